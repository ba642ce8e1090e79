"""The sensor process: :class:`~bitrate_etc.network.nodes.SensorNode`'s I/O.

Trigger, bits, encoder; DATA (and RESYNC) frames out, ACK / ACK_AT (and RESYNC_REQUEST)
frames in; one loop (:func:`run_sensor`) over the run's clock: the virtual clock's
event-driven sensor, the recovery protocol on or idle (:class:`_VirtualSensor`), and the
wall clock's sampled sensor, lossless or recovering (:class:`_WallSensor`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...coding.base import NoAllocation
from ...kernel import firing_sample, sample_time
from ..errors import FrameError, FrameStale
from ..node import (
    Node,
    lookahead_of,
    raw_counter,
    recovery_of,
    sensor_period_of,
    slot_protocol,
    wall_recovery_of,
)
from ..nodes import SensorNode
from ..recovery import REF_BYTES, TICK_BYTES, Recovery, SlotRule, within_T_M
from ..runtime import EndpointState, to_plain

__all__ = ["run_sensor"]


def _event_frame(node: Node, sensor: SensorNode, t_k: float, ev: dict[str, Any]) -> bytes | None:
    """The sensor's DATA frame of the event t_k the plant found (``ev``: x_e, V, V_d, the
    reason), or None when no allocation meets the scheme's rules: the plant is told to stop
    there."""
    try:
        return sensor.transmit(
            t_k, np.asarray(ev["xe"], dtype=float), float(ev["V"]), float(ev["Vd"]), ev["reason"]
        )
    except NoAllocation as exc:
        node.send("plant", "stop", name=exc.name, rule=exc.rule, message=exc.message)
        return None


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


class _VirtualSensor:
    """The event-driven sensor on the virtual clock: each frame goes to the channel with
    its retransmission deadline; the channel answers with the frames that reach the sensor
    before it (each one taken or not) or with ``quiet`` at the deadline. Without faults
    the recovery protocol is idle (no deadline, ACK frames: the frames of
    :func:`bitrate_etc.simulate`'s transmissions)."""

    def __init__(self, node: Node) -> None:
        spec, opts = node.spec, node.opts
        self.node, self.spec = node, spec
        tag_bits = 0 if opts.key is None else opts.key.tag_bits
        self.rec = recovery_of(spec, tag_bits) if opts.recovery else None
        self.sensor = SensorNode(spec.design, bits=spec.bits, key=opts.key, recovery=self.rec)
        self.enc = self.sensor.encoder
        self.injected: dict[str, int] = {}
        self.states: list[dict[str, Any]] = []
        self.updates = 0
        self.stop: list[Any] = []
        if self.rec is not None:
            node.on_raw = raw_counter(self.injected, self._check_raw)

    def _check_raw(self, data: bytes) -> None:
        kind, _seq = self.sensor.on_frame(data)
        if kind == "request":  # a valid request outside the channel: not from this run
            raise FrameStale("a RESYNC_REQUEST outside the channel", parameter="frame")

    def send(self, frame: bytes, t: float, *, last: bool = False) -> None:
        """A frame to the channel with its deadline (``last``: in flight at the horizon, no
        round: it is logged and not delivered)."""
        timer = None if last else self.sensor.deadline
        self.node.send("channel", "frame", t=t, data=frame.hex(), timer=timer)

    async def resync(self, t: float, echo: int) -> bool:
        """A RESYNC at t; False when the run ends instead (horizon, no allocation)."""
        node, enc = self.node, self.enc
        if t > self.spec.horizon:
            return False
        self.sensor.give_up()
        node.send(
            "plant",
            "sample",
            t=t,
            reason="resync",
            k=self.updates,
            delta=enc.delta,
            t_ref=enc.t_ref,
        )
        ev = await node.get("event")
        frame = _resync_frame(node, self.sensor, t, ev, echo)
        if frame is None:
            return False
        self.send(frame, t)
        return True

    async def run(self) -> None:
        """One event after another until the plant ends the run or a frame is lost for it."""
        node, enc = self.node, self.enc
        while True:
            node.send("plant", "advance", k=self.updates, delta=enc.delta, t_ref=enc.t_ref)
            msg = await node.get("event", "end")
            if msg["op"] == "end":
                self.stop = msg.get("stop") or []
                return
            t_k = float(msg["t"])
            frame = _event_frame(node, self.sensor, t_k, msg)
            if frame is None:
                return
            tx = self.sensor.transmissions[-1]
            if tx.r is not None and tx.r > self.spec.horizon:  # in flight at the horizon
                if self.rec is None:
                    self.send(frame, t_k, last=True)
                return
            self.send(frame, t_k)
            if not await self.until_ack():
                return

    async def until_ack(self) -> bool:
        """The channel's round of the frame in flight: True at its ACK, False when the run
        ends instead."""
        node = self.node
        while True:
            got = await node.get("frame", "quiet")
            self.updates = int(got["updates"])
            t = float(got["t"])
            if got["op"] == "quiet":  # the deadline passed without an ACK
                if not await self.quiet(t):
                    return False
                continue
            try:
                kind, seq = self.sensor.on_frame(bytes.fromhex(got["data"]))
            except FrameError:
                node.send("channel", "took", accepted=False)
                continue
            if kind == "request" and self.sensor.answering(seq):
                # its RESYNC is in flight: not taken, so the channel's round goes on (a
                # request taken here ended the round while this loop waited for its quiet)
                node.send("channel", "took", accepted=False)
                continue
            node.send("channel", "took", accepted=True)
            if kind == "request":
                if not await self.resync(t, seq):
                    return False
                continue
            enc = self.enc
            self.states.append(
                EndpointState(seq, enc.r, enc.xhat_r.copy(), enc.delta, enc.t_ref).to_message()
            )
            return True

    async def quiet(self, t: float) -> bool:
        """The deadline t passed without an ACK: the frame again, or a RESYNC; False when
        the run ends instead."""
        if t > self.spec.horizon:
            return False
        again = self.sensor.timeout(t)
        if again is not None:
            self.send(again, t)
            return True
        return await self.resync(t, 0)

    async def finish(self) -> dict[str, Any]:
        sensor, enc, opts = self.sensor, self.enc, self.node.opts
        report: dict[str, Any] = {
            "transmissions": [tx.to_dict() for tx in sensor.transmissions],
            "states": to_plain(self.states),
            "out_of_box": [list(o) for o in enc.out_of_box],
            "tag_bits": 0 if opts.key is None else opts.key.tag_bits,
        }
        if self.rec is None:
            return report
        return report | {
            "recovery": self.rec.to_dict(),
            "ref_bits": 8 * REF_BYTES,
            "outages": [o.to_dict() for o in sensor.outages],
            "open_outage": sensor.outage_start is not None,
            "open_outage_from": sensor.outage_start,
            "retransmissions": sensor.retransmissions,
            "abandoned": sensor.abandoned,
            "resync_unmet": sensor.unmet,
            "refused": dict(sensor.refused),
            "injected": self.injected,
            "stop": self.stop,
        }


class _WallSensor:
    """The sampled sensor on the wall clock, lossless or with the recovery protocol
    (``--recovery``; over the slot protocol only, ``processes.run_node`` checks it).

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

    def __init__(self, node: Node) -> None:
        spec, opts = node.spec, node.opts
        assert node.clock is not None
        self.node, self.spec = node, spec
        self.h = h = sensor_period_of(spec)
        self.slot = slot_protocol(opts, spec)
        self.recovering = opts.recovery
        self.rec = wall_recovery_of(spec, opts) if self.recovering else None
        # the controller's slot rule
        slots = SlotRule(h, spec.design.T_M, opts.slot_policy) if self.recovering else None
        self.sensor = SensorNode(
            spec.design, bits=spec.bits, key=opts.key, recovery=self.rec, slots=slots
        )
        self.enc = self.sensor.encoder
        self.budget = lookahead_of(opts, spec, slot=self.slot)
        self.channel = node.peers["channel"]
        self.injected: dict[str, int] = {}
        self.requests: list[dict[str, Any]] = []
        self.sends: dict[int, list[float]] = {}
        #: the waits that a controller's frame ends
        self.frames: tuple[str, ...] = ("raw",) if self.recovering else ()
        if self.recovering:
            node.on_raw = self.idle_frame
        self.sample_id = 0
        self.ready_at = math.nan
        self.states: list[dict[str, Any]] = []
        self.late: list[dict[str, Any]] = []
        self.acked = 0
        self.since = spec.design.t0  # the plant's last jump: no sample before it
        #: a RESYNC's sample being waited for (its t_s; None: none)
        self.sampling: float | None = None
        self.ended = False

    def outcome(self, msg: dict[str, Any], what: str) -> None:
        """Count a frame from an address other than the channel's (a third process)."""
        if msg.get("from") != self.channel:
            self.injected[what] = self.injected.get(what, 0) + 1

    def take_request(self, msg: dict[str, Any], nonce: int) -> bool:
        """A RESYNC_REQUEST read: True when a RESYNC must answer it (:meth:`SensorNode.ask`)."""
        if not self.sensor.ask(nonce):
            self.outcome(msg, "request answered already (its RESYNC in flight)")
            return False
        self.outcome(msg, "answered")
        idle = self.sensor.pending is None
        # taken while a RESYNC's sample is waited for, that RESYNC answers it: its t_s
        # was chosen before the request arrived
        during = self.sampling is not None
        self.requests.append(
            {"nonce": nonce, "at": self.node.now(), "idle": idle, "during_sample": during}
        )
        return True

    def idle_frame(self, msg: dict[str, Any]) -> bool:
        """A frame while nothing is in flight: True for a RESYNC_REQUEST to answer; anything
        else (a late copy of an ACK_AT: stale) is refused and counted."""
        try:
            kind, nonce = self.sensor.on_frame(msg["data"])
        except FrameError as exc:
            self.outcome(msg, type(exc).__name__)
            return False
        if kind == "request":
            return self.take_request(msg, nonce)
        self.outcome(msg, "accepted")
        return False

    def ask_sample(self, t: float, reason: str, **state: Any) -> int:
        """Ask the plant for x(t), which it sends at t on the wall clock; the sample's id."""
        self.sample_id += 1
        sid = self.sample_id
        self.node.send("plant", "sample", t=t, reason=reason, push=True, id=sid, **state)
        return sid

    async def wait_for(self, op: str, *, sid: int = 0, interrupt: bool = False) -> Any:
        """The plant's next ``op`` message (a reading: of sample ``sid``; a replaced sample's
        reading is dropped). Frames from the controller that arrive meanwhile are read
        (:meth:`idle_frame`); with ``interrupt``, a RESYNC_REQUEST to answer ends the wait
        (None)."""
        while True:
            msg = await self.node.get(op, *self.frames)
            if msg["op"] == "raw":
                if self.idle_frame(msg) and interrupt:
                    return None
                continue
            if op == "event" and msg.get("id") != sid:
                continue
            return msg

    def send(self, frame: bytes, seq: int) -> None:
        self.sends.setdefault(seq, []).append(self.node.now())
        self.node.send_raw("channel", frame)

    async def resync(self) -> int | None:
        """A RESYNC (the encoder's base state, t_s, a packet of x(t_s) − x̂(t_s)) at the grid
        sample :func:`_resync_sample`, answering :attr:`SensorNode.asked` (none: the sensor
        gave up on its own); its sequence number, or None when the run ends instead (horizon,
        no allocation)."""
        sensor, enc = self.sensor, self.enc
        sensor.give_up()  # the frame in flight, if any: the encoder is back at its base
        j_min = 0 if self.acked == 0 or enc.r > enc.t_ref else 1
        t_s = _resync_sample(enc.r, max(self.node.now(), self.since), self.h, j_min)
        if t_s > self.spec.horizon:
            return None
        sid = self.ask_sample(t_s, "resync", k=self.acked, delta=enc.delta, t_ref=enc.t_ref)
        self.sampling = t_s
        try:
            ev = await self.wait_for("event", sid=sid)
        finally:
            self.sampling = None
        assert ev is not None
        echo = sensor.asked or 0  # a request taken while the sample was waited for too
        frame = _resync_frame(self.node, sensor, t_s, ev, echo)
        if frame is None:
            return None
        k = sensor.transmissions[-1].k
        self.send(frame, k)
        for r in self.requests:
            if r["nonce"] == echo and "seq" not in r:
                r.update(seq=k, t_s=t_s, sent=self.sends[k][0])
        return k

    def acknowledged(self, seq: int) -> None:
        enc = self.enc
        self.acked = seq
        self.states.append(
            EndpointState(seq, enc.r, enc.xhat_r.copy(), enc.delta, enc.t_ref).to_message()
        )

    async def await_ack(self, seq: int) -> bool:
        """Until the ACK_AT of the frame in flight (True), or the run ends (False): the
        retransmission timer on the wall clock, a RESYNC after a give-up or in answer to a
        restarted controller's RESYNC_REQUEST."""
        node, sensor = self.node, self.sensor
        while True:
            wait = (sensor.deadline - node.now()) / node.opts.speed
            got = await node.get("raw", timeout=max(0.0, wait))
            if got["op"] == "silence":
                now = node.now()
                if now > self.spec.horizon:
                    return False
                again = sensor.timeout(now)
                if again is not None:
                    self.send(again, seq)
                    continue
            else:
                try:
                    kind, got_seq = sensor.on_frame(got["data"])
                except FrameError as exc:
                    self.outcome(got, type(exc).__name__)
                    continue
                if kind != "request":
                    self.outcome(got, "accepted")
                    for s in self.late:
                        if s["k"] == got_seq:
                            s.update(r=sensor.transmissions[-1].r)
                    self.acknowledged(got_seq)
                    return True
                # a restarted controller without state asks (its nonce)
                if not self.take_request(got, got_seq):
                    continue
            # given up (the encoder is back at its last acknowledged state), or asked: a RESYNC
            k = await self.resync()
            if k is None:
                return False
            seq = k

    async def await_ack_lossless(self) -> None:
        while True:
            got = await self.node.get("raw")
            try:
                if self.slot:
                    seq, m, r = self.sensor.on_ack_at(got["data"], self.h)
                    self.late[-1].update(slot=m, r=r)
                else:
                    seq = self.sensor.on_ack(got["data"])
            except FrameError:
                continue
            self.acknowledged(seq)
            return

    async def run(self) -> None:
        self.ready_at = self.node.now()  # after t0: every process was still starting at t0
        while await self.step():
            pass

    async def step(self) -> bool:
        """One sample and its frame (or a RESYNC answering a request); False at the end."""
        if self.sensor.asked is not None:  # a restarted controller's request: answered first
            return await self.answer_request()
        node, enc = self.node, self.enc
        node.send("plant", "predict", k=self.acked, delta=enc.delta, t_ref=enc.t_ref)
        msg = await self.wait_for("prediction")
        if msg["t"] is None:
            return False
        t_star, reason = float(msg["t"]), str(msg["reason"])
        base = enc.r
        j_min = 0 if self.acked == 0 or enc.r > enc.t_ref else 1
        # the plant serves no sample before its last jump (a late update's arrival)
        self.since = float(msg.get("since", base))
        if self.sensor.asked is not None:
            return True
        j = firing_sample(base, t_star, self.h, self.budget, j_min=j_min, since=self.since)
        t_j = sample_time(base, j, self.h)
        if t_j > self.spec.horizon:
            return False
        sid = self.ask_sample(t_j, reason)
        ev = await self.wait_for("event", sid=sid, interrupt=self.recovering)
        if ev is None:  # a request came first: its RESYNC replaces this sample
            return True
        return await self.transmit(j, t_j, t_star, reason, ev)

    async def answer_request(self) -> bool:
        k = await self.resync()
        if k is None or not await self.await_ack(k):
            self.ended = k is not None
            return False
        return self.enc.r <= self.spec.horizon

    async def transmit(
        self, j: int, t_j: float, t_star: float, reason: str, ev: dict[str, Any]
    ) -> bool:
        """The DATA frame of sample j (the plant's reading ``ev``) and its ACK; False when
        the run ends."""
        node, sensor = self.node, self.sensor
        sampled = node.now()
        woke = float(ev["served"])  # when the plant's reading left (the sample's wake-up)
        xe = np.asarray(ev["xe"], dtype=float)
        try:
            frame = sensor.transmit_sampled(j, t_j, xe, float(ev["V"]), float(ev["Vd"]), reason)
        except NoAllocation as exc:
            node.send("plant", "stop", name=exc.name, rule=exc.rule, message=exc.message)
            return False
        tx = sensor.transmissions[-1]
        sent = node.now()
        self.send(frame, tx.k)
        self.late.append(
            {
                "k": tx.k,
                "t_k": t_j,
                "woke": woke,
                "sampled": sampled,
                "sent": sent,
                "t_star": t_star,
            }
        )
        if self.recovering:
            if not await self.await_ack(tx.k):
                self.ended = True
                return False
        else:
            if tx.r is not None and tx.r > self.spec.horizon:
                return False
            await self.await_ack_lossless()
        return self.enc.r <= self.spec.horizon  # decoded at a slot after it: the record ends

    async def finish(self) -> dict[str, Any]:
        sensor, enc, opts, node = self.sensor, self.enc, self.node.opts, self.node
        report: dict[str, Any] = {
            "transmissions": [tx.to_dict() for tx in sensor.transmissions],
            "states": to_plain(self.states),
            "out_of_box": [list(o) for o in enc.out_of_box],
            "tag_bits": 0 if opts.key is None else opts.key.tag_bits,
            "sensor_period": self.h,
            "tick_bits": 8 * TICK_BYTES,
            # the slot protocol's budget is the design's T_M (Theorem V.4); else L
            "lateness_budget": self.spec.design.T_M if self.slot else self.budget,
            "lookahead": self.budget,
            "protocol": "slot" if self.slot else "model",
            "ready_at": self.ready_at,
            "samples": self.late,
        }
        if self.rec is not None:
            report |= _sensor_recovery_report(node, sensor, self.rec, self.sends, self.ended)
            report |= {
                "injected": self.injected,
                "requests_answered": self.requests,
                "ended_real": await node.ended(self.injected, "channel"),
            }
        return report


async def run_sensor(node: Node) -> None:
    """The sensor on the run's clock (:class:`_VirtualSensor`, :class:`_WallSensor`):
    ready when the plant and the channel are; at the end it tells them ``finish`` and
    writes its report."""
    me: _VirtualSensor | _WallSensor
    me = _WallSensor(node) if node.opts.clock == "wall" else _VirtualSensor(node)
    await node.ping_peers(need_ready=("plant", "channel"))
    try:
        await me.run()
    finally:
        for peer in ("plant", "channel"):
            node.send(peer, "finish")
        node.write_report(await me.finish())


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
    open_from = sensor.outage_start
    if open_from is None and ended:  # a frame in flight never acknowledged: from its slot
        open_from = sensor.earliest_slot_in_flight()
    late_retx = [
        {"seq": k, "t_k": txs[k].t, "sent": after}
        for k, v in sends.items()
        if (after := [t for t in v[1:] if not within_T_M(txs[k].t, t, T_M)])
    ]
    return {
        "recovery": rec.to_dict(),
        "outages": [o.to_dict() for o in sensor.outages],
        "open_outage": open_from is not None,
        # where the outage still open at the end began (SensorNode.open_outage_start)
        "open_outage_from": open_from,
        "retransmissions": sensor.retransmissions,
        "abandoned": sensor.abandoned,
        "resync_unmet": sensor.unmet,
        "refused": dict(sensor.refused),
        "sends": {str(k): v for k, v in sends.items()},
        "late_retransmissions": late_retx,
    }
