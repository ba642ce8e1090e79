"""The plant process: the loop's exact flow (:class:`~bitrate_etc.network.runtime.PlantCore`).

It serves the sensor its state (the event detector's events, the wall clock's predictions and
samples) and applies the controller's x̂ updates; one loop (:func:`run_plant`) for both
clocks.
"""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np

from ..node import Node
from ..recovery import BaseState
from ..runtime import PlantCore

__all__ = ["run_plant"]


class _Plant:
    """The plant's answers to the sensor (``advance``, ``predict``, ``sample``) and its
    x̂ updates; a request the controller's update has not reached yet waits for it."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.core = PlantCore(node.spec)
        self.waiting: dict[str, Any] | None = None
        self.pushes: set[asyncio.Task[None]] = set()
        self.serving = {"advance": self.serve, "predict": self.predict, "sample": self.sample}
        # the wall clock's recovery protocol: the sensor names the sequence number it had
        # acknowledged, which need not be the count of updates (a frame given up on, a RESYNC)
        self.by_seq = node.wall and node.opts.recovery
        self.last_seq = 0

    def reading(self, ev: Any, **extra: Any) -> None:
        """The plant's reading at a sample (or an event) to the sensor."""
        self.node.send(
            "sensor", "event", t=ev.t, x=ev.x, xe=ev.xe, V=ev.V, Vd=ev.Vd, reason=ev.reason, **extra
        )

    def serve(self, msg: dict[str, Any]) -> None:
        core = self.core
        ev = core.advance(msg["delta"], msg["t_ref"])
        if ev is None:
            stop = core.stop
            self.node.send("sensor", "end", stop=None if stop is None else list(stop[:4]))
        else:
            self.reading(ev)

    def predict(self, msg: dict[str, Any]) -> None:
        got = self.core.predict(msg["delta"], msg["t_ref"])
        self.node.send(
            "sensor",
            "prediction",
            t=None if got is None else got[0],
            reason=None if got is None else got[1],
            since=self.core.loop.point.t,  # the actuator's last jump: no sample before it
        )

    async def push(self, ev: Any, sid: Any) -> None:
        assert self.node.clock is not None
        await self.node.clock.wait_until(ev.t)
        self.reading(ev, served=self.node.now(), id=sid)

    def sample(self, msg: dict[str, Any]) -> None:
        # a sample asked while another's reading is not served yet replaces it (the wall
        # clock's sensor answers a RESYNC_REQUEST first): a cancelled push has sent nothing
        for task in self.pushes:
            if not task.done() and task.cancel():
                self.core.withdraw_sample()
        self.pushes.clear()
        ev = self.core.sample(float(msg["t"]), msg["reason"], msg.get("delta"), msg.get("t_ref"))
        if msg.get("push") and self.node.wall:
            # the sampler's reading leaves at t on the wall clock (at once if t is past):
            # the sensor asks ahead and sleeps, so no request waits for a process to wake
            self.pushes.add(asyncio.create_task(self.push(ev, msg.get("id"))))
            return
        self.reading(ev, id=msg.get("id"))

    def behind(self, msg: dict[str, Any]) -> bool:
        need = int(msg.get("k", 0))
        return (self.last_seq if self.by_seq else self.core.updates) < need

    def update(self, msg: dict[str, Any]) -> None:
        """The controller's x̂ update; then the request that waited for it."""
        node, base = self.node, msg.get("base")
        self.core.update(
            float(msg["r"]),
            np.asarray(msg["xhat"], dtype=float),
            bytes.fromhex(msg["packet"]),
            None if base is None else BaseState.from_message(base),
            # the wall clock: the actuator applies x̂ when the update really arrived
            arrival=(float(msg["_at"]) if node.wall and node.opts.actuator == "arrival" else None),
        )
        if msg.get("seq") is not None:
            self.last_seq = max(self.last_seq, int(msg["seq"]))
            self.core.applied[-1]["seq"] = int(msg["seq"])
        if self.waiting is not None and not self.behind(self.waiting):
            self.serving[self.waiting["op"]](self.waiting)
            self.waiting = None

    def on_message(self, msg: dict[str, Any]) -> None:
        op = msg["op"]
        if op == "update":
            self.update(msg)
        elif op == "advance" and self.core.updates < int(msg["k"]):
            self.waiting = msg  # the controller's x̂ of transmission k is still on its way
        elif op in ("predict", "sample") and self.behind(msg):
            self.waiting = msg
        elif op in self.serving:
            self.serving[op](msg)
        elif op == "stop":
            self.core.stop_at_event(msg["name"], msg["rule"], msg["message"])


async def run_plant(node: Node) -> None:
    """The plant on either clock: it serves the sensor and applies the controller's x̂
    until ``finish``; a plant that failed or was stopped ends its record where it got to."""
    me = _Plant(node)
    pinger = asyncio.create_task(node.ping_peers())
    finished = False
    try:
        while (msg := await node.get())["op"] != "finish":
            me.on_message(msg)
        finished = True
    finally:
        if not finished:  # failed or stopped: the record ends where the plant got to
            me.core.abort(f"the {node.role} stopped before the run's end")
        pinger.cancel()
        node.write_report(me.core.report())
