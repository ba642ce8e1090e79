"""The channel process: :class:`~bitrate_etc.network.emulator.ChannelEmulator` both ways.

DATA frames forward, ACK frames back, every frame logged; one loop (:func:`run_channel`)
over the run's clock: on the virtual clock a discrete-event scheduler of the frame path
(:class:`_Rounds`, the recovery protocol on or idle), on the wall clock each frame sent on
when its delivery time comes in real time (:class:`_Timers`).
"""

from __future__ import annotations

import asyncio
import heapq
import zlib
from collections import Counter
from typing import Any

from ..clock import VirtualClock
from ..emulator import ChannelEmulator, Delivery
from ..errors import FrameError
from ..frame import FrameKind, decode_frame
from ..node import Node, channel_configs

__all__ = ["run_channel"]


#: real seconds the virtual clock's channel waits for the controller's answer to a DATA
#: frame before it counts the frame as lost at the controller (a controller that was killed)
DONE_TIMEOUT = 0.5


class _Channel:
    """The two emulated channels of the design (DATA forward, ACK back) and their logs."""

    def __init__(self, node: Node) -> None:
        self.node, self.spec, opts = node, node.spec, node.opts
        self.fwd_cfg, self.rev_cfg = channel_configs(self.spec, opts.faults)
        self.fwd = ChannelEmulator(self.fwd_cfg, seed=opts.channel_seed)
        self.rev = ChannelEmulator(self.rev_cfg, seed=opts.channel_seed + 1)

    async def on_message(self, msg: dict[str, Any]) -> None:
        raise NotImplementedError

    def submit(self, direction: str, data: bytes, t: float) -> list[Delivery]:
        """The frame into its direction's emulator at t (arrivals on one channel are
        ordered: equal stamps stay in order); its deliveries."""
        emulator = self.fwd if direction == "data" else self.rev
        t = max(t, emulator.log[-1].t_send) if emulator.log else t
        return emulator.submit(data, t)

    def report(self) -> dict[str, Any]:
        return {
            "data": [r.to_dict() for r in self.fwd.log],
            "ack": [r.to_dict() for r in self.rev.log],
            "seed": self.node.opts.channel_seed,
            "config": {"data": self.fwd_cfg.to_dict(), "ack": self.rev_cfg.to_dict()},
        }


class _Rounds(_Channel):
    """The channel on the virtual clock: a discrete-event scheduler of the frame path. A
    sensor frame comes with its deadline T; the channel hands out the deliveries of both
    directions in time order up to T, waits for each receiver's answer (the controller's
    ACK or request enters the reverse channel at its time), and ends the round when the
    sensor takes a frame or, with ``quiet``, at T. A frame without a deadline (in flight at
    the horizon) is logged, not delivered. Without faults (the recovery protocol idle) a
    round is the frame at t_k + Δ(p_k) and its ACK; a silent controller is then an error,
    not a loss."""

    def __init__(self, node: Node) -> None:
        super().__init__(node)
        assert isinstance(node.clock, VirtualClock)
        #: the channel's time: that of the latest message or delivery (the virtual clock)
        self.clock = node.clock
        self.heap: list[tuple[float, int, int, str, Delivery]] = []
        self.order = 0
        self.updates = 0
        self.lost_at_controller: list[float] = []
        self.done_timeout = DONE_TIMEOUT if node.opts.recovery else None

    def push(self, direction: str, data: bytes, t: float) -> None:
        for d in self.submit(direction, data, t):
            self.order += 1
            prio = 0 if direction == "data" else 1
            heapq.heappush(self.heap, (d.time, prio, self.order, direction, d))

    def tap(self, d: Delivery) -> None:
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
            self.push("ack", data, self.clock.now())
            return
        t = float(msg["t"])
        self.clock.observe(t)
        self.push("data", data, t)
        if msg.get("timer") is not None:
            await self.round_(float(msg["timer"]))

    async def round_(self, deadline: float) -> None:
        node = self.node
        limit = min(deadline, self.spec.horizon)
        while self.heap and self.heap[0][0] <= limit:
            t, _p, _o, direction, d = heapq.heappop(self.heap)
            # a delivery due before the channel's time (left from a round that ended when
            # the sensor took an earlier frame, e.g. a restarted controller's request) is
            # handed out now: a receiver never sees a time before the latest one
            t = self.clock.observe(t)
            if direction == "data":
                await self.to_controller(t, d)
                continue
            node.send("sensor", "frame", t=t, data=d.data.hex(), updates=self.updates)
            took = await node.get("took")
            self.tap(d)
            if took["accepted"]:
                return
        node.send("sensor", "quiet", t=deadline, updates=self.updates)

    async def to_controller(self, t: float, d: Delivery) -> None:
        """A DATA delivery: the controller's ``done`` (its reply enters the reverse channel)
        or its silence (a killed controller: the frame is lost there)."""
        node = self.node
        node.send("controller", "frame", t=t, data=d.data.hex(), corrupted=bool(d.flipped_bits))
        while True:
            reply = await node.get("done", "frame", timeout=self.done_timeout)
            if reply["op"] != "frame":
                break
            self.push("ack", bytes.fromhex(reply["data"]), self.clock.now())  # a restarted one's
        self.tap(d)
        if reply["op"] == "silence":
            self.lost_at_controller.append(t)
            return
        self.updates = int(reply["updates"])
        if reply.get("reply"):
            self.push("ack", bytes.fromhex(reply["reply"]), float(reply["t"]))

    def report(self) -> dict[str, Any]:
        return super().report() | {
            "after_horizon": [(dirn, d.index, d.copy, t) for t, _p, _o, dirn, d in self.heap],
            "lost_at_controller": self.lost_at_controller,
        }


