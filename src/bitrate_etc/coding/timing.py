"""The timing coding scheme: event times that carry information.

The derivation, with every constant and every check, is docs/theory/timing-scheme.md
(§n below); the design's pure functions are :mod:`bitrate_etc.coding._timing_math`, which
this module only calls. In the real modal form A = T J T⁻¹ the error of block g,
z_g = (T⁻¹ x_e)_g, obeys ż_g = J_g z_g + (T⁻¹ v)_g between receptions, whatever the
controller does.

* **Zoom packet** (§6): at t0 the sensor quantizes every block's initial box with p_g bits
  per coordinate (the exact cells of :func:`~bitrate_etc.coding.quantizer.cell`); the
  decoder knows its send time t0, so it jumps by e^{J_g (t_c − t0)} times the cell centre.
* **Trigger** (§2): an *active* block g (θ_g = μ_g + β/2 > 0) is armed from the reception
  of its previous packet on; its packet is formed at the first t_x with
  ‖z_g(t_x)‖ = J_g(t_x) = j_g √V_d(t_x) (the ratio r_g = ‖z_g‖/J_g reaches 1). One packet
  is in flight at a time; a packet formed while the channel is busy waits in a FIFO queue
  and is sent at the acknowledgement of the one ahead.
* **Packet** (§2, §9): ``[prefix codeword of the block][sign, or q phase bits for a pair]``
  ``[t timing bits: the index of t_x's cell modulo 2^t]``; no header, no timestamp (§0):
  the bytes are the bits MSB first, zero padded to a byte; the payload bits are counted.
* **Decoder** (§2-§4): at the reception time t_c, the window [a, t_c] ∋ t_x from its own
  reception history (:func:`~._timing_math.window_start`), the cell
  (:func:`~._timing_math.decode_cell`), the range of the magnitudes
  (:func:`~._timing_math.magnitude_range`), and the jump by their midpoint. It reads the
  bytes and the reception times only; the sensor runs a replica of it, fed by the acks.

The bound the ``encoding_error`` monitor checks (§1, §6): ‖x_e(t)‖₂ ≤ √n c ε̄ √V_d(t)
after the zoom packet's reception (ε ≤ ε̄ = :func:`~._timing_math.eps_bar`), and
‖x_e(t)‖₂ ≤ √n d_e(t) before it, d_e of (26a) from the initial box.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg import expm

from .._linalg import FloatArray, Memo, factorization, inf_norms, two_norm
from ..channel import UnknownDelay, clock_reading
from ..checks import Check
from ..errors import InfeasibleDesign, InvalidExperiment
from . import _timing_math as tm
from .base import (
    Allocation,
    BestSpec,
    BitRequest,
    CodingScheme,
    Encoded,
    ThresholdCoding,
    ThresholdDecoder,
    ThresholdSensor,
)
from .quantizer import cell
from .wire import pack_fields, unpack_fields

if TYPE_CHECKING:
    from ..bounds import PostCondition
    from ..conditions import Condition
    from ..design import Design

__all__ = ["TimingDecoder", "TimingScheme", "TimingSensor", "timing_scheme_design"]

#: the parameter a failed timing check names (the rest: ``channel.delay_bound``)
_PARAMETERS = {
    "timing_lemma_derivative": "performance.beta",
    "timing_b0": "performance.Vd0",
    "timing_block_kinds": "quantizer.kind",
    "timing_envelope": "performance.V0",
    "timing_passive": "performance.beta",
    "timing_zoom_capture": "initial.de0",
    "timing_precision": "quantizer.kind",
}


@dataclass(frozen=True)
class _Bound:
    """What both ends know of the error: before the zoom packet's reception the initial
    box (``scale`` = d_e(t0), grown by (26a) from ``t_ref`` = t0); after it the envelope
    (``scale`` = c ε̄: ‖x_e(t)‖₂ ≤ √n c ε̄ √V_d(t))."""

    zoomed: bool
    scale: float
    t_ref: float


#: Newton iterations of :meth:`TimingScheme.ratio_step`'s disturbed model at most, and
#: the share of the gap to its root (in ln r, from h = 0) at which they stop
_NEWTON_STEPS = 8
_NEWTON_TOL = 1e-3


class TimingScheme(CodingScheme, ThresholdCoding):
    """The timing scheme of a :class:`~._timing_math.TimingDesign` (shared by both ends)."""

    name = "timing"
    needs_exact_flow = True
    threshold_trigger = True
    header_bytes = 0

    def __init__(self, design: Design, td: tm.TimingDesign) -> None:
        self.td = td
        #: the delay bound the design is made for: the channel's γ, plus the reception
        #: clock's tick when both ends read reception times on one (§0 item 1)
        self.gamma = td.gamma
        ch = design.channel
        #: the reception clock's tick (``[channel] clock_tick``; None: exact times)
        self.tick = ch.tick if isinstance(ch, UnknownDelay) else None
        self.form = form = td.form
        self.n = design.n
        self.A, self.Abar = design.A, design.Abar
        self.t0, self.xhat0 = design.t0, design.xhat0.copy()
        self.beta, self.V0, self.Vd0 = design.beta, design.V0, design.Vd0
        self.nu = float(design.nu)
        self.normA = two_norm(design.A)
        self.envelope_scale = design.c * tm.eps_bar(design)
        self.T, self.Tinv = form.T, form.Tinv
        #: the thresholds: one per active block, in block order
        self.active = [m for m in td.modes if m.active]
        self.G = len(self.active)
        self.slices = [form.blocks[m.block] for m in self.active]
        self.j = np.array([m.j for m in self.active])
        #: J(t) at the last few times asked (a pure function of t: :class:`Memo`'s rule,
        #: the oldest of 8 goes)
        self._thresholds = Memo(self._make_thresholds, 8)
        self.mu = np.array([m.lam for m in self.active])
        self.theta = np.array([m.theta for m in self.active])
        self.nu_g = np.array([m.nu_g for m in self.active])
        self.codewords = tm.canonical_codewords([m.code_len for m in self.active])
        self.zoom_widths = [m.zoom_bits for m in td.modes for _ in range(m.size) if m.zoom_bits]

    def reading(self, t: float) -> float:
        """A reception time as both ends' clock reads it: t, or with a clock tick the first
        multiple t0 + k·tick at or after t (:func:`~bitrate_etc.channel.clock_reading`)."""
        return t if self.tick is None else clock_reading(t, t0=self.t0, tick=self.tick)

    # ------------------------------------------------------------------ V_d, thresholds
    def Vd(self, t: float) -> float:
        return tm.vd(t, Vd0=self.Vd0, V0=self.V0, beta=self.beta, t0=self.t0)

    def thresholds(self, t: float) -> FloatArray:
        """J_g(t) = j_g √V_d(t) of every active block (read-only: the threshold walk asks
        for each step's end four times, and :attr:`_thresholds` keeps the last few)."""
        out: FloatArray = self._thresholds(t)
        return out

    def _make_thresholds(self, t: float) -> FloatArray:
        out: FloatArray = self.j * math.sqrt(self.Vd(t))
        out.setflags(write=False)
        return out

    # ------------------------------------------------------------------ 9. own thresholds
    def ratios(self, t: float, error: FloatArray) -> FloatArray:
        z = self.Tinv @ error
        norms = np.array([math.hypot(*z[lo:hi]) for lo, hi in self.slices])
        out: FloatArray = norms / self.thresholds(t)
        return out

    def ratio_sup(self, t_a: float, r_a: FloatArray, t_b: float, r_b: FloatArray) -> FloatArray:
        """Without disturbance, ‖z_g(t)‖ = e^{μ_g (t − t_a)} ‖z_g(t_a)‖ exactly (a real
        block, or a pair: e^{J_g s} is e^{σ s} times a rotation) and ln J_g falls at a rate
        in [0, β/2], so d ln r_g/dt ∈ [μ_g, θ_g]: ln r_g lies below both lines through the
        ends with those slopes, whose meeting point bounds it. With a disturbance,
        ‖z_g(t)‖ ≤ e^{μ⁺ h} ‖z_g(t_a)‖ + ν_g E(μ⁺, h) and J_g(t) ≥ J_g(t_b)."""
        h = t_b - t_a
        if self.nu:
            Ja, Jb = self.thresholds(t_a), self.thresholds(t_b)
            mup = np.maximum(self.mu, 0.0)
            grow = np.array([tm.expm1_over(float(m), h) for m in mup])
            out: FloatArray = (np.exp(mup * h) * r_a * Ja + self.nu_g * grow) / Jb
            return out
        sup = np.zeros(self.G)
        for i in range(self.G):
            ra, rb = float(r_a[i]), float(r_b[i])
            if ra == 0.0 or rb == 0.0:  # z_g ≡ 0 on the step
                continue
            la, lb = math.log(ra), math.log(rb)
            th, mu = float(self.theta[i]), float(self.mu[i])
            s = min(max((lb - la - mu * h) / (th - mu), 0.0), h)
            sup[i] = math.exp(min(la + th * s, lb - mu * (h - s)))
        return sup

    def ratio_step(self, t: float, r: FloatArray, target: float = 1.0) -> FloatArray:
        """Without disturbance, ln(target / r_g) / θ_g (ln r_g rises at most at θ_g).

        With one, the root of the convex upper model e^{θ⁺ h} (r_g + k_g h) = target of
        :meth:`ratio_sup`'s bound (θ⁺ = μ_g⁺ + β/2 bounds the growth of e^{μ⁺h} J_g(t)/J_g(t + h),
        k_g = ν_g / J_g(t) and E(μ⁺, h) ≤ h e^{μ⁺h} its ν-term's): Newton's iterates on
        its logarithm, which is concave in h, stay below the root, so the bound of the step
        proposed is at most ``target`` and the step is not refused for the model's sake."""
        out = np.full(self.G, math.inf)
        if self.nu:
            Js = self.thresholds(t).tolist()
            log_target = math.log(target)
            for i in range(self.G):
                ri = float(r[i])
                if ri >= target:
                    out[i] = 0.0
                    continue
                th = max(float(self.mu[i]), 0.0) + 0.5 * self.beta
                k = float(self.nu_g[i]) / Js[i]
                if ri <= 0.0:  # no log at h = 0: the linear model's step (a predictor)
                    out[i] = target / k if k > 0.0 else math.inf
                    continue
                if th <= 0.0 and k <= 0.0:
                    continue
                h = 0.0
                f = f0 = math.log(ri) - log_target  # < 0
                for _ in range(_NEWTON_STEPS):
                    h -= f / (th + k / (ri + k * h))
                    f = th * h + math.log(ri + k * h) - log_target
                    if f >= _NEWTON_TOL * f0:
                        break
                out[i] = h
            return out
        for i in range(self.G):
            ri = float(r[i])
            if ri >= target:
                out[i] = 0.0
            elif ri > 0.0 and self.theta[i] > 0:
                out[i] = math.log(target / ri) / self.theta[i]
        return out

    def norm_ratios(self) -> tuple[list[FloatArray], FloatArray]:
        """r_g = ‖(T⁻¹ x_e)_g‖₂ / (j_g √V_d): the rows of T⁻¹ of each active block."""
        return [self.Tinv[lo:hi, :] for lo, hi in self.slices], self.j

    def threshold_sensor(self) -> TimingSensor:
        return TimingSensor(self)

    def threshold_decoder(self) -> TimingDecoder:
        return TimingDecoder(self)

    def received_bound(self, t_c: float) -> _Bound:
        return _Bound(True, self.envelope_scale, t_c)

    def max_transmissions(self, span: float) -> float | None:
        """1 (the zoom packet) + Σ_g (⌊span/τ_g⌋ + 1): block g crosses at most once per
        τ_g, its inter-event lower bound with the longest window's ρ_max (any delay
        pattern, queues included; §5)."""
        total = 1.0
        for m in self.active:
            if not m.rho_max < 1.0:
                return math.inf
            tau = tm.min_inter_event_time(m.rho_max, m.lam, m.theta, tm.nu_rel(m, self.V0))
            total += math.floor(span / tau) + 1.0 if tau > 0 else math.inf
        return total

    def residual_bound(self, g: int) -> float:
        return float(self.active[g].rho_max)

    # ------------------------------------------------------------------ packets
    def bits_per_coordinate(self, alloc: Sequence[int]) -> int:
        """The zoom packet (``alloc`` = ()): its largest p_g; an event packet quantizes no
        coordinate (sign, phase and timing bits): 0."""
        return 0 if alloc else max((m.zoom_bits for m in self.td.modes), default=0)

    def zoom_packet(self, z: FloatArray) -> tuple[bytes, FloatArray]:
        """The zoom packet of the modal error z(t0) and the cell centres it encodes."""
        values: list[int] = []
        centres = np.zeros(self.n)
        for m, (lo, hi) in zip(self.td.modes, self.form.blocks, strict=True):
            if not m.zoom_bits:
                continue
            for i in range(lo, hi):
                idx, _res = cell(float(z[i]), m.d0, m.zoom_bits)
                values.append(idx)
                centres[i] = _centre(idx, m.d0, m.zoom_bits)
        return pack_fields(values, self.zoom_widths), centres

    def zoom_centres(self, data: bytes) -> FloatArray:
        """The cell centres a zoom packet encodes (``ValueError`` for malformed bytes)."""
        values = iter(unpack_fields(data, self.zoom_widths))
        centres = np.zeros(self.n)
        for m, (lo, hi) in zip(self.td.modes, self.form.blocks, strict=True):
            if m.zoom_bits:
                for i in range(lo, hi):
                    centres[i] = _centre(next(values), m.d0, m.zoom_bits)
        return centres

    def event_packet(self, g: int, t_x: float, zg: FloatArray) -> bytes:
        """``[codeword][sign or phase][cell index mod 2^t]`` of block g's crossing at t_x."""
        m = self.active[g]
        bits = self.codewords[g]
        if m.kind == "real":
            bits += "1" if float(zg[0]) >= 0.0 else "0"
        else:
            bits += format(tm.phase_encode(zg, m.phase_bits), f"0{m.phase_bits}b")
        if m.timing_bits:
            code = tm.encode_cell(t_x, t0=self.t0, width=m.width, timing_bits=m.timing_bits)
            bits += format(code, f"0{m.timing_bits}b")
        return _bits_to_bytes(bits)

    def parse_event(self, data: bytes) -> tuple[int, int, int]:
        """(block g, sign (±1) or phase code, cell code) of an event packet."""
        bits = "".join(format(b, "08b") for b in data)
        hits = [i for i, word in enumerate(self.codewords) if bits.startswith(word)]
        if not hits:
            raise ValueError("no block's codeword starts the packet")
        g = hits[0]  # a prefix code: one at most
        word = self.codewords[g]
        m = self.active[g]
        pos = len(word)
        if m.kind == "real":
            field_ = 1 if bits[pos] == "1" else -1
            pos += 1
        else:
            field_ = int(bits[pos : pos + m.phase_bits], 2)
            pos += m.phase_bits
        code = int(bits[pos : pos + m.timing_bits], 2) if m.timing_bits else 0
        pos += m.timing_bits
        if len(data) != (pos + 7) // 8 or "1" in bits[pos:]:
            size = (pos + 7) // 8
            raise ValueError(f"a {pos}-bit packet of block {m.block} is {size} bytes, zero padded")
        return g, field_, code

    def payload_bits(self, alloc: Sequence[int]) -> int:
        """``alloc`` = (block,) for an event packet, () for the zoom packet."""
        if not alloc:
            return self.td.zoom_bits
        return int(self.active[alloc[0]].payload_bits)

    # ------------------------------------------------------------------ 1. bounds
    def initial(self, de0: float) -> _Bound:
        return _Bound(False, float(de0), self.t0)

    def box(self, Phi: FloatArray, delta: Any, tau: float) -> float:
        return self._N(float(inf_norms(Phi[None])[0]), delta, tau)

    def _N(self, Phi_inf: float, delta: _Bound, tau: float) -> float:
        if delta.zoomed:
            return delta.scale * math.sqrt(self.Vd(delta.t_ref + tau))
        grow = self.nu * tm.expm1_over(self.normA, tau) if self.nu else 0.0
        return Phi_inf * delta.scale + grow

    def numerator(self, box: Any) -> float:
        if isinstance(box, _Bound):
            return self._N(1.0, box, 0.0)
        return float(box)

    # 2. detector (the threshold path's own: ratios, ratio_sup)
    def point_values(
        self, Phi: FloatArray, Phi_inf: float, delta: Any, tau: float, best: BestSpec | None
    ) -> tuple[float, float, Any]:
        return self._N(Phi_inf, delta, tau), 0.0, None

    def step_sup(
        self, a: Any, b: Any, delta: Any, tau_b: float, h: float, best: BestSpec | None
    ) -> tuple[float, float]:
        raise NotImplementedError("the timing scheme's detector is scan_thresholds (item 9)")

    def rows_numerator(
        self, Phis: FloatArray, deltas: Sequence[Any], counts: Sequence[int], taus: FloatArray
    ) -> FloatArray:
        norms = (inf_norms(Phis) if len(Phis) else np.zeros(0)).tolist()
        tau_list = taus.tolist()
        N = self._N
        out: list[float] = []
        i = 0
        for d, c in zip(deltas, counts, strict=True):
            out += [N(norms[r], d, tau_list[r]) for r in range(i, i + c)]
            i += c
        return np.array(out, dtype=float).reshape(len(taus))

    # 3.-6. the paper's trigger, bits, quantizer and wire: not this scheme's (item 9)
    def channel_condition(self, cond: PostCondition, pbar: int) -> Condition:
        raise NotImplementedError("the timing scheme triggers on its thresholds (item 9)")

    def post_growth(self, growth_T_M: float) -> float:
        raise NotImplementedError("the timing scheme triggers on its thresholds (item 9)")

    def check_policy(self, bits: Any) -> None:
        if bits not in (None, "minimum"):
            raise InvalidExperiment(
                f"`simulation.bits` = {bits!r}: the timing scheme's bits per packet are "
                'design constants (docs/theory/timing-scheme.md §5); use "minimum"',
                parameter="simulation.bits",
            )

    def allocate(self, box: Any, req: BitRequest) -> Allocation:
        raise NotImplementedError("the timing scheme's bits are design constants (item 9)")

    def encode(self, error: FloatArray, box: Any, alloc: Sequence[int]) -> Encoded:
        raise NotImplementedError("the timing scheme's packets: event_packet (item 9)")

    def decode(
        self, indices: Sequence[int], center: FloatArray, box: Any, alloc: Sequence[int]
    ) -> FloatArray:
        raise NotImplementedError("the timing scheme's decoder: TimingDecoder (item 9)")

    def post(self, box: Any, alloc: Sequence[int]) -> Any:
        raise NotImplementedError("the timing scheme's decoder: TimingDecoder (item 9)")

    def pack(self, alloc: Sequence[int], indices: Sequence[int]) -> bytes:
        raise NotImplementedError("the timing scheme's packets: event_packet (item 9)")

    def unpack(self, data: bytes) -> tuple[tuple[int, ...], tuple[int, ...]]:
        raise NotImplementedError("the timing scheme's packets: parse_event (item 9)")

    # 7. monitors
    inf_bound_text = (
        "sqrt(n) N(t) >= ||x_e(t)||_2 after the zoom packet, N = c eps_bar sqrt(V_d(t)) "
        "(eps <= eps_bar, timing-scheme.md §1); d_e(t) of (26a) before it"
    )

    def inf_bound_rows(
        self,
        N: FloatArray,
        Phis: FloatArray,
        deltas: Sequence[Any],
        counts: Sequence[int],
        taus: FloatArray,
    ) -> FloatArray:
        """‖x_e‖∞ ≤ ‖x_e‖₂ ≤ √n N(t) after the zoom packet; before it N is d_e of (26a),
        a bound on ‖x_e‖∞ itself."""
        zoomed = np.repeat([bool(d.zoomed) for d in deltas], counts)
        return np.where(zoomed, math.sqrt(self.n) * N, N)

    # 8. baseline: a time-triggered loop has no event times to carry information
    def periodic_alloc(self, h: float, beta: float, pbar: int) -> tuple[int, ...] | None:
        raise NotImplementedError("the timing scheme has no time-triggered baseline")

    def initial_alloc(self, de0: float, target: float, budget: int) -> tuple[int, ...] | None:
        raise NotImplementedError("the timing scheme has no time-triggered baseline")


def _centre(idx: int, d0: float, p: int) -> float:
    """The centre of cell idx of [−d0, d0] cut into 2^p cells."""
    return d0 * (2 * idx + 1 - (1 << p)) / (1 << p)


def _bits_to_bytes(bits: str) -> bytes:
    pad = (-len(bits)) % 8
    return int(bits + "0" * pad, 2).to_bytes((len(bits) + pad) // 8, "big") if bits else b""


class TimingDecoder(ThresholdDecoder):
    """The controller (§2): from the packets' bytes and their reception times only."""

    def __init__(self, scheme: TimingScheme) -> None:
        self.scheme = scheme
        self._eAbar = factorization(scheme.Abar).expm
        self.r = scheme.t0
        self.xhat_r = scheme.xhat0.copy()
        #: the reception times since (and including) the zoom packet's
        self.receptions: list[float] = []
        #: per threshold, the reception time of its previous packet
        self.t_prev = [scheme.t0] * scheme.G
        self.received: list[bytes] = []
        self.last_jump = np.zeros(scheme.n)
        #: the last packet's threshold (None: the zoom packet) and its window (a, lo, hi)
        self.last_threshold: int | None = None
        self.last_window: tuple[float, float, float] | None = None

    def xhat(self, t: float) -> FloatArray:
        out: FloatArray = self._eAbar(t - self.r) @ self.xhat_r
        return out

    def receive(self, data: bytes, t_c: float) -> FloatArray:
        """The packet ``data`` received at t_c, read on the reception clock
        (:meth:`TimingScheme.reading`: with a clock tick, the decoder knows only the tick
        it was taken in at; the loop takes it in at that reading); x̂ just after."""
        s = self.scheme
        form = s.form
        t_c = s.reading(t_c)
        before = self.xhat(t_c)
        zhat = np.zeros(s.n)
        if not self.receptions:  # the zoom packet, sent at t0
            centres = s.zoom_centres(bytes(data))
            d0 = t_c - s.t0
            for lo, hi in form.blocks:
                zhat[lo:hi] = expm(form.J[lo:hi, lo:hi] * d0) @ centres[lo:hi]
            self.last_threshold, self.last_window = None, None
        else:
            g, field_, code = s.parse_event(bytes(data))
            m = s.active[g]
            a = tm.window_start(t_c, self.receptions, self.t_prev[g], s.gamma, s.G)
            if m.timing_bits:
                lo_t, hi_t = tm.decode_cell(
                    code, a=a, t_c=t_c, t0=s.t0, width=m.width, timing_bits=m.timing_bits
                )
            else:
                lo_t, hi_t = a, t_c
            d_lo, d_hi = max(t_c - hi_t, 0.0), max(t_c - lo_t, 0.0)
            m_lo, m_hi = tm.magnitude_range(
                m.lam, t_c=t_c, d_lo=d_lo, d_hi=d_hi, j=m.j, Vd0=s.Vd0, V0=s.V0, beta=s.beta,
                t0=s.t0,
            )  # fmt: skip
            mag = 0.5 * (m_lo + m_hi)
            lo, hi = s.slices[g]
            if m.kind == "real":
                zhat[lo] = field_ * mag
            else:
                Jg = form.J[lo:hi, lo:hi]
                rot = expm((Jg - m.lam * np.eye(2)) * (0.5 * (d_lo + d_hi)))
                zhat[lo:hi] = mag * (rot @ tm.phase_decode(field_, m.phase_bits))
            self.t_prev[g] = t_c
            self.last_threshold, self.last_window = g, (a, lo_t, hi_t)
        jump: FloatArray = s.T @ zhat
        self.last_jump = jump
        self.xhat_r = before + jump
        self.r = t_c
        self.receptions.append(t_c)
        self.received.append(bytes(data))
        return self.xhat_r.copy()


class TimingSensor(ThresholdSensor):
    """The sensor (§2): it reads the true error, forms the packets, and replicates the
    decoder from the acknowledgements (it learns every reception time)."""

    def __init__(self, scheme: TimingScheme) -> None:
        self.scheme = scheme
        self.replica = TimingDecoder(scheme)
        self._armed = np.zeros(scheme.G)

    def start(self, t0: float, error: FloatArray) -> bytes:
        packet, _centres = self.scheme.zoom_packet(self.scheme.Tinv @ error)
        return packet

    def armed(self) -> FloatArray:
        return self._armed.copy()

    def crossed(self, g: int, t_x: float, error: FloatArray) -> bytes:
        lo, hi = self.scheme.slices[g]
        self._armed[g] = 0.0
        return self.scheme.event_packet(g, t_x, (self.scheme.Tinv @ error)[lo:hi])

    def acknowledged(self, packet: bytes, t_c: float) -> None:
        self.replica.receive(packet, t_c)
        g = self.replica.last_threshold
        if g is None:
            self._armed[:] = 1.0  # every active block starts armed (the zoom capture, §6)
        else:
            self._armed[g] = 1.0

    def xhat(self, t: float) -> FloatArray:
        return self.replica.xhat(t)


# ============================================================================ design
#: the checks whose failure stops the design even when it is not strict: without a zoom
#: allocation (``timing_envelope``) there are no thresholds and no block code to build
_GATES = frozenset({"timing_envelope"})


def timing_scheme_design(design: Design, *, strict: bool = True) -> Design:
    """The paper's design with the timing scheme for the channel's delay bound γ
    (:func:`~._timing_math.timing_design`): its checks (§8) join the paper's (the paper's
    ``instantaneous`` check is dropped: the zoom flight is checked against γ instead), a
    failed binding check raises naming its parameter, and the design's trigger becomes
    ``"threshold"``."""
    ch = design.channel
    if not isinstance(ch, UnknownDelay):
        raise InvalidExperiment(
            '`quantizer.kind = "timing"` needs a channel of unknown bounded delay: '
            '`[channel] delay = "uniform"` or `"worst"` with `delay_bound` = gamma (s)',
            parameter="channel.delay",
        )
    td = tm.timing_design(design, tm.clocked_delay_bound(float(ch.bound), ch.tick))
    checks: list[Check] = []
    for tc in td.checks:
        chk = tc
        checks.append(chk)
        if chk.binding and not chk.ok and (strict or tc.name in _GATES):
            raise _failure(design, ch, chk)
    paper = tuple(c for c in design.checks if c.name != "instantaneous")
    return dataclasses.replace(
        design,
        coding=TimingScheme(design, td),
        checks=(*paper, *checks),
        trigger="threshold",
    )


def _failure(design: Design, ch: UnknownDelay, chk: Check) -> InfeasibleDesign:
    """The error of a failed binding check: its own (naming its parameter), or, when the
    design holds with exact reception times and fails only once the reception clock's
    tick is added to γ, one naming ``channel.clock_tick`` with the tick it admits."""
    if ch.tick is None:
        return chk.failure(_parameter(chk.name))
    gamma = float(ch.bound)
    exact = tm.timing_design(design, gamma)
    if not exact.ok:
        first = next(c for c in exact.checks if c.binding and not c.ok)
        return first.failure(_parameter(first.name))
    room = tm.admissible_gamma(design)["admissible"] - gamma
    return InfeasibleDesign(
        f"`channel.clock_tick` = {ch.tick!r} s is too coarse for this design: both ends read "
        "a reception time as the clock's next tick, up to one tick after the arrival, so the "
        f"design must hold for delay_bound + clock_tick = {gamma!r} + {ch.tick!r} = "
        f"{tm.clocked_delay_bound(gamma, ch.tick):.6g} s (timing-scheme.md §0 item 1), and "
        f"there {chk.detail}; with exact reception times (delay_bound = {gamma!r} s) it "
        f"holds: use a tick below {room:.3g} s (the admissible delay bound "
        f"{gamma + room:.6g} s minus delay_bound), or a smaller delay_bound",
        parameter="channel.clock_tick",
        rule=chk.rule,
    )


def _parameter(check: str) -> str:
    for prefix, param in _PARAMETERS.items():
        if check == prefix or check.startswith(prefix + "_"):
            return param
    return "channel.delay_bound"
