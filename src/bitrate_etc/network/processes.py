"""The four processes of a networked loop: plant, sensor, controller, channel.

Each process binds one UDP endpoint (``--listen``) and knows its peers' addresses
(``--peer ROLE=HOST:PORT``):

=========== ================== =================================================
role        peers              what it does
=========== ================== =================================================
plant       sensor, controller integrates the loop exactly (:class:`PlantCore`); serves
                               the sensor its state; applies the controller's x̂
sensor      plant, channel     :class:`~bitrate_etc.network.nodes.SensorNode`: trigger,
                               bits, encoder; DATA frames out, ACK frames in
channel     sensor, controller :class:`~bitrate_etc.network.emulator.ChannelEmulator`
                               both ways (DATA forward, ACK back); logs every frame
controller  channel, plant     :class:`~bitrate_etc.network.nodes.ControllerNode`:
                               frames in, x̂ to the plant, ACK frames back
=========== ================== =================================================

The plant–sensor and controller–plant links are local and not rate-limited (the paper's
sensor reads x; its actuator applies u = K x̂); they carry JSON messages
(:func:`~bitrate_etc.network.runtime.encode_message`). The sensor–channel–controller path
carries frames (:mod:`bitrate_etc.network.frame`).

**The virtual clock.** Time advances by messages: every message on the frame path carries
its virtual time (the send time t_k of a DATA frame, the arrival time the channel's model
gives it, the time of the ACK). The sensor asks the plant to run the event detector over
its exact flow with the encoder's bound state, so the same detector on the same flow
finds the same events as :func:`bitrate_etc.simulate`; the channel delivers each frame at
its model time (t_k + Δ(p) without faults); the controller decodes at that time and sends
its x̂ to the plant; the plant applies the jump before it serves the next event.

**Start and end.** A process answers ``ping`` with ``pong`` (``ready`` once its own peers
other than the sensor answered); the sensor starts when the plant and the channel are
ready and ends the run with ``finish``, which the channel passes to the controller. Each
process then writes its report (``--report``) and exits.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..coding.base import NoAllocation
from ..kernel import firing_sample, sample_time
from .emulator import ChannelEmulator
from .errors import FrameAuthError, FrameError, FrameReplayed, FrameStale, NetworkUsageError
from .frame import Frame, FrameKind, decode_frame, encode_frame
from .node import (
    ACTUATOR_MARGIN_REAL,
    IDLE_TIMEOUT,
    SENSOR_PERIOD,
    Node,
    NodeOptions,
    channel_configs,
    lookahead_of,
    raw_counter,
    recovery_of,
    slot_protocol,
    wall_recovery_of,
)
from .nodes import ControllerNode, SensorNode
from .recovery import (
    REF_BYTES,
    SLOT_MAX,
    TICK_BYTES,
    BaseState,
    Recovery,
    SlotRule,
    choose_slot,
    tick_index,
    within_T_M,
)
from .runtime import (
    EndpointState,
    PlantCore,
    RunSpec,
    decode_message,
    encode_message,
    prepare,
    to_plain,
)
from .udp import open_endpoint

__all__ = ["run_node"]


async def _plant(node: Node) -> None:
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
    pinger.cancel()
    node.write_report(core.report())


async def _sensor(node: Node) -> None:
    spec, opts = node.spec, node.opts
    sensor = SensorNode(spec.design, bits=spec.bits, key=opts.key)
    enc = sensor.encoder
    await node.ping_peers(need_ready=("plant", "channel"))
    states: list[dict[str, Any]] = []
    acked = 0
    while True:
        node.send("plant", "advance", k=acked, delta=enc.delta, t_ref=enc.t_ref)
        msg = await node.get("event", "end")
        if msg["op"] == "end":
            break
        t_k = float(msg["t"])
        try:
            frame = sensor.transmit(
                t_k,
                np.asarray(msg["xe"], dtype=float),
                float(msg["V"]),
                float(msg["Vd"]),
                msg["reason"],
            )
        except NoAllocation as exc:
            node.send("plant", "stop", name=exc.name, rule=exc.rule, message=exc.message)
            break
        tx = sensor.transmissions[-1]
        node.send("channel", "frame", t=t_k, data=frame.hex())
        if tx.r is not None and tx.r > spec.horizon:  # in flight at the horizon
            break
        while True:  # the ACK of this frame
            ack = await node.get("frame")
            try:
                seq = sensor.on_ack(bytes.fromhex(ack["data"]))
            except FrameError:
                continue
            acked = seq
            states.append(
                EndpointState(seq, enc.r, enc.xhat_r.copy(), enc.delta, enc.t_ref).to_message()
            )
            break
    for peer in ("plant", "channel"):
        node.send(peer, "finish")
    node.write_report(
        {
            "transmissions": [tx.to_dict() for tx in sensor.transmissions],
            "states": to_plain(states),
            "out_of_box": [list(o) for o in enc.out_of_box],
            "tag_bits": 0 if opts.key is None else opts.key.tag_bits,
        }
    )


async def _controller(node: Node) -> None:
    controller = ControllerNode(node.spec.design, key=node.opts.key)
    dec = controller.decoder
    pinger = asyncio.create_task(node.ping_peers())
    states: list[dict[str, Any]] = []
    while True:
        msg = await node.get()
        if msg["op"] == "finish":
            break
        if msg["op"] != "frame":
            continue
        r = float(msg["t"])
        data = bytes.fromhex(msg["data"])
        rec = controller.on_frame(data, r)
        if rec.xhat is None or rec.ack is None:
            continue
        seq = decode_frame(rec.ack, key=node.opts.key).seq
        node.send("plant", "update", r=r, xhat=rec.xhat, packet=dec.received[-1].hex())
        states.append(
            EndpointState(seq, dec.r, dec.xhat_r.copy(), dec.delta, dec.t_ref).to_message()
        )
        node.send("channel", "frame", t=r, data=rec.ack.hex())
    pinger.cancel()
    node.write_report(
        {
            "states": to_plain(states),
            "received": [p.hex() for p in dec.received],
            "refused": list(controller.refused),
        }
    )


async def _channel(node: Node) -> None:
    spec, opts = node.spec, node.opts
    fwd_cfg, rev_cfg = channel_configs(spec, opts.faults)
    fwd = ChannelEmulator(fwd_cfg, seed=opts.channel_seed)
    rev = ChannelEmulator(rev_cfg, seed=opts.channel_seed + 1)
    pinger = asyncio.create_task(node.ping_peers())
    undelivered: list[tuple[str, int, int, float]] = []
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


def _lateness_record(
    seq: int, t_k: float, r_k: float, r_model: float, a: float, T_M: float
) -> dict[str, Any]:
    """A decoded frame's entry in the wall clock's report: its times and its lateness
    a − r_model (against the model reception time) and a − (t_k + T_M)."""
    return {
        "seq": seq,
        "t_k": t_k,
        "r_k": r_k,
        "r_model": r_model,
        "arrival": a,
        "lateness": a - r_model,
        "lateness_vs_T_M": a - (t_k + T_M),
    }


async def _controller_wall(node: Node) -> None:
    """The controller on the wall clock: a DATA frame arrives at a (simulated) time a; its
    tick gives t_k on the sensor's grid. It decodes at the model reception time
    r_k = t_k + Δ(p_k) and answers ACK, or, under the slot protocol
    (:func:`slot_protocol`), at the first slot r = t_k + Δ(p_k) + m h at or after the
    decision time plus :data:`ACTUATOR_MARGIN_REAL` × speed (``--slot-policy earliest``) or
    the latest slot r ≤ t_k + T_M after it (``latest``, :func:`choose_slot`), and answers
    ACK_AT(seq, m).
    Each frame's lateness a − (t_k + Δ(p_k)) and, with slots, its delay r − t_k against
    T_M are recorded."""
    spec, opts = node.spec, node.opts
    controller = ControllerNode(spec.design, key=opts.key)
    dec, scheme = controller.decoder, spec.design.coding
    pinger = asyncio.create_task(node.ping_peers())
    states: list[dict[str, Any]] = []
    frames: list[dict[str, Any]] = []
    h = SENSOR_PERIOD
    T_M = spec.design.T_M
    slot = slot_protocol(opts, spec)
    margin = ACTUATOR_MARGIN_REAL * opts.speed
    while True:
        msg = await node.get()
        if msg["op"] == "finish":
            break
        if msg["op"] != "raw":
            continue
        a = float(msg["at"])
        try:
            frame = decode_frame(msg["data"], key=opts.key)
            if frame.kind is not FrameKind.DATA or len(frame.payload) <= TICK_BYTES:
                raise FrameError(f"a {frame.kind.name} frame reached the controller")
            controller.window.accept(frame.seq)
        except FrameError as exc:
            controller.refused.append(str(exc))
            frames.append({"arrival": a, "refused": str(exc)})
            continue
        tick = int.from_bytes(frame.payload[:TICK_BYTES], "big")
        packet = frame.payload[TICK_BYTES:]
        j_min = 0 if dec.k == 0 or dec.r > dec.t_ref else 1
        t_k = sample_time(dec.r, tick_index(tick, dec.r, h, a, j_min), h)
        alloc, _ = scheme.unpack(packet)
        delay = spec.design.channel.delay(scheme.delay_argument(alloc))
        r_model = t_k + delay
        record: dict[str, Any] = {}
        if slot:
            decided = node.now()
            m, r_k = choose_slot(t_k, delay, T_M, max(a, decided) + margin, h, opts.slot_policy)
            if m > SLOT_MAX:
                raise NetworkUsageError(
                    f"DATA frame {frame.seq} of t_k = {t_k!r} arrived at {a!r}: its slot m = "
                    f"{m} does not fit the ACK_AT's 16 bits",
                    parameter="frame",
                )
            xhat = dec.receive_at(packet, t_k, r_k)
            ack = Frame.ack_at(frame.seq, m)
            record = {"slot": m, "decided": decided, "delay": r_k - t_k, "T_M": T_M}
        else:
            r_k = r_model
            xhat = controller.receive_packet(packet, r_k)
            ack = Frame.ack(frame.seq)
        if not (slot and r_k > spec.horizon):  # a slot after the horizon: the record ends
            node.send("plant", "update", r=r_k, xhat=xhat, packet=packet.hex())
        states.append(
            EndpointState(frame.seq, dec.r, dec.xhat_r.copy(), dec.delta, dec.t_ref).to_message()
        )
        node.send_raw("channel", encode_frame(ack, key=opts.key))
        frames.append({**_lateness_record(frame.seq, t_k, r_k, r_model, a, T_M), **record})
    pinger.cancel()
    node.write_report(
        {
            "states": to_plain(states),
            "received": [p.hex() for p in dec.received],
            "refused": list(controller.refused),
            "frames": frames,
        }
    )


async def _channel_wall(node: Node) -> None:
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

    while True:
        msg = await node.get()
        if msg["op"] == "finish":
            node.send("controller", "finish")
            break
        if msg["op"] != "raw":
            continue
        t = float(msg["at"])
        data = msg["data"]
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
    pinger.cancel()
    node.write_report(
        {
            "data": [r.to_dict() for r in fwd.log],
            "ack": [r.to_dict() for r in rev.log],
            "seed": opts.channel_seed,
            "after_horizon": [],
            "sent": sent,
            "config": {"data": fwd_cfg.to_dict(), "ack": rev_cfg.to_dict()},
        }
    )


#: frame as lost at the controller (a controller that was killed)
DONE_TIMEOUT = 0.5


def _resync_frame(
    node: Node, sensor: SensorNode, t_s: float, ev: dict[str, Any], echo: int
) -> bytes | None:
    """The sensor's RESYNC at t_s from the plant's sample ``ev`` (answering ``echo``), or
    None when no allocation meets the scheme's rules: the plant is told to stop there."""
    try:
        return sensor.resync(
            t_s, np.asarray(ev["x"], dtype=float), float(ev["V"]), float(ev["Vd"]), echo=echo
        )
    except NoAllocation as exc:
        node.send("plant", "stop", name=exc.name, rule=exc.rule, message=exc.message)
        return None


