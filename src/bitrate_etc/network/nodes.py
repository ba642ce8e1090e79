"""The sensor and the controller as protocol cores without I/O (the style of h11, h2).

:class:`SensorNode` holds the trigger's post-transmission condition, the bit policy and
the :class:`~bitrate_etc.coding.Encoder` (Algorithm 1); :class:`ControllerNode` holds the
:class:`~bitrate_etc.coding.Decoder` (Algorithm 2). They exchange frames
(:mod:`bitrate_etc.network.frame`): DATA frames carry the coding scheme's packet, ACK
frames acknowledge them. Nothing here reads a clock or a socket: the simulator
(:func:`bitrate_etc.simulate`), the tests and the network runtime drive the same objects,
so a simulated loop and a networked one run the same encoder and decoder.

The sensor applies a transmission to its copy of the decoder state at r_k = t_k + Δ(p_k),
the reception time both ends know (Algorithms 1 and 2), when the ACK of its frame arrives;
until then it sends nothing else (one packet in flight, Theorem V.4).
"""

from __future__ import annotations

import math
import secrets
from collections import Counter
from dataclasses import dataclass
from dataclasses import replace as dataclass_replace
from typing import TYPE_CHECKING, Any

import numpy as np

from .._linalg import FloatArray
from ..coding.base import Allocation, BitRequest, NoAllocation
from ..coding.endpoints import Decoder, Encoder, SharedKnowledge
from ..policies import as_policy
from ..result import Transmission
from ..triggers import post_condition_of
from .errors import (
    FrameError,
    FrameExpired,
    FrameMalformed,
    FrameReplayed,
    FrameStale,
    NetworkUsageError,
)
from .frame import Frame, FrameKey, FrameKind, ReplayWindow, decode_frame, encode_frame
from .recovery import (
    SLOT_MAX,
    TICK_BYTES,
    TICK_MOD,
    BaseState,
    Outage,
    Recovery,
    SlotRule,
    pack_data,
    pack_resync,
    reception_slot,
    slot_time,
    tick_index,
    unpack_data,
    unpack_resync,
    within_T_M,
)

if TYPE_CHECKING:
    from ..design import Design

__all__ = ["ControllerNode", "Reception", "SensorNode"]

_RANGE_RULE = "the loop's quantities stay within binary64's range"


