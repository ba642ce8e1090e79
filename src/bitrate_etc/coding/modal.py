"""The modal coding scheme: per-block error bounds, bit allocation, quantizer, wire format.

Coordinates y = T⁻¹ x of the real block-diagonal form (:mod:`bitrate_etc.modal`). Encoder
and decoder keep one bound per block, d_g ≥ ‖(y − ŷ)_g‖₂, which between samples grows as

    d_g(t) = ‖e^{J_g (t − t_k)}‖₂ δ_g + ν_g (e^{μ_g (t − t_k)} − 1) / μ_g,   ν_g = ‖(T⁻¹)_g‖₂ ν,

and the ε-numerator (the quantity that replaces the paper's d_e in ε = d_e / (c √V_d)) is

    N(t) = ‖T‖₂ ‖d(t)‖₂ / √n    (so that ‖x_e‖₂ ≤ √n N(t), as ‖x_e‖₂ ≤ √n d_e for the paper).

**Quantizer.** Block g with p_g ≥ 1 bits per coordinate: the box [−w_g, w_g]^{m_g} around
ŷ_g, w_g = (1 + GUARD) d_g (it contains the ball with the hypercube quantizer's margin for
rounding, :func:`~bitrate_etc.coding.quantizer.guarded`), is cut into 2^{p_g} cells per
coordinate, with the hypercube quantizer's tie rule; after it the block's error is at most
√m_g w_g / 2^{p_g} in the 2-norm (exact for scalar blocks: w_g / 2^{p_g}). A block with
p_g = 0 is not sent; its bound carries over unchanged.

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

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import _numba
from .. import bounds as bd
from .._linalg import FloatArray
from ..checks import Check, CheckEntry, run_checks, t_m_cap_fix
from ..conditions import Condition, best_channel_condition
from ..errors import InvalidExperiment
from ..modal import ModalForm, modal_constants, modal_form, modal_growth_rate
from .base import Allocation, BestSpec, BitRequest, CodingScheme, Encoded, NoAllocation, wire_stop
from .quantizer import GUARD, cell, guarded, post_bound
from .quantizer import P_MAX as QUANTIZER_P_MAX
from .wire import pack_fields, unpack_fields

if TYPE_CHECKING:
    from ..bounds import PostCondition
    from ..design import Design

__all__ = ["MODAL_CHECKS", "ModalPacket", "ModalScheme", "modal_design"]

_MODAL_BITS_RULE = "p_k of (24)/(29) exists (Theorems IV.7(i), V.4(i))"

P_MAX = QUANTIZER_P_MAX  # a header byte per block; cells are exact for any p
#: The least block bound, relative to the largest. In exact arithmetic the modes do not
#: mix; in binary64, y = T⁻¹ x_e and the propagation of x_e by e^{Aτ} carry an absolute
#: error of a few ulps of the largest mode into every block, and a stable block beside a
#: fast unstable one (its bound shrinking like e^{−|λ| τ} while the other grows) is then
#: dominated by that rounding: measured 7e-16 of the largest block after 26 s, 70 times its
#: bound. 2^-40 covers the rounding of thousands of steps and binds only for such blocks.
#: That error reaches block g through T⁻¹: a rounding |δx_e| ≤ k u |x_e| of x_e = T y
#: becomes |δy_g| ≤ k u (|T⁻¹| |T| |y|)_g, so block g's floor is LEAK times
#: ‖(|T⁻¹| |T|)_g‖₂ (:func:`leak_factors`, at least 1) times the largest block: with entries
#: of A up to 2.4e4 (κ(T) = 2e4) the rounding of y = T⁻¹ x_e put a small block 4e-12 of the
#: largest out of its box of 2^-40 (docs/reliability.md).
LEAK = 2.0**-40


def leak_factors(form: ModalForm) -> FloatArray:
    """‖(|T⁻¹| |T|)_g‖₂ per block g (its rows of |T⁻¹| |T|): how much of a rounding of x_e,
    relative to |x_e| componentwise, the block's coordinates y_g = (T⁻¹ x_e)_g can hold,
    relative to |y|."""
    C = np.abs(form.Tinv) @ np.abs(form.T)
    return np.array([max(1.0, float(np.linalg.norm(C[a:b, :], 2))) for a, b in form.blocks])


def _floored(d: FloatArray, leak: FloatArray) -> FloatArray:
    """The block bounds with block g at least ``leak[g]`` (LEAK times its
    :func:`leak_factors`) times the largest: of one point (1-D), or of every row (R × G)."""
    if d.shape[-1] <= 1:
        return d
    if d.ndim == 1:
        return np.maximum(d, leak * float(np.max(d)))
    return np.maximum(d, leak * d.max(axis=-1, keepdims=True))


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


def _kernels() -> Any:
    """The compiled kernels (:mod:`bitrate_etc.coding._modal_kernels`) where they run now
    (:func:`bitrate_etc._numba.available` and :func:`~bitrate_etc._numba.ready`), else
    ``None`` (the reference below, the same values)."""
    if not _numba.available():
        return None
    from . import _modal_kernels as K

    return K if _numba.ready(K) else None


class ModalScheme(CodingScheme):
    """The modal coding scheme (shared by both ends): per-block bounds in the real
    block-diagonal form of A."""

    name = "modal"
    uses_best = True
    needs_exact_flow = True
    inf_needs_boxes = True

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
        #: ‖T_(i,g)‖₂, row i of T on block g's columns: ‖x_e‖∞ ≤ max_i (T_rows d)_i
        self.T_rows = np.array(
            [[float(np.linalg.norm(form.T[i, a:b])) for a, b in form.blocks] for i in range(n)]
        )
        self.has_nu = nu > 0
        #: each block's floor relative to the largest block (:func:`_floored`)
        self.leak = LEAK * leak_factors(form)
        self._m_int = [int(v) for v in self.sizes]
        self._sqrt_m_list = [math.sqrt(v) for v in self.sizes]
        self._first = [self._first_step(g) for g in range(self.G)]
        # the same for the compiled greedy (coding._modal_kernels)
        self._kernel_args = (
            np.array(self._m_int, dtype=np.int64),
            np.array(self._sqrt_m_list, dtype=float),
            np.array(self._first, dtype=np.int64),
        )
        self.header_bytes = self.G
        #: μ̄, the rate that the modal Lemma IV.1 constants use in place of ‖A‖₂
        self.mu_bar = modal_growth_rate(form)

    # ------------------------------------------------------------------ bounds
    def initial(self, de0: float) -> FloatArray:
        """d_g(t0) from the paper's common knowledge ‖x_e(t0)‖∞ ≤ d_e(t0)."""
        return de0 * np.array(self.form.rows_Tinv_l1)

    def dist(self, tau: float) -> FloatArray:
        """ν_g ∫₀^τ e^{μ_g s} ds ≥ ν_g ∫₀^τ ‖e^{J_g s}‖ ds (increasing in τ): each block's
        :func:`bitrate_etc.bounds.nu_term` (compiled where :func:`_kernels`:
        :func:`bitrate_etc.coding._modal_kernels.nu_terms`, the same values)."""
        if not self.has_nu or tau <= 0.0:
            return np.zeros(self.G)
        K = _kernels()
        if K is not None:
            out: FloatArray = K.nu_terms(self.nu_g, self.mu_g, float(tau), bd.NU_LOG_DOMAIN)
            return out
        pairs = zip(self.nu_g, self.mu_g, strict=True)
        return np.array([bd.nu_term(nu, mu, tau) for nu, mu in pairs])

    def dist_rows(self, taus: FloatArray) -> FloatArray:
        """:meth:`dist` at every τ of ``taus``, as an (R, G) array (compiled where
        :func:`_kernels`: :func:`~._modal_kernels.nu_terms_rows`, the
        same values)."""
        ts = np.asarray(taus, dtype=float)
        K = _kernels()
        if K is not None:
            out: FloatArray = K.nu_terms_rows(self.nu_g, self.mu_g, ts, bd.NU_LOG_DOMAIN)
            return out
        return np.array([self.dist(t) for t in ts.tolist()]).reshape(ts.size, self.G)

    def range_end(self) -> tuple[float, str]:
        ends = [bd.nu_term_end(nu, mu) for nu, mu in zip(self.nu_g, self.mu_g, strict=True)]
        g = int(np.argmin(ends))
        what = (
            f"the modal bound's nu-term nu_g (e^(mu_g tau) - 1)/mu_g of block {g + 1} of "
            f"{self.G} (mu_g = {self.mu_g[g]:.6g}, the log-norm of its J_g; nu_g = "
            f"{self.nu_g[g]:.6g})"
        )
        return float(ends[g]), what

    def bounds(self, gn: FloatArray, delta: FloatArray, tau: float) -> FloatArray:
        """d(t) from the block norms gn = ‖e^{J_g τ}‖₂ and δ = d(t_k), each at least
        :data:`LEAK` of the largest (:func:`_floored`)."""
        return _floored(gn * delta + self.dist(tau), self.leak)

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
        with np.errstate(over="ignore"):  # +inf beyond binary64: it certifies nothing
            up_a = gna * np.exp(np.maximum(self.mu_g, 0.0) * h)
            up_b = gnb * np.exp(np.maximum(self.mu_neg, 0.0) * h)
        return _floored(np.minimum(up_a, up_b) * delta + self.dist(tau_b), self.leak)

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

    def greedy(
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

        Returns (alloc or None, the weighted numerator reached). Compiled where
        :func:`_kernels` (:mod:`bitrate_etc.coding._modal_kernels`,
        the same arithmetic); this is its reference.
        """
        K = _kernels()
        if K is not None:
            found, got, reached = K.greedy(
                np.array(d, dtype=float),
                np.ones(self.G) if weights is None else np.array(weights, dtype=float),
                float(target), math.inf if budget is None else float(budget), fill,
                self.scale, *self._kernel_args, P_MAX, GUARD,
            )  # fmt: skip
            return (tuple(got.tolist()) if found else None), float(reached)
        G = self.G
        wl = [1.0] * G if weights is None else [float(v) for v in weights]
        dl = [float(v) for v in d]
        ml = self._m_int
        sm = self._sqrt_m_list
        first = self._first
        alloc = [0] * G
        sq = [(wl[g] * dl[g]) * (wl[g] * dl[g]) for g in range(G)]  # exactly rounded squares
        total = sum(sq)
        spent = 0
        lim = math.inf if budget is None else budget
        q = target / self.scale
        t2 = q * q if target < math.inf else math.inf
        # each block's next step (its gain per bit, cost and new bound; None: no step),
        # which changes only when the block takes it
        nxt = [self._next_step(g, 0, sq[g], sm[g] * wl[g] * dl[g], first, ml) for g in range(G)]
        while True:
            if not fill and total <= t2:
                return tuple(alloc), self.scale * math.sqrt(max(total, 0.0))
            best_g, best_gain = -1, 0.0
            for g in range(G):
                step = nxt[g]
                if step is None or spent + step[1] > lim:
                    continue
                if step[0] > best_gain:
                    best_g, best_gain = g, step[0]
            if best_g < 0:
                reached = self.scale * math.sqrt(max(total, 0.0))
                if fill or total <= t2:
                    return tuple(alloc), reached
                return None, reached
            g = best_g
            _gain, cost, new = nxt[g]  # type: ignore[misc]
            alloc[g] = alloc[g] + 1 if alloc[g] > 0 else first[g]
            spent += cost
            sq[g] = new * new
            total = sum(sq)
            nxt[g] = self._next_step(g, alloc[g], sq[g], sm[g] * wl[g] * dl[g], first, ml)
            if fill:
                spent = self._skip_periods(alloc, sq, nxt, spent, lim, wl, dl)
                total = sum(sq)

    def _skip_periods(
        self,
        alloc: list[int],
        sq: list[float],
        nxt: list[tuple[float, int, float] | None],
        spent: int,
        lim: float,
        wl: Sequence[float],
        dl: Sequence[float],
    ) -> int:
        """The greedy's next whole rounds of steps at once, the same steps it would take
        one by one; returns the bits spent after them.

        After its first step a block's bound with p bits per coordinate is 2^-p times one
        number and its gain per bit 4^-p times another (post_bound scales by a power of
        two, exactly in binary64's normal range). Take the blocks whose gain is above a
        quarter of the largest, all past their first step: each is the best exactly once
        in every round of steps, in one order, and a round divides each one's gain by 4.
        The rounds go on, as the greedy's own steps, while every other block's gain stays
        below theirs, within the budget, P_MAX and the normal range."""
        live = [g for g in range(self.G) if nxt[g] is not None]
        if not live:
            return spent
        gain = {g: nxt[g][0] for g in live}  # type: ignore[index]
        top = max(gain.values())
        cycle = [g for g in live if gain[g] > 0.25 * top]
        if any(alloc[g] == 0 for g in cycle):
            return spent
        low = min(gain[g] for g in cycle)
        rest = max((gain[g] for g in live if g not in cycle), default=0.0)
        per = sum(self._m_int[g] for g in cycle)
        rounds = int((lim - spent) // per) if math.isfinite(lim) else P_MAX
        rounds = min(rounds, min(P_MAX - 1 - alloc[g] for g in cycle))
        # every bound, gain and square stays above 2^-900 (exact scaling, no subnormals)
        tiny = min(low, min(sq[g] for g in cycle))
        rounds = min(rounds, max(0, (math.frexp(tiny)[1] + 900) // 2 - 1))
        # round r (from 0) picks from the cycle while rest < low / 4^r
        while rounds > 0 and not rest < math.ldexp(low, -2 * (rounds - 1)):
            rounds = min(rounds - 1, max(0, (math.frexp(low)[1] - math.frexp(rest)[1]) // 2 + 1))
        if rounds < 1:
            return spent
        for g in cycle:
            alloc[g] += rounds
            sq[g] = math.ldexp(sq[g], -2 * rounds)
            scaled = self._sqrt_m_list[g] * wl[g] * dl[g]
            nxt[g] = self._next_step(g, alloc[g], sq[g], scaled, self._first, self._m_int)
        return spent + rounds * per

    @staticmethod
    def _next_step(
        g: int, p0: int, sq: float, scaled: float, first: Sequence[int], ml: Sequence[int]
    ) -> tuple[float, int, float] | None:
        """Block g's next greedy step from p0 bits per coordinate: (the decrease of
        (w_g d_g)² per bit, its cost in bits, the block's new bound), or None when the
        block's bound is 0 or it is at P_MAX. ``scaled`` = √m_g w_g d_g."""
        if sq == 0.0:
            return None
        p1 = p0 + 1 if p0 > 0 else first[g]
        if p1 > P_MAX:
            return None
        cost = ml[g] * (p1 - p0)
        new = post_bound(scaled, p1)
        return (sq - new * new) / cost, cost, new

    def best(self, d: FloatArray, budget: int, weights: FloatArray | None = None) -> float:
        """The smallest weighted numerator any allocation of ``budget`` bits reaches."""
        return self.greedy(d, 0.0, budget, weights, fill=True)[1]

    def quantize(
        self, error: FloatArray, d: FloatArray, alloc: Sequence[int]
    ) -> tuple[list[int], float, FloatArray]:
        """Cell indices of y = T⁻¹ x_e (x_e = x − center) in the boxes of half-width
        (1 + GUARD) d_g.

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
            half = guarded(float(d[g]))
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
            y[a:b] = y[a:b] + guarded(float(d[g])) * np.ldexp(num, -p)
        out: FloatArray = self.form.T @ y
        return out

    # ------------------------------------------------------------------ the contract
    def box(self, Phi: FloatArray, delta: Any, tau: float) -> FloatArray:
        """d(t) per block from Φ = e^{Aτ} and δ."""
        return self.bounds(self.form.block_norms(Phi), delta, tau)

    def point_values(
        self, Phi: FloatArray, Phi_inf: float, delta: Any, tau: float, best: BestSpec | None
    ) -> tuple[float, float, Any]:
        """N(t), the N of the best allocation of n·p̄ bits, and the block norms."""
        gn = self.form.block_norms(Phi)
        dv = self.bounds(gn, delta, tau)
        de = self.numerator(dv)
        b = self.best(dv, best.budget, best.weights) if best is not None else 0.0
        return de, b, gn

    def step_sup(
        self, a: Any, b: Any, delta: Any, tau_b: float, h: float, best: BestSpec | None
    ) -> tuple[float, float]:
        """Per-block sup bounds (:meth:`sup_bounds`); N and the best-allocation N are
        monotone in the block bounds."""
        dsup = self.sup_bounds(a.aux, b.aux, delta, tau_b, h)
        up = self.best(dsup, best.budget, best.weights) if best is not None else 0.0
        return self.numerator(dsup), up

    def rows_bounds(
        self, Phis: FloatArray, deltas: Sequence[Any], counts: Sequence[int], taus: FloatArray
    ) -> FloatArray:
        """:meth:`bounds` on every output row, as an (R, G) array: the rows of segment s
        (``counts[s]`` of them) from its δ_s, their Φ and τ."""
        n = self.form.T.shape[0]
        D = self.form.block_norms_rows(np.asarray(Phis, dtype=float).reshape(-1, n, n))
        i = 0
        for delta, m in zip(deltas, counts, strict=True):
            D[i : i + m] *= np.asarray(delta, dtype=float)
            i += m
        if self.has_nu:
            D += self.dist_rows(taus)
        return _floored(D, self.leak)

    def rows_numerator(
        self, Phis: FloatArray, deltas: Sequence[Any], counts: Sequence[int], taus: FloatArray
    ) -> FloatArray:
        return self._rows_numerator(self.rows_bounds(Phis, deltas, counts, taus))

    def _rows_numerator(self, D: FloatArray) -> FloatArray:
        """:meth:`numerator` of every row of the block bounds D."""
        out: FloatArray = self.scale * np.sqrt(np.einsum("ij,ij->i", D, D))
        return out

    def rows_columns(
        self, Phis: FloatArray, deltas: Sequence[Any], counts: Sequence[int], taus: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """N and the bound on ‖x_e‖∞ from one :meth:`rows_bounds`."""
        D = self.rows_bounds(Phis, deltas, counts, taus)
        return self._rows_numerator(D), self._rows_inf_bound(D)

    def channel_condition(self, cond: PostCondition, pbar: int) -> Condition:
        """The channel condition with ε_best of the greedy allocation in its own term."""
        return best_channel_condition(cond)

    def post_growth(self, growth_T_M: float) -> float:
        """1: the growth over T_M is folded into ψ by the weights e^{μ_g⁺ T_M}."""
        return 1.0

    def best_weights(self, trigger: str, T_M: float) -> FloatArray | None:
        return self.delayed_weights(T_M) if trigger == "delayed" else None

    def check_policy(self, bits: Any) -> None:
        if bits not in (None, "minimum", "max"):
            raise InvalidExperiment(
                f"the modal quantizer allocates its own bits; `simulation.bits` = {bits!r} is "
                'not supported (use "minimum" or "max")',
                parameter="simulation.bits",
            )

    def allocate(self, box: Any, req: BitRequest) -> Allocation:
        """The fewest bits (greedy, per block) that meet the trigger's post-transmission
        condition (docs/theory/modal-quantizer.md, §5):

        * finite (20): ε(t_k) ≤ 1;  bounded (24): ε(t_k) ≤ ρ_T(b(t_k));
        * delayed (29): e^{βT_M/2} ε_w(t_k) + α(T_M) ≤ ρ_T(b̃(T_M, b(t_k), ε(t_k^-))), with
          ε_w weighted by e^{μ_g⁺ T_M}.

        The ``"max"`` policy spends the whole n·p̄ budget on the best allocation instead.
        """
        cond = req.cond
        room = cond.room(req.b, req.eps)
        if not room > 0.0:
            raise NoAllocation(
                "bits_exist",
                _MODAL_BITS_RULE,
                f"transmission {req.k} at t = {req.t:.9g}: no allocation meets the "
                f"post-transmission condition of the {req.trigger} trigger (its right side is "
                f"{room:.6g} <= 0); the run stops here",
            )
        target = req.root * room / cond.weight  # in units of the numerator N
        alloc, _reached = self.greedy(box, target, req.budget, req.weights)
        if alloc is None:
            if req.budget is None:  # the finite trigger: only the header's P_MAX limits
                raise wire_stop(req.k, req.t, P_MAX + 1)
            raise NoAllocation(
                "bits_exist",
                _MODAL_BITS_RULE,
                f"transmission {req.k} at t = {req.t:.9g}: no allocation of n*pbar = "
                f"{req.budget} bits meets the post-transmission condition (the channel "
                "trigger should have fired earlier); the run stops here",
            )
        min_bits = self.payload_bits(alloc)
        if getattr(req.policy, "name", None) == "max" and req.budget is not None:
            filled, _ = self.greedy(box, target, req.budget, req.weights, fill=True)
            alloc = filled if filled is not None else alloc
        return Allocation(tuple(alloc), max(alloc), min_bits, self.payload_bits(alloc))

    def encode(self, error: FloatArray, box: Any, alloc: Sequence[int]) -> Encoded:
        idx, excess, residual = self.quantize(error, box, alloc)
        return Encoded(tuple(idx), residual, excess if excess > 1e-9 * float(np.max(box)) else None)

    def pack(self, alloc: Sequence[int], indices: Sequence[int]) -> bytes:
        return ModalPacket(alloc=tuple(int(p) for p in alloc), indices=tuple(indices)).to_bytes(
            self.sizes
        )

    def unpack(self, data: bytes) -> tuple[tuple[int, ...], tuple[int, ...]]:
        pkt = ModalPacket.from_bytes(bytes(data), self.sizes)
        return pkt.alloc, pkt.indices

    def payload_bits(self, alloc: Sequence[int]) -> int:
        return sum(p * m for p, m in zip(alloc, self.sizes, strict=True))

    inf_bound_text = (
        "max_i sum_g ||T_(i,g)||_2 d_g(t): the per-block bounds ||(T^-1 x_e)_g||_2 <= d_g(t) "
        "in the state coordinates"
    )

    def inf_bound_rows(
        self,
        N: FloatArray,
        Phis: FloatArray,
        deltas: Sequence[Any],
        counts: Sequence[int],
        taus: FloatArray,
    ) -> FloatArray:
        """‖x_e‖∞ ≤ max_i Σ_g ‖T_(i,g)‖₂ d_g(t): x_e = T ξ with ‖ξ_g‖₂ ≤ d_g, and
        |x_e,i| ≤ Σ_g ‖T_(i,g)‖₂ ‖ξ_g‖₂ (Cauchy-Schwarz on row i of T, block g's columns)."""
        return self._rows_inf_bound(self.rows_bounds(Phis, deltas, counts, taus))

    def _rows_inf_bound(self, D: FloatArray) -> FloatArray:
        """max_i Σ_g ‖T_(i,g)‖₂ D_g on every row of the block bounds D."""
        out: FloatArray = (D @ self.T_rows.T).max(axis=1) if len(D) else np.empty(0)
        return out

    def periodic_alloc(self, h: float, beta: float, pbar: int) -> tuple[int, ...] | None:
        """Per block: 0 bits where ‖e^{J_g h}‖₂ e^{βh/2} ≤ 1, else
        ⌈log2(√m_g ‖e^{J_g h}‖₂ e^{βh/2} (1 + GUARD))⌉."""
        out = []
        for G, m in zip(self.form.block_expm_norms(h), self.sizes, strict=True):
            f = G * math.exp(beta * h / 2.0)
            if f <= 1.0:
                out.append(0)
            else:
                out.append(max(1, math.ceil(math.log2(math.sqrt(m) * f * (1.0 + GUARD)) - 1e-12)))
        if max(out) > pbar:
            return None
        return tuple(out)

    def initial_alloc(self, de0: float, target: float, budget: int) -> tuple[int, ...] | None:
        alloc, _ = self.greedy(self.initial(de0), target, budget)
        return alloc


# ============================================================================ the design


class _ModalQuantities:
    """The modal design's quantities: the paper's design with the modal constants."""

    def __init__(self, design: Design) -> None:
        self.design = design
        self.form = modal_form(design.A)
        self.k = modal_constants(design.constants, self.form)
        self.scheme = ModalScheme(self.form, design.nu, design.n)
        self.g1 = bd.gamma1(self.k, 1.0, 1.0)
        self.root0 = design.c * math.sqrt(design.Vd0)
        self.d0 = self.scheme.initial(design.de0)
        self.eps0 = self.scheme.numerator(self.d0) / self.root0
        self.budget = design.n * design.pbar


def _modal_gamma1_positive(q: _ModalQuantities) -> Check:
    return Check(
        name="modal_gamma1_positive",
        rule="Lemma IV.2(i), modal constants",
        value=q.g1,
        limit=0.0,
        relation=">",
        ok=q.g1 > 0,
        detail=f"Gamma1(1,1) = {q.g1:.6g} with the modal constants is not positive",
    )


def _modal_h_ch_t0(q: _ModalQuantities) -> Check:
    d = q.design
    eps_best0 = q.scheme.best(q.d0, q.budget) / q.root0
    rho0 = bd.post_condition(q.k, "bounded").room(d.b0, d.eps0)  # ρ_T(b(t0))
    return Check(
        name="modal_h_ch_t0",
        rule="Theorem IV.7, modal channel trigger at t0",
        value=eps_best0,
        limit=rho0,
        relation="<=",
        ok=eps_best0 <= rho0,
        detail=f"the best allocation of n*pbar = {q.budget} bits leaves eps = {eps_best0:.6g} "
        f"> rho_T(b(t0)) = {rho0:.6g} at t0: raise `channel.pbar`",
    )


def _modal_T_M_bound(q: _ModalQuantities) -> Check:
    d = q.design
    cap = min(q.g1, d.T, bd.T_star(q.k))
    return Check(
        name="modal_T_M_bound",
        rule="Assumption (A), modal constants",
        value=d.T_M,
        limit=cap,
        relation="<",
        ok=cap > d.T_M,
        detail=f"T_M = {d.T_M:.6g} is not below min(Gamma1(1,1), T, T*) = {cap:.6g} with "
        "the modal constants; "
        + t_m_cap_fix(
            q.g1, d.T, bd.T_star(q.k), d.T_M, d.T_M if d.T_M_rule.startswith("given") else "auto"
        ),
    )


def _modal_theorem_V4_t0(q: _ModalQuantities) -> Check:
    d = q.design
    bt0 = bd.btilde(q.k, d.T_M, d.b0, q.eps0)
    g1_0 = bd.gamma1(q.k, min(d.b0, 1.0), q.eps0)
    return Check(
        name="modal_theorem_V4_t0",
        rule="proof of Theorem V.4(iii) at k = 0, modal constants",
        value=bt0,
        limit=1.0,
        relation="<=",
        ok=bt0 <= 1.0,
        detail=f"btilde(T_M, b(t0), eps(t0)) = {bt0:.6g} exceeds 1 with the modal eps(t0) = "
        f"{q.eps0:.6g} (the modal bound of the initial box is larger than the box by up "
        f"to kappa(T) = {q.form.kappa:.3g}); the largest T_M that would do is "
        f"Gamma1(b(t0), eps(t0)) = {g1_0:.6g}",
    )


def _modal_hbar_ch_t0(q: _ModalQuantities) -> Check:
    """(28) at t0: the best allocation of n·p̄ bits meets (29), weights e^{μ_g⁺ T_M}."""
    d = q.design
    cond = bd.post_condition(q.k, "delayed", d.T_M, 1.0)
    psi0 = q.scheme.best(q.d0, q.budget, q.scheme.delayed_weights(d.T_M)) / q.root0
    room0 = cond.room(d.b0, q.eps0)
    return Check(
        name="modal_hbar_ch_t0",
        rule="Theorem V.4, modal channel trigger at t0",
        value=cond.weight * psi0,
        limit=room0,
        relation="<=",
        ok=cond.holds(psi0, d.b0, q.eps0),
        detail=f"the best allocation of n*pbar = {q.budget} bits leaves "
        f"e^(beta T_M/2) eps_w = {cond.weight * psi0:.6g} above rho_T(btilde(T_M, b, "
        f"eps)) - alpha(T_M) = {room0:.6g} at t0: raise `channel.pbar` or lower T_M",
    )


_DELAYED = frozenset({"delayed"})

#: The modal scheme's own assumptions, checked after the paper's (:func:`modal_design`).
MODAL_CHECKS: tuple[CheckEntry, ...] = (
    CheckEntry(_modal_gamma1_positive, "quantizer.kind"),
    CheckEntry(_modal_h_ch_t0, "channel.pbar", frozenset({"bounded"})),
    CheckEntry(_modal_T_M_bound, "channel.T_M", _DELAYED),
    CheckEntry(_modal_theorem_V4_t0, "channel.T_M", _DELAYED),
    CheckEntry(_modal_hbar_ch_t0, "channel.pbar", _DELAYED),
)


def modal_design(design: Design, *, strict: bool = True) -> Design:
    """The same design (plant, K, Q, β, V_d, T, p̄, channel, x(t0), d_e(t0)) with the modal
    coding scheme: the Lemma IV.1 constants of :func:`~bitrate_etc.modal.modal_constants`
    (Γ1(1,1) and T* follow from them), and :data:`MODAL_CHECKS` on top of the paper's.

    T is kept (any T > 0 is admissible in Theorems IV.7 and V.4), so both quantizers run
    under the same design parameters.
    """
    q = _ModalQuantities(design)
    extra = run_checks(MODAL_CHECKS, q, design.trigger, strict)
    return dataclasses.replace(
        design, constants=q.k, coding=q.scheme, checks=(*design.checks, *extra)
    )
