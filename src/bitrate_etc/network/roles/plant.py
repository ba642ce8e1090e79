"""The plant process: the loop's exact flow (:class:`~bitrate_etc.network.runtime.PlantCore`).

It serves the sensor its state (the event detector's events, the wall clock's predictions and
samples) and applies the controller's x̂ updates; one main for both clocks.
"""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np

from ..node import Node
from ..recovery import BaseState
from ..runtime import PlantCore

__all__ = ["run_plant"]


async def run_plant(node: Node) -> None:
    """The plant on either clock: it serves the sensor and applies the controller's x̂."""
    core = PlantCore(node.spec)
    waiting: dict[str, Any] | None = None
    pinger = asyncio.create_task(node.ping_peers())

    def reading(ev: Any, **extra: Any) -> None:
        """The plant's reading at a sample (or an event) to the sensor."""
        node.send(
            "sensor", "event", t=ev.t, x=ev.x, xe=ev.xe, V=ev.V, Vd=ev.Vd, reason=ev.reason, **extra
        )

    def serve(msg: dict[str, Any]) -> None:
        ev = core.advance(msg["delta"], msg["t_ref"])
        if ev is None:
            stop = core.stop
            node.send("sensor", "end", stop=None if stop is None else list(stop[:4]))
        else:
            reading(ev)

    def predict(msg: dict[str, Any]) -> None:
        got = core.predict(msg["delta"], msg["t_ref"])
        node.send(
            "sensor",
            "prediction",
            t=None if got is None else got[0],
            reason=None if got is None else got[1],
            since=core.loop.point.t,  # the actuator's last jump: no sample before it
        )

    pushes: set[asyncio.Task[None]] = set()

    async def push(ev: Any, sid: Any) -> None:
        assert node.clock is not None
        await node.clock.wait_until(ev.t)
        reading(ev, served=node.now(), id=sid)

    def sample(msg: dict[str, Any]) -> None:
        # a sample asked while another's reading is not served yet replaces it (the wall
        # clock's sensor answers a RESYNC_REQUEST first): a cancelled push has sent nothing
        for task in pushes:
            if not task.done() and task.cancel():
                core.withdraw_sample()
        pushes.clear()
        ev = core.sample(float(msg["t"]), msg["reason"], msg.get("delta"), msg.get("t_ref"))
        if msg.get("push") and node.clock is not None:
            # the sampler's reading leaves at t on the wall clock (at once if t is past):
            # the sensor asks ahead and sleeps, so no request waits for a process to wake
            pushes.add(asyncio.create_task(push(ev, msg.get("id"))))
            return
        reading(ev, id=msg.get("id"))

    serving = {"advance": serve, "predict": predict, "sample": sample}
    # the wall clock's recovery protocol: the sensor names the sequence number it had
    # acknowledged, which need not be the count of updates (a frame given up on, a RESYNC)
    by_seq = node.clock is not None and node.opts.recovery
    last_seq = [0]

    def behind(msg: dict[str, Any]) -> bool:
        need = int(msg.get("k", 0))
        return (last_seq[0] if by_seq else core.updates) < need

    finished = False
    try:
        while True:
            msg = await node.get()
            op = msg["op"]
            if op == "advance":
                if core.updates < int(msg["k"]):
                    waiting = msg  # the controller's x̂ of transmission k is still on its way
                else:
                    serve(msg)
            elif op == "update":
                base = msg.get("base")
                core.update(
                    float(msg["r"]),
                    np.asarray(msg["xhat"], dtype=float),
                    bytes.fromhex(msg["packet"]),
                    None if base is None else BaseState.from_message(base),
                    # the wall clock: the actuator applies x̂ when the update really arrived
                    arrival=(
                        float(msg["_at"])
                        if node.clock is not None and node.opts.actuator == "arrival"
                        else None
                    ),
                )
                if msg.get("seq") is not None:
                    last_seq[0] = max(last_seq[0], int(msg["seq"]))
                    core.applied[-1]["seq"] = int(msg["seq"])
                if waiting is not None and not behind(waiting):
                    serving[waiting["op"]](waiting)
                    waiting = None
            elif op == "predict":
                if behind(msg):
                    waiting = msg
                else:
                    predict(msg)
            elif op == "sample":
                if behind(msg):
                    waiting = msg
                else:
                    sample(msg)
            elif op == "stop":
                core.stop_at_event(msg["name"], msg["rule"], msg["message"])
            elif op == "finish":
                break
        finished = True
    finally:
        if not finished:  # failed or stopped: the record ends where the plant got to
            core.abort(f"the {node.role} stopped before the run's end")
        pinger.cancel()
        node.write_report(core.report())
