"""An exact reference for the event times of a run: the closed-form flow in 40 digits.

Between receptions the loop is linear, ż = M z with z = (x, x_e) and (ν = 0)
M = [[A + BK, −BK], [0, A]], and so are the instantaneous triggers' quantities:
V(x) = x'Px, V_d of (7), d_e(t) = ‖e^{A(t − r_k)}‖∞ d_e(r_k) of (12a). This module evaluates,
in ``DIGITS``-digit arithmetic (:mod:`mpmath`) from the loop's own state after a reception
(the trajectory's ``post`` row: x and x_e as the flow carried them, d_e), the two conditions
of the bounded trigger (Theorem IV.7), each as a gap that is negative before its crossing:

* ``performance``: (V − V_d) / V_d, the crossing b = 1;
* ``channel``: (ε − 2^p̄ ρ_T(b)) / 2^p̄, the crossing of (23) with ε = d_e / (c √V_d) and
  ρ_T(b) = c3 (1 − b) + 1 of (18) (written as a difference: the ratio h_ch / 2^p̄ − 1 changes
  sign again where ρ_T crosses 0).

It reads the design's binary64 inputs (A, B, K, P, V_d(t0), V0, β, c, c3, p̄) and nothing
the detector computes, so its crossing is that of the exact trajectory of those inputs.
Used by ``tests/unit/test_event_times_exact.py`` and ``benchmarks/bench_simulate.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mpmath as mp
import numpy as np

import bitrate_etc as be

DIGITS = 40
REASONS = ("performance", "channel")


def _mat(a: Any) -> Any:
    return mp.matrix(np.atleast_2d(np.asarray(a, dtype=float)).tolist())


@dataclass
class Interval:
    """The loop from the reception at ``r`` on, in exact arithmetic."""

    design: be.Design
    r: float
    z0: Any  # mp column (x, x_e)
    de0: Any  # mp d_e(r)
    M: Any
    A: Any

    @classmethod
    def after(cls, result: be.SimulationResult, k: int) -> Interval:
        """The interval after transmission ``k``'s reception (its ``post`` row)."""
        d, tr = result.design, result.trajectory
        if tr.xe is None:
            raise ValueError("the trajectory carries no x_e (a run read back from files)")
        r = result.transmissions[k].r
        rows = [j for j in range(len(tr.t)) if tr.t[j] == r and tr.phase[j] == "post"]
        if not rows:
            raise ValueError(f"no post row at the reception of transmission {k}")
        j = rows[-1]
        A, BK = _mat(d.A), _mat(d.B) * _mat(d.K)
        n = A.rows
        M = mp.zeros(2 * n, 2 * n)
        for i in range(n):
            for m in range(n):
                M[i, m] = A[i, m] + BK[i, m]
                M[i, n + m] = -BK[i, m]
                M[n + i, n + m] = A[i, m]
        z0 = mp.matrix([mp.mpf(float(v)) for v in [*tr.x[j], *tr.xe[j]]])
        return cls(d, float(r), z0, mp.mpf(float(tr.de[j])), M, A)

    def gaps(self, tau: Any) -> dict[str, Any]:
        """Each condition's gap at r + τ (negative before its crossing)."""
        d = self.design
        n = self.A.rows
        z = mp.expm(self.M * tau) * self.z0
        x = mp.matrix([z[i] for i in range(n)])
        V = (x.T * _mat(d.P) * x)[0]
        t = mp.mpf(self.r) + tau
        Vd = (mp.mpf(d.Vd0) - mp.mpf(d.V0)) * mp.exp(-mp.mpf(d.beta) * (t - mp.mpf(d.t0)))
        Vd += mp.mpf(d.V0)
        eA = mp.expm(self.A * tau)
        row_sums = [sum(abs(eA[i, m]) for m in range(n)) for i in range(n)]
        de = max(row_sums) * self.de0
        b = V / Vd
        eps = de / (mp.mpf(d.c) * mp.sqrt(Vd))
        two_p = mp.mpf(2) ** d.pbar
        rho = mp.mpf(d.c3) * (1 - b) + 1
        return {"performance": (V - Vd) / Vd, "channel": (eps - two_p * rho) / two_p}

    def terms(self, tau: Any) -> dict[str, Any]:
        """The size of each condition's terms at r + τ, in the units of its gap:
        b + 1 (performance) and c3 b + ε / 2^p̄ + c3 + 1 (channel)."""
        g = self.gaps(tau)
        b = g["performance"] + 1
        c3 = mp.mpf(self.design.c3)
        eps_over = g["channel"] + c3 * (1 - b) + 1  # ε / 2^p̄
        return {"performance": b + 1, "channel": c3 * b + abs(eps_over) + c3 + 1}

    def first_gap(self, tau: Any) -> Any:
        """The larger of the two gaps: the trigger fires where it reaches 0."""
        return max(self.gaps(tau).values())


def judge_event(result: be.SimulationResult, k: int, grid: int = 32) -> dict[str, Any]:
    """Transmission ``k`` (k ≥ 1, of a bounded-trigger run without disturbance) against the
    exact crossing from the reception of ``k − 1``: ``late`` (the trigger's value at the
    event, > 0 if it fired after the true crossing), ``earlier`` (the largest value on a grid
    before it: > 0 if a crossing was skipped), ``t_star`` (the true crossing) and
    ``early_by`` = t* − t_k."""
    ev = result.transmissions[k]
    with mp.workdps(DIGITS):
        iv = Interval.after(result, k - 1)
        tau = mp.mpf(ev.t) - mp.mpf(iv.r)
        at_event = iv.first_gap(tau)
        earlier = max(iv.first_gap(tau * i / grid) for i in range(1, grid))
        hi = tau + mp.mpf(1e-9) * max(1.0, abs(ev.t))
        root = None
        if at_event <= 0 < iv.first_gap(hi):
            root = mp.findroot(iv.first_gap, (tau, hi), solver="anderson")
        return {
            "k": k,
            "reason": ev.reason,
            "terms": iv.terms(tau)[ev.reason],
            "late": at_event,
            "earlier": earlier,
            "t_star": None if root is None else mp.mpf(iv.r) + root,
            "early_by": None if root is None else root - tau,
        }