class SensorNode:
    """The sensor: at an event, the bits, the packet and its DATA frame; at an ACK, the
    encoder's update (steps 5-7 of Algorithm 1).

    Parameters
    ----------
    design : the loop's design (its coding scheme, trigger and channel).
    bits : the bit policy (``"minimum"``, ``"max"``, a list, a callable).
    key : frames are authenticated with this key (truncated HMAC-SHA256) when given.
    recovery : the recovery protocol (:mod:`bitrate_etc.network.recovery`): DATA payloads
        carry t_k, ACK_AT frames name the reception slot, :meth:`timeout` retransmits and
        gives up, :meth:`resync` resynchronises. None: the lossless protocol (ACK frames,
        the decoder finds t_k from the arrival time).
    slots : with ``recovery``, the wall clock's slot protocol (:class:`SlotRule`, the
        controller's): the earliest slot the controller can pick for a frame, from which
        the outage of a frame given up on is dated. None: the model reception time
        t_k + Δ(p_k) (the virtual clock's first slot).
    """

    def __init__(
        self,
        design: Design,
        *,
        bits: Any = None,
        key: FrameKey | None = None,
        recovery: Recovery | None = None,
        slots: SlotRule | None = None,
    ) -> None:
        design.coding.check_policy(bits)
        self.design = design
        self.encoder = Encoder(SharedKnowledge.from_design(design))
        self.cond = post_condition_of(design)
        self.policy = as_policy(bits)
        self.key = key
        self.transmissions: list[Transmission] = []
        #: p_k of the first records of :attr:`transmissions`, as :meth:`history` last
        #: returned them (extended there: records are appended, and one replaced keeps its p)
        self._p_known: tuple[int, ...] = ()
        #: the transmission in flight: (sequence number, r_k)
        self.pending: tuple[int, float] | None = None
        self.recovery = recovery
        self.slots = slots
        #: the pending frame's bytes, sends, Δ(p_k), kind and the nonce it answers
        self._frame = b""
        self._sends = 0
        self._delay = 0.0
        self._sent_at = 0.0
        self._kind = FrameKind.DATA
        self._echo = 0
        #: when the pending frame's retransmission timer runs out (simulated s)
        self.deadline = math.inf
        #: the outage in progress: (seq given up on, its earliest slot, sends, RESYNCs)
        self._outage: tuple[int, float, int, int] | None = None
        self.outages: list[Outage] = []
        #: frames refused, by reason (the error's class name)
        self.refused: Counter[str] = Counter()
        self.retransmissions = 0
        #: sequence numbers given up on (the encoder abandoned them)
        self.abandoned: list[int] = []
        #: RESYNCs sent with p̄ bits because no p met the post-transmission condition
        self.unmet: list[int] = []
        #: the RESYNC_REQUEST nonces whose RESYNC was acknowledged: a request repeating one
        #: is a replay (or a late copy) and is refused, so it cannot force another RESYNC
        self.answered: set[int] = set()
        #: the nonce of a RESYNC_REQUEST taken (:meth:`ask`) whose RESYNC is not built yet
        self.asked: int | None = None

    def transmit_sampled(
        self, j: int, t_j: float, error: FloatArray, V: float, Vd: float, reason: str
    ) -> bytes:
        """The wall clock's DATA frame of the sample t_j = r + j h (the sampled sensor's
        grid, :func:`bitrate_etc.kernel.sample_time`): the payload is the tick
        j mod 2^16 (:data:`~bitrate_etc.network.recovery.TICK_BYTES` bytes), then the scheme's
        packet (:meth:`transmit_packet`); the controller places t_k on its grid from the tick
        (:meth:`SlotRule.t_k`). Under the recovery protocol it is the frame in flight, which
        :meth:`timeout` retransmits."""
        k, packet = self.transmit_packet(t_j, error, V, Vd, reason)
        tick = (j % TICK_MOD).to_bytes(TICK_BYTES, "big")
        frame = encode_frame(Frame.data(k, tick + packet), key=self.key)
        return frame if self.recovery is None else self._send(frame, t_j)

    def transmit(self, t_k: float, error: FloatArray, V: float, Vd: float, reason: str) -> bytes:
        """The k-th transmission at the event t_k, as a DATA frame (:meth:`transmit_packet`
        framed: CRC-32 and, with a key, its tag)."""
        k, packet = self.transmit_packet(t_k, error, V, Vd, reason)
        if self.recovery is None:
            return encode_frame(Frame.data(k, packet), key=self.key)
        return self._send(encode_frame(Frame.data(k, pack_data(t_k, packet)), key=self.key), t_k)

    def _send(
        self, frame: bytes, t: float, kind: FrameKind = FrameKind.DATA, echo: int = 0
    ) -> bytes:
        assert self.recovery is not None
        self._frame, self._sends, self._kind, self._echo = frame, 1, kind, echo
        self._sent_at = t
        self.deadline = t + self.recovery.rto
        return frame

    def timeout(self, now: float) -> bytes | None:
        """The pending frame's timer ran out at ``now`` (no ACK of it arrived before): its
        retransmission (the same bytes), or None when it was sent 1 + ``retries`` times —
        the encoder then abandons it and the caller resynchronises (:meth:`resync`)."""
        rec = self._need_recovery("timeout")
        if self.pending is None:
            raise NetworkUsageError(
                f"a timeout at t = {now!r} with nothing in flight", parameter="sensor"
            )
        if self._sends <= rec.retries:
            self._sends += 1
            self.retransmissions += 1
            # the last send's timer runs out at the controller's expiry, exactly
            last = self._sends == rec.retries + 1
            self.deadline = rec.expires_at(self._sent_at) if last else now + rec.rto
            return self._frame
        self.give_up()
        return None

    @property
    def outage_start(self) -> float | None:
        """Where the outage still open began: the earliest slot of the frame given up on
        (:meth:`give_up`); None when no outage is open."""
        return None if self._outage is None else self._outage[1]

    def earliest_slot_in_flight(self) -> float | None:
        """The earliest slot the controller can pick for the frame in flight (its model
        reception time, or :meth:`SlotRule.earliest` under the slot protocol); None
        without a frame in flight."""
        if self.pending is None:
            return None
        if self.slots is not None:
            return self.slots.earliest(self.transmissions[-1].t, self._delay)
        return self.pending[1]

    def give_up(self) -> None:
        """Abandon the frame in flight (:meth:`Encoder.abandon`): the encoder keeps the state
        of the last acknowledged transmission; an outage starts at the earliest slot the
        controller could pick for the frame (:meth:`earliest_slot_in_flight`), unless one is
        open: the decoder
        may have applied it there while the encoder now does not (every ACK lost), so from
        then on the encoder's model is not certain until a RESYNC restores agreement."""
        start = self.earliest_slot_in_flight()
        if self.pending is None or start is None:
            return
        seq, _ = self.pending
        self.encoder.abandon()
        self.pending = None
        self.deadline = math.inf
        self.abandoned.append(seq)
        resync = 1 if self._kind is FrameKind.RESYNC else 0
        if self._outage is None:
            self._outage = (seq, start, self._sends, resync)
        else:
            s0, start, sends, resyncs = self._outage
            self._outage = (s0, start, sends + self._sends, resyncs + resync)

    def base_state(self) -> BaseState:
        """The encoder's state after its last acknowledged transmission."""
        enc = self.encoder
        return BaseState(enc.xhat_r.copy(), enc.r, enc.delta, enc.t_ref)

    def resync(self, t_s: float, x: FloatArray, V: float, Vd: float, *, echo: int = 0) -> bytes:
        """A RESYNC frame at t_s (:mod:`bitrate_etc.network.recovery`): the encoder's state
        after its last acknowledged transmission, t_s, and a packet of x(t_s) − x̂(t_s) in
        the encoder's box at t_s; ``echo``: the nonce of the RESYNC_REQUEST answered (0
        when the sensor gave up on its own). A frame in flight is abandoned first."""
        self._need_recovery("resync")
        self.give_up()
        base = self.base_state()
        error = np.asarray(x, dtype=float) - self.encoder.xhat(t_s)
        k, packet = self.transmit_packet(t_s, error, V, Vd, "resync")
        if echo and echo == self.asked:
            self.asked = None
        frame = Frame.resync(k, echo, pack_resync(base, t_s, packet))
        return self._send(encode_frame(frame, key=self.key), t_s, FrameKind.RESYNC, echo)

    def answering(self, nonce: int) -> bool:
        """A RESYNC answering ``nonce`` is in flight, or due (:meth:`ask`: taken, not built)."""
        in_flight = self.pending is not None and self._kind is FrameKind.RESYNC
        return self.asked == nonce or (in_flight and self._echo == nonce)

    def ask(self, nonce: int) -> bool:
        """A RESYNC_REQUEST of ``nonce`` (:meth:`on_frame`'s ``("request", nonce)``) is taken:
        True when a RESYNC must answer it (the caller samples and calls :meth:`resync` with
        ``echo`` = :attr:`asked`), False when one answering it is in flight or due already.
        A request is answered whether a frame is in flight or not: a restarted controller
        has no state until the RESYNC echoing its nonce arrives."""
        if self.answering(nonce):
            return False
        self.asked = nonce
        return True

    def on_frame(self, data: bytes) -> tuple[str, int]:
        """A frame from the controller (recovery protocol): ``("ack", seq)`` when it
        acknowledges the frame in flight (the encoder applies it at the slot it names),
        ``("request", nonce)`` for a RESYNC_REQUEST. Raises
        :class:`~bitrate_etc.network.errors.FrameError` for anything else (counted in
        :attr:`refused`; it changes nothing). Without the protocol (idle: a lossless
        run) only the ACK of the frame in flight: ``("ack", seq)`` (:meth:`on_ack`)."""
        if self.recovery is None:
            try:
                return "ack", self.on_ack(data)
            except FrameError as exc:
                self.refused[type(exc).__name__] += 1
                raise
        rec = self.recovery
        try:
            frame = decode_frame(data, key=self.key)
            if frame.kind is FrameKind.RESYNC_REQUEST:
                if frame.seq in self.answered:
                    raise FrameReplayed(
                        f"RESYNC_REQUEST of nonce {frame.seq}: its RESYNC was acknowledged "
                        "already (a controller asks with a fresh nonce after each restart)",
                        parameter="frame.seq",
                    )
                return "request", frame.seq
            m = self._slot_of(frame, "ACK_AT with a 2-byte slot and RESYNC_REQUEST")
        except FrameError as exc:
            self.refused[type(exc).__name__] += 1
            raise
        assert self.pending is not None  # _slot_of checked it
        seq, _ = self.pending
        tx = self.transmissions[-1]
        r = slot_time(tx.t, self._delay, m, rec.slot)
        self.encoder.deliver(r)
        self.pending = None
        self.deadline = math.inf
        self.transmissions[-1] = dataclass_replace(tx, r=r)
        resync = 1 if self._kind is FrameKind.RESYNC else 0
        if resync and self._echo:
            self.answered.add(self._echo)
        if self._outage is not None:
            s0, start, sends, resyncs = self._outage
            if r > start:  # else agreement came back before any slot the frame could have
                self.outages.append(
                    Outage(s0, start, r, seq, sends + self._sends, resyncs + resync)
                )
            self._outage = None
        elif not within_T_M(tx.t, r, self.design.T_M):
            start = tx.t + self.design.T_M
            self.outages.append(Outage(seq, start, r, seq, self._sends, resync))
        return "ack", seq

    def _need_recovery(self, what: str) -> Recovery:
        if self.recovery is None:
            raise NetworkUsageError(
                f"SensorNode.{what} needs the recovery protocol (recovery=Recovery(...))",
                parameter="recovery",
            )
        return self.recovery

    def history(self) -> tuple[int, ...]:
        """p_1, …, p_k of the transmissions so far (a bit policy's
        :attr:`~bitrate_etc.policies.BitContext.history`). Each call extends the last
        one's tuple by the records appended since, so that a run's k-th transmission
        costs a copy of k pointers, not k attribute reads."""
        known, txs = self._p_known, self.transmissions
        if len(known) < len(txs):
            known += tuple(tx.p for tx in txs[len(known) :])
            self._p_known = known
        return known

    def transmit_packet(
        self, t_k: float, error: FloatArray, V: float, Vd: float, reason: str
    ) -> tuple[int, bytes]:
        """The k-th transmission at the event t_k: the sensor measures the encoding error
        x(t_k) − x̂(t_k^-) and V(x(t_k)); returns (k, the scheme's packet), k the sequence
        number (its record is the last of :attr:`transmissions`). Raises
        :class:`~bitrate_etc.coding.base.NoAllocation` when no bits meet the trigger's
        post-transmission condition (or ε left binary64)."""
        if self.pending is not None:
            raise NetworkUsageError(
                f"transmission {len(self.transmissions) + 1} at t = {t_k:.9g}: frame "
                f"{self.pending[0]} is still unacknowledged (one packet in flight)",
                parameter="sensor",
            )
        d, enc = self.design, self.encoder
        k = len(self.transmissions) + 1
        de_minus = enc.de(t_k)
        eps_minus = de_minus / (d.c * math.sqrt(Vd))
        if not (math.isfinite(eps_minus) and eps_minus > 0.0):
            raise NoAllocation(
                "binary64_range",
                _RANGE_RULE,
                f"transmission {k} at t = {t_k:.9g}: eps(t_k^-) = d_e / (c sqrt(V_d)) "
                f"= {de_minus!r} / (c sqrt({Vd!r})) is outside binary64's range (the bound "
                "(12a) grew unchecked, or V_d underflowed); the run stops here",
            )
        b_k = V / Vd
        bounded = d.trigger in ("bounded", "delayed")
        req = BitRequest(
            k=k,
            t=t_k,
            reason=reason,
            trigger=d.trigger,
            b=b_k,
            eps=eps_minus,
            root=d.c * math.sqrt(Vd),
            cond=self.cond,
            budget=d.n * d.pbar if bounded else None,
            pbar=d.pbar if bounded else None,
            policy=self.policy,
            history=self.history(),
            weights=d.coding.best_weights(d.trigger, d.T_M),
        )
        try:
            alloc = d.coding.allocate(enc.box(t_k), req)
        except NoAllocation as exc:
            if reason != "resync" or exc.name != "bits_exist" or not self.transmissions:
                raise
            # a RESYNC goes all the same, with p̄ bits per group: agreement first; the
            # post-transmission condition is unmet (the guarantee stays suspended)
            groups = len(d.coding.unpack(bytes.fromhex(self.transmissions[-1].packet))[0])
            alloc = Allocation((d.pbar,) * groups, d.pbar, d.pbar, groups * d.pbar)
            reason = "resync (post-condition unmet)"
            self.unmet.append(k)
        packet = enc.encode(error, t_k, alloc.alloc)
        self._delay = d.channel.delay(d.coding.delay_argument(alloc.alloc))
        r_k = t_k + self._delay
        hb = d.coding.header_bytes
        self.transmissions.append(
            Transmission(
                k=k,
                t=t_k,
                r=r_k,
                p=alloc.p,
                p_lower=alloc.p_lower,
                bits=alloc.bits,
                header_bits=8 * hb,
                reason=reason,
                payload=packet[hb:].hex(),
                packet=packet.hex(),
                b=b_k,
                eps_minus=eps_minus,
                de_minus=de_minus,
                Vd=Vd,
            )
        )
        self.pending = (k, r_k)
        return k, packet

    def on_ack(self, data: bytes) -> int:
        """An ACK arrived: the encoder applies the acknowledged transmission at its r_k
        (steps 5-7 of Algorithm 1). Returns the acknowledged sequence number. Raises
        :class:`~bitrate_etc.network.errors.FrameError` for a corrupted, forged or stray
        ACK (which changes nothing)."""
        frame = decode_frame(data, key=self.key)
        if frame.kind is not FrameKind.ACK:
            raise FrameError(
                f"a {frame.kind.name} frame reached the sensor", parameter="frame.kind"
            )
        return self.acknowledged(frame.seq)

    def _slot_of(self, frame: Frame, takes: str) -> int:
        """The slot index m of an ACK_AT of the frame in flight; :class:`FrameError` for
        another kind or length (the sensor takes ``takes``), :class:`FrameStale` for an
        ACK_AT of another frame."""
        if frame.kind is not FrameKind.ACK_AT or len(frame.payload) != 2:
            raise FrameError(
                f"a {frame.kind.name} frame with {len(frame.payload)} payload bytes reached "
                f"the sensor (it takes {takes})",
                parameter="frame.kind",
            )
        if self.pending is None or frame.seq != self.pending[0]:
            raise FrameStale(
                f"ACK_AT {frame.seq} is not the ACK of the frame in flight "
                f"({self.pending[0] if self.pending else 'none'})",
                parameter="frame.seq",
            )
        return int.from_bytes(frame.payload, "big")

    def on_ack_at(self, data: bytes, slot: float) -> tuple[int, int, float]:
        """An ACK_AT arrived (the wall clock's slot protocol): the controller decoded the
        frame in flight at the slot r = t_k + Δ(p_k) + m h it names (h = ``slot``); the
        encoder applies the transmission at the same r (:func:`recovery.slot_time`, the
        controller's expression), so both ends take the delay r − t_k. Returns (seq, m, r).
        Raises :class:`~bitrate_etc.network.errors.FrameError` for a corrupted, forged or
        stray frame (which changes nothing)."""
        frame = decode_frame(data, key=self.key)
        m = self._slot_of(frame, "ACK_AT with a 2-byte slot")
        tx = self.transmissions[-1]
        r = slot_time(tx.t, self._delay, m, slot)
        self.encoder.deliver(r)
        self.pending = None
        self.transmissions[-1] = dataclass_replace(tx, r=r)
        return frame.seq, m, r

    def acknowledged(self, seq: int) -> int:
        """Transmission ``seq`` was received: the encoder applies it at its r_k."""
        if self.pending is None or seq != self.pending[0]:
            raise FrameError(
                f"ACK {seq} is not the ACK of the frame in flight "
                f"({self.pending[0] if self.pending else 'none'})",
                parameter="frame.seq",
            )
        self.encoder.deliver(self.pending[1])
        self.pending = None
        return seq


