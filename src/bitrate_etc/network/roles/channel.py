"""The channel process: :class:`~bitrate_etc.network.emulator.ChannelEmulator` both ways.

DATA frames forward, ACK frames back, every frame logged: on the virtual clock at each
frame's model time (:func:`run_channel`), as the recovery protocol's discrete-event
scheduler (:func:`run_channel_recovery`), and on the wall clock in real time
(:func:`run_channel_wall`).
"""

from __future__ import annotations

import asyncio
import zlib
from collections import Counter
from typing import Any

from ..emulator import ChannelEmulator
from ..errors import FrameError
from ..frame import FrameKind, decode_frame
from ..node import Node, channel_configs

__all__ = ["run_channel", "run_channel_recovery", "run_channel_wall"]


async def run_channel(node: Node) -> None:
    """The channel on the virtual clock: each frame delivered at its model time."""
    spec, opts = node.spec, node.opts
    fwd_cfg, rev_cfg = channel_configs(spec, opts.faults)
    fwd = ChannelEmulator(fwd_cfg, seed=opts.channel_seed)
    rev = ChannelEmulator(rev_cfg, seed=opts.channel_seed + 1)
    pinger = asyncio.create_task(node.ping_peers())
    undelivered: list[tuple[str, int, int, float]] = []
    try:
        while True:
            msg = await node.get()
            op = msg["op"]
            if op == "finish":
                node.send("controller", "finish")
                break
            if op != "frame":
                continue
            data = bytes.fromhex(msg["data"])
            t = float(msg["t"])
            if msg["sender"] == "sensor":
                emulator, to, direction = fwd, "controller", "data"
            else:
                emulator, to, direction = rev, "sensor", "ack"
            for d in emulator.submit(data, t):
                if d.time > spec.horizon:  # in flight at the horizon
                    undelivered.append((direction, d.index, d.copy, d.time))
                    continue
                node.send(to, "frame", t=d.time, data=d.data.hex())
    finally:
        pinger.cancel()
        node.write_report(
            {
                "data": [r.to_dict() for r in fwd.log],
                "ack": [r.to_dict() for r in rev.log],
                "seed": opts.channel_seed,
                "after_horizon": undelivered,
                "config": {"data": fwd_cfg.to_dict(), "ack": rev_cfg.to_dict()},
            }
        )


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


async def run_channel_recovery(node: Node) -> None:
    """The channel of the recovery protocol on the virtual clock: a discrete-event scheduler
    of the frame path. A sensor frame comes with its deadline T; the channel hands out the
    deliveries of both directions in time order up to T, waits for each receiver's answer
    (the controller's ACK_AT or request enters the reverse channel at its time), and ends the
    round when the sensor takes a frame or, with ``quiet``, at T."""
    import heapq

    spec, opts = node.spec, node.opts
    fwd_cfg, rev_cfg = channel_configs(spec, opts.faults)
    fwd = ChannelEmulator(fwd_cfg, seed=opts.channel_seed)
    rev = ChannelEmulator(rev_cfg, seed=opts.channel_seed + 1)
    pinger = asyncio.create_task(node.ping_peers())
    heap: list[tuple[float, int, int, str, Any]] = []
    order = [0]
    now = [spec.design.t0]
    updates = [0]
    lost_at_controller: list[float] = []

    def push(direction: str, deliveries: list[Any]) -> None:
        for d in deliveries:
            order[0] += 1
            heapq.heappush(heap, (d.time, 0 if direction == "data" else 1, order[0], direction, d))

    def submit(direction: str, data: bytes, t: float) -> None:
        emulator = fwd if direction == "data" else rev
        t = max(t, emulator.log[-1].t_send) if emulator.log else t
        push(direction, emulator.submit(data, t))

    def tap(d: Any) -> None:
        """The eavesdropper on the path (the injector) hears a frame once its receiver has
        taken it: on the virtual clock time is the channel's messages', so a replay that
        overtook the delivery would reach the receiver with no time of its own."""
        if "tap" in node.peers:
            node.send_raw("tap", d.data)

    async def round_(deadline: float) -> None:
        limit = min(deadline, spec.horizon)
        while heap and heap[0][0] <= limit:
            t, _p, _o, direction, d = heapq.heappop(heap)
            now[0] = max(now[0], t)
            if direction == "data":
                node.send(
                    "controller", "frame", t=t, data=d.data.hex(), corrupted=bool(d.flipped_bits)
                )
                while True:
                    reply = await node.get("done", "frame", timeout=DONE_TIMEOUT)
                    if reply["op"] == "frame":  # a restarted controller's request
                        submit("ack", bytes.fromhex(reply["data"]), now[0])
                        continue
                    break
                tap(d)
                if reply["op"] == "silence":
                    lost_at_controller.append(t)
                    continue
                updates[0] = int(reply["updates"])
                if reply.get("reply"):
                    submit("ack", bytes.fromhex(reply["reply"]), float(reply["t"]))
            else:
                node.send("sensor", "frame", t=t, data=d.data.hex(), updates=updates[0])
                took = await node.get("took")
                tap(d)
                if took["accepted"]:
                    return
        node.send("sensor", "quiet", t=deadline, updates=updates[0])

    try:
        while True:
            msg = await node.get()
            op = msg["op"]
            if op == "finish":
                node.send("controller", "finish")
                break
            if op != "frame":
                continue
            data = bytes.fromhex(msg["data"])
            if msg["sender"] == "sensor":
                t = float(msg["t"])
                now[0] = max(now[0], t)
                submit("data", data, t)
                await round_(float(msg["timer"]))
            else:  # a restarted controller's request, stamped with the channel's time
                submit("ack", data, now[0])
    finally:
        pinger.cancel()
        node.write_report(
            {
                "data": [r.to_dict() for r in fwd.log],
                "ack": [r.to_dict() for r in rev.log],
                "seed": opts.channel_seed,
                "after_horizon": [(dirn, d.index, d.copy, t) for t, _p, _o, dirn, d in heap],
                "lost_at_controller": lost_at_controller,
                "config": {"data": fwd_cfg.to_dict(), "ack": rev_cfg.to_dict()},
            }
        )
