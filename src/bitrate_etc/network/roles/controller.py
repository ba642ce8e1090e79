"""The controller process: :class:`~bitrate_etc.network.nodes.ControllerNode`'s I/O.

Frames in, x̂ updates to the plant, ACK / ACK_AT frames back; one loop
(:func:`run_controller`) over the run's clock and protocol: the virtual clock's rounds,
the recovery protocol on or idle (:class:`_VirtualController`); the wall clock's
lossless decoding at r_k or at a slot (:class:`_WallController`); the wall clock's slot
protocol with the recovery protocol (:class:`_WallRecoveryController`).
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import time
import zlib
from pathlib import Path
from typing import Any, Protocol

from ..errors import FrameAuthError, FrameReplayed, FrameStale, NetworkUsageError
from ..node import (
    ACTUATOR_MARGIN_REAL,
    Node,
    raw_counter,
    recovery_of,
    sensor_period_of,
    slot_protocol,
    wall_recovery_of,
)
from ..nodes import ControllerNode, Reception
from ..recovery import SlotRule
from ..runtime import EndpointState, to_plain

__all__ = ["controller_wall_report", "run_controller"]


def halt_at(halt_after: int | None, journalled: int) -> None:
    """``--halt-after`` N: once the N-th decoded frame is journalled, this process stops
    itself (SIGSTOP) for the launcher's SIGKILL, which then finds it at exactly N decoded
    frames however fast the run goes (the launcher polls the journal)."""
    if halt_after is not None and journalled == halt_after:
        os.kill(os.getpid(), signal.SIGSTOP)


class _Handler(Protocol):
    """What the controller's loop drives: the clock's and the protocol's part."""

    def start(self) -> None: ...

    def on_message(self, msg: dict[str, Any]) -> None: ...

    async def finish(self) -> dict[str, Any]: ...


async def run_controller(node: Node) -> None:
    """The controller on the run's clock and protocol until ``finish``; then its report."""
    me: _Handler
    if node.opts.clock == "virtual":
        me = _VirtualController(node)
    elif node.opts.recovery:
        me = _WallRecoveryController(node)
    else:
        me = _WallController(node)
    pinger = asyncio.create_task(node.ping_peers())
    me.start()
    try:
        while True:
            msg = await node.get()
            if msg["op"] == "finish":
                break
            me.on_message(msg)
    finally:
        pinger.cancel()
        node.write_report(await me.finish())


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


class _VirtualController:
    """The controller on the virtual clock: it answers each frame the channel delivers
    with ``done`` (the ACK or ACK_AT, the RESYNC_REQUEST or nothing, and its count of x̂
    updates sent to the plant). Without faults the recovery protocol is idle: each DATA
    frame is decoded at its delivery time, r_k = t_k + Δ(p_k). Every decoded frame is
    journalled at once (``REPORT.journal``), so the states of a controller that is killed
    survive it."""

    def __init__(self, node: Node) -> None:
        spec, opts = node.spec, node.opts
        self.node = node
        tag_bits = 0 if opts.key is None else opts.key.tag_bits
        rec = recovery_of(spec, tag_bits) if opts.recovery else None
        self.controller = ControllerNode(
            spec.design, key=opts.key, recovery=rec, horizon=spec.horizon, rejoin=opts.rejoin
        )
        self.journal = None if opts.report is None else Path(opts.report + ".journal")
        self.journalled = 0
        self.injected: dict[str, int] = {}
        self.last_time = spec.design.t0
        self.updates = 0
        self.decoded_corrupted = 0
        if rec is not None:
            node.on_raw = raw_counter(self.injected, self._check_raw)

    def _check_raw(self, data: bytes) -> None:
        controller = self.controller
        before = dict(controller.refusals)
        got = controller.on_frame(data, self.last_time)
        if got.xhat is not None:
            raise NetworkUsageError("an injected frame was decoded", parameter="frame")
        if got.duplicate:  # a copy of the last accepted frame: not decoded
            raise FrameReplayed("a copy of the last accepted frame", parameter="frame.seq")
        grew = [k for k, v in controller.refusals.items() if v > before.get(k, 0)]
        exc = {"FrameAuthError": FrameAuthError, "FrameReplayed": FrameReplayed}.get(
            grew[0] if grew else "", FrameStale
        )
        raise exc(got.error or "refused", parameter="frame")

    def start(self) -> None:
        if self.node.opts.rejoin:
            self.node.send("channel", "frame", t=None, data=self.controller.request().hex())

    def on_message(self, msg: dict[str, Any]) -> None:
        if msg["op"] == "frame":
            self.on_frame(msg)

    def on_frame(self, msg: dict[str, Any]) -> None:
        """A frame delivered at its time: decoded (x̂ to the plant, journalled) or not; the
        channel is told ``done`` with the reply."""
        node, dec = self.node, self.controller.decoder
        a = self.last_time = float(msg["t"])
        got = self.controller.on_frame(bytes.fromhex(msg["data"]), a)
        if got.xhat is not None:
            assert got.r is not None and got.seq is not None
            self.updates += 1
            self.decoded_corrupted += bool(msg.get("corrupted"))
            base = None if got.base is None else got.base.to_message()
            packet = dec.received[-1].hex()
            node.send("plant", "update", r=got.r, xhat=got.xhat, packet=packet, base=base)
            state = EndpointState(got.seq, dec.r, dec.xhat_r.copy(), dec.delta, dec.t_ref)
            self.log({"state": state.to_message(), "packet": packet})
        node.send(
            "channel",
            "done",
            t=a if got.r is None else got.r,
            reply=None if got.ack is None else got.ack.hex(),
            updates=self.updates,
        )

    def log(self, line: dict[str, Any]) -> None:
        if self.journal is not None:
            with open(self.journal, "a", encoding="utf-8") as f:
                f.write(json.dumps(to_plain(line)) + "\n")
            self.journalled += 1
            halt_at(self.node.opts.halt_after, self.journalled)

    async def finish(self) -> dict[str, Any]:
        journal, controller = self.journal, self.controller
        lines = []
        if journal is not None and journal.exists():
            lines = [json.loads(x) for x in journal.read_text().splitlines() if x.strip()]
        return {
            "states": [x["state"] for x in lines],
            "received": [x["packet"] for x in lines],
            "refused": list(controller.refused),
            "refusals": dict(controller.refusals),
            "duplicates": controller.duplicates,
            "decoded_corrupted": self.decoded_corrupted,
            "injected": self.injected,
            "rejoined": self.node.opts.rejoin,
        }


