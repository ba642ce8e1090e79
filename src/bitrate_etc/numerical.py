"""The numerical flow, for a user-supplied disturbance v(t) that no exosystem generates.

The loop dx/dt = A x + B K x̂ + v(t), dx̂/dt = Ā x̂ is integrated with
:func:`scipy.integrate.solve_ivp` (DOP853) at the disturbance's stated ``rtol`` and
``atol``, and the result says so (``result.flow == "numerical"``). Φ = e^{A(t − t_k)}
does not depend on v and stays exact.

The event detector's certificate needs no bound on dv/dt: with f = A x + B K x̂,

    V' = 2 xᵀP f + 2 xᵀP v,    |2 xᵀP v| ≤ 2 ν ‖P x‖,

and g = 2 xᵀP f is differentiable with |g'| ≤ 2‖P‖(‖ẋ‖‖f‖ + ‖x‖(‖A‖‖ẋ‖ + ‖BKĀ‖‖x̂‖)),
so V(t_a + u) ≤ V_a + (g_a + 2ν‖Px_a‖) u + L u²/2 on the step (and likewise from t_b),
with sup ‖(x, x̂)‖ ≤ e^{max(μ,0) h}(‖(x, x̂)(t_a)‖ + ν h) by Grönwall. The certificate
holds up to the integrator's error, which is why the result is flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ._linalg import FloatArray, quadratic_form_rounding
from .coding.base import BestSpec
from .design import Design
from .disturbance import CallableDisturbance
from .flow import HEADROOM, Point, coarsest_level

__all__ = ["NumericalFlow"]


@dataclass
class _NPoint(Point):
    g: float = 0.0  # 2 x'P f, the disturbance-free part of V'
    Px: float = 0.0  # ||P x||


class NumericalFlow:
    """The closed loop with a callable disturbance, integrated numerically."""

    exact = False

    def __init__(self, design: Design, dist: CallableDisturbance) -> None:
        n = design.n
        self.design = design
        self.dist = dist
        self.n = n
        # y = (x, x_e) as in flow.LinearFlow: dx/dt = Ā x − B K x_e + v, dx_e/dt = A x_e + v
        BK = design.B @ design.K
        M0 = np.zeros((2 * n, 2 * n))
        M0[:n, :n] = design.Abar
        M0[:n, n:] = -BK
        M0[n:, n:] = design.A
        self.M0 = M0
        self.F = M0[:n, :]  # f = F y = A x + B K x̂
        self.P = design.P
        self._absP = np.abs(design.P)
        self.normP = float(np.linalg.norm(design.P, 2))
        self.normF = float(np.linalg.norm(self.F, 2))
        self.normA = design.normA
        self.scheme = design.coding
        self.batched = False
        self.best: BestSpec | None = None
        self.normA_inf = float(np.max(np.sum(np.abs(design.A), axis=1)))
        self.normBKAbar = float(np.linalg.norm(design.B @ design.K @ design.Abar, 2))
        self.mu = float(np.max(np.linalg.eigvalsh(0.5 * (M0 + M0.T))))
        self.nu = float(dist.nu)
        scale = max(float(np.linalg.norm(M0, 2)), 1e-3)
        self.h_top = 2.0 ** (math.floor(math.log2(16.0 / scale)) + HEADROOM)  # as LinearFlow
        # the coarsest level: as LinearFlow.j_min, with ‖e^{M0 τ}‖₂ ≤ e^{μ⁺ τ}
        self.j_min = coarsest_level(self.h, lambda tau: max(self.mu, 0.0) * tau)
        self._eA: dict[float, FloatArray] = {}
        self.evaluations = 0

    # ------------------------------------------------------------------ propagation
    def _v(self, t: float) -> FloatArray:
        v = np.asarray(self.dist.func(t), dtype=float).reshape(-1)
        if v.shape != (self.n,):
            raise ValueError(f"the disturbance returned shape {v.shape}; expected ({self.n},)")
        return v

    def _rhs(self, t: float, y: FloatArray) -> FloatArray:
        dy = self.M0 @ y
        v = self._v(t)
        dy[: self.n] += v  # v drives x and x_e alike
        dy[self.n :] += v
        return dy

    def _integrate(self, t: float, z: FloatArray, tau: float) -> FloatArray:
        from scipy.integrate import solve_ivp  # imported when a run needs it (~40 ms)

        self.evaluations += 1
        sol = solve_ivp(
            self._rhs, (t, t + tau), z, method="DOP853", rtol=self.dist.rtol, atol=self.dist.atol
        )
        if not sol.success:
            raise RuntimeError(f"the integrator failed on [{t}, {t + tau}]: {sol.message}")
        return np.asarray(sol.y[:, -1], dtype=float)

    def h(self, j: int) -> float:
        return math.ldexp(self.h_top, -j)

    def eA(self, tau: float) -> FloatArray:
        E = self._eA.get(tau)
        if E is None:
            E = expm(self.design.A * tau)
            if len(self._eA) > 8192:
                self._eA.clear()
            self._eA[tau] = E
        return E

    def ladder(
        self, t: float, z: FloatArray, Phi: FloatArray, j: int
    ) -> tuple[FloatArray, FloatArray]:
        return self.propagate(t, z, Phi, self.h(j))

    def propagate(
        self, t: float, z: FloatArray, Phi: FloatArray, tau: float
    ) -> tuple[FloatArray, FloatArray]:
        if tau <= 0.0:
            return z, Phi
        return self._integrate(t, z, tau), self.eA(tau) @ Phi

    # ------------------------------------------------------------------ evaluation
    def point(self, t: float, z: FloatArray, Phi: FloatArray, delta: float, t_ref: float) -> Point:
        n = self.n
        d = self.design
        x = z[:n]
        Px = self.P @ x
        f = self.F @ z
        g = 2.0 * float(Px @ f)
        dV = g + 2.0 * float(Px @ self._v(t))
        Phi_inf = float(np.max(np.sum(np.abs(Phi), axis=1)))
        de, _best, aux = self.scheme.point_values(Phi, Phi_inf, delta, t - t_ref, None)
        return _NPoint(
            t=t,
            z=z,
            Phi=Phi,
            V=float(x @ Px),
            dV=dV,
            d2V=math.nan,
            z2=float(z @ z),
            Phi_inf=Phi_inf,
            Vd=d.Vd(t),
            de=de,
            aux=aux,
            g=g,
            Px=float(np.linalg.norm(Px)),
            Vr=float(quadratic_form_rounding(x, self._absP, 2 * n)),  # P x, then x·(P x)
        )

    def smooth_sup(self, alpha: float, kappa: float, a: Point, b: Point, h: float) -> float:
        """Upper bound of α V + κ V_d on the step, without any bound on dv/dt."""
        if not (isinstance(a, _NPoint) and isinstance(b, _NPoint)):
            raise TypeError("NumericalFlow.smooth_sup needs its own points")
        d = self.design
        beta, V0, nu = d.beta, d.V0, self.nu
        sup_y = math.exp(max(self.mu, 0.0) * h) * (math.sqrt(max(a.z2, b.z2)) + nu * h)
        sup_f = self.normF * sup_y
        sup_xhat = math.sqrt(2.0) * sup_y  # ‖x − x_e‖ ≤ √2 ‖(x, x_e)‖
        sup_xdot = sup_f + nu
        sup_g1 = (
            2.0
            * self.normP
            * (sup_xdot * sup_f + sup_y * (self.normA * sup_xdot + self.normBKAbar * sup_xhat))
        )
        L_V = sup_g1 + 2.0 * nu * self.normP * sup_xdot
        L = alpha * L_V + abs(kappa) * beta * beta * (a.Vd - V0)
        sa = alpha * a.V + kappa * a.Vd
        sb = alpha * b.V + kappa * b.Vd
        dsa = alpha * (a.g + 2.0 * nu * a.Px) - kappa * beta * (a.Vd - V0)
        dsb = alpha * (b.g - 2.0 * nu * b.Px) - kappa * beta * (b.Vd - V0)
        q = L * h * h / 8.0
        return max(sa, sa + 0.5 * dsa * h + q, sb, sb - 0.5 * dsb * h + q)
