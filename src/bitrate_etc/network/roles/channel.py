"""The channel process: :class:`~bitrate_etc.network.emulator.ChannelEmulator` both ways.

DATA frames forward, ACK frames back, every frame logged: on the virtual clock at each
frame's model time (:func:`run_channel`), as the recovery protocol's discrete-event
scheduler (:func:`run_channel_recovery`), and on the wall clock in real time
(:func:`run_channel_wall`).
"""

from __future__ import annotations

import asyncio
import heapq
import zlib
from collections import Counter
from typing import Any

from ..emulator import ChannelEmulator
from ..errors import FrameError
from ..frame import FrameKind, decode_frame
from ..node import Node, channel_configs

__all__ = ["run_channel_virtual", "run_channel_wall"]


async def run_channel_wall(node: Node) -> None:
    """The channel on the wall clock: each frame is submitted to the emulator at its
    arrival time and sent on when the emulator's delivery time comes (real time)."""
    spec, opts = node.spec, node.opts
    clock = node.clock
    assert clock is not None
    fwd_cfg, rev_cfg = channel_configs(spec, opts.faults)
    fwd = ChannelEmulator(fwd_cfg, seed=opts.channel_seed)
    rev = ChannelEmulator(rev_cfg, seed=opts.channel_seed + 1)
    loop = asyncio.get_running_loop()
    pinger = asyncio.create_task(node.ping_peers())
    sent: list[dict[str, Any]] = []
    tasks: set[asyncio.Task[None]] = set()
    ends = {node.peers["sensor"], node.peers["controller"]}
    #: datagrams not submitted to the emulator, by reason (their bits are not the loop's)
    refused: Counter[str] = Counter()

    def deliver_now(d: Any, to: str, direction: str) -> None:
        node.send_raw(to, d.data)
        if "tap" in node.peers:  # an eavesdropper on the path (the injector) hears it too
            node.send_raw("tap", d.data)
        sent.append(
            {
                "direction": direction,
                "index": d.index,
                "copy": d.copy,
                "model": d.time,
                "sent": node.now(),
                # the copy's CRC-32 of its bytes, and whether bits of it were flipped: the
                # controller's decoded frames are checked against the corrupted ones
                "digest": zlib.crc32(d.data),
                "corrupted": bool(d.flipped_bits),
            }
        )

    async def deliver(d: Any, to: str, direction: str) -> None:
        await clock.wait_until(d.time)  # spins the last stretch: no 1 ms timer slack
        deliver_now(d, to, direction)

    try:
        while True:
            msg = await node.get()
            if msg["op"] == "finish":
                node.send("controller", "finish")
                break
            if msg["op"] != "raw":
                continue
            t = float(msg["at"])
            data = msg["data"]
            if msg.get("from") not in ends:  # the tap's address: not the loop's traffic
                refused["not from the sensor or the controller"] += 1
                continue
            if opts.key is not None:  # only the loop's frames are the loop's bits
                try:
                    decode_frame(data, key=opts.key)
                except FrameError as exc:
                    refused[type(exc).__name__] += 1
                    continue
            kind = data[1] & 0x0F if len(data) > 1 else 0
            if kind in (FrameKind.ACK, FrameKind.ACK_AT, FrameKind.RESYNC_REQUEST):
                emulator, to, direction = rev, "sensor", "ack"
            else:
                emulator, to, direction = fwd, "controller", "data"
            if emulator.log:  # arrivals on one clock are ordered; equal stamps stay in order
                t = max(t, emulator.log[-1].t_send)
            for d in emulator.submit(data, t):
                if d.time <= clock.now():  # due (an instantaneous channel): on at once
                    deliver_now(d, to, direction)
                else:
                    tasks.add(loop.create_task(deliver(d, to, direction)))
                    tasks = {x for x in tasks if not x.done()}
    finally:
        pinger.cancel()
        node.write_report(
            {
                "data": [r.to_dict() for r in fwd.log],
                "ack": [r.to_dict() for r in rev.log],
                "seed": opts.channel_seed,
                "after_horizon": [],
                "sent": sent,
                "refused": dict(refused),
                "config": {"data": fwd_cfg.to_dict(), "ack": rev_cfg.to_dict()},
            }
        )


#: frame as lost at the controller (a controller that was killed)
DONE_TIMEOUT = 0.5


