"""The modal coding scheme: per-block error bounds, bit allocation, quantizer, wire format.

Coordinates y = T⁻¹ x of the real block-diagonal form (:mod:`bitrate_etc.modal`). Encoder
and decoder keep one bound per block, d_g ≥ ‖(y − ŷ)_g‖₂, which between samples grows as

    d_g(t) = ‖e^{J_g (t − t_k)}‖₂ δ_g + ν_g (e^{μ_g (t − t_k)} − 1) / μ_g,   ν_g = ‖(T⁻¹)_g‖₂ ν,

and the ε-numerator (the quantity that replaces the paper's d_e in ε = d_e / (c √V_d)) is

    N(t) = ‖T‖₂ ‖d(t)‖₂ / √n    (so that ‖x_e‖₂ ≤ √n N(t), as ‖x_e‖₂ ≤ √n d_e for the paper).

**Quantizer.** Block g with p_g ≥ 1 bits per coordinate: the box [−d_g, d_g]^{m_g} around
ŷ_g (it contains the ball) is cut into 2^{p_g} cells per coordinate, with the hypercube
quantizer's tie rule; after it the block's error is at most √m_g d_g / 2^{p_g} in the
2-norm (exact for scalar blocks: d_g / 2^{p_g}). A block with p_g = 0 is not sent; its
bound carries over unchanged.

**Allocation.** The fewest bits Σ m_g p_g with N_post ≤ target (weights w_g for the
delayed trigger, where the bound must hold T_M later): greedy, each step giving one more
bit per coordinate to the block with the largest decrease of Σ (w_g d_g)² per bit. For
scalar blocks (unit costs) the decreases of one block, 3/4 (w_g d_g)² 4^{-j}, shrink
geometrically, so the k greedy steps are the k largest decreases over all blocks: greedy
reaches any reduction with the fewest bits (docs/theory/modal-quantizer.md, §5).

**Wire format** (:class:`ModalPacket`): header of G bytes, p_g for each block in block
order (0..255); payload: for each block with p_g > 0, in block order, its m_g coordinate
cell indices, each p_g bits MSB first; all fields concatenated and zero padded to bytes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._linalg import FloatArray
from ..modal import ModalForm
from .endpoints import SharedKnowledge, _Endpoint
from .quantizer import P_MAX as QUANTIZER_P_MAX
from .quantizer import cell, post_bound
from .wire import pack_fields, unpack_fields

__all__ = ["ModalDecoder", "ModalEncoder", "ModalPacket", "ModalScheme"]

P_MAX = QUANTIZER_P_MAX  # a header byte per block; cells are exact for any p
#: The least block bound, relative to the largest. In exact arithmetic the modes do not
#: mix; in binary64, y = T⁻¹ x_e and the propagation of x_e by e^{Aτ} carry an absolute
#: error of a few ulps of the largest mode into every block, and a stable block beside a
#: fast unstable one (its bound shrinking like e^{−|λ| τ} while the other grows) is then
#: dominated by that rounding: measured 7e-16 of the largest block after 26 s, 70 times its
#: bound. 2^-40 covers the rounding of thousands of steps and binds only for such blocks.
LEAK = 2.0**-40


def _floored(d: FloatArray) -> FloatArray:
    """The block bounds with every block at least LEAK times the largest."""
    return np.maximum(d, LEAK * float(np.max(d))) if d.size > 1 else d


@dataclass(frozen=True)
class ModalPacket:
    """Per-block bit counts (bits per coordinate of the block) and the cell indices."""

    alloc: tuple[int, ...]  # p_g, block order
    indices: tuple[int, ...]  # for blocks with p_g > 0, their m_g indices, block order

    def widths(self, sizes: Sequence[int]) -> list[int]:
        return [p for p, m in zip(self.alloc, sizes, strict=True) for _ in range(m) if p > 0]

    def to_bytes(self, sizes: Sequence[int]) -> bytes:
        if any(not 0 <= p <= P_MAX for p in self.alloc):
            raise ValueError(f"bits per block must lie in [0, {P_MAX}]; got {self.alloc}")
        return bytes(self.alloc) + pack_fields(self.indices, self.widths(sizes))

    @classmethod
    def from_bytes(cls, data: bytes, sizes: Sequence[int]) -> ModalPacket:
        G = len(sizes)
        if len(data) < G:
            raise ValueError(f"packet of {len(data)} bytes is shorter than its {G}-byte header")
        alloc = tuple(data[:G])
        if any(p > P_MAX for p in alloc):
            raise ValueError(f"bad header: bits per block {alloc} outside [0, {P_MAX}]")
        pkt = cls(alloc=alloc, indices=())
        idx = unpack_fields(data[G:], pkt.widths(sizes))
        return cls(alloc=alloc, indices=tuple(idx))

    def payload_bits(self, sizes: Sequence[int]) -> int:
        return sum(p * m for p, m in zip(self.alloc, sizes, strict=True))


class ModalScheme:
    """Everything the loop needs of the modal coding scheme (shared by both ends)."""

    name = "modal"

    def __init__(self, form: ModalForm, nu: float, n: int) -> None:
        self.form = form
        self.n = n
        self.sizes = form.sizes
        self.G = form.G
        self.m = np.array(self.sizes, dtype=float)
        self.sqrt_m = np.sqrt(self.m)
        self.nu_g = nu * np.array(form.rows_Tinv)
        self.mu_g = np.array(form.mu)
        # μ₂(−J_g) = −λ_min((J_g + J_gᵀ)/2): ‖e^{−J_g s}‖ ≤ e^{μ₂(−J_g) s}
        self.mu_neg = np.array(
            [
                -float(np.min(np.linalg.eigvalsh(0.5 * (Jg + Jg.T))))
                for Jg in (form.J[a:b, a:b] for a, b in form.blocks)
            ]
        )
        self.scale = form.normT / math.sqrt(n)
        self.has_nu = nu > 0
        self._m_int = [int(v) for v in self.sizes]
        self._sqrt_m_list = [math.sqrt(v) for v in self.sizes]
        self._first = [self._first_step(g) for g in range(self.G)]

    # ------------------------------------------------------------------ bounds
    def initial(self, de0: float) -> FloatArray:
        """d_g(t0) from the paper's common knowledge ‖x_e(t0)‖∞ ≤ d_e(t0)."""
        return de0 * np.array(self.form.rows_Tinv_l1)

    def dist(self, tau: float) -> FloatArray:
        """ν_g ∫₀^τ e^{μ_g s} ds ≥ ν_g ∫₀^τ ‖e^{J_g s}‖ ds (increasing in τ)."""
        if not self.has_nu or tau <= 0.0:
            return np.zeros(self.G)
        out = np.empty(self.G)
        for g, mu in enumerate(self.mu_g):
            out[g] = tau if abs(mu * tau) < 1e-300 else math.expm1(mu * tau) / mu
        return self.nu_g * out

    def bounds(self, gn: FloatArray, delta: FloatArray, tau: float) -> FloatArray:
        """d(t) from the block norms gn = ‖e^{J_g τ}‖₂ and δ = d(t_k), each at least
        :data:`LEAK` of the largest (:func:`_floored`)."""
        return _floored(gn * delta + self.dist(tau))

    def numerator(self, d: FloatArray) -> float:
        """N = ‖T‖₂ ‖d‖₂ / √n (ε = N / (c √V_d))."""
        return self.scale * float(np.sqrt(np.dot(d, d)))

    def delayed_weights(self, T_M: float) -> FloatArray:
        """w_g = e^{max(μ_g, 0) T_M} ≥ sup_{0 ≤ τ ≤ T_M} ‖e^{J_g τ}‖₂ (Theorem V.4's look-ahead)."""
        return np.exp(np.maximum(self.mu_g, 0.0) * T_M)

    def sup_bounds(
        self, gna: FloatArray, gnb: FloatArray, delta: FloatArray, tau_b: float, h: float
    ) -> FloatArray:
        """Upper bounds of d_g over a step [τ_b − h, τ_b] from the block norms at both ends:
        ‖e^{J_g τ}‖ ≤ min(‖e^{J_g τ_a}‖ e^{μ_g⁺ h}, ‖e^{J_g τ_b}‖ e^{μ₂(−J_g)⁺ h}); the ν-term
        increases in τ, so its value at τ_b bounds it."""
        up_a = gna * np.exp(np.maximum(self.mu_g, 0.0) * h)
        up_b = gnb * np.exp(np.maximum(self.mu_neg, 0.0) * h)
        return _floored(np.minimum(up_a, up_b) * delta + self.dist(tau_b))

    # ------------------------------------------------------------------ quantization
    def post(self, d: FloatArray, alloc: Sequence[int]) -> FloatArray:
        """The block bounds just after quantizing with ``alloc`` bits per coordinate."""
        out = np.array(d, dtype=float)
        for g, p in enumerate(alloc):
            if p > 0:
                out[g] = post_bound(self.sqrt_m[g] * d[g], p)
        return out

    def _first_step(self, g: int) -> int:
        """The smallest p ≥ 1 with √m_g / 2^p < 1 (the first useful step of block g)."""
        p = 1
        while post_bound(self.sqrt_m[g], p) >= 1.0:
            p += 1
        return p

    def allocate(
        self,
        d: FloatArray,
        target: float,
        budget: int | None,
        weights: FloatArray | None = None,
        *,
        fill: bool = False,
    ) -> tuple[tuple[int, ...] | None, float]:
        """Greedy allocation: the fewest bits with N_w(post) ≤ target (``None`` if the
        budget cannot reach it). With ``fill`` the whole budget is spent (best N_w).

        Returns (alloc or None, the weighted numerator reached).
        """
        G = self.G
        wl = [1.0] * G if weights is None else [float(v) for v in weights]
        dl = [float(v) for v in d]
        ml = self._m_int
        sm = self._sqrt_m_list
        first = self._first
        alloc = [0] * G
        sq = [(wl[g] * dl[g]) ** 2 for g in range(G)]
        total = sum(sq)
        spent = 0
        lim = math.inf if budget is None else budget
        t2 = (target / self.scale) ** 2 if target < math.inf else math.inf
        while True:
            if not fill and total <= t2:
                return tuple(alloc), self.scale * math.sqrt(max(total, 0.0))
            best_g, best_gain, best_cost, best_new = -1, 0.0, 0, 0.0
            for g in range(G):
                if sq[g] == 0.0:
                    continue
                p0 = alloc[g]
                p1 = p0 + 1 if p0 > 0 else first[g]
                if p1 > P_MAX:
                    continue
                cost = ml[g] * (p1 - p0)
                if spent + cost > lim:
                    continue
                new = post_bound(sm[g] * wl[g] * dl[g], p1)
                gain = (sq[g] - new * new) / cost
                if gain > best_gain:
                    best_g, best_gain, best_cost, best_new = g, gain, cost, new
            if best_g < 0:
                reached = self.scale * math.sqrt(max(total, 0.0))
                if fill or total <= t2:
                    return tuple(alloc), reached
                return None, reached
            g = best_g
            alloc[g] = alloc[g] + 1 if alloc[g] > 0 else first[g]
            spent += best_cost
            sq[g] = best_new * best_new
            total = sum(sq)

    def best(self, d: FloatArray, budget: int, weights: FloatArray | None = None) -> float:
        """The smallest weighted numerator any allocation of ``budget`` bits reaches."""
        return self.allocate(d, 0.0, budget, weights, fill=True)[1]

    def encode(
        self, error: FloatArray, d: FloatArray, alloc: Sequence[int]
    ) -> tuple[list[int], float, FloatArray]:
        """Cell indices of y = T⁻¹ x_e (x_e = x − center) in the boxes of half-width d_g.

        Returns the indices, the largest excess ‖y_g‖₂ − d_g (≤ 0 when the bound holds)
        and the error left after the centroids, T (y − ŷ): each cell is decided exactly and
        y − ŷ rounded once (:func:`~bitrate_etc.coding.quantizer.cell`), so the residual
        keeps its own relative precision.
        """
        y = self.form.Tinv @ np.asarray(error, dtype=float)
        out: list[int] = []
        excess = -math.inf
        y_res = y.copy()
        for g, (a, b) in enumerate(self.form.blocks):
            excess = max(excess, float(np.linalg.norm(y[a:b])) - float(d[g]))
            p = alloc[g]
            if p == 0:
                continue
            half = float(d[g])
            for j in range(a, b):
                i, y_res[j] = cell(float(y[j]), half, p)
                out.append(i)
        residual: FloatArray = self.form.T @ y_res
        return out, excess, residual

    def decode(
        self, indices: Sequence[int], center: FloatArray, d: FloatArray, alloc: Sequence[int]
    ) -> FloatArray:
        """x̂ = T ŷ with ŷ_g the cell centroid (blocks with p_g = 0 keep T⁻¹ center)."""
        y = self.form.Tinv @ np.asarray(center, dtype=float)
        it = iter(indices)
        for g, (a, b) in enumerate(self.form.blocks):
            p = alloc[g]
            if p == 0:
                continue
            num = np.array([2 * next(it) + 1 - (1 << p) for _ in range(b - a)], dtype=float)
            y[a:b] = y[a:b] + float(d[g]) * np.ldexp(num, -p)
        out: FloatArray = self.form.T @ y
        return out