async def _sensor_recovery(node: Node) -> None:
    """The sensor of the recovery protocol on the virtual clock: each frame goes to the
    channel with its retransmission deadline; the channel answers with the frames that reach
    the sensor before it (each one taken or not) or with ``quiet`` at the deadline."""
    spec, opts = node.spec, node.opts
    rec = recovery_of(spec, 0 if opts.key is None else opts.key.tag_bits)
    sensor = SensorNode(spec.design, bits=spec.bits, key=opts.key, recovery=rec)
    enc = sensor.encoder
    injected: dict[str, int] = {}

    def check_raw(data: bytes) -> None:
        kind, _seq = sensor.on_frame(data)
        if kind == "request":  # a valid request outside the channel: not from this run
            raise FrameStale("a RESYNC_REQUEST outside the channel", parameter="frame")

    node.on_raw = raw_counter(injected, check_raw)
    await node.ping_peers(need_ready=("plant", "channel"))
    states: list[dict[str, Any]] = []
    updates = 0
    ended: list[Any] = []

    def send(frame: bytes, t: float) -> None:
        node.send("channel", "frame", t=t, data=frame.hex(), timer=sensor.deadline)

    async def resync(t: float, echo: int) -> bool:
        """A RESYNC at t; False when the run ends instead (horizon, no allocation)."""
        if t > spec.horizon:
            return False
        sensor.give_up()
        node.send(
            "plant", "sample", t=t, reason="resync", k=updates, delta=enc.delta, t_ref=enc.t_ref
        )
        ev = await node.get("event")
        frame = _resync_frame(node, sensor, t, ev, echo)
        if frame is None:
            return False
        send(frame, t)
        return True

    running = True
    while running:
        node.send("plant", "advance", k=updates, delta=enc.delta, t_ref=enc.t_ref)
        msg = await node.get("event", "end")
        if msg["op"] == "end":
            ended = msg.get("stop") or []
            break
        t_k = float(msg["t"])
        try:
            frame = sensor.transmit(
                t_k,
                np.asarray(msg["xe"], dtype=float),
                float(msg["V"]),
                float(msg["Vd"]),
                msg["reason"],
            )
        except NoAllocation as exc:
            node.send("plant", "stop", name=exc.name, rule=exc.rule, message=exc.message)
            break
        tx = sensor.transmissions[-1]
        if tx.r is not None and tx.r > spec.horizon:  # in flight at the horizon
            break
        send(frame, t_k)
        while True:  # until an ACK_AT of the frame in flight
            got = await node.get("frame", "quiet")
            updates = int(got["updates"])
            t = float(got["t"])
            if got["op"] == "quiet":  # the deadline passed without an ACK
                if t > spec.horizon:
                    running = False
                    break
                again = sensor.timeout(t)
                if again is not None:
                    send(again, t)
                elif not await resync(t, 0):
                    running = False
                    break
                continue
            try:
                kind, seq = sensor.on_frame(bytes.fromhex(got["data"]))
            except FrameError:
                node.send("channel", "took", accepted=False)
                continue
            node.send("channel", "took", accepted=True)
            if kind == "request":
                if sensor.answering(seq):
                    continue  # its RESYNC is in flight
                if not await resync(t, seq):
                    running = False
                    break
                continue
            states.append(
                EndpointState(seq, enc.r, enc.xhat_r.copy(), enc.delta, enc.t_ref).to_message()
            )
            break
    for peer in ("plant", "channel"):
        node.send(peer, "finish")
    node.write_report(
        {
            "transmissions": [tx.to_dict() for tx in sensor.transmissions],
            "states": to_plain(states),
            "out_of_box": [list(o) for o in enc.out_of_box],
            "tag_bits": 0 if opts.key is None else opts.key.tag_bits,
            "recovery": rec.to_dict(),
            "ref_bits": 8 * REF_BYTES,
            "outages": [o.to_dict() for o in sensor.outages],
            "open_outage": sensor._outage is not None,
            "retransmissions": sensor.retransmissions,
            "abandoned": sensor.abandoned,
            "resync_unmet": sensor.unmet,
            "refused": dict(sensor.refused),
            "injected": injected,
            "stop": ended,
        }
    )