class _Timers(_Channel):
    """The channel on the wall clock: each frame is submitted to the emulator at its
    arrival time and sent on when the emulator's delivery time comes (real time). Only
    the loop's frames are the loop's bits: datagrams from a third address, or (with a key)
    that fail their tag, are counted by reason and not submitted."""

    def __init__(self, node: Node) -> None:
        super().__init__(node)
        assert node.clock is not None
        self.clock = node.clock
        self.sent: list[dict[str, Any]] = []
        self.tasks: set[asyncio.Task[None]] = set()
        self.ends = {node.peers["sensor"], node.peers["controller"]}
        self.refused: Counter[str] = Counter()

    def loop_frame(self, msg: dict[str, Any]) -> bool:
        if msg.get("from") not in self.ends:  # the tap's address: not the loop's traffic
            self.refused["not from the sensor or the controller"] += 1
            return False
        key = self.node.opts.key
        if key is not None:
            try:
                decode_frame(msg["data"], key=key)
            except FrameError as exc:
                self.refused[type(exc).__name__] += 1
                return False
        return True

    async def on_message(self, msg: dict[str, Any]) -> None:
        if msg["op"] != "raw" or not self.loop_frame(msg):
            return
        data = msg["data"]
        kind = data[1] & 0x0F if len(data) > 1 else 0
        if kind in (FrameKind.ACK, FrameKind.ACK_AT, FrameKind.RESYNC_REQUEST):
            to, direction = "sensor", "ack"
        else:
            to, direction = "controller", "data"
        for d in self.submit(direction, data, float(msg["at"])):
            if d.time <= self.clock.now():  # due (an instantaneous channel): on at once
                self.deliver_now(d, to, direction)
            else:
                self.tasks.add(asyncio.create_task(self.deliver(d, to, direction)))
                self.tasks = {x for x in self.tasks if not x.done()}

    async def deliver(self, d: Delivery, to: str, direction: str) -> None:
        await self.clock.wait_until(d.time)  # spins the last stretch: no 1 ms timer slack
        self.deliver_now(d, to, direction)

    def deliver_now(self, d: Delivery, to: str, direction: str) -> None:
        node = self.node
        node.send_raw(to, d.data)
        if "tap" in node.peers:  # an eavesdropper on the path (the injector) hears it too
            node.send_raw("tap", d.data)
        self.sent.append(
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

    def report(self) -> dict[str, Any]:
        return super().report() | {
            "after_horizon": [],
            "sent": self.sent,
            "refused": dict(self.refused),
        }


async def run_channel(node: Node) -> None:
    """The channel on the run's clock (:class:`_Rounds` or :class:`_Timers`) until the
    sensor's ``finish``, which it passes to the controller; then its report."""
    me: _Channel = _Timers(node) if node.opts.clock == "wall" else _Rounds(node)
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
