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

from .flow import LEVELS, LinearFlow, Point
from .triggers import Condition, Reason

__all__ = ["Found", "scan"]

_J0 = 2
_SAFETY = 1e-13  # relative margin on the certificate, far above rounding


@dataclass
class Found:
    """An event: the last certified point before the crossing and the reason."""

    point: Point
    reason: Reason
    steps: int


def _values(conds: tuple[Condition, ...], p: Point, c: float) -> list[float]:
    root = math.sqrt(p.Vd)
    return [k.alpha * p.V + k.kappa * p.Vd + (k.gamma / c) * p.de * root for k in conds]


def scan(
    flow: LinearFlow,
    conds: tuple[Condition, ...],
    start: Point,
    delta: float,
    t_ref: float,
    t_end: float,
    *,
    rtol: float = 1e-12,
) -> tuple[Found | None, Point, int]:
    """Walk from ``start`` to ``t_end``; return (event or None, last point, steps)."""
    d = flow.design
    c = d.c
    beta, V0 = d.beta, d.V0
    mu_pos = max(flow.mu, 0.0)
    LA = flow.normA_inf
    K3n = flow.norm_H3
    a = start
    j = _J0
    grow_ok = True
    steps = 0
    _values(conds, a, c)
    while True:
        remaining = t_end - a.t
        if remaining <= 0.0:
            return None, a, steps
        h = flow.h(j)
        last = h >= remaining
        if last:
            h = remaining
            E = flow.expm(h)
            tb = t_end
        else:
            E = flow.step_matrix(j)
            tb = a.t + h
        zb, Phib = flow.advance(a.z, a.Phi, E)
        b = flow.point(tb, zb, Phib, delta, t_ref)
        steps += 1
        vb = _values(conds, b, c)
        fired = max(vb) >= 0.0
        certified = False
        worst = -1
        if not fired:
            certified = True
            sup_z2 = math.exp(2.0 * mu_pos * h) * a.z2
            supV2 = 0.5 * (abs(a.d2V) + abs(b.d2V) + K3n * sup_z2 * h)
            Phi_sup = math.sqrt(a.Phi_inf * b.Phi_inf) * math.exp(0.5 * LA * h)
            grow_b = b.de - b.Phi_inf * delta  # the ν-term at t_b (increasing in t)
            de_sup = Phi_sup * delta + grow_b
            root_a = math.sqrt(a.Vd)
            dVd_a = -beta * (a.Vd - V0)
            dVd_b = -beta * (b.Vd - V0)
            for i, k in enumerate(conds):
                L = k.alpha * supV2 + abs(k.kappa) * beta * beta * (a.Vd - V0)
                sa = k.alpha * a.V + k.kappa * a.Vd
                sb = k.alpha * b.V + k.kappa * b.Vd
                dsa = k.alpha * a.dV + k.kappa * dVd_a
                dsb = k.alpha * b.dV + k.kappa * dVd_b
                q = L * h * h / 8.0
                s_up = max(sa, sa + 0.5 * dsa * h + q, sb, sb - 0.5 * dsb * h + q)
                de_term = (k.gamma / c) * de_sup * root_a
                scale = abs(k.alpha * a.V) + abs(k.kappa * a.Vd) + de_term
                if s_up + de_term + _SAFETY * scale >= 0.0:
                    certified = False
                    worst = i
                    break
        if certified:
            a, _va = b, vb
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
        j += 1
        grow_ok = False