async def _controller_recovery(node: Node) -> None:
    """The controller of the recovery protocol on the virtual clock: it answers each frame
    the channel delivers with ``done`` (the ACK_AT, the RESYNC_REQUEST or nothing, and its
    count of x̂ updates sent to the plant). Every decoded frame is journalled at once
    (``REPORT.journal``), so the states of a controller that is killed survive it."""
    spec, opts = node.spec, node.opts
    rec = recovery_of(spec, 0 if opts.key is None else opts.key.tag_bits)
    controller = ControllerNode(
        spec.design, key=opts.key, recovery=rec, horizon=spec.horizon, rejoin=opts.rejoin
    )
    dec = controller.decoder
    journal = None if opts.report is None else Path(opts.report + ".journal")
    injected: dict[str, int] = {}
    last_time = [spec.design.t0]

    def check_raw(data: bytes) -> None:
        before = dict(controller.refusals)
        got = controller.on_frame(data, last_time[0])
        if got.xhat is not None:
            raise NetworkUsageError("an injected frame was decoded", parameter="frame")
        if got.duplicate:  # a copy of the last accepted frame: not decoded
            raise FrameReplayed("a copy of the last accepted frame", parameter="frame.seq")
        grew = [k for k, v in controller.refusals.items() if v > before.get(k, 0)]
        exc = {"FrameAuthError": FrameAuthError, "FrameReplayed": FrameReplayed}.get(
            grew[0] if grew else "", FrameStale
        )
        raise exc(got.error or "refused", parameter="frame")

    node.on_raw = raw_counter(injected, check_raw)
    pinger = asyncio.create_task(node.ping_peers())
    updates = 0
    decoded_corrupted = 0
    if opts.rejoin:
        node.send("channel", "frame", t=None, data=controller.request().hex())
    while True:
        msg = await node.get()
        if msg["op"] == "finish":
            break
        if msg["op"] != "frame":
            continue
        a = float(msg["t"])
        last_time[0] = a
        got = controller.on_frame(bytes.fromhex(msg["data"]), a)
        if got.xhat is not None:
            assert got.r is not None and got.seq is not None
            updates += 1
            decoded_corrupted += bool(msg.get("corrupted"))
            node.send(
                "plant",
                "update",
                r=got.r,
                xhat=got.xhat,
                packet=dec.received[-1].hex(),
                base=None if got.base is None else got.base.to_message(),
            )
            line = {
                "state": EndpointState(
                    got.seq, dec.r, dec.xhat_r.copy(), dec.delta, dec.t_ref
                ).to_message(),
                "packet": dec.received[-1].hex(),
            }
            if journal is not None:
                with open(journal, "a", encoding="utf-8") as f:
                    f.write(json.dumps(to_plain(line)) + "\n")
        node.send(
            "channel",
            "done",
            t=a if got.r is None else got.r,
            reply=None if got.ack is None else got.ack.hex(),
            updates=updates,
        )
    pinger.cancel()
    lines = []
    if journal is not None and journal.exists():
        lines = [json.loads(x) for x in journal.read_text().splitlines() if x.strip()]
    node.write_report(
        {
            "states": [x["state"] for x in lines],
            "received": [x["packet"] for x in lines],
            "refused": list(controller.refused),
            "refusals": dict(controller.refusals),
            "duplicates": controller.duplicates,
            "decoded_corrupted": decoded_corrupted,
            "injected": injected,
            "rejoined": opts.rejoin,
        }
    )