class _ModalEndpoint(_Endpoint):
    def __init__(self, shared: SharedKnowledge, scheme: ModalScheme) -> None:
        super().__init__(shared)
        self.scheme = scheme
        self.delta = scheme.initial(shared.de0)  # type: ignore[assignment]

    def bounds(self, t: float) -> FloatArray:
        """d(t) for t ≥ r_k (per block)."""
        tau = t - self.t_ref
        gn = self.scheme.form.block_norms(self._eA(tau))
        return self.scheme.bounds(gn, self.delta, tau)  # type: ignore[arg-type]

    def de(self, t: float) -> float:
        """The ε-numerator N(t) = ‖T‖₂ ‖d(t)‖₂ / √n."""
        return self.scheme.numerator(self.bounds(t))

    def _delay(self, bits: int) -> float:
        return self.shared.channel.delay(bits / self.shared.n)  # type: ignore[arg-type]


class ModalEncoder(_ModalEndpoint):
    """Algorithm 1 with the modal scheme: x(t_k) in, bytes out."""

    def __init__(self, shared: SharedKnowledge, scheme: ModalScheme) -> None:
        super().__init__(shared, scheme)
        self._pending: tuple[ModalPacket, FloatArray, FloatArray, float] | None = None
        self.out_of_box: list[tuple[int, float]] = []
        #: the encoding error just after the last packet's centroids, x(t_k) − z_D,k
        self.residual: FloatArray = np.zeros(shared.n)

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def encode(self, error: FloatArray, t_k: float, alloc: Sequence[int]) -> bytes:
        """Quantize the encoding error x(t_k) − x̂(t_k^-) (as for
        :meth:`bitrate_etc.coding.Encoder.encode`); the error left is :attr:`residual`."""
        if self._pending is not None:
            raise RuntimeError("the encoder is still waiting for the previous delivery")
        z_k = self.xhat(t_k)
        d = self.bounds(t_k)
        idx, excess, self.residual = self.scheme.encode(error, d, alloc)
        if excess > 1e-9 * float(np.max(d)):
            self.out_of_box.append((self.k + 1, excess))
        packet = ModalPacket(alloc=tuple(int(p) for p in alloc), indices=tuple(idx))
        self._pending = (packet, z_k, d, t_k)
        return packet.to_bytes(self.scheme.sizes)

    def deliver(self, r_k: float) -> None:
        if self._pending is None:
            raise RuntimeError("nothing to deliver")
        packet, z_k, d, t_k = self._pending
        z_D = self.scheme.decode(packet.indices, z_k, d, packet.alloc)
        self._update(z_k, z_D, self.scheme.post(d, packet.alloc), t_k, r_k)  # type: ignore[arg-type]
        self._pending = None


class ModalDecoder(_ModalEndpoint):
    """Algorithm 2 with the modal scheme: bytes in, x̂ out; it never sees x."""

    def __init__(self, shared: SharedKnowledge, scheme: ModalScheme) -> None:
        super().__init__(shared, scheme)
        self.received: list[bytes] = []

    def receive(self, data: bytes, r_k: float) -> FloatArray:
        packet = ModalPacket.from_bytes(bytes(data), self.scheme.sizes)
        dk = self._delay(packet.payload_bits(self.scheme.sizes))
        t_k = r_k - dk
        z_k = self.xhat(t_k)  # x̂(t_k^-) = e^{-Ā Δ_k} x̂(r_k^-), as the encoder computes it
        d = self.bounds(t_k)
        z_D = self.scheme.decode(packet.indices, z_k, d, packet.alloc)
        self._update(z_k, z_D, self.scheme.post(d, packet.alloc), t_k, r_k)  # type: ignore[arg-type]
        self.received.append(bytes(data))
        return self.xhat_r.copy()