class _WallController:
    """The controller on the wall clock, lossless: a DATA frame arrives at a (simulated)
    time a; its tick gives t_k on the sensor's grid. It decodes at the model reception time
    r_k = t_k + Δ(p_k) and answers ACK, or, under the slot protocol
    (:func:`slot_protocol`), at the first slot r = t_k + Δ(p_k) + m h at or after the
    decision time plus :data:`ACTUATOR_MARGIN_REAL` × speed (``--slot-policy earliest``) or
    the latest slot r ≤ t_k + T_M after it (``latest``, :func:`choose_slot`), and answers
    ACK_AT(seq, m) (:class:`ControllerNode` with a ``grid``). Each frame's lateness
    a − (t_k + Δ(p_k)) and, with slots, its delay r − t_k against T_M are recorded."""

    def __init__(self, node: Node) -> None:
        spec, opts = node.spec, node.opts
        self.node, self.spec = node, spec
        h, T_M = sensor_period_of(spec), spec.design.T_M
        self.slot = slot_protocol(opts, spec)
        slots = SlotRule(h, T_M, opts.slot_policy) if self.slot else None
        self.controller = ControllerNode(spec.design, key=opts.key, slots=slots, grid=h)
        self.states: list[dict[str, Any]] = []
        self.frames: list[dict[str, Any]] = []
        self.margin = ACTUATOR_MARGIN_REAL * opts.speed

    def start(self) -> None:
        pass

    def on_message(self, msg: dict[str, Any]) -> None:
        if msg["op"] != "raw":
            return
        node, dec, T_M = self.node, self.controller.decoder, self.spec.design.T_M
        a = float(msg["at"])
        decided = node.now()
        got = self.controller.on_frame(msg["data"], a, ready=max(a, decided) + self.margin)
        if got.xhat is None:
            self.frames.append({"arrival": a, "refused": got.error})
            return
        assert got.r is not None and got.t_k is not None and got.delay is not None
        assert got.seq is not None and got.ack is not None
        r_k, t_k = got.r, got.t_k
        if not (self.slot and r_k > self.spec.horizon):  # a slot after it: the record ends
            node.send("plant", "update", r=r_k, xhat=got.xhat, packet=got.packet.hex())
        state = EndpointState(got.seq, dec.r, dec.xhat_r.copy(), dec.delta, dec.t_ref)
        self.states.append(state.to_message())
        node.send_raw("channel", got.ack)
        record = {"slot": got.slot, "decided": decided, "delay": r_k - t_k, "T_M": T_M}
        frame = _lateness_record(got.seq, t_k, r_k, t_k + got.delay, a, T_M)
        self.frames.append(frame | (record if self.slot else {}))

    async def finish(self) -> dict[str, Any]:
        return {
            "states": to_plain(self.states),
            "received": [p.hex() for p in self.controller.decoder.received],
            "refused": list(self.controller.refused),
            "frames": self.frames,
        }