async def _channel_recovery(node: Node) -> None:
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

    async def round_(deadline: float) -> None:
        limit = min(deadline, spec.horizon)
        while heap and heap[0][0] <= limit:
            t, _p, _o, direction, d = heapq.heappop(heap)
            now[0] = max(now[0], t)
            if "tap" in node.peers:  # an eavesdropper on the path (the injector)
                node.send_raw("tap", d.data)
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
                if reply["op"] == "silence":
                    lost_at_controller.append(t)
                    continue
                updates[0] = int(reply["updates"])
                if reply.get("reply"):
                    submit("ack", bytes.fromhex(reply["reply"]), float(reply["t"]))
            else:
                node.send("sensor", "frame", t=t, data=d.data.hex(), updates=updates[0])
                took = await node.get("took")
                if took["accepted"]:
                    return
        node.send("sensor", "quiet", t=deadline, updates=updates[0])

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


#: real seconds between two injected frames
INJECT_EVERY = 0.005


def forge_frame(rng: np.random.Generator, tag_bytes: int) -> tuple[str, bytes]:
    """A forged frame and its target: a DATA, RESYNC or ACK_AT frame with a random sequence
    number (0-63, where the run's are), a random payload and a random tag, and a valid CRC-32
    (anyone can compute one), so that only the tag tells it from a real one."""
    kind = [FrameKind.DATA, FrameKind.RESYNC, FrameKind.ACK_AT][int(rng.integers(3))]
    seq = int(rng.integers(64))
    body = bytes([1, int(kind) | (0x80 if tag_bytes else 0)]) + seq.to_bytes(4, "big")
    if kind is FrameKind.RESYNC:
        body += int(rng.integers(1 << 32)).to_bytes(4, "big")
    size = 2 if kind is FrameKind.ACK_AT else int(rng.integers(4, 80))
    body += rng.bytes(size) + rng.bytes(tag_bytes)
    target = "sensor" if kind is FrameKind.ACK_AT else "controller"
    return target, body + zlib.crc32(body).to_bytes(4, "big")


def _kind_of(data: bytes) -> FrameKind | int:
    """The kind code of a frame's bytes (a :class:`FrameKind`, or the unknown code)."""
    code = data[1] & 0x0F if len(data) > 1 else 0
    try:
        return FrameKind(code)
    except ValueError:
        return code


async def _injector(node: Node) -> None:
    """A third process (seeded): ``inject`` forged frames and ``inject`` replays of frames it
    overheard (the channel copies what it delivers to the ``tap`` peer), sent to the
    controller's and the sensor's ports while the run goes on: ACK_AT, ACK and RESYNC_REQUEST
    frames to the sensor, DATA and RESYNC frames to the controller. Its report logs every
    frame sent (real time, target, forged or replayed, kind), so that the run can count
    those that reached a process after it ended or while it was down."""
    opts = node.opts
    rng = np.random.default_rng(opts.inject_seed)
    tag_bytes = 0 if opts.tag_bits == 0 else opts.tag_bits // 8
    heard: list[bytes] = []
    while not heard:  # the run has started when the first frame is overheard
        m = await node.get("raw", timeout=IDLE_TIMEOUT)
        if m["op"] != "raw":
            raise NetworkUsageError(
                f"the injector overheard nothing for {IDLE_TIMEOUT} s", parameter="--peer"
            )
        heard.append(bytes(m["data"]))
    sent = {"forged": 0, "replayed": 0}
    log: list[dict[str, Any]] = []
    to_sensor = (FrameKind.ACK_AT, FrameKind.ACK, FrameKind.RESYNC_REQUEST)
    for i in range(2 * opts.inject):
        await asyncio.sleep(INJECT_EVERY)
        while not node.inbox.empty():
            m = node.inbox.get_nowait()
            if m["op"] == "raw":
                heard.append(bytes(m["data"]))
        how = "forged" if i % 2 == 0 or not heard else "replayed"
        if how == "forged":
            target, data = forge_frame(rng, tag_bytes)
        else:
            data = heard[int(rng.integers(len(heard)))]
            target = "sensor" if _kind_of(data) in to_sensor else "controller"
        sent[how] += 1
        kind = _kind_of(data)
        name = kind.name if isinstance(kind, FrameKind) else str(kind)
        log.append({"real": time.time(), "target": target, "how": how, "kind": name})
        node.send_raw(target, data)
    node.write_report({"sent": sent, "heard": len(heard), "seed": opts.inject_seed, "log": log})