class _Rounds:
    """The channel on the virtual clock: a discrete-event scheduler of the frame path. A
    sensor frame comes with its deadline T; the channel hands out the deliveries of both
    directions in time order up to T, waits for each receiver's answer (the controller's
    ACK or request enters the reverse channel at its time), and ends the round when the
    sensor takes a frame or, with ``quiet``, at T. A frame without a deadline (in flight at
    the horizon) is logged, not delivered. Without faults (the recovery protocol idle) a
    round is the frame at t_k + Δ(p_k) and its ACK; a silent controller is then an error,
    not a loss."""

    def __init__(self, node: Node) -> None:
        self.node, self.spec = node, node.spec
        opts = node.opts
        self.fwd_cfg, self.rev_cfg = channel_configs(self.spec, opts.faults)
        self.fwd = ChannelEmulator(self.fwd_cfg, seed=opts.channel_seed)
        self.rev = ChannelEmulator(self.rev_cfg, seed=opts.channel_seed + 1)
        self.heap: list[tuple[float, int, int, str, Any]] = []
        self.order = 0
        self.now = self.spec.design.t0
        self.updates = 0
        self.lost_at_controller: list[float] = []
        self.done_timeout = DONE_TIMEOUT if opts.recovery else None

    def submit(self, direction: str, data: bytes, t: float) -> None:
        emulator = self.fwd if direction == "data" else self.rev
        t = max(t, emulator.log[-1].t_send) if emulator.log else t
        for d in emulator.submit(data, t):
            self.order += 1
            prio = 0 if direction == "data" else 1
            heapq.heappush(self.heap, (d.time, prio, self.order, direction, d))

    def tap(self, d: Any) -> None:
        """The eavesdropper on the path (the injector) hears a frame once its receiver has
        taken it: on the virtual clock time is the channel's messages', so a replay that
        overtook the delivery would reach the receiver with no time of its own."""
        if "tap" in self.node.peers:
            self.node.send_raw("tap", d.data)

    async def on_message(self, msg: dict[str, Any]) -> None:
        if msg["op"] != "frame":
            return
        data = bytes.fromhex(msg["data"])
        if msg["sender"] != "sensor":  # a restarted controller's request, at the channel's time
            self.submit("ack", data, self.now)
            return
        t = float(msg["t"])
        self.now = max(self.now, t)
        self.submit("data", data, t)
        if msg.get("timer") is not None:
            await self.round_(float(msg["timer"]))

    async def round_(self, deadline: float) -> None:
        node = self.node
        limit = min(deadline, self.spec.horizon)
        while self.heap and self.heap[0][0] <= limit:
            t, _p, _o, direction, d = heapq.heappop(self.heap)
            self.now = max(self.now, t)
            if direction == "data":
                await self.to_controller(t, d)
                continue
            node.send("sensor", "frame", t=t, data=d.data.hex(), updates=self.updates)
            took = await node.get("took")
            self.tap(d)
            if took["accepted"]:
                return
        node.send("sensor", "quiet", t=deadline, updates=self.updates)

    async def to_controller(self, t: float, d: Any) -> None:
        """A DATA delivery: the controller's ``done`` (its reply enters the reverse channel)
        or its silence (a killed controller: the frame is lost there)."""
        node = self.node
        node.send("controller", "frame", t=t, data=d.data.hex(), corrupted=bool(d.flipped_bits))
        while True:
            reply = await node.get("done", "frame", timeout=self.done_timeout)
            if reply["op"] != "frame":
                break
            self.submit("ack", bytes.fromhex(reply["data"]), self.now)  # a restarted one's
        self.tap(d)
        if reply["op"] == "silence":
            self.lost_at_controller.append(t)
            return
        self.updates = int(reply["updates"])
        if reply.get("reply"):
            self.submit("ack", bytes.fromhex(reply["reply"]), float(reply["t"]))

    def report(self) -> dict[str, Any]:
        return {
            "data": [r.to_dict() for r in self.fwd.log],
            "ack": [r.to_dict() for r in self.rev.log],
            "seed": self.node.opts.channel_seed,
            "after_horizon": [(dirn, d.index, d.copy, t) for t, _p, _o, dirn, d in self.heap],
            "lost_at_controller": self.lost_at_controller,
            "config": {"data": self.fwd_cfg.to_dict(), "ack": self.rev_cfg.to_dict()},
        }


async def run_channel_virtual(node: Node) -> None:
    """The channel on the virtual clock (:class:`_Rounds`)."""
    me = _Rounds(node)
    pinger = asyncio.create_task(node.ping_peers())
    try:
        while True:
            msg = await node.get()
            if msg["op"] == "finish":
                node.send("controller", "finish")
                break
            await me.on_message(msg)
    finally:
        pinger.cancel()
        node.write_report(me.report())
