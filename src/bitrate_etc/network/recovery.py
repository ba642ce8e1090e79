"""The recovery protocol: what the sensor and the controller do about a lost, duplicated,
reordered or corrupted frame, and about a controller that lost its state.

Without faults every DATA frame arrives at its model time r_k = t_k + Δ(p_k), and the
decoder finds t_k from its arrival. With faults a frame can arrive late (a retransmission, a
reordered copy), so in the recovery protocol:

* a DATA payload starts with the **reference** t_k (8 bytes, binary64: the event time of the
  continuous detector, any float) before the scheme's packet, so a copy decoded late is
  decoded against the encoder's t_k;
* the controller decodes a frame arriving at a at the **reception slot**
  r = t_k + Δ(p_k) + m h, the first slot at or after a (m ≥ 0, h = :attr:`Recovery.slot`),
  with Algorithm 2's own update for a delay r − t_k (:meth:`Decoder.receive_at
  <bitrate_etc.coding.endpoints.Decoder.receive_at>`), and answers ACK_AT(seq, m); the
  sensor applies the acknowledged transmission at the same r. Both ends compute r from
  (t_k, p_k, m), so they agree bit for bit; the plant applies the jump at r, so the
  encoding error after it is the quantization residual flowed from t_k, as after an
  on-time reception;
* the sensor retransmits the unacknowledged frame (same seq, same bytes) :attr:`Recovery.rto`
  after each send, :attr:`Recovery.retries` times; the controller answers a copy of the
  sequence number it accepted last with the same ACK_AT, without decoding twice, and drops
  any older one (the replay window);
* a frame whose slot falls after t_k + :attr:`Recovery.expiry` (the sensor has given up on
  it by then) is refused, so a late copy never moves the decoder past the sensor;
* when the sensor gives up it abandons the packet (the encoder's state stays that of the
  last acknowledged transmission j) and sends a **RESYNC** at the give-up time t_s: the
  encoder's state after j (x̂(r_j), r_j, δ_j, t_ref,j as binary64) and t_s, then a fresh
  packet of the error x(t_s) − x̂_j(t_s) in the encoder's box at t_s (grown from t_ref,j;
  the bit policy sizes it). The controller restores that state and decodes the packet from
  it, whether it had decoded the lost frame or not, so after the RESYNC's ACK both ends hold
  the same state again. A restarted controller (no state) answers every frame with a
  RESYNC_REQUEST of a fresh nonce and accepts only the RESYNC that echoes it.

What it guarantees: the encoder and the decoder agree at every acknowledged frame (the
decoder's state after seq s equals the encoder's after the ACK of s); no frame failing its
CRC or tag, no older sequence number and no expired frame is decoded. What it does not: the
trigger's bound holds when the jump is applied by t_k + T_M (Theorem V.4); a frame decoded at
a later slot, or a RESYNC, leaves the loop without the paper's guarantee from the model
reception time t_k + Δ(p_k) to the slot at which agreement is restored (an **outage**,
:class:`Outage`), which the run records and measures.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._linalg import FloatArray
from .errors import FrameMalformed, NetworkUsageError

__all__ = [
    "REF_BYTES",
    "SLOT_MAX",
    "SLOT_POLICIES",
    "TICK_BYTES",
    "TICK_MOD",
    "BaseState",
    "Outage",
    "Recovery",
    "SlotRule",
    "choose_slot",
    "pack_data",
    "pack_resync",
    "reception_slot",
    "slot_time",
    "tick_index",
    "unpack_data",
    "unpack_resync",
    "within_T_M",
]

#: the reference t_k in a DATA or RESYNC payload: one binary64, big-endian
REF_BYTES = 8
_F64 = struct.Struct(">d")
#: the slot protocol's choices of slot (:func:`choose_slot`)
SLOT_POLICIES = ("latest", "earliest")
#: the largest reception slot an ACK_AT carries (16 bits)
SLOT_MAX = (1 << 16) - 1


@dataclass(frozen=True)
class Recovery:
    """The recovery protocol's constants, shared by both ends.

    Attributes
    ----------
    slot : the reception grid h (simulated s): a late frame is decoded at
        t_k + Δ(p_k) + m h.
    rto : the retransmission timeout (simulated s) after each send.
    retries : retransmissions of one frame before the sensor gives up and resynchronises.
    """

    slot: float
    rto: float
    retries: int = 3

    def __post_init__(self) -> None:
        for name in ("slot", "rto"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise NetworkUsageError(
                    f"`recovery.{name}` = {v!r} must be a finite positive number of seconds",
                    parameter=f"recovery.{name}",
                )
        if not (isinstance(self.retries, int) and self.retries >= 0):
            raise NetworkUsageError(
                f"`recovery.retries` = {self.retries!r} must be an integer >= 0",
                parameter="recovery.retries",
            )

    @property
    def expiry(self) -> float:
        """A frame sent at t_k is decoded only at a slot r ≤ t_k + expiry: the sensor's last
        timer of it runs out at t_k + (retries + 1) rto."""
        return (self.retries + 1) * self.rto

    def expires_at(self, t_k: float) -> float:
        """t_k + expiry, the one binary64 value both ends use: the controller refuses a slot
        after it, the sensor's last timer of the frame runs out at it (not at the sum of
        its rto steps, which can round an ulp below)."""
        return t_k + self.expiry

    @classmethod
    def for_design(cls, design: Any, *, ack_delay: float = 0.0, retries: int = 3) -> Recovery:
        """The protocol for a design: slot h = 1 ms (the sampled sensor's period), and an rto
        of the longest frame's round trip, Δ(p̄) + the ACK's delay, plus two slots."""
        slot = 1e-3
        rtt = float(design.channel.delay(design.pbar)) + float(ack_delay)
        return cls(slot=slot, rto=rtt + 2 * slot, retries=retries)

    def to_dict(self) -> dict[str, object]:
        return {
            "slot": self.slot,
            "rto": self.rto,
            "retries": self.retries,
            "expiry": self.expiry,
        }


def reception_slot(t_k: float, delay: float, arrival: float, slot: float) -> tuple[int, float]:
    """(m, r): the first slot r = t_k + Δ + m h at or after the arrival (m ≥ 0). The same
    expression at both ends, so the sensor's r from (t_k, Δ, m) is the controller's."""
    base = t_k + delay
    m = max(0, math.ceil((arrival - base) / slot)) if arrival > base else 0
    while base + m * slot < arrival:  # the rounding of the ceil
        m += 1
    while m > 0 and base + (m - 1) * slot >= arrival:
        m -= 1
    return m, base + m * slot


def slot_time(t_k: float, delay: float, m: int, slot: float) -> float:
    """r = t_k + Δ + m h (:func:`reception_slot`'s expression)."""
    return t_k + delay + m * slot


def within_T_M(t_k: float, a: float, T_M: float) -> bool:
    """Theorem V.4's premise for one frame (Assumption (A), Δ_k ≤ T_M): its jump at ``a``
    is no later than the deadline t_k + T_M. The one test of it: the slot protocol picks
    its slots by it and the run's report judges them by it. The deadline is the binary64
    sum t_k + T_M, as the simulator's reception t_k + Δ(p) is a sum; the difference a − t_k
    of a slot on that deadline can exceed T_M by an ulp of t_k."""
    return a <= t_k + T_M


#: the DATA payload's tick: the sample index j of t_k = r_{k-1} + j h, modulo 2^16, in two
#: bytes before the packet (a frame up to 2^16 h = 65.5 s late is placed right)
TICK_BYTES = 2
TICK_MOD = 1 << (8 * TICK_BYTES)


def choose_slot(
    t_k: float, delay: float, T_M: float, ready: float, h: float, policy: str
) -> tuple[int, float]:
    """(m, r): the slot r = t_k + Δ + m h at which the controller decodes a frame of t_k it
    can hand to the actuator from ``ready`` on (its decision time plus
    :data:`~bitrate_etc.network.node.ACTUATOR_MARGIN_REAL` × speed). ``"earliest"``:
    the first slot at or after ``ready``. ``"latest"``: the last slot at or before
    t_k + T_M when that is at or after ``ready`` (a playout buffer: every frame applied at
    the same delay, with the most time for the update to reach the plant), else the first
    slot after ``ready`` (the frame then suspends the guarantee: r − t_k > T_M)."""
    m_first, r_first = reception_slot(t_k, delay, ready, h)
    if policy != "latest":
        return m_first, r_first
    m = max(0, math.floor((T_M - delay) / h))
    while m > 0 and not within_T_M(t_k, slot_time(t_k, delay, m, h), T_M):  # the floor's rounding
        m -= 1
    while within_T_M(t_k, slot_time(t_k, delay, m + 1, h), T_M):
        m += 1
    if m >= m_first and within_T_M(t_k, slot_time(t_k, delay, m, h), T_M):
        return m, slot_time(t_k, delay, m, h)
    return m_first, r_first


def tick_index(tick: int, base: float, h: float, arrival: float, j_min: int) -> int:
    """The sample index j ≡ ``tick`` (mod 2^16), j ≥ j_min, of the latest grid point at or
    before ``arrival``: the sender's j when the frame is less than 2^16 h late."""
    j_hi = max(j_min, math.floor((arrival - base) / h))
    j = j_hi - ((j_hi - tick) % TICK_MOD)
    return j if j >= j_min else j + TICK_MOD


@dataclass(frozen=True)
class SlotRule:
    """The wall clock's slot protocol at the controller (Theorem V.4): a DATA payload starts
    with the tick j mod 2^16 of t_k = r_{k-1} + j h (:func:`tick_index`), and a frame is
    decoded at the slot :func:`choose_slot` picks.

    Attributes
    ----------
    h : the sensor's sampling period and the slot grid (simulated s).
    T_M : the design's largest admissible delay (Assumption (A)).
    policy : ``"latest"`` (the last slot r ≤ t_k + T_M still ahead) or ``"earliest"``.
    """

    h: float
    T_M: float
    policy: str = "latest"

    def __post_init__(self) -> None:
        if self.policy not in SLOT_POLICIES:
            raise NetworkUsageError(
                f"`slot_policy` = {self.policy!r} must be {' or '.join(SLOT_POLICIES)}",
                parameter="slot_policy",
            )

    def choose(self, t_k: float, delay: float, ready: float) -> tuple[int, float]:
        """(m, r) for a frame of t_k whose update can reach the actuator from ``ready`` on."""
        return choose_slot(t_k, delay, self.T_M, ready, self.h, self.policy)

    def earliest(self, t_k: float, delay: float) -> float:
        """The earliest slot the controller can pick for a frame of t_k, whenever it arrives:
        t_k + Δ under ``"earliest"``, the last slot within T_M under ``"latest"``. The
        sensor dates the outage of a frame it gave up on from it (the decoder may have
        applied the frame there while the encoder did not)."""
        return self.choose(t_k, delay, t_k)[1]

    def t_k(self, tick: int, base: float, arrival: float, j_min: int) -> float:
        """The sample time t_k = base + j h of a DATA frame's ``tick`` arriving at ``arrival``:
        the sensor's grid, :func:`bitrate_etc.kernel.sample_time`'s expression (a layer above
        this one; the wall-clock tests check t_k against the sensor's, bit for bit)."""
        return base + tick_index(tick, base, self.h, arrival, j_min) * self.h


def pack_data(t_k: float, packet: bytes) -> bytes:
    """A DATA payload of the recovery protocol: t_k (binary64), then the packet."""
    return _F64.pack(float(t_k)) + bytes(packet)


def unpack_data(payload: bytes) -> tuple[float, bytes]:
    """(t_k, packet) of :func:`pack_data`; FrameMalformed when too short or t_k is not finite."""
    if len(payload) <= REF_BYTES:
        raise FrameMalformed(
            f"a DATA payload of the recovery protocol has {REF_BYTES} bytes of t_k and a "
            f"packet; this one has {len(payload)} bytes",
            parameter="frame.payload",
        )
    (t_k,) = _F64.unpack_from(payload)
    if not math.isfinite(t_k):
        raise FrameMalformed(
            f"the DATA frame's t_k = {t_k!r} is not finite", parameter="frame.payload"
        )
    return t_k, payload[REF_BYTES:]


@dataclass(frozen=True, eq=False)
class BaseState:
    """An endpoint's state after its last acknowledged transmission: x̂(r), r, δ, t_ref."""

    xhat_r: FloatArray
    r: float
    delta: Any
    t_ref: float

    def to_message(self) -> dict[str, Any]:
        return {"xhat_r": self.xhat_r, "r": self.r, "delta": self.delta, "t_ref": self.t_ref}

    @classmethod
    def from_message(cls, m: dict[str, Any]) -> BaseState:
        return cls(
            np.asarray(m["xhat_r"], dtype=float), float(m["r"]), m["delta"], float(m["t_ref"])
        )


def pack_resync(base: BaseState, t_s: float, packet: bytes) -> bytes:
    """A RESYNC payload: the count c of δ's numbers (1 byte), x̂(r_j) (n binary64), r_j,
    t_ref,j, δ_j (c binary64), t_s (binary64), then the packet. Its size:
    8 + 64 (n + c + 3) bits before the packet."""
    delta = np.atleast_1d(np.asarray(base.delta, dtype=float)).ravel()
    if delta.size > 255:
        raise NetworkUsageError(
            f"δ has {delta.size} numbers; a RESYNC carries at most 255", parameter="delta"
        )
    nums = [*np.asarray(base.xhat_r, dtype=float).ravel(), base.r, base.t_ref, *delta, t_s]
    return bytes([delta.size]) + struct.pack(f">{len(nums)}d", *nums) + bytes(packet)


def unpack_resync(payload: bytes, n: int, scalar_delta: bool) -> tuple[BaseState, float, bytes]:
    """(base, t_s, packet) of :func:`pack_resync` for a plant of order n; δ comes back a float
    when ``scalar_delta`` (the hypercube scheme), else an array."""
    if not payload:
        raise FrameMalformed("an empty RESYNC payload", parameter="frame.payload")
    c = payload[0]
    count = n + c + 3
    size = 1 + 8 * count
    if len(payload) <= size:
        raise FrameMalformed(
            f"a RESYNC payload for n = {n} and {c} numbers of δ has {size} bytes of state and "
            f"a packet; this one has {len(payload)} bytes",
            parameter="frame.payload",
        )
    nums = struct.unpack_from(f">{count}d", payload, 1)
    if not all(math.isfinite(v) for v in nums):
        raise FrameMalformed("a RESYNC state number is not finite", parameter="frame.payload")
    xhat = np.array(nums[:n], dtype=float)
    r, t_ref = nums[n], nums[n + 1]
    d = np.array(nums[n + 2 : n + 2 + c], dtype=float)
    delta: Any = float(d[0]) if scalar_delta and c == 1 else d
    t_s = nums[-1]
    return BaseState(xhat, r, delta, t_ref), t_s, payload[size:]


@dataclass(frozen=True)
class Outage:
    """An interval without the paper's guarantee, from ``start`` to the slot ``end`` at
    which agreement (and the jump) came back with the acknowledged frame ``restored_by``,
    sent ``attempts`` times in all (retransmissions and RESYNCs), ``resyncs`` of them
    RESYNC frames. Two kinds: the frame ``seq`` was acknowledged at a slot after its
    deadline t_k + T_M (Theorem V.4's premise, :func:`within_T_M`; T_M = 0 for the
    instantaneous Theorems IV.3 and IV.7), then ``start`` = t_k + T_M; or the sensor gave up
    on it, then ``start`` is its earliest slot (t_k + Δ(p_k), or :meth:`SlotRule.earliest`
    under the slot protocol: the decoder may have applied it there while the encoder did
    not). A frame acknowledged at a later slot within T_M is no
    outage: Theorem V.4 admits any delay up to T_M that both ends know."""

    seq: int
    start: float
    end: float
    restored_by: int
    attempts: int
    resyncs: int

    @property
    def recovery_time(self) -> float:
        return self.end - self.start

    def to_dict(self) -> dict[str, object]:
        return {
            "seq": self.seq,
            "start": self.start,
            "end": self.end,
            "recovery_time": self.recovery_time,
            "restored_by": self.restored_by,
            "attempts": self.attempts,
            "resyncs": self.resyncs,
        }