async def _sensor_wall(node: Node) -> None:
    """The sampled sensor on the wall clock, lossless or with the recovery protocol
    (``--recovery``; over the slot protocol only, :func:`_main` checks it).

    After each reception r_k (and at t0) it asks for the certified first crossing t* of
    the trigger from the plant's last jump (:meth:`PlantCore.predict`: the detector on the
    exact flow; ν = 0 makes the loop deterministic between updates). At a sample t_j, at
    or after that jump, it fires unless the trigger is certified negative until
    t_j + h + L (L the lateness budget, :func:`lookahead_of`), i.e. unless
    t_j + h + L < t* (:func:`~bitrate_etc.kernel.firing_sample`); it asks the plant for
    x(t_j), which the plant sends at t_j, and sends the DATA frame, whose payload starts with
    the tick j mod 2^16 (:meth:`SensorNode.transmit_sampled`). What this guarantees when
    frames are late is in docs/network.md ("The wall clock").

    With the recovery protocol (:class:`SensorNode` with a :class:`Recovery` and the
    controller's :class:`SlotRule`): the frame in flight is sent again, the same bytes, when
    no ACK_AT of it arrived ``rto`` (simulated, on the wall clock) after a send; after
    1 + ``retries`` sends the encoder abandons it and a RESYNC follows. Every wait (the
    plant's prediction, its reading, an ACK_AT) is one wait on the node's inbox, where the
    plant's reading (sent at its sample time by the plant's spin-wait) and the controller's
    frames arrive in order: a RESYNC_REQUEST of a restarted controller is answered when it
    arrives, with nothing in flight too (the DATA sample waited for is withdrawn). A RESYNC
    is sampled at :func:`_resync_sample`'s grid point and carries the encoder's base state,
    t_s and a packet of x(t_s) − x̂(t_s) (:meth:`SensorNode.resync`); the controller
    decodes it at a slot. Frames that fail their CRC or tag, or acknowledge another frame,
    change nothing (counted in ``refused``). Outages: a frame acknowledged at a slot after
    t_k + T_M (from t_k + T_M), or given up on (from :meth:`SlotRule.earliest`), to the slot
    of the frame that restored agreement."""
    spec, opts = node.spec, node.opts
    assert node.clock is not None
    h = SENSOR_PERIOD
    slot = slot_protocol(opts, spec)
    recovering = opts.recovery
    rec = wall_recovery_of(spec, opts) if recovering else None
    slots = (
        SlotRule(h, spec.design.T_M, opts.slot_policy) if recovering else None
    )  # the controller's
    sensor = SensorNode(spec.design, bits=spec.bits, key=opts.key, recovery=rec, slots=slots)
    enc = sensor.encoder
    budget = lookahead_of(opts, slot=slot)
    channel = node.peers["channel"]
    injected: dict[str, int] = {}
    requests: list[dict[str, Any]] = []
    sends: dict[int, list[float]] = {}
    frames = ("raw",) if recovering else ()  # the waits that a controller's frame ends

    def outcome(msg: dict[str, Any], what: str) -> None:
        """Count a frame from an address other than the channel's (a third process)."""
        if msg.get("from") != channel:
            injected[what] = injected.get(what, 0) + 1

    def take_request(msg: dict[str, Any], nonce: int) -> bool:
        """A RESYNC_REQUEST read: True when a RESYNC must answer it (:meth:`SensorNode.ask`)."""
        if not sensor.ask(nonce):
            outcome(msg, "request answered already (its RESYNC in flight)")
            return False
        outcome(msg, "answered")
        requests.append({"nonce": nonce, "at": node.now(), "idle": sensor.pending is None})
        return True

    def idle_frame(msg: dict[str, Any]) -> bool:
        """A frame while nothing is in flight: True for a RESYNC_REQUEST to answer; anything
        else (a late copy of an ACK_AT: stale) is refused and counted."""
        try:
            kind, nonce = sensor.on_frame(msg["data"])
        except FrameError as exc:
            outcome(msg, type(exc).__name__)
            return False
        if kind == "request":
            return take_request(msg, nonce)
        outcome(msg, "accepted")
        return False

    if recovering:
        node.on_raw = idle_frame
    sample_id = 0

    def ask_sample(t: float, reason: str, **state: Any) -> int:
        """Ask the plant for x(t), which it sends at t on the wall clock; the sample's id."""
        nonlocal sample_id
        sample_id += 1
        node.send("plant", "sample", t=t, reason=reason, push=True, id=sample_id, **state)
        return sample_id

    async def wait_for(op: str, *, sid: int = 0, interrupt: bool = False) -> dict[str, Any] | None:
        """The plant's next ``op`` message (a reading: of sample ``sid``; a replaced sample's
        reading is dropped). Frames from the controller that arrive meanwhile are read
        (:func:`idle_frame`); with ``interrupt``, a RESYNC_REQUEST to answer ends the wait
        (None)."""
        while True:
            msg = await node.get(op, *frames)
            if msg["op"] == "raw":
                if idle_frame(msg) and interrupt:
                    return None
                continue
            if op == "event" and msg.get("id") != sid:
                continue
            return msg

    await node.ping_peers(need_ready=("plant", "channel"))
    ready_at = node.now()  # after t0: every process was still starting at t0
    states: list[dict[str, Any]] = []
    late: list[dict[str, Any]] = []
    acked = 0
    since = spec.design.t0  # the plant's last jump: no sample before it
    ended = False

    def send(frame: bytes, seq: int) -> None:
        sends.setdefault(seq, []).append(node.now())
        node.send_raw("channel", frame)

    async def resync() -> int | None:
        """A RESYNC (the encoder's base state, t_s, a packet of x(t_s) − x̂(t_s)) at the grid
        sample :func:`_resync_sample`, answering :attr:`SensorNode.asked` (none: the sensor
        gave up on its own); its sequence number, or None when the run ends instead (horizon,
        no allocation)."""
        sensor.give_up()  # the frame in flight, if any: the encoder is back at its base
        j_min = 0 if acked == 0 or enc.r > enc.t_ref else 1
        t_s = _resync_sample(enc.r, max(node.now(), since), h, j_min)
        if t_s > spec.horizon:
            return None
        sid = ask_sample(t_s, "resync", k=acked, delta=enc.delta, t_ref=enc.t_ref)
        ev = await wait_for("event", sid=sid)
        assert ev is not None
        echo = sensor.asked or 0  # a request taken while the sample was waited for too
        frame = _resync_frame(node, sensor, t_s, ev, echo)
        if frame is None:
            return None
        k = sensor.transmissions[-1].k
        send(frame, k)
        for r in requests:
            if r["nonce"] == echo and "seq" not in r:
                r.update(seq=k, t_s=t_s, sent=sends[k][0])
        return k

    def acknowledged(seq: int) -> None:
        nonlocal acked
        acked = seq
        states.append(
            EndpointState(seq, enc.r, enc.xhat_r.copy(), enc.delta, enc.t_ref).to_message()
        )

    async def await_ack(seq: int) -> bool:
        """Until the ACK_AT of the frame in flight (True), or the run ends (False): the
        retransmission timer on the wall clock, a RESYNC after a give-up or in answer to a
        restarted controller's RESYNC_REQUEST."""
        while True:
            wait = (sensor.deadline - node.now()) / opts.speed
            got = await node.get("raw", timeout=max(0.0, wait))
            now = node.now()
            if got["op"] == "silence":
                if now > spec.horizon:
                    return False
                again = sensor.timeout(now)
                if again is not None:
                    send(again, seq)
                    continue
                # given up: the encoder is back at its last acknowledged state; a RESYNC
                k = await resync()
                if k is None:
                    return False
                seq = k
                continue
            try:
                kind, got_seq = sensor.on_frame(got["data"])
            except FrameError as exc:
                outcome(got, type(exc).__name__)
                continue
            if kind == "request":  # a restarted controller without state asks (its nonce)
                if not take_request(got, got_seq):
                    continue
                k = await resync()
                if k is None:
                    return False
                seq = k
                continue
            outcome(got, "accepted")
            tx = sensor.transmissions[-1]
            for s in late:
                if s["k"] == got_seq:
                    s.update(r=tx.r)
            acknowledged(got_seq)
            return True

    async def await_ack_lossless() -> None:
        while True:
            got = await node.get("raw")
            try:
                if slot:
                    seq, m, r = sensor.on_ack_at(got["data"], h)
                    late[-1].update(slot=m, r=r)
                else:
                    seq = sensor.on_ack(got["data"])
            except FrameError:
                continue
            acknowledged(seq)
            return

    while True:
        if sensor.asked is not None:  # a restarted controller's request: answered first
            k = await resync()
            if k is None or not await await_ack(k):
                ended = k is not None
                break
            if enc.r > spec.horizon:
                break
            continue
        node.send("plant", "predict", k=acked, delta=enc.delta, t_ref=enc.t_ref)
        msg = await wait_for("prediction")
        assert msg is not None
        if msg["t"] is None:
            break
        t_star, reason = float(msg["t"]), str(msg["reason"])
        base = enc.r
        j_min = 0 if acked == 0 or enc.r > enc.t_ref else 1
        # the plant serves no sample before its last jump (a late update's arrival)
        since = float(msg.get("since", base))
        if sensor.asked is not None:
            continue
        j = firing_sample(base, t_star, h, budget, j_min=j_min, since=since)
        t_j = sample_time(base, j, h)
        if t_j > spec.horizon:
            break
        ev = await wait_for("event", sid=ask_sample(t_j, reason), interrupt=recovering)
        if ev is None:  # a request came first: its RESYNC replaces this sample
            continue
        sampled = node.now()
        woke = float(ev["served"])  # when the plant's reading left (the sample's wake-up)
        try:
            frame = sensor.transmit_sampled(
                j, t_j, np.asarray(ev["xe"], dtype=float), float(ev["V"]), float(ev["Vd"]), reason
            )
        except NoAllocation as exc:
            node.send("plant", "stop", name=exc.name, rule=exc.rule, message=exc.message)
            break
        tx = sensor.transmissions[-1]
        sent = node.now()
        send(frame, tx.k)
        late.append(
            {
                "k": tx.k,
                "t_k": t_j,
                "woke": woke,
                "sampled": sampled,
                "sent": sent,
                "t_star": t_star,
            }
        )
        if recovering:
            if not await await_ack(tx.k):
                ended = True
                break
        else:
            if tx.r is not None and tx.r > spec.horizon:
                break
            await await_ack_lossless()
        if enc.r > spec.horizon:  # decoded at a slot after the horizon: the record ends
            break
    for peer in ("plant", "channel"):
        node.send(peer, "finish")
    report: dict[str, Any] = {
        "transmissions": [tx.to_dict() for tx in sensor.transmissions],
        "states": to_plain(states),
        "out_of_box": [list(o) for o in enc.out_of_box],
        "tag_bits": 0 if opts.key is None else opts.key.tag_bits,
        "sensor_period": h,
        "tick_bits": 8 * TICK_BYTES,
        # the slot protocol's budget is the design's T_M (Theorem V.4); else L
        "lateness_budget": spec.design.T_M if slot else budget,
        "lookahead": budget,
        "protocol": "slot" if slot else "model",
        "ready_at": ready_at,
        "samples": late,
    }
    if rec is not None:
        report |= _sensor_recovery_report(node, sensor, rec, sends, ended)
        report |= {
            "injected": injected,
            "requests_answered": requests,
            "ended_real": await node.ended(injected, "channel"),
        }
    node.write_report(report)


