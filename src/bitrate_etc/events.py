"""Certified event detection: find the first crossing of a trigger, never a later one.

A trigger is a tuple of affine conditions α b + γ ε + κ ≥ 0 (see
:mod:`bitrate_etc.triggers`). Multiplying by V_d > 0 gives the same sign to

    g(t) = α V(t) + κ V_d(t) + (γ / c) d_e(t) √V_d(t),

whose first two terms are smooth and whose last carries the (non-smooth) ‖e^{Aτ}‖∞.

The detector walks forward on a ladder of dyadic steps h_j = h_top / 2^j. A step
[t_a, t_b] is accepted only when an upper bound of g over the whole step is negative:

* smooth part s = αV + κV_d: convex Taylor bounds from both ends, with the exact
  s(t_a), s'(t_a), s(t_b), s'(t_b) and a bound L ≥ sup |s''| built from V'' at both
  ends and sup |V'''| ≤ ‖M'H + HM‖ e^{2 max(μ,0) h} ‖z(t_a)‖² (μ the log-norm of M);
* d_e part: ‖e^{A(t−t_k)}‖∞ ≤ √(‖Φ(t_a)‖∞ ‖Φ(t_b)‖∞) e^{‖A‖∞ h/2} on the step, and
  √V_d ≤ √V_d(t_a) (V_d decreases).

If g(t_b) ≥ 0 or the bound is not negative, the step is halved. When the step falls
below the time tolerance (1e-12 relative to t, well inside the 1e-10 asked for), the
event is placed at t_a, where g is still negative (notes for implementers, item 3).
Every earlier step was certified, so no crossing is skipped and none is late.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from ._linalg import FloatArray
from .design import Design
from .flow import LEVELS, Point
from .triggers import Condition, Reason

__all__ = ["Flow", "Found", "scan"]


class Flow(Protocol):
    """What the detector needs of a flow (exact: LinearFlow; numerical: NumericalFlow)."""

    design: Design
    n: int
    normA_inf: float
    exact: bool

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


_J0 = 5
_SAFETY = 1e-13  # relative margin on the certificate, far above rounding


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
    rtol: float = 1e-12,
) -> tuple[Found | None, Point, int]:
    """Walk from ``start`` to ``t_end``; return (event or None, last point, steps)."""
    c = flow.design.c
    LA = flow.normA_inf
    scheme = getattr(flow, "scheme", None)
    best_needed = any(k.gamma_best for k in conds)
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
        fired = max(vb) >= 0.0
        certified = False
        worst = -1
        if not fired:
            certified = True
            best_sup = 0.0
            if scheme is None:
                Phi_sup = math.sqrt(a.Phi_inf * b.Phi_inf) * math.exp(0.5 * LA * h)
                de_sup = Phi_sup * delta + (b.de - b.Phi_inf * delta)  # + the ν-term at t_b
            else:  # modal: per-block sup bounds; N and the best-allocation N are monotone
                dsup = scheme.sup_bounds(a.gn, b.gn, delta, tb - t_ref, h)
                de_sup = scheme.numerator(dsup)
                if best_needed:
                    best_sup = scheme.best(dsup, flow.budget, flow.best_weights)  # type: ignore[attr-defined]
            root_a = math.sqrt(a.Vd)
            for i, k in enumerate(conds):
                s_up = flow.smooth_sup(k.alpha, k.kappa, a, b, h)
                de_term = (k.gamma / c) * de_sup * root_a
                if k.gamma_best:
                    de_term += (k.gamma_best / c) * best_sup * root_a
                scale = abs(k.alpha * a.V) + abs(k.kappa * a.Vd) + de_term
                if s_up + de_term + _SAFETY * scale >= 0.0:
                    certified = False
                    worst = i
                    break
        if certified:
            a = b
            if last:
                return None, a, steps
            if grow_ok and j > 0:
                j -= 1
            grow_ok = True
            continue
        # fired or uncertain: halve, unless the step is already below the tolerance
        if h <= rtol * max(1.0, abs(a.t)) or j + 1 >= LEVELS:
            hits = [i for i, v in enumerate(vb) if v >= 0.0] if fired else [worst]
            reasons = [conds[i].reason for i in hits]
            reason: Reason = "performance" if "performance" in reasons else "channel"
            return Found(point=a, reason=reason, steps=steps), a, steps
        if fired:
            # jump straight to the scale of the crossing: the secant of max g between t_a
            # and t_b estimates how far it is; the certificate still vets every step
            ga, gb = max(_values(conds, a, c)), max(vb)
            frac = ga / (ga - gb) if gb > ga else 0.5
            skip = math.ceil(-math.log2(max(0.9 * frac, 2.0**-30))) if frac < 0.5 else 1
            j = min(j + max(1, skip), LEVELS - 1)
        else:
            j += 1
        grow_ok = False
