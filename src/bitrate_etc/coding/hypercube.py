"""The paper's coding scheme: the hypercube quantizer (13) with the bound (12), (26a).

Both ends keep δ_k, the half-width left by the last transmission; between transmissions
the box is

    d_e(t) = ‖e^{A(t − t_k)}‖∞ δ_k + ν/‖A‖ (e^{‖A‖(t − t_k)} − 1)      (26a)

and the ε-numerator is d_e itself (ε = d_e / (c √V_d), (16)). A transmission spends p_k
bits on every coordinate (an allocation (p_k, …, p_k), one entry per coordinate), chosen
by the bit policy in [max(1, p̲_k), p̄]; δ_k = (1 + GUARD) d_e(t_k^-) / 2^{p_k} (12b),
guarded. Packets are :class:`~bitrate_etc.coding.wire.Packet`: one header byte p_k, then
the n cell indices of p_k bits each.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg import expm

from .. import bounds as bd
from .._linalg import FloatArray, inf_norm, inf_norms, two_norm
from ..conditions import Condition, affine_channel_condition
from ..policies import BitContext, checked_bits
from .base import Allocation, BestSpec, BitRequest, CodingScheme, Encoded, NoAllocation, wire_stop
from .quantizer import GUARD, P_MAX, cell, guarded, post_bound
from .wire import HEADER_BITS, Packet

if TYPE_CHECKING:
    from ..bounds import PostCondition

__all__ = ["HypercubeScheme"]


class HypercubeScheme(CodingScheme):
    """The hypercube quantizer (13) of the paper, for a plant matrix A and disturbance
    bound ν."""

    name = "hypercube"
    batched = True
    header_bytes = HEADER_BITS // 8

    def __init__(self, A: FloatArray, nu: float) -> None:
        self.A = A
        self.n = int(A.shape[0])
        self.nu = float(nu)
        self.normA = two_norm(A)
        self.normA_inf = float(np.max(np.sum(np.abs(A), axis=1)))

    def _grow(self, tau: float) -> float:
        """The ν-term of (26a), ν (e^{‖A‖τ} − 1) / ‖A‖."""
        return bd.nu_term(self.nu, self.normA, tau)

    def range_end(self) -> tuple[float, str]:
        what = f"the nu-term nu (e^(||A||_2 tau) - 1)/||A||_2 of (26a) (nu = {self.nu:.6g}, "
        return bd.nu_term_end(self.nu, self.normA), what + f"||A||_2 = {self.normA:.6g})"

    # 1. bounds
    def initial(self, de0: float) -> float:
        return float(de0)

    def box(self, Phi: FloatArray, delta: Any, tau: float) -> float:
        """d_e(t) of (26a)."""
        return inf_norm(Phi) * delta + self._grow(tau)

    def numerator(self, box: Any) -> float:
        return float(box)

    # 2. detector
    def point_values(
        self, Phi: FloatArray, Phi_inf: float, delta: Any, tau: float, best: BestSpec | None
    ) -> tuple[float, float, Any]:
        return Phi_inf * delta + self._grow(tau), 0.0, None

    def step_sup(
        self, a: Any, b: Any, delta: Any, tau_b: float, h: float, best: BestSpec | None
    ) -> tuple[float, float]:
        """sup ‖Φ‖∞ ≤ √(‖Φ_a‖∞ ‖Φ_b‖∞) e^{‖A‖∞ h/2} on the step; the ν-term increases,
        so its value at t_b bounds it."""
        x = 0.5 * self.normA_inf * h  # +inf beyond binary64: such a bound certifies nothing
        Phi_sup = math.sqrt(a.Phi_inf * b.Phi_inf) * (math.exp(x) if x < 709.0 else math.inf)
        return Phi_sup * delta + (b.de - b.Phi_inf * delta), 0.0

    def rows_numerator(
        self, Phis: FloatArray, deltas: Sequence[Any], counts: Sequence[int], taus: FloatArray
    ) -> FloatArray:
        de_rows: FloatArray = inf_norms(Phis) * np.repeat([float(d) for d in deltas], counts)
        if self.nu:
            de_rows = de_rows + self.nu * (np.expm1(self.normA * taus) / self.normA)
        return de_rows

    # 3. trigger
    def channel_condition(self, cond: PostCondition, pbar: int) -> Condition:
        """(23), (28): n·p̄ bits leave ψ = (1 + GUARD) ε / 2^p̄, an affine term in ε."""
        return affine_channel_condition(cond, math.ldexp(1.0 + GUARD, -pbar))

    def post_growth(self, growth_T_M: float) -> float:
        return growth_T_M

    # 4. bits
    def allocate(self, box: Any, req: BitRequest) -> Allocation:
        """p_k from the bit policy within [max(1, p̲_k), p̄], p̲_k of (20), (24), (29)."""
        p_low = bd.pk_lower(req.cond, req.b, req.eps, GUARD)
        if p_low is None:
            raise NoAllocation(
                "bits_exist",
                "p_k of (29) exists (Theorem V.4(i))",
                f"transmission {req.k} at t = {req.t:.9g}: no number of bits satisfies (29) "
                "(rho_T(btilde(T_M, b, eps)) <= alpha(T_M)); the run stops here",
            )
        if p_low > P_MAX:
            raise wire_stop(req.k, req.t, p_low)
        ctx = BitContext(
            k=req.k,
            t=req.t,
            reason=req.reason,  # type: ignore[arg-type]
            p_lower=p_low,
            pbar=req.pbar,
            b=req.b,
            eps=req.eps,
            history=req.history,
        )
        p = checked_bits(req.policy, ctx, P_MAX)
        return Allocation((p,) * self.n, p, p_low, self.n * p)

    # 5. quantize
    def encode(self, error: FloatArray, box: Any, alloc: Sequence[int]) -> Encoded:
        """The cells of x = x̂ + error in the guarded box of half-width (1 + GUARD) d_e
        (:func:`~bitrate_etc.coding.quantizer.cell`, exact for any p ≤ P_MAX) and the error
        left after their centroids, x_e(t_k) of (13), at most δ_k = :meth:`post`."""
        half, p = float(box), int(alloc[0])
        if not (half > 0 and math.isfinite(half)):
            raise ValueError(f"the quantization box needs 0 < d_e < inf; got {half!r}")
        if not 1 <= p <= P_MAX:
            raise ValueError(f"p must lie in [1, {P_MAX}] bits per coordinate; got {p}")
        es = np.asarray(error, dtype=float).tolist()
        if not all(math.isfinite(e) for e in es):
            raise ValueError(f"the state to quantize is not finite: {es}")
        grid = guarded(half)
        cells = [cell(e, grid, p) for e in es]
        excess = inf_norm(np.asarray(error)) - half
        # the paper's d_e(t0) = 2 ||x(t0) - xhat(t0)||, and the same tie for n = 1, put a
        # coordinate on the box's edge: an ulp outside by rounding is not a violation
        return Encoded(
            tuple(i for i, _ in cells),
            np.array([r for _, r in cells]),
            excess if excess > 1e-12 * half else None,
        )

    def decode(
        self, indices: Sequence[int], center: FloatArray, box: Any, alloc: Sequence[int]
    ) -> FloatArray:
        """centroid = x̂ + w (2 i + 1 − 2^p) / 2^p, w = (1 + GUARD) d_e the guarded box's
        half-width (:func:`~bitrate_etc.coding.quantizer.guarded`)."""
        half, p = guarded(float(box)), int(alloc[0])
        two_p = 1 << p
        cs = np.asarray(center, dtype=float).tolist()
        # 2i + 1 − 2^p is an exact integer (a double for p ≤ 52), scaled exactly by 2^-p
        return np.array(
            [
                c + half * math.ldexp(float(2 * i + 1 - two_p), -p)
                for c, i in zip(cs, indices, strict=True)
            ]
        )

    def post(self, box: Any, alloc: Sequence[int]) -> float:
        """δ_k = (1 + GUARD) d_e(t_k^-) / 2^p: (12b), guarded."""
        return post_bound(float(box), int(alloc[0]))

    # 6. wire
    def pack(self, alloc: Sequence[int], indices: Sequence[int]) -> bytes:
        if len(set(alloc)) != 1 or len(alloc) != self.n:
            raise ValueError(
                f"the hypercube spends the same p on all {self.n} coordinates: {alloc}"
            )
        return Packet(p=int(alloc[0]), indices=tuple(indices)).to_bytes()

    def unpack(self, data: bytes) -> tuple[tuple[int, ...], tuple[int, ...]]:
        pkt = Packet.from_bytes(bytes(data), self.n)
        return (pkt.p,) * self.n, pkt.indices

    def payload_bits(self, alloc: Sequence[int]) -> int:
        return int(sum(alloc))

    # 7. monitors
    inf_bound_text = ""  # d_e(t) of (12), (26a): the monitor's own rule

    def inf_bound_rows(
        self,
        N: FloatArray,
        Phis: FloatArray,
        deltas: Sequence[Any],
        counts: Sequence[int],
        taus: FloatArray,
    ) -> FloatArray:
        """‖x_e‖∞ ≤ d_e (12): the ε-numerator is d_e itself."""
        return N

    # 8. baseline
    def periodic_alloc(self, h: float, beta: float, pbar: int) -> tuple[int, ...] | None:
        """p = ⌈log2(‖e^{Ah}‖∞ e^{βh/2} (1 + GUARD))⌉ on every coordinate."""
        g = inf_norm(np.asarray(expm(self.A * h))) * math.exp(beta * h / 2.0)
        p = max(1, math.ceil(math.log2(g * (1.0 + GUARD)) - 1e-12))
        return (p,) * self.n if p <= pbar else None

    def initial_alloc(self, de0: float, target: float, budget: int) -> tuple[int, ...] | None:
        p0 = max(1, bd.smallest_power_of_two(de0 * (1.0 + GUARD), target))
        return (p0,) * self.n if p0 * self.n <= budget else None