def _resync_sample(base: float, start: float, h: float, j_min: int) -> float:
    """The sample time t_s of a RESYNC: the first point of the sensor's grid
    t_j = base + j h (j ≥ j_min, base the encoder's last reception r_k) at or after
    ``start`` (now, and the plant's last jump: the plant has no state before it, and the
    encoder's x̂ is that of r_k from r_k on) — :func:`~bitrate_etc.kernel.firing_sample` of a
    crossing at ``start``."""
    return sample_time(base, firing_sample(base, start, h, 0.0, j_min=j_min, since=start), h)


def _sensor_recovery_report(
    node: Node, sensor: SensorNode, rec: Recovery, sends: dict[int, list[float]], ended: bool
) -> dict[str, Any]:
    """The recovery protocol's part of the wall-clock sensor's report: the protocol, the
    outages (one still open at the end, and where it began), retransmissions, frames given
    up on, RESYNCs whose post-condition was unmet, refusals, every send of every frame and
    the retransmissions sent after t_k + T_M (the guarantee needed the jump by then)."""
    T_M = node.spec.design.T_M
    txs = {tx.k: tx for tx in sensor.transmissions}
    late_retx = [
        {"seq": k, "t_k": txs[k].t, "sent": after}
        for k, v in sends.items()
        if (after := [t for t in v[1:] if not within_T_M(txs[k].t, t, T_M)])
    ]
    return {
        "recovery": rec.to_dict(),
        "outages": [o.to_dict() for o in sensor.outages],
        "open_outage": sensor._outage is not None or (sensor.pending is not None and ended),
        # where the outage still open at the end began (t_k + T_M of the frame given up)
        "open_outage_from": None if sensor._outage is None else sensor._outage[1],
        "retransmissions": sensor.retransmissions,
        "abandoned": sensor.abandoned,
        "resync_unmet": sensor.unmet,
        "refused": dict(sensor.refused),
        "sends": {str(k): v for k, v in sends.items()},
        "late_retransmissions": late_retx,
    }


