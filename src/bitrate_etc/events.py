"""Certified event detection: find the first crossing of a trigger, never a later one.

A trigger is a tuple of affine conditions α b + γ ε + κ ≥ 0 (see
:mod:`bitrate_etc.triggers`). Multiplying by V_d > 0 gives the same sign to

    g(t) = α V(t) + κ V_d(t) + (γ / c) d_e(t) √V_d(t),

whose first two terms are smooth and whose last carries the (non-smooth) ‖e^{Aτ}‖∞.

**The certificate.** A step [t_a, t_b] is accepted only when an upper bound of g over
the whole step is negative (with a margin of 1e-13 of the terms' size, far above
rounding):

* smooth part s = αV + κV_d: convex Taylor bounds from both ends, with the exact
  s(t_a), s'(t_a), s(t_b), s'(t_b) and a bound L ≥ sup |s''| built from V'', V''' at both
  ends and sup |V''''| ≤ ‖H4‖ e^{2 max(μ,0) h} ‖z(t_a)‖² (μ the log-norm of M), or the
  same in the norm of M's real eigenvector basis where that is smaller
  (:class:`~bitrate_etc.flow.ModalWeight`: a large gain puts μ far above M's eigenvalues);
* d_e part: D ≥ sup d_e on the step, with sup ‖e^{A(t−t_k)}‖∞ bounded by the smaller of
  √(‖Φ_a‖∞ ‖Φ_b‖∞) e^{‖A‖∞ h/2} and, exact flow with the hypercube, an interpolation
  bound: each entry of Φ is within h²/8 sup |Φ''| of its chord, the row sums of |chord|
  are convex, and Φ'' = A²Φ, so with q = ‖A²‖∞ h²/8 < 1/2,
  sup ‖Φ‖∞ ≤ max(‖Φ_a‖, ‖Φ_b‖) + q (‖Φ_a‖ + ‖Φ_b‖)/(1 − q); the ν-term is taken at t_b
  (it increases). Where ‖Φ‖∞ falls over the step the same argument gives an affine bound
  that falls, chord + q (‖Φ_a‖ + ‖Φ_b‖)/(1 − q) (:meth:`~bitrate_etc.flow.LinearFlow.phi_falling`),
  whose product with √V_d is convex: at t_b it does not carry ‖Φ_a‖ over, which near a
  crossing had limited the refinement's steps to a fraction of the gap (a linear approach);
* √V_d: ≤ √V_d(t_a) (the step-by-step walk), or, exact flow with the hypercube, below its
  chord (V_d = V0 + C e^{−βτ} makes √V_d convex: (√V_d)'' ∝ (V_d − V0)(V_d + V0) ≥ 0),
  so that (γ/c) D √V_d is below an affine function, which the smooth part's convex
  Taylor bound takes in unchanged (an affine term does not change L).

* where a step is refused with these, two tighter bounds are tried before it is refused
  (each costs more, and is needed only there): sup |V''''| block by block in M's real
  block-diagonal form (:class:`~bitrate_etc.flow.BlockBound`: a state in slow modes of a
  fast M), and d_e √V_d below the quadratic D(t) c(t), D the affine bound chord + R of
  ‖Φ‖∞ (rising or falling) plus the chord of the convex ν-term, c the chord of √V_d
  (:meth:`~bitrate_etc.flow.LinearFlow.de_product`: where the box grows while V falls,
  the sup-based bound has no slope at t_b and over-reaches by about |s'| h / 2).

The tightened bounds are second order in h (the others are first order), which the
Newton steps below need to approach a crossing quadratically.

**The exact flow with the hypercube** (:class:`~bitrate_etc.flow.LinearFlow` with a scheme
of the ``batched`` capability, whose N is d_e of (26a), or with any scheme where no
condition has a term in N, the finite trigger's (19), through
:meth:`~bitrate_etc.flow.LinearFlow.smooth_view`; an optimisation of the
step-by-step walk below, with the same certificate on arrays): the forward walk certifies
up to 32 dyadic steps h_j = h_top / 2^j per numpy batch (the powers e^{M k h_j} are cached
with the ladder; a walk's first batch, and every batch after a certified one, goes on with
32 steps twice as long, so that a quiet stretch is crossed in steps that grow fourfold per
batch, up to 2^8 times the ladder's natural scale, :data:`~bitrate_etc.flow.HEADROOM`).
When a step fires (g(t_b) ≥ 0 for some condition), the crossing is approached from the
last certified point p by certified steps of any length σ (e^{Mσ} from its Taylor
polynomial, truncated below rounding): σ is the root of a quadratic model g + g' σ + K σ²
= −4·margin of each condition at p (g' exact; K an estimate of the curvature and of the
certificate's overhead), so the gap shrinks about quadratically; within 4 margins of the
crossing σ is half the model's way to g = 0 (the margin of V's rounding can be thousands
of tolerances wide); after a step that fires or is refused the next is at most half as
long (and a fired one inflates K fourfold). The event is placed at p once a step of length
``rtol`` max(1, |t|) from p fires, or cannot be certified (``rtol`` = :data:`RTOL` =
1e-12): about four and a half evaluations per event. If the model does not converge in 40
steps, the dyadic walk takes over from p.

**The other schemes and the numerical flow** walk one dyadic step at a time: a step that
is not certified is halved (the event is placed at t_a once it is below ``rtol``
max(1, |t|), ``rtol`` = :data:`RTOL` = 1e-12); a step that fires hands the crossing to
:func:`_approach`, certified steps of any length from the last certified point p that aim
at g = −4·margin on the secant of each fired condition between p and the nearest time it
fired (regula falsi, with the Illinois rule after two certified steps in a row), within
4 margins at half the way to g = 0; a refused step caps the next at half its length; the
event is placed at p once a step of the tolerance fires, one of 1/64 of it cannot be
certified, or one is refused from within 4 margins of the crossing. The scheme's bound
of N over a step is first order in h, so near the crossing the gap halves about every two
evaluations (the modal scheme: 16 per event on the modal runs of a wide campaign, against
51 for the dyadic walk's halving).

Both place the event at a point where g is still negative (notes for implementers,
item 3); every earlier step was certified, so no crossing is skipped and none is late.

**How early.** An event lies in [t* − rtol·m − w, t*], m = max(1, |t*|), where w is the
certificate's resolution: near t* the bound of g over any step exceeds −1e-13 of g's
terms, so nothing closer is certified, and the event may sit a few such margins below 0,
w ≈ 4·1e-13·cond·m with cond = (size of g's terms) / (|g'(t*)| m). On transversal
crossings cond is of order 1 and w is below rtol; near a tangency (g' → 0) w grows, and no
certified detector with a margin relative to g's terms can do better
(``tests/unit/test_events.py`` measures both against 60-digit references).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from . import jit
from ._jit_layout import (
    CO_ABS_KAPPA,
    CO_ALPHA,
    CO_CG,
    CO_KAPPA,
    CO_KAPPA_B,
    CO_KAPPA_B2,
    COEF_ROWS,
    F_EXP_HALF,
    F_H2_8,
    F_HALF,
    F_K4,
    F_Q_RATIO,
)
from ._linalg import FloatArray, gamma_k, inf_norm_row, row_max
from .coding.base import BestSpec, CodingScheme, ThresholdCoding
from .conditions import Condition, Reason
from .flow import BATCH, HEADROOM, LEVELS, Batch, LinearFlow, Point, taylor_sup

if TYPE_CHECKING:
    from .design import Design

__all__ = ["Flow", "Found", "ThresholdCurvature", "ThresholdFound", "scan", "scan_thresholds"]


class Flow(Protocol):
    """What the detector needs of a flow (exact: LinearFlow; numerical: NumericalFlow)."""

    design: Design
    n: int
    normA_inf: float
    exact: bool
    #: the batched detector applies (:attr:`~bitrate_etc.coding.base.CodingScheme.batched`)
    batched: bool
    scheme: CodingScheme
    best: BestSpec | None
    #: the coarsest level of the ladder a walk may use
    j_min: int

    def h(self, j: int) -> float: ...

    def ladder(
        self, t: float, z: FloatArray, Phi: FloatArray, j: int
    ) -> tuple[FloatArray, FloatArray]: ...

    def propagate(
        self, t: float, z: FloatArray, Phi: FloatArray, tau: float
    ) -> tuple[FloatArray, FloatArray]: ...

    def eA(self, tau: float) -> FloatArray: ...

    def point(
        self, t: float, z: FloatArray, Phi: FloatArray, delta: float, t_ref: float
    ) -> Point: ...

    def smooth_sup(self, alpha: float, kappa: float, a: Point, b: Point, h: float) -> float: ...


#: the level a walk starts at: 2^-5 of the ladder's natural scale (flow.HEADROOM levels
#: below its top)
_J0 = 5 + HEADROOM
#: Event time tolerance relative to max(1, |t|), for every path (100 x inside the 1e-10 asked).
RTOL = 1e-12
_SAFETY = 1e-13  # relative margin on the certificate, far above rounding


def _margin(scale: float, alpha: float, Vr: float) -> float:
    """The certificate's margin: :data:`_SAFETY` of the terms' size, or twice the rounding
    bound of α V (``Vr``: :func:`~bitrate_etc._linalg.quadratic_form_rounding`, at either
    end of the step) where that is larger (a state along P's small eigenvectors with large
    entries: xᵀPx cancels). Either covers the rounding of V and of the other terms, so
    the exact V of the certified states is below V_d, not only the computed one."""
    return max(_SAFETY * scale, 2.0 * abs(alpha) * Vr)


@dataclass
class Found:
    """An event: the last certified point before the crossing and the reason."""

    point: Point
    reason: Reason
    steps: int


def _values(conds: tuple[Condition, ...], p: Point, c: float) -> list[float]:
    root = math.sqrt(p.Vd)
    out = [k.alpha * p.V + k.kappa * p.Vd + (k.gamma / c) * p.de * root for k in conds]
    for i, k in enumerate(conds):
        if k.gamma_best:  # the modal scheme's channel conditions only
            out[i] += (k.gamma_best / c) * p.de_best * root
    return out


def scan(
    flow: Flow,
    conds: tuple[Condition, ...],
    start: Point,
    delta: float,
    t_ref: float,
    t_end: float,
    *,
    rtol: float | None = None,
) -> tuple[Found | None, Point, int]:
    """Walk from ``start`` to ``t_end``; return (event or None, last point, steps): the
    batched walk on the exact flow of the hypercube, and of any scheme where the
    conditions have no term in its N (:meth:`~bitrate_etc.flow.LinearFlow.smooth_view`);
    else the walk one step at a time.

    ``rtol``: the events' time tolerance relative to max(1, |t|); default :data:`RTOL`."""
    rt = RTOL if rtol is None else rtol
    if flow.batched:  # the exact flow of a scheme with the batched capability
        return _scan_batched(flow, conds, start, delta, t_ref, t_end, rtol=rt)  # type: ignore[arg-type]
    if isinstance(flow, LinearFlow) and all(not k.gamma and not k.gamma_best for k in conds):
        # no term in N (the finite trigger): the batched walk serves any scheme; the
        # points it returns are formed again with the scheme's box
        found, last, steps = _scan_batched(
            flow.smooth_view(), conds, start, 0.0, t_ref, t_end, rtol=rt
        )
        last = flow.point(last.t, last.z, last.Phi, delta, t_ref)
        if found is not None:
            p = found.point
            p = last if p.t == last.t else flow.point(p.t, p.z, p.Phi, delta, t_ref)
            found = Found(point=p, reason=found.reason, steps=found.steps)
        return found, last, steps
    return _scan_single(flow, conds, start, delta, t_ref, t_end, rtol=rt)