class _WallRecoveryController:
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

    def __init__(self, node: Node) -> None:
        spec, opts = node.spec, node.opts
        self.node, self.spec = node, spec
        self.controller = ControllerNode(
            spec.design,
            key=opts.key,
            recovery=wall_recovery_of(spec, opts),
            rejoin=opts.rejoin,
            slots=SlotRule(sensor_period_of(spec), spec.design.T_M, opts.slot_policy),
        )
        report = opts.report
        self.journal = None if report is None else Path(report + ".journal")
        self.journalled = 0
        self.events = None if report is None else Path(report + ".events")
        self.logged = 0
        self.channel = node.peers["channel"]
        self.margin = ACTUATOR_MARGIN_REAL * opts.speed

    def log(self, path: Path | None, line: dict[str, Any]) -> None:
        """A line of the journal or of the event log; past :data:`MAX_EVENT_LINES` refused
        frames only their count is kept (a flood must not fill the disk)."""
        if path is None:
            return
        if "outcome" in line:
            self.logged += 1
            if self.logged > MAX_EVENT_LINES:
                return
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps(to_plain(line)) + "\n")
        if path == self.journal:
            self.journalled += 1
            halt_at(self.node.opts.halt_after, self.journalled)

    def start(self) -> None:
        node, rejoin = self.node, self.node.opts.rejoin
        self.log(self.events, {"started": time.time(), "at": node.now(), "rejoin": rejoin})
        if rejoin:
            self.log(self.events, {"request": self.controller.nonce, "at": node.now()})
            node.send_raw("channel", self.controller.request())

    def on_message(self, msg: dict[str, Any]) -> None:
        if msg["op"] != "raw":
            return
        a = float(msg["at"])
        data = bytes(msg["data"])
        third = msg.get("from") != self.channel
        decided = self.node.now()
        got = self.controller.on_frame(data, a, ready=max(a, decided) + self.margin)
        if got.xhat is None:
            self.not_decoded(got, a, third)
        else:
            self.decoded(got, a, data, decided, third)

    def not_decoded(self, got: Reception, a: float, third: bool) -> None:
        """A frame refused, or a copy of the frame accepted last (its ACK_AT again), or any
        frame to a controller waiting for its RESYNC (a RESYNC_REQUEST again): logged."""
        nonce = self.controller.nonce
        outcome = DUPLICATE if got.duplicate else got.refusal
        self.log(
            self.events,
            {"arrival": a, "outcome": outcome, "error": got.error, "third": third}
            | ({"request": nonce} if nonce is not None else {}),
        )
        if got.ack is not None:
            self.node.send_raw("channel", got.ack)

    def decoded(self, got: Reception, a: float, data: bytes, decided: float, third: bool) -> None:
        """A frame decoded at its slot: x̂ to the plant (a slot after the horizon ends the
        record), its ACK_AT, and its journal line."""
        node, dec, T_M = self.node, self.controller.decoder, self.spec.design.T_M
        assert got.r is not None and got.t_k is not None and got.ack is not None
        assert got.seq is not None and got.delay is not None and got.kind is not None
        r_k, t_k = got.r, got.t_k
        if r_k <= self.spec.horizon:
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
        state = EndpointState(got.seq, dec.r, dec.xhat_r.copy(), dec.delta, dec.t_ref)
        frame = {
            **_lateness_record(got.seq, t_k, r_k, t_k + got.delay, a, T_M),
            "kind": got.kind.name,
            "slot": got.slot,
            "decided": decided,
            "delay": r_k - t_k,
            "T_M": T_M,
            "rejoined": node.opts.rejoin,
        }
        self.log(
            self.journal,
            {
                "state": state.to_message(),
                "packet": got.packet.hex(),
                "digest": zlib.crc32(data),
                "third": third,
                "frame": frame,
            },
        )

    async def finish(self) -> dict[str, Any]:
        after: dict[str, int] = {}
        ended = await self.node.ended(after, "channel")
        self.log(self.events, {"after_end": after.get("after the end", 0)})
        self.log(self.events, {"not_logged": max(0, self.logged - MAX_EVENT_LINES)})
        return controller_wall_report(self.journal, self.events, ended, self.node.opts.rejoin)


#: refused frames logged one line each in a run; the rest are counted (``not_logged``)
MAX_EVENT_LINES = 10_000

#: the outcome of a copy of the frame accepted last: answered with the same ACK_AT bytes
DUPLICATE = "duplicate (its ACK_AT again, not decoded)"


def controller_wall_report(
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
        if e.get("third"):
            injected[e["outcome"]] = injected.get(e["outcome"], 0) + 1
    unlogged = sum(int(e["not_logged"]) for e in other if "not_logged" in e)
    if unlogged:
        refusals["not logged (over the event log's bound)"] = unlogged
    late = sum(int(e["after_end"]) for e in other if "after_end" in e)
    if late:
        injected["after the end"] = late
    for x in decoded:
        if x.get("third"):  # an injected frame decoded: the run must say so
            injected["decoded"] = injected.get("decoded", 0) + 1
    return {
        "states": [x["state"] for x in decoded],
        "received": [x["packet"] for x in decoded],
        "refused": [e["error"] for e in other if e.get("outcome") not in (None, DUPLICATE)],
        "refusals": refusals,
        "duplicates": sum(1 for e in other if e.get("outcome") == DUPLICATE),
        "decoded_digests": [x["digest"] for x in decoded if "digest" in x],
        "frames": [x["frame"] for x in decoded if "frame" in x]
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