async def _controller_wall_recovery(node: Node) -> None:
    """The controller of the slot protocol with the recovery protocol (wall clock), the I/O
    around :class:`~bitrate_etc.network.nodes.ControllerNode` with a
    :class:`~bitrate_etc.network.recovery.SlotRule`: a DATA frame (tick, packet) or a RESYNC
    is decoded at the slot :func:`choose_slot` picks after its decision time plus
    :data:`ACTUATOR_MARGIN_REAL` × speed and answered ACK_AT(seq, m); a copy of the frame
    accepted last is answered with the same ACK_AT bytes, not decoded; anything refused (CRC,
    tag, replay window, expiry) is logged, never decoded. Restarted (``--rejoin``), it has no
    state: it sends a RESYNC_REQUEST at once and answers every frame but the RESYNC echoing
    its nonce with another.

    Every decoded frame is journalled at once (``REPORT.journal``) and every other frame and
    the process's start in ``REPORT.events``, so the records of a controller that is killed
    survive it; the report at the end is assembled from both. Frames from an address other
    than the channel's (a third process) are counted by outcome in ``injected``: the
    protocol treats them as any frame (an address proves nothing)."""
    spec, opts = node.spec, node.opts
    rec = wall_recovery_of(spec, opts)
    T_M = spec.design.T_M
    controller = ControllerNode(
        spec.design,
        key=opts.key,
        recovery=rec,
        rejoin=opts.rejoin,
        slots=SlotRule(SENSOR_PERIOD, T_M, opts.slot_policy),
    )
    dec = controller.decoder
    journal = None if opts.report is None else Path(opts.report + ".journal")
    events = None if opts.report is None else Path(opts.report + ".events")

    def log(path: Path | None, line: dict[str, Any]) -> None:
        if path is not None:
            with open(path, "a", encoding="utf-8") as f:
                f.write(json.dumps(to_plain(line)) + "\n")

    channel = node.peers["channel"]
    log(events, {"started": time.time(), "at": node.now(), "rejoin": opts.rejoin})
    pinger = asyncio.create_task(node.ping_peers())
    margin = ACTUATOR_MARGIN_REAL * opts.speed
    if opts.rejoin:
        log(events, {"request": controller.nonce, "at": node.now()})
        node.send_raw("channel", controller.request())
    while True:
        msg = await node.get()
        if msg["op"] == "finish":
            break
        if msg["op"] != "raw":
            continue
        a = float(msg["at"])
        data = bytes(msg["data"])
        third = msg.get("from") != channel
        decided = node.now()
        got = controller.on_frame(data, a, ready=max(a, decided) + margin)
        if got.xhat is None:
            outcome = DUPLICATE if got.duplicate else got.refusal
            log(
                events,
                {"arrival": a, "outcome": outcome, "error": got.error, "third": third}
                | ({"request": controller.nonce} if controller.nonce is not None else {}),
            )
            if got.ack is not None:  # the same ACK_AT again, or a RESYNC_REQUEST
                node.send_raw("channel", got.ack)
            continue
        assert got.r is not None and got.t_k is not None and got.ack is not None
        assert got.seq is not None  # a decoded frame has its sequence number
        r_k, t_k = got.r, got.t_k
        if r_k <= spec.horizon:  # a slot after the horizon: the record ends
            node.send(
                "plant",
                "update",
                r=r_k,
                xhat=got.xhat,
                packet=got.packet.hex(),
                seq=got.seq,
                base=None if got.base is None else got.base.to_message(),
            )
        node.send_raw("channel", got.ack)
        assert got.delay is not None and got.kind is not None
        r_model = t_k + got.delay
        log(
            journal,
            {
                "state": EndpointState(
                    got.seq, dec.r, dec.xhat_r.copy(), dec.delta, dec.t_ref
                ).to_message(),
                "packet": got.packet.hex(),
                "digest": zlib.crc32(data),
                "third": third,
                "frame": {
                    **_lateness_record(got.seq, t_k, r_k, r_model, a, T_M),
                    "kind": got.kind.name,
                    "slot": got.slot,
                    "decided": decided,
                    "delay": r_k - t_k,
                    "T_M": T_M,
                    "rejoined": opts.rejoin,
                },
            },
        )
    pinger.cancel()
    after: dict[str, int] = {}
    ended = await node.ended(after, "channel")
    log(events, {"after_end": after.get("after the end", 0)})
    node.write_report(_controller_wall_report(journal, events, ended, opts.rejoin))


#: the outcome of a copy of the frame accepted last: answered with the same ACK_AT bytes
DUPLICATE = "duplicate (its ACK_AT again, not decoded)"