def _reason(conds: tuple[Condition, ...], hits: list[int]) -> Reason:
    reasons = [conds[i].reason for i in hits]
    return "performance" if "performance" in reasons else "channel"


def _scan_batched(
    flow: LinearFlow,
    conds: tuple[Condition, ...],
    start: Point,
    delta: float,
    t_ref: float,
    t_end: float,
    *,
    rtol: float = 1e-12,
) -> tuple[Found | None, Point, int]:
    """:func:`scan` for the exact flow with the hypercube.

    The forward walk applies the certificate to up to BATCH dyadic steps at once (numpy);
    a fired step is refined by :func:`_refine` (certified Newton steps)."""
    c = flow.design.c
    coef = _Coef.of(flow, conds)
    a = start
    j = _J0
    grow_ok = True
    steps = 0
    while True:
        remaining = t_end - a.t
        if remaining <= 0.0:
            return None, a, steps
        h = flow.h(j)
        count = min(BATCH, int(remaining // h))
        while count > 0 and a.t + count * h > t_end:
            count -= 1
        if count == 0:  # the last, partial step to t_end
            zb, Phib = flow.propagate(a.t, a.z, a.Phi, remaining)
            b = flow.point(t_end, zb, Phib, delta, t_ref)
            steps += 1
            vb = _values(conds, b, c)
            if max(vb) < 0.0 and _certify(flow, conds, a, b, remaining, delta, c) < 0:
                return None, b, steps
            if max(vb) >= 0.0:
                found, a, k = _refine(flow, conds, coef, a, b, vb, delta, t_ref, rtol)
                steps += k
                if found is not None:
                    return found, a, steps
            elif remaining <= rtol * max(1.0, abs(a.t)) or j + 1 >= LEVELS:
                worst = _certify(flow, conds, a, b, remaining, delta, c)
                reason = conds[worst].reason
                return Found(point=a, reason=reason, steps=steps), a, steps
            j = max(j + 1, flow.level_below(t_end - a.t))
            grow_ok = False
            continue
        tail = 0
        if grow_ok and j > flow.j_min and count == BATCH:
            # a batch after a certified one (or a walk's first) goes on with BATCH steps
            # twice as long: the loop right after an event needs short steps, and a quiet
            # stretch is crossed in steps that grow fourfold per batch
            t_mid = a.t + count * h
            tail = min(BATCH, int((t_end - t_mid) // (2.0 * h)))
            while tail > 0 and t_mid + tail * 2.0 * h > t_end:
                tail -= 1
        B = flow.batch(a, j, count, delta, t_ref, tail)
        steps += count + tail
        ok, gmax, bad = _certify_batch(flow, coef, B, B.h, delta)
        if ok.all():
            a = B.point(count + tail)
            if tail:
                j -= 1
                count = tail
            if grow_ok and j > flow.j_min and count == BATCH:
                j -= 1
            grow_ok = True
            continue
        f = int(np.argmin(ok))  # the first step [t_f, t_f+1] not certified
        if f >= count:  # in the tail
            j -= 1
            h = 2.0 * h
        if f > 0:
            a = B.point(f)
        if gmax[f + 1] >= 0.0:  # the crossing is in (t_f, t_f + h]
            b = B.point(f + 1)
            found, a, k = _refine(flow, conds, coef, a, b, _values(conds, b, c), delta, t_ref, rtol)
            steps += k
            if found is not None:
                return found, a, steps
            j = max(j + 1, flow.level_below(b.t - a.t))
        else:
            if h <= rtol * max(1.0, abs(a.t)) or j + 1 >= LEVELS:
                reason = conds[int(np.argmax(bad[:, f]))].reason
                return Found(point=a, reason=reason, steps=steps), a, steps
            j += 1
        j = min(j, LEVELS - 1)
        grow_ok = False


class _Coef:
    """The conditions' coefficients as columns, for the vectorized certificate."""

    def __init__(self, conds: tuple[Condition, ...], c: float, beta: float) -> None:
        #: a row per coefficient, a column per condition (the compiled kernels' layout,
        #: :mod:`bitrate_etc._jit_layout` CO_*); the columns below are views of it
        self.rows = np.empty((COEF_ROWS, len(conds)))
        for i, k in enumerate(conds):
            col = self.rows[:, i]
            col[CO_ALPHA], col[CO_KAPPA], col[CO_CG] = k.alpha, k.kappa, k.gamma / c
            col[CO_ABS_KAPPA] = abs(k.kappa)
            col[CO_KAPPA_B] = k.kappa * beta  # κ β
            col[CO_KAPPA_B2] = abs(k.kappa) * beta * beta  # |κ| β²
        self.alpha = self.rows[CO_ALPHA][:, None]
        self.kappa = self.rows[CO_KAPPA][:, None]
        self.cg = self.rows[CO_CG][:, None]
        self.abs_kappa = self.rows[CO_ABS_KAPPA][:, None]
        self.kappa_b = self.rows[CO_KAPPA_B][:, None]
        self.kappa_b2 = self.rows[CO_KAPPA_B2][:, None]
        self.rows.setflags(write=False)

    @classmethod
    def of(cls, flow: LinearFlow, conds: tuple[Condition, ...]) -> _Coef:
        """The coefficients of ``conds`` in ``flow``'s loop (c and β are its design's),
        kept by the flow for the next walk of the same tuple (``flow.coef_memo``)."""
        memo = flow.coef_memo
        if memo is not None and memo[0] is conds:
            coef: _Coef = memo[1]
            return coef
        coef = cls(conds, flow.design.c, flow.design.beta)
        flow.coef_memo = (conds, coef)
        return coef


def _certify_batch(
    flow: LinearFlow, co: _Coef, B: Batch, h: float | FloatArray, delta: float
) -> tuple[NDArray[np.bool_], FloatArray, NDArray[np.bool_]]:
    """:func:`_certify` on every step of a batch, all conditions at once.

    Returns (certified per step, max g per point, refused per condition and step).
    The factors that depend on the steps' lengths only come from ``B.hc``. A box beyond
    binary64 (d_e = inf) makes some terms inf · 0 = NaN: every comparison below refuses a
    NaN, so those steps are not certified and no warning is raised for them."""
    ok, gmax, bad = _certify_batch_terms(flow, co, B, h, delta)
    if flow.blocks is None or B.hc.blk_growth is None or ok.all():
        return ok, gmax, bad
    f = int(np.argmin(ok))
    if gmax[f + 1] >= 0.0:  # the first step that is not certified fires: found
        return ok, gmax, bad
    # refused without firing: once more with the block-by-block bound of V''''
    return _certify_batch_terms(flow, co, B, h, delta, blocks=True)


def _certify_batch_terms(
    flow: LinearFlow,
    co: _Coef,
    B: Batch,
    h: float | FloatArray,
    delta: float,
    blocks: bool = False,
) -> tuple[NDArray[np.bool_], FloatArray, NDArray[np.bool_]]:
    """The body of :func:`_certify_batch`: the decisions from :func:`_batch_bounds`."""
    gmax, ub = _batch_bounds(flow, co, B, h, delta, blocks)
    bad: NDArray[np.bool_] = ~(ub < 0.0)  # NaN is refused too
    ok: NDArray[np.bool_] = (gmax[1:] < 0.0) & ~_rows_any(bad)
    return ok, gmax, bad


def _batch_bounds(
    flow: LinearFlow,
    co: _Coef,
    B: Batch,
    h: float | FloatArray,
    delta: float,
    blocks: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """(max g per point, each condition's upper bound over each step plus its margin:
    certified where negative), compiled where :mod:`bitrate_etc.jit` applies and the
    block bound is not asked for (the same arithmetic, element by element)."""
    d = flow.design
    V0 = d.V0
    fd = jit.data(flow)
    if not blocks and fd is not None:
        return jit.batch_bounds(fd, co.rows, B, delta, V0, _SAFETY)
    with np.errstate(invalid="ignore", over="ignore"):  # NaN and inf refuse (_certify_batch)
        return _batch_bounds_numpy(flow, co, B, h, delta, V0, blocks)


def _batch_bounds_numpy(
    flow: LinearFlow,
    co: _Coef,
    B: Batch,
    h: float | FloatArray,
    delta: float,
    V0: float,
    blocks: bool,
) -> tuple[FloatArray, FloatArray]:
    """:func:`_batch_bounds` with numpy (the reference)."""
    hc = B.hc
    fac = hc.per_step  # the steps' factors, a column per step (StepFactors)
    half, h2_8 = fac[F_HALF], fac[F_H2_8]
    root = np.sqrt(B.Vd)
    s = co.alpha * B.V + co.kappa * B.Vd  # (conditions, points)
    gall = s + co.cg * (B.de * root)
    gmax = row_max(gall.T)  # over the conditions
    # D >= sup d_e on each step (phi_sup and the increasing nu-term at its right end)
    Pa, Pb = B.Phi_inf[:-1], B.Phi_inf[1:]
    Dphi = np.sqrt(Pa * Pb) * fac[F_EXP_HALF]
    Ea = Eb = Dphi  # the bound of ‖Φ‖∞ at each end of each step
    if hc.interp:
        R = fac[F_Q_RATIO] * (Pa + Pb)
        # where ‖Φ‖∞ falls, the affine bound of LinearFlow.phi_falling at both ends
        falling = (Pb < Pa) & (Pa + R <= Dphi)
        Dphi = np.minimum(Dphi, np.maximum(Pa, Pb) + R)
        Ea = Eb = Dphi
        if falling.any():
            Ea, Eb = np.where(falling, Pa + R, Dphi), np.where(falling, Pb + R, Dphi)
    Da, Db = Ea * delta, Eb * delta
    if B.grow is not None:
        Da, Db = Da + B.grow[1:], Db + B.grow[1:]
    # the smooth part's convex Taylor bounds (LinearFlow.smooth_sup), with the chord of
    # (gamma/c) D sqrt(V_d) as its affine part
    K4h = fac[F_K4] * B.z2[:-1]
    for i, k4w in enumerate(hc.k4w_rows):  # the smallest bound of sup |V''''| (ModalWeight)
        K4h = np.minimum(K4h, k4w * B.w2[i, :-1])
    bb = flow.blocks
    if blocks and bb is not None and hc.blk_growth is not None:  # block by block
        v2 = bb.v2_rows(B.Z[:-1], B.z2[:-1])
        K4h = np.minimum(K4h, bb.sup4_rows(v2, hc.blk_growth, hc.blk_c) * h2_8)
    d2 = np.abs(B.d2V)
    ad3 = np.abs(B.d3V)
    # the third derivative enters with each step's own h
    supV2 = np.maximum(d2[:-1] + half * ad3[:-1], d2[1:] + half * ad3[1:]) + K4h
    Vd0 = B.Vd - V0
    q = (co.alpha * supV2 + co.kappa_b2 * Vd0[:-1]) * h2_8
    ds = co.alpha * B.dV - co.kappa_b * Vd0
    la = co.cg * Da * root[:-1]
    lb = co.cg * Db * root[1:]
    dl = (lb - la) / h
    sa = s[:, :-1] + la
    sb = s[:, 1:] + lb
    up = np.maximum(
        np.maximum(sa, sa + half * (ds[:, :-1] + dl) + q),
        np.maximum(sb, sb - half * (ds[:, 1:] + dl) + q),
    )
    scale = co.alpha * np.abs(B.V[:-1]) + co.abs_kappa * B.Vd[:-1] + la
    # _margin on arrays: the rounding bound of V at either end of each step
    margin = np.maximum(_SAFETY * scale, 2.0 * np.abs(co.alpha) * np.maximum(B.Vr[:-1], B.Vr[1:]))
    return gmax, up + margin


def _rows_any(X: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """any over the rows (the conditions) of a (rows, points) boolean array."""
    out = X[0].copy()
    for row in X[1:]:
        out |= row
    return out


def _certify(
    flow: LinearFlow,
    conds: tuple[Condition, ...],
    a: Point,
    b: Point,
    h: float,
    delta: float,
    c: float,
) -> int:
    """−1 if every condition's upper bound over [t_a, t_b] is negative, else the index of
    the first that is not. With D ≥ sup d_e on the step (:meth:`LinearFlow.phi_sup` and the
    increasing ν-term at t_b) and √V_d convex (V_d = V0 + C e^{−βτ}: (√V_d)'' ∝
    (V_d − V0)(V_d + V0) ≥ 0), (γ/c) d_e √V_d is below the chord of (γ/c) D √V_d, an affine
    function that the smooth part's convex Taylor bound takes in (:meth:`smooth_sup`).
    Where ‖Φ‖∞ falls over the step, D is an affine bound that falls
    (:meth:`LinearFlow.phi_falling`), whose product with √V_d is convex too."""
    grow = b.de - b.Phi_inf * delta  # the ν-term at t_b (it increases)
    falling = flow.phi_falling(a.Phi_inf, b.Phi_inf, h)
    if falling is None:  # D ≥ sup d_e on the step, at both ends
        Da = Db = flow.phi_sup(a.Phi_inf, b.Phi_inf, h) * delta + grow
    else:  # an affine bound of d_e that falls (LinearFlow.phi_falling)
        Da, Db = falling[0] * delta + grow, falling[1] * delta + grow
    ra, rb = math.sqrt(a.Vd), math.sqrt(b.Vd)
    supV2 = flow.sup_V2(a, b, h)  # the same for every condition
    tightened = flow.blocks is None
    i = 0
    while i < len(conds):
        k = conds[i]
        cg = k.gamma / c
        if _holds(flow, k, a, b, h, cg * Da * ra, cg * Db * rb, supV2):
            i += 1
            continue
        # refused (NaN too): once more with the block-by-block bound of V'''' where it is
        # smaller (the bound falls with sup |V''|, α ≥ 0: the conditions before i hold)
        if not tightened:
            tightened = True
            tighter = flow.sup_V2(a, b, h, blocks=True)
            if tighter < supV2:
                supV2 = tighter
                continue
        return i if _certify_rising(flow, conds[i:], a, b, h, delta, c, supV2) else -1
    return -1


def _holds(
    flow: LinearFlow,
    k: Condition,
    a: Point,
    b: Point,
    h: float,
    la: float,
    lb: float,
    supV2: float,
    slopes: tuple[float, float, float] | None = None,
) -> bool:
    """Condition k's upper bound over the step, with the d_e term ℓ (its values ``la``,
    ``lb`` at both ends and, for a non-affine ℓ, ``slopes``: :meth:`LinearFlow.smooth_sup`),
    is below −margin (NaN is refused)."""
    s_up = flow.smooth_sup(k.alpha, k.kappa, a, b, h, la, lb, supV2, slopes)
    scale = abs(k.alpha * a.V) + abs(k.kappa * a.Vd) + la
    return s_up + _margin(scale, k.alpha, max(a.Vr, b.Vr)) < 0.0


def _certify_rising(
    flow: LinearFlow,
    conds: tuple[Condition, ...],
    a: Point,
    b: Point,
    h: float,
    delta: float,
    c: float,
    supV2: float,
) -> bool:
    """True if some condition is refused with the d_e term bounded by the quadratic of
    :meth:`LinearFlow.de_product` too (the second bound of :func:`_certify`, tried where
    the first refuses: where the box grows while V falls it keeps its slope at t_b)."""
    prod = flow.de_product(a, b, h, delta)
    if prod is None:
        return True
    pa, pb, (dpa, dpb, curv) = prod
    for k in conds:
        cg = k.gamma / c
        if not _holds(flow, k, a, b, h, cg * pa, cg * pb, supV2, (cg * dpa, cg * dpb, cg * curv)):
            return True
    return False


_NEWTON_MAX = 40


def _slopes(
    flow: LinearFlow, conds: tuple[Condition, ...], p: Point, delta: float, t_ref: float, c: float
) -> list[tuple[float, float]]:
    """(g'(t_p), K) per condition: a model g(t_p + u) ≈ g + g' u + K u² to predict steps
    (a predictor only: every step it proposes is certified or refused)."""
    d = flow.design
    beta, V0 = d.beta, d.V0
    r = p.imax if p.imax >= 0 else inf_norm_row(p.Phi)[1]
    # d/dt ‖Φ‖∞ along the largest row: Φ' = AΦ
    dPhi = sum(
        math.copysign(1.0, v) * w
        for v, w in zip(p.Phi[r].tolist(), (flow.A[r] @ p.Phi).tolist(), strict=True)
    )
    dgrow = flow.nu * math.exp(flow.normA * (p.t - t_ref)) if flow.nu else 0.0
    dde = dPhi * delta + dgrow
    root = math.sqrt(p.Vd)
    dVd = -beta * (p.Vd - V0)
    d2Vd = beta * beta * (p.Vd - V0)
    out = []
    for k in conds:
        cg = k.gamma / c
        g1 = k.alpha * p.dV + k.kappa * dVd + cg * (dde * root + p.de * dVd / (2.0 * root))
        L = k.alpha * abs(p.d2V) + abs(k.kappa) * d2Vd
        s2 = abs(k.alpha * p.d2V + k.kappa * d2Vd)
        e2 = cg * root * delta * p.Phi_inf * flow.normA2_inf
        out.append((g1, 0.5 * s2 + 0.25 * L + 0.75 * e2 + 1e-300))
    return out


@dataclass(slots=True)
class _Newton:
    """The state of :func:`_refine`: the last certified point p, a time where some
    condition is known to have fired (and which), the steps taken, the curvature's
    inflation after a step that fired and the cap after a refused one."""

    p: Point
    t_hi: float
    hits: list[int]
    steps: int = 0
    boost: float = 1.0  # inflates the model's curvature after a step that fired
    cap: float = math.inf  # after a refused step: at most half of it from the same point


def _refine(
    flow: LinearFlow,
    conds: tuple[Condition, ...],
    co: _Coef,
    a: Point,
    b: Point,
    vb: list[float],
    delta: float,
    t_ref: float,
    rtol: float,
) -> tuple[Found | None, Point, int]:
    """From a certified ``a`` (g < 0, every earlier step certified) and ``b`` where some
    condition fired: walk to the crossing by certified steps of any length whose sizes
    come from a quadratic model of each g at the current point (Newton-like: the gap to
    the crossing shrinks about quadratically). The event is placed at the last certified
    point p once a step of at most the tolerance from p fires (or cannot be certified).

    The iterations are :func:`_newton_iteration`'s; where :mod:`bitrate_etc.jit` applies,
    its compiled loop takes them while they are on its common path and hands each other
    one to the reference (the same arithmetic either way).

    Returns (event, p, steps), or (None, p, steps) to hand back to the dyadic walk from
    the certified p when the model does not converge."""
    c = flow.design.c
    s = _Newton(p=a, t_hi=b.t, hits=[i for i, v in enumerate(vb) if v >= 0.0])
    fd = jit.data(flow)
    it = 0
    while it < _NEWTON_MAX:
        if fd is not None:
            r = jit.refine(
                fd, co.rows, s.p, s.t_hi, s.hits, s.steps, s.boost, s.cap, it, delta, t_ref,
                rtol, _NEWTON_MAX, _SAFETY,
            )  # fmt: skip
            s.p, s.t_hi, s.hits, s.steps, s.boost, s.cap = (
                r.p, r.t_hi, r.hits, r.steps, r.boost, r.cap
            )  # fmt: skip
            if r.found:
                return Found(point=s.p, reason=_reason(conds, s.hits), steps=s.steps), s.p, s.steps
            it = r.iteration
            if it >= _NEWTON_MAX:
                break
        done = _newton_iteration(flow, conds, s, delta, t_ref, rtol, c)
        if done is not None:
            return done, s.p, s.steps
        it += 1
    return None, s.p, s.steps


def _newton_iteration(
    flow: LinearFlow,
    conds: tuple[Condition, ...],
    s: _Newton,
    delta: float,
    t_ref: float,
    rtol: float,
    c: float,
) -> Found | None:
    """One iteration of :func:`_refine` on its state ``s`` (updated in place): the event
    where it is found, else None."""
    p = s.p
    tol = rtol * max(1.0, abs(p.t))
    hi = s.t_hi - p.t
    if hi <= tol:
        return Found(point=p, reason=_reason(conds, s.hits), steps=s.steps)
    root = math.sqrt(p.Vd)
    sigma = math.inf
    for k, (g1, K) in zip(conds, _slopes(flow, conds, p, delta, t_ref, c), strict=True):
        de_term = (k.gamma / c) * p.de * root
        g = k.alpha * p.V + k.kappa * p.Vd + de_term
        # aim below the certificate's safety margin: g(t_p + u) ≈ −4 margin; within
        # it, at half the way to the predicted crossing (g = 0), so that the gap halves
        # per step rather than closing by the tolerance (a margin of V's rounding can be
        # thousands of tolerance steps wide)
        m4 = _four_margins(k, p, root, c)
        near = g + m4 >= 0.0
        if not near:
            g += m4
        elif g >= 0.0:  # p is at the crossing: try the tolerance
            sigma = 0.0
            break
        K *= s.boost
        den = g1 + math.sqrt(g1 * g1 - 4.0 * K * g)
        root_k = -2.0 * g / den if den > 0.0 else math.inf
        sigma = min(sigma, 0.5 * root_k if near else root_k)
    if not sigma < hi:
        sigma = 0.5 * hi
    sigma = max(min(sigma, s.cap), tol)
    zb, Phib = flow.advance(p.z, p.Phi, flow.step(sigma))
    q = flow.point(p.t + sigma, zb, Phib, delta, t_ref)
    s.steps += 1
    vq = _values(conds, q, c)
    if max(vq) >= 0.0:
        s.t_hi = q.t
        s.hits = [i for i, v in enumerate(vq) if v >= 0.0]
        if sigma <= tol:
            return Found(point=p, reason=_reason(conds, s.hits), steps=s.steps)
        s.boost *= 4.0
        s.cap = 0.5 * sigma
        return None
    worst = _certify(flow, conds, p, q, sigma, delta, c)
    if worst < 0:
        s.p = q
        s.cap = math.inf
        return None
    if sigma <= tol:
        return Found(point=p, reason=conds[worst].reason, steps=s.steps)
    s.cap = 0.5 * sigma
    return None


def _certify_single(
    flow: Flow,
    conds: tuple[Condition, ...],
    a: Point,
    b: Point,
    h: float,
    delta: float,
    t_ref: float,
    c: float,
) -> int:
    """−1 if every condition's upper bound over [t_a, t_b] (h = t_b − t_a) is below −margin,
    else the index of the first that is not: the step-by-step walk's certificate, with
    D ≥ sup N on the step from the scheme's
    :meth:`~bitrate_etc.coding.base.CodingScheme.step_sup` and the smooth part's convex
    Taylor bound (:meth:`~bitrate_etc.flow.LinearFlow.smooth_sup`)."""
    de_sup, best_sup = flow.scheme.step_sup(a, b, delta, b.t - t_ref, h, flow.best)
    root_a = math.sqrt(a.Vd)  # √V_d falls: its value at t_a bounds it on the step
    # the exact flow's bound of sup |V''|, the same for every condition, and its bound of
    # V'''' block by block (BlockBound), asked for only once a condition is refused
    # without it
    exact = flow if isinstance(flow, LinearFlow) else None
    supV2 = exact.sup_V2(a, b, h) if exact is not None else None
    tightened = exact is None or exact.blocks is None
    i = 0
    while i < len(conds):
        k = conds[i]
        if exact is None:
            s_up = flow.smooth_sup(k.alpha, k.kappa, a, b, h)
        else:
            s_up = exact.smooth_sup(k.alpha, k.kappa, a, b, h, supV2=supV2)
        de_term = _d_term(k, de_sup, best_sup, root_a, c)
        scale = abs(k.alpha * a.V) + abs(k.kappa * a.Vd) + de_term
        if s_up + de_term + _margin(scale, k.alpha, max(a.Vr, b.Vr)) < 0.0:
            i += 1
            continue
        # refused (NaN too): once more, block by block
        if not tightened and exact is not None and supV2 is not None:
            tightened = True
            tighter = exact.sup_V2(a, b, h, blocks=True)
            if tighter < supV2:
                supV2 = tighter
                continue
        return i
    return -1


#: the most steps :func:`_approach` takes before it hands back to the dyadic walk
_APPROACH_MAX = 60
#: the shortest step :func:`_approach` tries, relative to the tolerance
_BELOW_TOL = 2.0**-6


def _d_term(k: Condition, de: float, de_best: float, root: float, c: float) -> float:
    """Condition k's term of the numerator N (``de``) and, for the modal scheme's channel
    conditions, of the best allocation's (``de_best``), at √V_d = ``root``."""
    out = (k.gamma / c) * de * root
    if k.gamma_best:
        out += (k.gamma_best / c) * de_best * root
    return out


def _four_margins(k: Condition, p: Point, root: float, c: float) -> float:
    """4 × :func:`_margin` of condition k's terms at p (``root`` = √V_d(t_p)): how close to
    its crossing the certificate can place a step."""
    de_term = _d_term(k, p.de, p.de_best, root, c)
    return 4.0 * _margin(abs(k.alpha * p.V) + abs(k.kappa * p.Vd) + de_term, k.alpha, p.Vr)


def _approach(
    flow: Flow,
    conds: tuple[Condition, ...],
    a: Point,
    b: Point,
    vb: list[float],
    delta: float,
    t_ref: float,
    rtol: float,
) -> tuple[Found | None, Point, float, int]:
    """From a certified ``a`` (every earlier step certified) and ``b`` where some condition
    fired: walk to the crossing by certified steps of any length, for the step-by-step
    walk (:func:`_scan_single`), the way :func:`_refine` does for the batched one.

    The step from the last certified point p aims at g = −4·margin on the secant of each
    fired condition between p and the nearest time t_hi where it fired (regula falsi with
    the Illinois rule: after two certified steps in a row the values at t_hi are halved, so
    that the gap also closes from above); within 4 margins of the crossing at half the
    secant's way to g = 0. A step that fires becomes t_hi; one that is refused caps the
    next at half its length. The event is placed at p once a step of at most
    ``rtol`` max(1, |t_p|) fires, t_hi is that close, a step of 1/64 of it cannot be
    certified, or a step is refused from within 4 margins of the crossing (the
    certificate's resolution).

    A predictor only: every step it proposes is evaluated and certified, so no crossing is
    skipped and none is late. Returns (event, p, t_hi, steps), or (None, p, t_hi, steps)
    to hand back to the dyadic walk from the certified p after :data:`_APPROACH_MAX`
    steps."""
    c = flow.design.c
    p, gp, t_hi = a, _values(conds, a, c), b.t
    g_hi = list(vb)
    hits = [i for i, v in enumerate(vb) if v >= 0.0]
    steps, cap, run = 0, math.inf, 0
    while steps < _APPROACH_MAX:
        tol = rtol * max(1.0, abs(p.t))
        hi = t_hi - p.t
        if hi <= tol:
            return Found(point=p, reason=_reason(conds, hits), steps=steps), p, t_hi, steps
        root = math.sqrt(p.Vd)
        sigma = math.inf
        for i in hits:
            m4 = _four_margins(conds[i], p, root, c)
            rise = g_hi[i] - gp[i]
            if not rise > 0.0:
                continue
            # the secant's way to g = −4 margins; within them, half its way to g = 0
            near = gp[i] + m4 >= 0.0
            u = 0.5 * hi * (-gp[i]) / rise if near else hi * (-m4 - gp[i]) / rise
            sigma = min(sigma, u)
        if not sigma < hi:
            sigma = 0.5 * hi
        # at least the tolerance, unless refused steps capped it below (see below)
        sigma = max(min(sigma, cap), min(tol, cap))
        if isinstance(flow, LinearFlow):  # e^{Mσ} from its Taylor polynomial where short
            zq, Phiq = flow.advance(p.z, p.Phi, flow.step(sigma))
        else:
            zq, Phiq = flow.propagate(p.t, p.z, p.Phi, sigma)
        q = flow.point(p.t + sigma, zq, Phiq, delta, t_ref)
        steps += 1
        vq = _values(conds, q, c)
        if max(vq) >= 0.0:
            t_hi, g_hi, run = q.t, vq, 0
            hits = [i for i, v in enumerate(vq) if v >= 0.0]
            if sigma <= tol:
                return Found(point=p, reason=_reason(conds, hits), steps=steps), p, t_hi, steps
            cap = 0.5 * sigma
            continue
        worst = _certify_single(flow, conds, p, q, sigma, delta, t_ref, c)
        if worst >= 0:
            # p within 4 margins of the crossing: the certificate's resolution, the event
            # is p; else the scheme's bound over a step is first order in its length, a
            # step of the tolerance can be refused from more than the tolerance away, and
            # shorter ones are tried down to 1/64 of it (the event then lies within it)
            near = gp[worst] + _four_margins(conds[worst], p, root, c) >= 0.0
            if near or sigma <= tol * _BELOW_TOL:
                return Found(point=p, reason=conds[worst].reason, steps=steps), p, t_hi, steps
            cap = 0.5 * sigma
            continue
        p, gp, cap, run = q, vq, math.inf, run + 1
        if run >= 2:  # Illinois: the values at t_hi halved, the secant moves up to it
            g_hi = [0.5 * v for v in g_hi]
    return None, p, t_hi, steps


def _scan_single(
    flow: Flow,
    conds: tuple[Condition, ...],
    start: Point,
    delta: float,
    t_ref: float,
    t_end: float,
    *,
    rtol: float = 1e-12,
) -> tuple[Found | None, Point, int]:
    """The walk one step at a time (the numerical flow, schemes without the batched
    capability), each step certified by :func:`_certify_single`; a step that fires hands
    the crossing to :func:`_approach`."""
    c = flow.design.c
    a = start
    j = _J0
    grow_ok = True
    steps = 0
    while True:
        remaining = t_end - a.t
        if remaining <= 0.0:
            return None, a, steps
        h = flow.h(j)
        last = h >= remaining
        if last:
            h = remaining
            tb = t_end
            zb, Phib = flow.propagate(a.t, a.z, a.Phi, h)
        else:
            tb = a.t + h
            zb, Phib = flow.ladder(a.t, a.z, a.Phi, j)
        b = flow.point(tb, zb, Phib, delta, t_ref)
        steps += 1
        vb = _values(conds, b, c)
        if max(vb) >= 0.0:
            found, a, t_hi, k = _approach(flow, conds, a, b, vb, delta, t_ref, rtol)
            steps += k
            if found is not None:
                return found, a, steps
            # not converged: the dyadic walk from the certified a, below the span to t_hi
            while j + 1 < LEVELS and flow.h(j) > 0.5 * (t_hi - a.t):
                j += 1
            grow_ok = False
            continue
        worst = _certify_single(flow, conds, a, b, h, delta, t_ref, c)
        if worst < 0:
            a = b
            if last:
                return None, a, steps
            if grow_ok and j > flow.j_min:
                j -= 1
            grow_ok = True
            continue
        # uncertain: halve, unless the step is already below the tolerance
        if h <= rtol * max(1.0, abs(a.t)) or j + 1 >= LEVELS:
            return Found(point=a, reason=conds[worst].reason, steps=steps), a, steps
        j += 1
        grow_ok = False


# ============================================================================ thresholds
#: relative margin of the threshold certificate (r_g ≤ 1 − this on every accepted step),
#: far above the rounding of r_g (a few ulps)
THRESHOLD_SAFETY = 1e-12
#: where the threshold walk's steps aim the certificate's bound: below its acceptance
#: level 1 − THRESHOLD_SAFETY (aimed at 1, the steps near a crossing would be refused and
#: halved down to the tolerance)
_THRESHOLD_AIM = 1.0 - 2.0 * THRESHOLD_SAFETY
#: the largest armed ratio from which the threshold walk also asks the curvature
#: certificate for a step (below, the first certificate's steps are as long)
_CURVATURE_NEAR = 0.99
#: a proposed step stops this fraction short of the predicted crossing, so that the gap
#: to the crossing shrinks geometrically (by this factor per step when the prediction is
#: exact, as without disturbance and with V0 = 0)
_SHORT = 1e-3


@dataclass
class ThresholdFound:
    """A threshold event: the last certified point before the crossing and the threshold."""

    point: Point
    index: int
    steps: int


class ThresholdCurvature:
    """The threshold walk's second-order certificate, for a scheme whose ratios are
    r_g = ‖W_g x_e‖₂ / (j_g √V_d(t)) (:meth:`~ThresholdCoding.norm_ratios`), on the exact
    flow of a disturbance with an exosystem.

    The error and the exosystem's state evolve alone: y = (x_e, w), ẏ = M_e y (the flow's M
    without its x rows and columns). With f_g = ‖W_g x_e‖² = yᵀ G_g y and
    ρ = 1 − 2 :data:`THRESHOLD_SAFETY`, ψ_g = f_g − ρ² j_g² V_d is below 0 on a step exactly
    where r_g < ρ; ψ_g' = yᵀ G1_g y + ρ² j_g² β (V_d − V0), G1_g = M_eᵀ G_g + G_g M_e, and
    |ψ_g''| ≤ ‖G2_g‖₂ e^{2μ⁺h} ‖y(t_a)‖² + ρ² j_g² β² |V_d(t_a) − V0| on a step of length h
    (G2_g = M_eᵀ G1_g + G1_g M_e, μ the log-norm of M_e; |V_d − V0| is largest at t_a).
    A step is certified for threshold g where the convex Taylor bound of ψ_g from both ends
    (:func:`~bitrate_etc.flow.taylor_sup`), with the rounding of ψ' and of the values, is
    below 0. The worst-case bound of :meth:`~ThresholdCoding.ratio_sup` spends the whole ν
    of the disturbance on every step, and near a crossing closes the gap by a fixed factor
    per step; this one is second order in the step, and closes it quadratically.

    Every constant bounds the exact quantity: ‖G2_g‖₂ of the computed product plus the
    bound of its formation error (three levels of products, each within γ of the same
    products of absolute values), ψ' evaluated within γ_{m²+1} of its absolute form plus
    G1_g's formation error, μ with 4 ε ‖M_e‖ for its eigenvalue's rounding.
    """

    def __init__(self, rows: list[FloatArray], j: FloatArray, flow: LinearFlow) -> None:
        """``rows`` and ``j`` of :meth:`~ThresholdCoding.norm_ratios`."""
        n = flow.n
        Me = np.ascontiguousarray(flow.M[n:, n:])
        m = Me.shape[0]
        aMe = np.abs(Me)
        self.n = n
        eps = float(np.finfo(float).eps)
        G1s: list[FloatArray] = []
        c2: list[float] = []
        e1: list[float] = []
        for W in rows:
            Wy = np.zeros((W.shape[0], m))
            Wy[:, :n] = W
            G = Wy.T @ Wy
            aG = np.abs(Wy).T @ np.abs(Wy)
            G1 = Me.T @ G + G @ Me
            aG1 = aMe.T @ aG + aG @ aMe
            G2 = Me.T @ G1 + G1 @ Me
            aG2 = aMe.T @ aG1 + aG1 @ aMe
            g = gamma_k(2 * m + W.shape[0] + 2)
            c2.append(
                (float(np.linalg.norm(G2, 2)) + 4.0 * g * float(np.linalg.norm(aG2)))
                * (1.0 + 1e-12)
            )
            e1.append((gamma_k(m * m + 1) + 2.0 * g) * float(np.linalg.norm(aG1, 2)) * 1.01)
            G1s.append(G1.reshape(-1))
        #: the forms G1_g as rows, for one product with y ⊗ y
        self.G1 = np.array(G1s).reshape(len(rows), m * m)
        #: per threshold: the bound of ‖G2_g‖₂, the bound of the error of the computed
        #: ψ_g' relative to ‖y‖², and j_g²
        self._c2: list[float] = c2
        self._e1: list[float] = e1
        self._j2: list[float] = [float(v) ** 2 for v in np.asarray(j, dtype=float)]
        mu = float(np.max(np.linalg.eigvalsh(0.5 * (Me + Me.T))))
        self.mu = max(mu + 4.0 * eps * float(np.linalg.norm(Me, 2)), 0.0)
        self.rho2 = (1.0 - 2.0 * THRESHOLD_SAFETY) ** 2
        design = flow.design
        self.beta, self.V0 = float(design.beta), float(design.V0)
        self._Vd = design.Vd

    @classmethod
    def of(cls, coding: ThresholdCoding, flow: LinearFlow) -> ThresholdCurvature | None:
        """The certificate where it applies: ratios of the norm form and a disturbance
        (without one, :meth:`~ThresholdCoding.ratio_sup`'s bound is exact for the
        scheme's blocks)."""
        forms = coding.norm_ratios()
        if forms is None or not flow.q or not flow.design.nu:
            return None
        return cls(*forms, flow)

    def at(self, t: float, z: FloatArray, r: FloatArray) -> _CurvaturePoint:
        """At one point: ψ_g and ψ_g' (computed, one per threshold), ‖y‖² and V_d(t)."""
        y = z[self.n :]
        Vd = self._Vd(t)
        dpsi = (self.G1 @ np.multiply.outer(y, y).reshape(-1)).tolist()
        dv = self.beta * (Vd - self.V0)
        rho2, j2s = self.rho2, self._j2
        psi, d = [], []
        for g, rg in enumerate(r.tolist()):
            J2 = j2s[g] * Vd
            psi.append(rg * rg * J2 - rho2 * J2)
            d.append(dpsi[g] + rho2 * j2s[g] * dv)
        return psi, d, float(y @ y), Vd

    def _L(self, g: int, y2a: float, Vda: float, h: float) -> float:
        """The bound of |ψ_g''| on a step of length h from t_a."""
        x = 2.0 * self.mu * h
        grow = math.exp(x) if x < 709.0 else math.inf
        return self._c2[g] * (grow * y2a) + self.rho2 * self._j2[g] * (
            self.beta * self.beta * abs(Vda - self.V0)
        )

    def _slack(self, g: int, psi: float, Vd: float) -> float:
        """The rounding of a computed ψ_g (f from r J, J² = j² V_d): 16 ε of its terms."""
        J2 = self.rho2 * self._j2[g] * Vd
        return _EPS16 * ((psi + J2) + J2)

    def certified(self, a: _CurvaturePoint, b: _CurvaturePoint, h: float) -> NDArray[np.bool_]:
        """Per threshold, whether r_g < ρ on the step [t_a, t_a + h] (values from :meth:`at`)."""
        psa, dpa, y2a, Vda = a
        psb, dpb, y2b, Vdb = b
        y2 = max(y2a, y2b)
        out = np.zeros(len(psa), dtype=bool)
        for g in range(len(psa)):
            up = taylor_sup(
                psa[g] + self._slack(g, psa[g], Vda), dpa[g],
                psb[g] + self._slack(g, psb[g], Vdb), dpb[g],
                self._L(g, y2a, Vda, h), h,
            )  # fmt: skip
            out[g] = up + 0.5 * h * self._e1[g] * y2 < 0.0  # ψ' within e1 ‖y‖² at either end
        return out

    def step(self, a: _CurvaturePoint) -> FloatArray:
        """Per threshold, a step whose Taylor model from t_a, ψ_a + ψ'_a s + L s²/2 with L
        the bound of |ψ''| on that step, stays below 0 (a predictor: ``inf`` where it
        never reaches 0)."""
        psa, dpa, y2a, Vda = a
        out = np.empty(len(psa))
        for g in range(len(psa)):
            c = psa[g] + self._slack(g, psa[g], Vda)
            b = dpa[g] + self._e1[g] * y2a
            s = _quadratic_root(c, b, self._L(g, y2a, Vda, 0.0))
            if 0.0 < s < math.inf:  # L grows with the step: once more with L at that step
                s = _quadratic_root(c, b, self._L(g, y2a, Vda, s))
            out[g] = s
        return out


#: 16 ε: the rounding allowance of a computed ψ relative to its terms
_EPS16 = 16.0 * float(np.finfo(float).eps)
#: what :meth:`ThresholdCurvature.at` gives of a point: ψ_g and ψ_g' per threshold, ‖y‖²
#: and V_d
_CurvaturePoint = tuple[list[float], list[float], float, float]


def _quadratic_root(c: float, b: float, L: float) -> float:
    """The positive root of c + b s + L s²/2 (c < 0, L ≥ 0), in the stable form
    2(−c)/(b + √(b² − 2Lc)); 0 where c ≥ 0, ``inf`` where there is none."""
    if not c < 0.0:
        return 0.0
    den = b + math.sqrt(b * b - 2.0 * L * c)
    return 2.0 * (-c) / den if den > 0.0 else math.inf


def scan_thresholds(
    flow: LinearFlow,
    coding: ThresholdCoding,
    armed: FloatArray,
    start: Point,
    delta: Any,
    t_ref: float,
    t_end: float,
    *,
    rtol: float = RTOL,
    curvature: ThresholdCurvature | None = None,
) -> tuple[ThresholdFound | None, Point, int]:
    """The first crossing r_g(t) = 1 of an armed threshold after ``start`` (a scheme with
    the ``threshold_trigger`` capability: r_g = :meth:`~ThresholdCoding.ratios` of the
    true error x_e), never a later one; (event or None, last point, steps).

    **The certificate.** A step [t_a, t_b] is accepted only when the scheme's upper bound
    of every armed r_g over the whole step, :meth:`~ThresholdCoding.ratio_sup` from the
    values at both ends, is below 1 − :data:`THRESHOLD_SAFETY`. Steps come from the
    scheme's predictor :meth:`~ThresholdCoding.ratio_step`, aimed at the bound reaching
    1 − 2 :data:`THRESHOLD_SAFETY` (below the acceptance level, so that near a crossing the
    steps are accepted rather than refused and halved) and shortened by the factor
    1 − 10⁻³ (the gap shrinks a thousandfold per step where the prediction is exact); a
    refused step is halved. With ``curvature`` (:class:`ThresholdCurvature`, a disturbance
    with an exosystem) a step is also accepted where its second-order certificate holds
    for every armed threshold that the first refuses, and the step proposed is the longer
    of the two predictors'. The event is placed at the last certified point once the
    proposed step is below ``rtol`` max(1, |t|): every earlier step was certified, so no
    crossing is skipped and none is late.
    """
    n = flow.n
    mask = np.asarray(armed) > 0.0
    any_armed = bool(mask.any())
    steps = 0
    # the last certified point as (t, z, Φ); its Point (what the loop goes on from) is
    # formed only where the walk returns it, from the same state
    a_t, a_z, a_Phi = start.t, start.z, start.Phi
    a_point: Point | None = start

    def last_point() -> Point:
        return a_point if a_point is not None else flow.point(a_t, a_z, a_Phi, delta, t_ref)

    ra = coding.ratios(a_t, a_z[n : 2 * n])
    if any_armed and float(np.max(ra[mask])) >= 1.0 - THRESHOLD_SAFETY:
        idx = int(np.flatnonzero(mask)[np.argmax(ra[mask])])
        return ThresholdFound(point=start, index=idx, steps=0), start, 0
    cap = math.inf
    limit = 4.0 * flow.h(flow.j_min)
    if not any_armed:
        curvature = None
    ca: _CurvaturePoint | None = None  # the curvature certificate's values at a, once asked
    while True:
        remaining = t_end - a_t
        if remaining <= 0.0:
            return None, last_point(), steps
        tol = rtol * max(1.0, abs(a_t))
        if any_armed:
            pred = coding.ratio_step(a_t, ra, _THRESHOLD_AIM)
            if curvature is not None and float(np.max(ra[mask])) >= _CURVATURE_NEAR:
                if ca is None:
                    ca = curvature.at(a_t, a_z, ra)
                pred = np.maximum(pred, curvature.step(ca))
            pred = pred[mask]
        else:
            pred = np.array([math.inf])
        sigma = min((1.0 - _SHORT) * float(np.min(pred)), cap, limit)
        if sigma <= tol and any_armed:
            sup_idx = int(np.flatnonzero(mask)[np.argmax(ra[mask])])
            p = last_point()
            return ThresholdFound(point=p, index=sup_idx, steps=steps), p, steps
        sigma = max(sigma, tol)
        last = sigma >= remaining
        if last:
            sigma = remaining
            zb, Phib = flow.propagate(a_t, a_z, a_Phi, sigma)
        else:  # a step at most σ from the cached exponentials
            sigma, E = flow.step_at_most(sigma)
            zb, Phib = flow.advance(a_z, a_Phi, E)
        tb = t_end if last else a_t + sigma
        steps += 1
        rb = coding.ratios(tb, zb[n : 2 * n])
        ok = True
        cb: _CurvaturePoint | None = None
        if any_armed:
            sup = coding.ratio_sup(a_t, ra, tb, rb)
            fine = sup < 1.0 - THRESHOLD_SAFETY  # NaN is refused too
            ok = bool(np.all(fine[mask]))
            if not ok and curvature is not None:
                if ca is None:
                    ca = curvature.at(a_t, a_z, ra)
                cb = curvature.at(tb, zb, rb)
                fine |= curvature.certified(ca, cb, tb - a_t)
                ok = bool(np.all(fine[mask]))
        if ok:
            a_t, a_z, a_Phi, a_point, ra, ca = tb, zb, Phib, None, rb, cb
            cap = math.inf
            continue
        if sigma <= tol:
            idx = int(np.flatnonzero(mask)[np.argmax(sup[mask])])
            p = last_point()
            return ThresholdFound(point=p, index=idx, steps=steps), p, steps
        cap = 0.5 * sigma