@dataclass(frozen=True)
class Reception:
    """What the controller made of a frame: x̂(r) after it (``None``: the frame was not
    decoded), the frame to send back (an ACK, an ACK_AT, a RESYNC_REQUEST; ``None``:
    nothing), why it was refused, and for a decoded frame its slot r, sequence number and
    (a RESYNC) the base state it restored."""

    xhat: FloatArray | None
    ack: bytes | None
    error: str = ""
    r: float | None = None
    seq: int | None = None
    base: BaseState | None = None
    duplicate: bool = False
    #: a refused frame: the class name of its :class:`FrameError` ("" when not refused)
    refusal: str = ""
    #: a decoded frame: its kind, t_k, Δ(p_k), slot index m and the scheme's packet
    kind: FrameKind | None = None
    t_k: float | None = None
    delay: float | None = None
    slot: int | None = None
    packet: bytes = b""


class ControllerNode:
    """The controller: DATA frames in (bytes and their reception times), x̂ and ACKs out.
    It never sees the plant state.

    Parameters
    ----------
    design : the loop's design.
    key : the frame key (truncated HMAC-SHA256), or None.
    recovery : the recovery protocol (:mod:`bitrate_etc.network.recovery`), or None.
    horizon : with ``recovery``, frames whose slot falls after it are refused (the run has
        ended there).
    rejoin : a restarted controller: no decoder state; it answers every frame with a
        RESYNC_REQUEST of a fresh nonce (:attr:`nonce`) until the RESYNC echoing it arrives.
    slots : with ``recovery``, the wall clock's slot protocol (:class:`SlotRule`): a DATA
        payload is the tick and the packet, and a frame is decoded at the slot the rule picks
        after the ``ready`` time given to :meth:`on_frame`. None: the virtual clock's, t_k
        in the payload and the first slot at or after the arrival.
    grid : without ``recovery``, the wall clock's sampled sensor's period h: a DATA payload
        is the tick j mod 2^16 of t_k = r_{k-1} + j h and the packet; the frame is decoded
        at r_k = t_k + Δ(p_k) (an ACK) or, with ``slots``, at the slot the rule picks (an
        ACK_AT). None: the lossless virtual clock's, decoded at its arrival.
    """

    def __init__(
        self,
        design: Design,
        *,
        key: FrameKey | None = None,
        recovery: Recovery | None = None,
        horizon: float = math.inf,
        rejoin: bool = False,
        slots: SlotRule | None = None,
        grid: float | None = None,
    ) -> None:
        self.design = design
        self.slots = slots
        self.grid = grid
        self.decoder = Decoder(SharedKnowledge.from_design(design))
        self.key = key
        self.window = ReplayWindow()
        #: frames refused (CRC, tag, replay, malformed), with why
        self.refused: list[str] = []
        #: frames refused, by reason (the error's class name)
        self.refusals: Counter[str] = Counter()
        self.recovery = recovery
        self.horizon = horizon
        if rejoin and recovery is None:
            raise NetworkUsageError("rejoin needs the recovery protocol", parameter="rejoin")
        #: the RESYNC_REQUEST nonce of a controller without state (None: it has state)
        self.nonce: int | None = 1 + secrets.randbelow(2**32 - 1) if rejoin else None
        #: the last accepted (seq, slot m, its ACK_AT bytes): a copy of it is re-acknowledged
        self._last: tuple[int, bytes] | None = None
        self.duplicates = 0
        self._scalar_delta = isinstance(self.decoder.delta, float)

    def request(self) -> bytes:
        """The RESYNC_REQUEST of a controller without state (its nonce)."""
        if self.nonce is None:
            raise NetworkUsageError(
                "the controller has state: nothing to request", parameter="rejoin"
            )
        return encode_frame(Frame.resync_request(self.nonce), key=self.key)

    def on_frame(self, data: bytes, r: float, *, ready: float | None = None) -> Reception:
        """A frame arrived at r. Lossless protocol: r is the reception time r_k of its
        transmission (steps 2-7 of Algorithm 2). Recovery protocol: r is the arrival time
        and the frame is decoded at its slot (:mod:`bitrate_etc.network.recovery`); under
        the slot protocol (``slots``) at the slot chosen for an update that can reach the
        actuator from ``ready`` on (default: the arrival). A frame that fails its CRC or tag,
        or repeats a sequence number, is refused and logged, never decoded."""
        if self.recovery is not None:
            return self._on_frame_recovery(data, r, self.recovery, r if ready is None else ready)
        if self.grid is not None:
            return self._on_frame_sampled(data, r, self.grid, r if ready is None else ready)
        try:
            frame = decode_frame(data, key=self.key)
            if frame.kind is not FrameKind.DATA:
                raise FrameError(
                    f"a {frame.kind.name} frame reached the controller", parameter="frame.kind"
                )
            self.window.accept(frame.seq)
        except FrameError as exc:
            self.refused.append(str(exc))
            self.refusals[type(exc).__name__] += 1
            return Reception(None, None, str(exc), refusal=type(exc).__name__)
        xhat = self.receive_packet(frame.payload, r)
        return Reception(xhat, encode_frame(Frame.ack(frame.seq), key=self.key), r=r, seq=frame.seq)

    def _on_frame_sampled(self, data: bytes, a: float, h: float, ready: float) -> Reception:
        """The wall clock without the recovery protocol (:attr:`grid` = h): a DATA frame
        (tick, packet) arrived at a; its tick gives t_k on the sensor's grid. Decoded at
        r_k = t_k + Δ(p_k) and answered ACK, or under the slot protocol (:attr:`slots`) at
        the slot picked for an update that can reach the actuator from ``ready`` on, and
        answered ACK_AT(seq, m)."""
        try:
            frame = decode_frame(data, key=self.key)
            if frame.kind is not FrameKind.DATA or len(frame.payload) <= TICK_BYTES:
                raise FrameError(f"a {frame.kind.name} frame reached the controller")
            self.window.accept(frame.seq)
        except FrameError as exc:
            self.refused.append(str(exc))
            return Reception(None, None, str(exc), refusal=type(exc).__name__)
        dec, scheme = self.decoder, self.design.coding
        tick = int.from_bytes(frame.payload[:TICK_BYTES], "big")
        packet = frame.payload[TICK_BYTES:]
        j_min = 0 if dec.k == 0 or dec.r > dec.t_ref else 1
        t_k = dec.r + tick_index(tick, dec.r, h, a, j_min) * h  # kernel.sample_time's
        alloc, _ = scheme.unpack(packet)
        delay = self.design.channel.delay(scheme.delay_argument(alloc))
        seq, kind = frame.seq, frame.kind
        if self.slots is None:
            xhat = self.receive_packet(packet, t_k + delay)
            ack = encode_frame(Frame.ack(seq), key=self.key)
            r_k = t_k + delay
            return Reception(
                xhat, ack, r=r_k, seq=seq, kind=kind, t_k=t_k, delay=delay, packet=packet
            )
        m, r = self.slots.choose(t_k, delay, ready)
        if m > SLOT_MAX:
            raise NetworkUsageError(
                f"DATA frame {frame.seq} of t_k = {t_k!r} arrived at {a!r}: its slot m = "
                f"{m} does not fit the ACK_AT's 16 bits",
                parameter="frame",
            )
        xhat = dec.receive_at(packet, t_k, r)
        ack = encode_frame(Frame.ack_at(seq, m), key=self.key)
        return Reception(
            xhat, ack, r=r, seq=seq, kind=kind, t_k=t_k, delay=delay, slot=m, packet=packet
        )

    def _on_frame_recovery(self, data: bytes, a: float, rec: Recovery, ready: float) -> Reception:
        d, scheme, slots = self.design, self.design.coding, self.slots
        try:
            frame = decode_frame(data, key=self.key)
            if frame.kind not in (FrameKind.DATA, FrameKind.RESYNC):
                raise FrameMalformed(
                    f"a {frame.kind.name} frame reached the controller", parameter="frame.kind"
                )
            if self._last is not None and frame.seq == self._last[0]:
                self.duplicates += 1  # a copy of the frame accepted last: its ACK again
                return Reception(None, self._last[1], "duplicate", seq=frame.seq, duplicate=True)
            if self.nonce is not None and (
                frame.kind is not FrameKind.RESYNC or frame.echo != self.nonce
            ):
                self.refusals["FrameStale"] += 1
                msg = (
                    f"{frame.kind.name} frame {frame.seq}: the controller has no state and "
                    f"waits for the RESYNC echoing its nonce {self.nonce}"
                )
                self.refused.append(msg)
                return Reception(None, self.request(), msg, refusal="FrameStale")
            self.window.check(frame.seq)
            base, t_k, packet = self._contents(frame, a)
            alloc, _ = scheme.unpack(packet)
            delay = d.channel.delay(scheme.delay_argument(alloc))
            if slots is not None:
                m, r = slots.choose(t_k, delay, ready)
            else:
                m, r = reception_slot(t_k, delay, a, rec.slot)
            # the sensor gives up at t_k + expiry: the slot must precede it, so that an update
            # decoded but never acknowledged is applied before the RESYNC's sample (on the
            # wall clock the sensor retransmits past t_k + T_M, so the latest slot is never
            # refused: node.wall_recovery_of)
            if m > SLOT_MAX or r > rec.expires_at(t_k) or r > self.horizon:
                raise FrameExpired(
                    f"{frame.kind.name} frame {frame.seq} of t_k = {t_k!r} arrived at {a!r}: "
                    f"its slot r = {r!r} is after t_k + expiry = {rec.expires_at(t_k)!r} or the "
                    f"horizon {self.horizon!r} (the sensor has given up on it)",
                    parameter="frame",
                )
            if base is None and t_k < self.decoder.r:
                raise FrameReplayed(
                    f"DATA frame {frame.seq}: t_k = {t_k!r} precedes the decoder's last "
                    f"reception {self.decoder.r!r}",
                    parameter="frame.seq",
                )
        except FrameError as exc:
            self.refused.append(str(exc))
            self.refusals[type(exc).__name__] += 1
            return Reception(None, None, str(exc), refusal=type(exc).__name__)
        self.window.accept(frame.seq)
        if base is not None:
            self.decoder.restore(base.xhat_r, base.r, base.delta, base.t_ref)
            self.nonce = None
        xhat = self.decoder.receive_at(packet, t_k, r)
        ack = encode_frame(Frame.ack_at(frame.seq, m), key=self.key)
        self._last = (frame.seq, ack)
        return Reception(
            xhat,
            ack,
            r=r,
            seq=frame.seq,
            base=base,
            kind=frame.kind,
            t_k=t_k,
            delay=delay,
            slot=m,
            packet=packet,
        )

    def _contents(self, frame: Frame, a: float) -> tuple[BaseState | None, float, bytes]:
        """A RESYNC's or a DATA frame's (base state or None, t_k, packet); under the slot
        protocol t_k from the tick j mod 2^16 on the sensor's grid (arrived at a)."""
        if frame.kind is FrameKind.RESYNC:
            return unpack_resync(frame.payload, self.design.n, self._scalar_delta)
        if self.slots is None:
            t_k, packet = unpack_data(frame.payload)
            return None, t_k, packet
        if len(frame.payload) <= TICK_BYTES:
            raise FrameMalformed(
                f"DATA frame {frame.seq}: a payload of {len(frame.payload)} bytes has "
                f"no packet after the {TICK_BYTES}-byte tick",
                parameter="frame.payload",
            )
        dec = self.decoder
        tick = int.from_bytes(frame.payload[:TICK_BYTES], "big")
        j_min = 0 if dec.k == 0 or dec.r > dec.t_ref else 1
        return None, self.slots.t_k(tick, dec.r, a, j_min), frame.payload[TICK_BYTES:]

    def receive_packet(self, packet: bytes, r: float) -> FloatArray:
        """The scheme's packet of a transmission, received at r (a lossless link: the
        simulator's); x̂(r) after it."""
        return self.decoder.receive(packet, r)

    def xhat(self, t: float) -> FloatArray:
        """x̂(t) for t at or after the last reception, (4a)."""
        return self.decoder.xhat(t)

    def u(self, t: float) -> FloatArray:
        """The control input u(t) = K x̂(t)."""
        out: FloatArray = self.design.K @ self.xhat(t)
        return out