def _controller_wall_report(
    journal: Path | None, events: Path | None, ended: float, rejoined: bool
) -> dict[str, Any]:
    """The wall-clock controller's report from its journals (those of every process that
    ran as the controller, a killed one's included): the decoded frames' states, packets,
    digests and records; refusals by reason; duplicates; the frames from a third process by
    outcome; each process's start; when the last one stopped reading (``ended``, real s)."""

    def lines(path: Path | None) -> list[dict[str, Any]]:
        if path is None or not path.exists():
            return []
        return [json.loads(x) for x in path.read_text(encoding="utf-8").splitlines() if x.strip()]

    decoded, other = lines(journal), lines(events)
    refusals: dict[str, int] = {}
    injected: dict[str, int] = {}
    for e in other:
        if "outcome" not in e:
            continue
        if e["outcome"] != DUPLICATE:
            refusals[e["outcome"]] = refusals.get(e["outcome"], 0) + 1
        if e["third"]:
            injected[e["outcome"]] = injected.get(e["outcome"], 0) + 1
    late = sum(int(e["after_end"]) for e in other if "after_end" in e)
    if late:
        injected["after the end"] = late
    for x in decoded:
        if x["third"]:  # an injected frame decoded: the run must say so
            injected["decoded"] = injected.get("decoded", 0) + 1
    return {
        "states": [x["state"] for x in decoded],
        "received": [x["packet"] for x in decoded],
        "refused": [e["error"] for e in other if e.get("outcome") not in (None, DUPLICATE)],
        "refusals": refusals,
        "duplicates": sum(1 for e in other if e.get("outcome") == DUPLICATE),
        "decoded_digests": [x["digest"] for x in decoded],
        "frames": [x["frame"] for x in decoded]
        + [
            {"arrival": e["arrival"], "refused": e["error"], "error": e["outcome"]}
            for e in other
            if e.get("outcome") not in (None, DUPLICATE)
        ],
        "injected": injected,
        "starts": [e for e in other if "started" in e],
        "requests": [e for e in other if "request" in e and "outcome" not in e],
        "ended_real": ended,
        "rejoined": rejoined,
    }


_ROLE_MAIN = {"plant": _plant, "sensor": _sensor, "controller": _controller, "channel": _channel}
_WALL_MAIN = {"sensor": _sensor_wall, "controller": _controller_wall, "channel": _channel_wall}
_RECOVERY_MAIN = {
    "sensor": _sensor_recovery,
    "controller": _controller_recovery,
    "channel": _channel_recovery,
}
_WALL_RECOVERY_MAIN = {"sensor": _sensor_wall, "controller": _controller_wall_recovery}


#: real seconds between the wake-ups of a wall-clock process's keep-awake task
KEEP_AWAKE = 1e-3


async def _keep_awake() -> None:
    """Wake the process every :data:`KEEP_AWAKE` s. Measured in one run each (inst-p12,
    S = 8): without it every hop of the first frame, after seconds of idling, took about
    3 ms real and its update reached the plant 94 ms (simulated) late; with it, 32 ms."""
    while True:
        await asyncio.sleep(KEEP_AWAKE)


def warm_up(spec: RunSpec) -> None:
    """One transmission of the run's loop in this process, thrown away: the code paths of
    a frame (the detector, the encoder, the decoder, the plant's jump, the messages) run
    once before t0, so that the first frame of a wall-clock run does not pay for their
    first calls."""
    plant = PlantCore(spec)
    sensor = SensorNode(spec.design, bits=spec.bits)
    controller = ControllerNode(spec.design)
    enc = sensor.encoder
    got = plant.predict(enc.delta, enc.t_ref)
    if got is None:
        return
    t = max(spec.design.t0, got[0] - SENSOR_PERIOD)
    ev = plant.sample(t, got[1])
    decode_message(encode_message("event", t=ev.t, x=ev.x, xe=ev.xe, V=ev.V, Vd=ev.Vd))
    try:
        _k, packet = sensor.transmit_packet(ev.t, ev.xe, ev.V, ev.Vd, ev.reason)
    except NoAllocation:
        return
    r = sensor.transmissions[-1].r
    if r is None:
        return
    xhat = controller.receive_packet(packet, r)
    plant.update(r, xhat, packet, arrival=r + SENSOR_PERIOD)
    encode_frame(Frame.data(1, packet))
    plant.predict(enc.delta, enc.t_ref)


async def _main(opts: NodeOptions) -> None:
    tag_bits = opts.key.tag_bits if opts.key is not None else opts.tag_bits
    spec = prepare(opts.experiment, seed=opts.seed, horizon=opts.horizon, tag_bits=tag_bits)
    if opts.clock == "wall" and opts.role in ("plant", "sensor", "controller", "channel"):
        warm_up(spec)
    if opts.standby:  # imported and warmed up: take over when told (the port is free then)
        line = await asyncio.to_thread(sys.stdin.readline)
        if line.strip() != "go":
            return
    ep = await open_endpoint(opts.listen[0], opts.listen[1])
    node = Node(opts, spec, ep)
    pump = asyncio.create_task(node.pump())
    awake = asyncio.create_task(_keep_awake()) if opts.clock == "wall" else None
    try:
        main = _WALL_MAIN.get(opts.role) if opts.clock == "wall" else None
        if opts.recovery and opts.clock == "virtual":
            main = _RECOVERY_MAIN.get(opts.role, main)
        elif opts.recovery and opts.role in _WALL_RECOVERY_MAIN:
            if not slot_protocol(opts, spec):
                raise NetworkUsageError(
                    "the recovery protocol on the wall clock needs the slot protocol (a "
                    "delayed design, --actuator arrival)",
                    parameter="--recovery",
                )
            main = _WALL_RECOVERY_MAIN[opts.role]
        if opts.role == "injector":
            main = _injector
        await (main or _ROLE_MAIN[opts.role])(node)
    finally:
        node.done = True
        pump.cancel()
        if awake is not None:
            awake.cancel()
        ep.close()


def run_node(opts: NodeOptions) -> None:
    """Run one process of a networked loop until the sensor ends the run.

    The process uses one BLAS thread (threadpoolctl): the plant's matrix exponentials are
    of a few rows, and OpenBLAS waking its thread pool for each took 8-16 ms real on two
    cores (0.03 ms on one thread), the largest term of a frame's lateness."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        asyncio.run(_main(opts))
