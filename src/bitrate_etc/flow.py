"""Exact propagation of the closed loop between events.

Between receptions the loop is linear in the augmented state z = (x, x_e, w), the plant
state, the encoding error x_e = x − x̂ of (5b) and the exosystem:

    dx/dt = Ā x − B K x_e + E w,   dx_e/dt = A x_e + E w,   dw/dt = S w,

so z(t + τ) = e^{Mτ} z(t) with M = [[Ā, −BK, E], [0, A, E], [0, 0, S]]; the controller
state is x̂ = x − x_e. V comes from x and the quantizer gets x_e, each kept to its own
relative precision however the quantization box compares with the state (x − x̂ formed
from two nearly equal numbers would lose the digits of a small box; x_e + x̂ those of a
small state inside a large box). Since x̂ obeys dx̂/dt = Ā x̂ alone, the x rows of e^{Mτ}
are [e^{Āτ}, e^{Aτ} − e^{Āτ}, W(τ)] with W(τ) the x_e rows' own w block; every e^{Mτ} the
flow forms by expm or by products keeps that identity (:meth:`LinearFlow._tie`). The
middle block of e^{Mτ} is e^{Aτ}, which also propagates Φ(t) = e^{A(t − t_k)} for the
hypercube bound
d_e(t) = ‖Φ(t)‖∞ δ_k + ν/‖A‖ (e^{‖A‖(t−t_k)} − 1) of (26a).

:class:`LinearFlow` factors the matrix exponentials once per loop: a ladder of
dyadic steps e^{M h_top 2^{-j}} and, per level, the powers e^{M k h_j}, k ≤ BATCH (the
event detector's batches), shared by every flow of the same M; the Taylor polynomial of
e^{Mσ} for short steps of any length (:meth:`LinearFlow.step`, truncated below rounding); the
two levels of powers of the output grid's step (:meth:`LinearFlow.rows`, also shared); and a
cache of other steps. It also holds the quadratic forms whose values bound V's
derivatives on an interval (used to certify that no crossing is skipped).
"""

from __future__ import annotations

import bisect
import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg import expm

from ._jit_layout import F_EXP_HALF, F_H, F_H2_8, F_HALF, F_K4, F_Q_RATIO, STEP_ROWS, UNUSED
from ._linalg import (
    SLICES_BELOW,
    FloatArray,
    Memo,
    factorization,
    gamma_k,
    inf_norm_row,
    inf_norms,
)
from .coding.base import BestSpec
from .disturbance import Disturbance

if TYPE_CHECKING:
    from .design import Design

__all__ = ["Batch", "LinearFlow", "ModalWeight", "Point"]

#: levels of the ladder above its natural scale (16 / ‖M‖, or one time unit of the flow in
#: a norm where it is nearly normal): a quiet stretch is walked in steps up to 2^HEADROOM
#: times that scale when the certificate accepts them (every step is still certified)
HEADROOM = 8
LEVELS = 60 + HEADROOM  # dyadic levels: the natural scale / 2^59 is below 2e-18 of it
BATCH = 32  # points of one vectorized batch of dyadic steps (a power of 2)
_TAYLOR_MAX = 24  # highest degree of the Taylor polynomial of e^{Mσ}


def coarsest_level(h: Callable[[int], float], growth_log: Callable[[float], float]) -> int:
    """The coarsest ladder level j ≥ 0 a walk may use: the headroom above the natural scale
    (level HEADROOM) reaches only as far as a batch's longest exponential e^{M BATCH h_j}
    keeps ``growth_log`` (an upper bound of ln ‖e^{Mτ}‖₂) at most 200, far inside binary64;
    the natural scale itself is always allowed."""
    j = HEADROOM
    while j > 0 and growth_log(BATCH * h(j - 1)) <= 200.0:
        j -= 1
    return j


def _taylor_reach() -> list[float]:
    """x_m = the largest x = ‖Mσ‖∞ with x^{m+1}/(m+1)! e^{2x} ≤ 1e-17 (the remainder of the
    degree-m polynomial, relative to ‖e^{Mσ}‖ ≥ e^{−x}), for m = 0.._TAYLOR_MAX."""
    out = []
    for m in range(_TAYLOR_MAX + 1):
        lo, hi = 0.0, 4.0
        for _ in range(60):
            x = 0.5 * (lo + hi)
            r = math.exp((m + 1) * math.log(x) - math.lgamma(m + 2) + 2.0 * x)
            lo, hi = (x, hi) if r <= 1e-17 else (lo, x)
        out.append(lo)
    return out


_REACH = _taylor_reach()


def _exp(x: float) -> float:
    """e^x, +inf beyond binary64 (a bound that large certifies nothing, and says so)."""
    return math.exp(x) if x < 709.0 else math.inf


def _expm1(x: float) -> float:
    """e^x − 1, +inf beyond binary64."""
    return math.expm1(x) if x < 709.0 else math.inf


def _exps(x: float | FloatArray) -> float | FloatArray:
    """:func:`_exp` of a float or an array."""
    with np.errstate(over="ignore"):
        return np.exp(x)


def _taylor_degree(x: float) -> int:
    """The least degree m ≥ 1 whose Taylor remainder is below rounding at ‖Mσ‖∞ = x."""
    return bisect.bisect_left(_REACH, x, lo=1)


@dataclass(slots=True)
class Point:
    """The loop at one instant, with what the trigger and its certificate need."""

    t: float
    z: FloatArray
    Phi: FloatArray  # e^{A (t - t_ref)}
    V: float
    dV: float
    d2V: float
    z2: float  # ||z||_2^2
    Phi_inf: float
    Vd: float
    de: float  # the ε-numerator N of the coding scheme (the hypercube: d_e of (26a))
    d3V: float = float("nan")  # V''' (exact flows only)
    #: the scheme's N of the best allocation of n·p̄ bits (schemes with ``uses_best``), and
    #: its data for :meth:`~bitrate_etc.coding.base.CodingScheme.step_sup`
    de_best: float = 0.0
    aux: Any = None
    #: the row of Φ with the largest absolute sum (−1: not computed)
    imax: int = -1
    #: a bound on the rounding of V as computed here
    #: (:func:`~bitrate_etc._linalg.quadratic_form_rounding`): the certificate's margin
    #: covers it, so that the exact V of the state stays below V_d (0: not computed)
    Vr: float = 0.0
    #: ‖W z‖² in the norm of each of the flow's :class:`ModalWeight` s (empty: the bound
    #: of V'''' uses ``z2`` alone)
    w2: tuple[float, ...] = ()


class _NoNumerator:
    """The scheme of :meth:`LinearFlow.smooth_view`: N = 0 at every point."""

    def point_values(
        self, Phi: FloatArray, Phi_inf: float, delta: Any, tau: float, best: BestSpec | None
    ) -> tuple[float, float, Any]:
        return 0.0, 0.0, None


_NO_NUMERATOR = _NoNumerator()


def taylor_sup(fa: float, dfa: float, fb: float, dfb: float, L: float, h: float) -> float:
    """An upper bound of a C² function f on [t_a, t_b] (h = t_b − t_a) with |f''| ≤ L from
    its values and slopes at both ends: the Taylor bounds from each end are convex, so on
    each half of the step their largest value is at the half's ends,
    max(f_a, f_a + f'_a h/2 + L h²/8, f_b, f_b − f'_b h/2 + L h²/8)."""
    q = L * h * h / 8.0
    return max(fa, fa + 0.5 * dfa * h + q, fb, fb - 0.5 * dfb * h + q)


@dataclass(frozen=True)
class StepFactors:
    """What the batched certificate needs of the steps' lengths h alone, a column per
    step, computed once per batch shape: ``per_step``'s rows (their positions F_* of
    :mod:`bitrate_etc._jit_layout`, read by the numpy certificate and the compiled one)
    are h / 2, h² / 8, e^{‖A‖∞ h / 2}, q / (1 − q) with q = ‖A²‖∞ h² / 8 (q itself where
    ``interp`` is false), ‖H4‖ e^{2 max(μ, 0) h} h² / 8 and h; ``k4w_rows`` the same bound
    of V'''' in each weighted norm (:class:`ModalWeight`), a row per weight."""

    interp: bool  # q < 1/2 on every step: the interpolation bound applies
    per_step: FloatArray
    k4w_rows: FloatArray
    #: the block bound's e^{μ_g⁺ h} (m × 1 or m × steps) and e^{μ⁺_max h}(e^{ē h} − 1)
    #: (:meth:`BlockBound.sup4_rows`; None without a block bound)
    blk_growth: FloatArray | None = None
    blk_c: float | FloatArray = 0.0


@dataclass(slots=True)
class Batch:
    """The loop at t_a + k h, k = 0..count (index 0 is the start point), as arrays."""

    t: FloatArray
    Z: FloatArray
    Phi: FloatArray
    V: FloatArray
    dV: FloatArray
    d2V: FloatArray
    d3V: FloatArray
    z2: FloatArray
    Phi_inf: FloatArray
    Vd: FloatArray
    grow: FloatArray | None  # the ν-term of d_e (None: ν = 0)
    de: FloatArray
    h: float | FloatArray  # the steps' lengths (one float when they are equal)
    hc: StepFactors
    Vr: FloatArray  # the rounding bound of V (Point.Vr)
    w2: FloatArray  # ‖W z‖² per weight (rows) and point (Point.w2)

    def point(self, i: int) -> Point:
        return Point(
            t=float(self.t[i]),
            z=self.Z[i].copy(),
            Phi=self.Phi[i].copy(),
            V=float(self.V[i]),
            dV=float(self.dV[i]),
            d2V=float(self.d2V[i]),
            z2=float(self.z2[i]),
            Phi_inf=float(self.Phi_inf[i]),
            Vd=float(self.Vd[i]),
            de=float(self.de[i]),
            d3V=float(self.d3V[i]),
            Vr=float(self.Vr[i]),
            w2=tuple(self.w2[:, i].tolist()),
        )


def _inverse_error(T: FloatArray, W: FloatArray) -> float | None:
    """‖F‖₂ bounded from above, F = W T − I for a basis T and its computed inverse W (the
    product's own rounding below N eps |W||T|); ``None`` where the basis cannot help: the
    rounding of W z reaches 1e-3 of it (or W is beyond binary64), or ‖F‖ > 1e-4."""
    N = T.shape[0]
    eps = float(np.finfo(float).eps)
    aT, aW = np.abs(T), np.abs(W)
    if not N * eps * float(np.linalg.norm(aW, 2)) * float(np.linalg.norm(T, 2)) < 1e-3:
        return None
    f = float(np.linalg.norm(W @ T - np.eye(N), 2) + N * eps * np.linalg.norm(aW @ aT, 2))
    return f if f <= 1e-4 else None


def _gram(W: FloatArray) -> tuple[FloatArray, float]:
    """G = fl(WᵀW) of the rows W and G_err: ‖W z‖² = zᵀ (WᵀW) z, evaluated as the quadratic
    form of G, is within γ_{N²+1} |z|ᵀ|G||z| + γ_N |z|ᵀ|W|ᵀ|W||z| ≤ G_err ‖z‖² of the exact
    value (the computed ‖z‖² within γ_{N²+1} of its own)."""
    N = W.shape[1]
    G = W.T @ W
    nW = float(np.linalg.norm(np.abs(W), 2))
    G_err = (gamma_k(N * N + 1) * float(np.linalg.norm(np.abs(G), 2)) + gamma_k(N) * nW * nW) * (
        1.0 + 4.0 * gamma_k(N * N + 1)
    )
    return G, G_err


@dataclass(frozen=True)
class ModalWeight:
    """A norm ‖W z‖ in which M is nearly normal, for the bound of V'''' on a step.

    The certificate bounds sup |V''''| = sup |zᵀ H4 z| on a step from z(t_a). In the
    2-norm that is ‖H4‖ e^{2 μ h} ‖z(t_a)‖², μ the log-norm of M; where M is far from
    normal (a large gain K couples x and x_e) μ is orders of magnitude above the real
    parts of M's eigenvalues and the bound is useless beyond tiny steps. With a basis T
    and w = T⁻¹ z exactly, V'''' = wᵀ (Tᵀ H4 T) w and d‖w‖²/dt = 2 wᵀ (T⁻¹ M T) w, so
    sup |V''''| ≤ ``H4`` e^{2 max(``mu``, 0) h} ‖w(t_a)‖², with ``mu`` ≥ the log-norm of
    T⁻¹ M T. Two bases (:meth:`all_of`): the Cholesky factor of a Lyapunov solution
    (:meth:`lyapunov`: ``mu`` ≤ α, a little above the eigenvalues' real parts, and a
    moderate condition number) and the real eigenvector basis (:meth:`eigen`: ``mu`` at
    the eigenvalues' real parts, but ill-conditioned where M is far from normal). ``W``
    is the computed inverse of T; with F = W T − I, T⁻¹ M T = (I + F)⁻¹ W M T and
    ‖T⁻¹ z‖ ≤ ‖W z‖ / (1 − ‖F‖): the constants include those and the products'
    rounding, so that the bound holds of the exact quantities. The certificate takes the
    smallest of the bounds at every point (each is rigorous).

    Attributes
    ----------
    W : ndarray
        The weight (N × N).
    mu : float
        An upper bound of the log-norm of T⁻¹ M T.
    H4 : float
        An upper bound of ‖Tᵀ H4 T‖₂, times 1 / (1 − ‖F‖)², by which ‖W z‖² may fall
        short of ‖T⁻¹ z‖².
    norm : float
        An upper bound of ‖T⁻¹ M T‖₂: the time scale of the flow in this norm.
    G, G_err : ndarray, float
        The quadratic form WᵀW as computed, and the bound of its evaluation's error
        relative to ‖z‖²: ‖W z‖² ≤ zᵀ G z (as computed) + ``G_err`` ‖z‖².
    log_cond : float
        ln κ₂(W): ‖e^{Mτ}‖₂ ≤ κ₂(W) ‖e^{Mτ}‖_W (:meth:`LinearFlow.growth_log`).
    """

    W: FloatArray
    mu: float
    H4: float
    norm: float
    G: FloatArray
    G_err: float
    log_cond: float

    @classmethod
    def all_of(cls, M: FloatArray, H4: FloatArray) -> tuple[ModalWeight, ...]:
        """The weights of :meth:`lyapunov` and :meth:`eigen` that exist: neither is
        better on every plant (a large gain with an ill-conditioned eigenvector basis
        favours the first, a moderate one the second), and the certificate takes the
        smallest of their bounds and of the 2-norm's at every point."""
        return tuple(w for w in (cls.lyapunov(M, H4), cls.eigen(M, H4)) if w is not None)

    @classmethod
    def lyapunov(cls, M: FloatArray, H4: FloatArray) -> ModalWeight | None:
        """The norm of X, (M − αI)ᵀ X + X (M − αI) = −I with α above the real parts of
        M's eigenvalues (α = max(a, 0) + max(1, |a|) / 2, a the largest real part): in it
        d‖z‖²_X/dt ≤ 2α ‖z‖²_X, and X stays far better conditioned than an eigenvector
        basis where M is far from normal. W is X's Cholesky factor (X = Wᵀ W)."""
        from scipy.linalg import cholesky, solve_continuous_lyapunov

        N = M.shape[0]
        try:
            a = float(np.max(np.linalg.eigvals(M).real))
            alpha = max(a, 0.0) + 0.5 * max(1.0, abs(a))
            X = solve_continuous_lyapunov((M - alpha * np.eye(N)).T, -np.eye(N))
            W = cholesky(0.5 * (X + X.T))  # upper: X = Wᵀ W
            T = np.linalg.inv(W)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if not (np.all(np.isfinite(W)) and np.all(np.isfinite(T))):
            return None
        return cls.from_basis(M, H4, T, W)

    @classmethod
    def eigen(cls, M: FloatArray, H4: FloatArray) -> ModalWeight | None:
        """The weight of M's real eigenvector basis, or ``None`` where that basis is not
        available to working precision (a defective or nearly defective M: ‖F‖ > 1e-4)."""
        N = M.shape[0]
        try:
            lam, S = np.linalg.eig(M)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(S)):
            return None
        cols = []
        for i, lv in enumerate(lam):
            if abs(lv.imag) <= 1e-12 * max(1.0, abs(lv)):
                cols.append(S[:, i].real)
            elif lv.imag > 0.0:
                cols += [S[:, i].real, S[:, i].imag]
        if len(cols) != N:
            return None
        T = np.column_stack(cols)
        norms = np.linalg.norm(T, axis=0)
        if not np.all(norms > 0.0):
            return None
        T = T / norms
        try:
            W = np.linalg.inv(T)
        except np.linalg.LinAlgError:
            return None
        return cls.from_basis(M, H4, T, W)

    @classmethod
    def from_basis(
        cls, M: FloatArray, H4: FloatArray, T: FloatArray, W: FloatArray
    ) -> ModalWeight | None:
        """The weight ‖W z‖ of the basis T (w = T⁻¹ z exactly), W ≈ T⁻¹ as computed: the
        constants bound the exact quantities (``None`` where W T is 1e-4 away from I)."""
        N = M.shape[0]
        eps = float(np.finfo(float).eps)
        f = _inverse_error(T, W)
        if f is None:
            return None
        aT, aW, aM = np.abs(T), np.abs(W), np.abs(M)
        X = W @ M @ T
        x_err = 2.0 * N * eps * float(np.linalg.norm(aW @ aM @ aT, 2))  # the products
        normX = float(np.linalg.norm(X, 2)) * (1.0 + 1e-12) + x_err
        # T⁻¹ M T = X + ((I + F)⁻¹ − I) X: within ‖X‖ f / (1 − f) of X
        far = normX * f / (1.0 - f) + x_err
        mu = float(np.max(np.linalg.eigvalsh(0.5 * (X + X.T)))) + 4.0 * eps * normX + far
        Y = T.T @ H4 @ T
        y_err = 2.0 * N * eps * float(np.linalg.norm(aT.T @ np.abs(H4) @ aT, 2))
        h4 = float(np.linalg.norm(Y, 2)) * (1.0 + 1e-12) + y_err
        # ‖T⁻¹ z‖² ≤ ‖W z‖² / (1 − f)², ‖W z‖² evaluated as zᵀ G z within G_err ‖z‖²
        G, G_err = _gram(W)
        shortfall = 1.0 / (1.0 - f) ** 2
        finite = (mu, h4 * shortfall, normX + far, G_err)
        if not (all(math.isfinite(v) for v in finite) and np.all(np.isfinite(G))):
            return None
        log_cond = float(np.log(np.linalg.cond(W)))
        return cls(W, mu, h4 * shortfall, normX + far, G, G_err, log_cond)


@dataclass(frozen=True)
class BlockBound:
    """sup |V''''| on a step, block by block in M's real block-diagonal form.

    With y = T⁻¹ z in the basis T of M's real block-diagonal form
    (:func:`~bitrate_etc.modal.modal_form`: one column per real eigenvalue, the real and
    imaginary parts of one eigenvector per complex pair, an orthonormal basis of the
    invariant subspace per cluster of close eigenvalues), J = T⁻¹ M T is block diagonal and
    each block's norm r_g = ‖y_g‖ grows at the rate of its own eigenvalue: r_g' ≤ μ_g r_g +
    Σ_{h≠g} ‖J_gh‖ r_h, μ_g the log-norm of J_gg (the real part of its eigenvalue; the
    off-diagonal blocks are rounding). By comparison with the nonnegative Q⁺ = diag(μ_g⁺) +
    (‖J_gh‖), r(t) ≤ e^{Q⁺h} r(t_a) on the step, and e^{Q⁺h} ≤ diag(e^{μ_g⁺ h}) + c 𝟙𝟙ᵀ with
    c = e^{μ⁺_max h}(e^{ē h} − 1), ē ≥ ‖Q⁺ − diag‖∞ (the Duhamel formula). Then |V''''| =
    |yᵀ Y y| ≤ uᵀ B u, Y = Tᵀ H4 T, B_gh ≥ ‖Y_gh‖₂ and
    u_g = e^{μ_g⁺ h} r_g + c max_k r_k. The one scalar weight of :class:`ModalWeight`
    spends the fast blocks' size on the slow ones: where the state lies in slow modes and
    M has fast ones (``examples/reliability/modal-cancel-5state.toml``) that bound is
    1e8 to 1e12 times the true V'''' on its trajectory and this one 1 to 6e4 times.

    Every constant bounds the exact quantity: W is the computed inverse of T with
    F = W T − I, so ‖(T⁻¹ z)_g‖ ≤ ‖(W z)_g‖ + ``spill`` ‖W z‖, spill = ‖F‖ / (1 − ‖F‖);
    the blocks of J are those of the computed W M T within its rounding and spill ‖W M T‖;
    B includes the rounding of Tᵀ H4 T and of H4 itself (formed from M and P in four
    levels of products), and ‖(W z)_g‖² is evaluated as zᵀ G_g z within ``G_err`` ‖z‖².

    Attributes
    ----------
    blocks : tuple of tuple of int
        The basis columns of each block.
    G : ndarray
        The blocks' quadratic forms W_gᵀ W_g as computed (m × N × N).
    G_err : ndarray
        Their evaluation error relative to ‖z‖² (m).
    spill : float
        ‖F‖ / (1 − ‖F‖).
    mu : ndarray
        Upper bounds of the blocks' log-norms, floored at 0 (μ_g⁺, m).
    e_off : float
        ē, an upper bound of the largest row sum of the off-diagonal block norms of J.
    B : ndarray
        Upper bounds of ‖(Tᵀ H4 T)_gh‖₂ (m × m).
    """

    blocks: tuple[tuple[int, ...], ...]
    G: FloatArray
    G_err: FloatArray
    spill: float
    mu: FloatArray
    e_off: float
    B: FloatArray

    @classmethod
    def of(cls, M: FloatArray, H4: FloatArray, H4_abs: FloatArray) -> BlockBound | None:
        """The bound of M's real block-diagonal form (``None`` where that form is not
        available to working precision: :func:`~bitrate_etc.modal.modal_form` refuses it,
        ‖F‖ > 1e-4, or its rounding reaches 1e-3).
        ``H4_abs`` bounds the entries of H4's formation (their error is below
        γ_{8N+16} of it)."""
        from .errors import InfeasibleDesign
        from .modal import modal_form

        N = M.shape[0]
        eps = float(np.finfo(float).eps)
        try:  # clusters of close eigenvalues are one block, with a well-conditioned basis
            form = modal_form(M)
        except (InfeasibleDesign, np.linalg.LinAlgError, ValueError):
            return None
        T, W = form.T, form.Tinv
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(W))):
            return None
        spans = [slice(lo, hi) for lo, hi in form.blocks]  # each block's basis columns
        f = _inverse_error(T, W)
        if f is None:
            return None
        aT, aW, aM = np.abs(T), np.abs(W), np.abs(M)
        spill = f / (1.0 - f) * (1.0 + 1e-12)
        # J = (I + F)⁻¹ X, X = W M T exactly; X̂ = fl(W M T) within x_err entrywise
        X = W @ M @ T
        x_err = 2.0 * gamma_k(N) * (aW @ aM @ aT)
        nX = float(np.linalg.norm(X, 2)) * (1.0 + 1e-12) + float(np.linalg.norm(x_err))
        far = spill * nX  # ‖J − X‖₂ ≤ ‖F‖/(1 − ‖F‖) ‖X‖
        m = len(spans)
        mu = np.empty(m)
        off = np.zeros((m, m))
        for g, bg in enumerate(spans):
            for k, bk in enumerate(spans):
                Xgk = X[bg, bk]
                err = float(np.linalg.norm(x_err[bg, bk])) + far
                if g == k:
                    sym = 0.5 * (Xgk + Xgk.T)
                    top = float(np.max(np.linalg.eigvalsh(sym)))
                    mu[g] = max(top + 4.0 * eps * float(np.linalg.norm(Xgk)) + err, 0.0)
                else:
                    off[g, k] = float(np.linalg.norm(Xgk)) * (1.0 + 1e-12) + err
        e_off = float(np.max(off.sum(axis=1))) * (1.0 + 1e-12)
        # Y = Tᵀ H4 T: the computed product within 2 γ_N |T|ᵀ|H4||T|, and H4 itself within
        # γ_{8N+16} H4_abs of the exact form of M and P
        Y = T.T @ H4 @ T
        Y_err = aT.T @ (2.0 * gamma_k(N) * np.abs(H4) + gamma_k(8 * N + 16) * H4_abs) @ aT
        B = np.empty((m, m))
        for g, bg in enumerate(spans):
            for k, bk in enumerate(spans):
                B[g, k] = (
                    float(np.linalg.norm(Y[bg, bk], 2)) + float(np.linalg.norm(Y_err[bg, bk]))
                ) * (1.0 + 1e-12)
        G = np.empty((m, N, N))
        G_err = np.empty(m)
        for g, bg in enumerate(spans):
            G[g], G_err[g] = _gram(W[bg, :])
        finite = [spill, e_off, *mu.tolist(), *B.ravel().tolist(), *G_err.tolist()]
        if not (all(math.isfinite(v) for v in finite) and np.all(np.isfinite(G))):
            return None
        blocks = tuple(tuple(range(lo, hi)) for lo, hi in form.blocks)
        return cls(blocks, G, G_err, spill, mu, e_off, B)

    @property
    def forms(self) -> FloatArray:
        """The blocks' forms as columns (N² × m), for (z ⊗ z) products."""
        return self.G.reshape(len(self.blocks), -1).T

    def v2(self, z: FloatArray, z2: float) -> list[float]:
        """Upper bounds of ‖(W z)_g‖² of every block at z (z2 = ‖z‖² as computed)."""
        zz = np.multiply.outer(z, z).reshape(-1)
        return ((zz @ self.forms) + self.G_err * z2).tolist()

    def v2_rows(self, Z: FloatArray, z2: FloatArray) -> FloatArray:
        """:meth:`v2` of the rows of Z (m × rows)."""
        ZZ = (Z[:, :, None] * Z[:, None, :]).reshape(Z.shape[0], -1)
        out: FloatArray = (ZZ @ self.forms).T + self.G_err[:, None] * z2
        return out

    def sup4(self, v2: list[float], h: float) -> float:
        """The bound of sup |V''''| on a step of length h from a point whose blocks'
        ‖(W z)_g‖² bounds are ``v2`` (:meth:`v2`)."""
        total = math.sqrt(sum(v2))
        r = [math.sqrt(v) + self.spill * total for v in v2]
        mu = self.mu.tolist()
        c = _exp(max(mu) * h) * _expm1(self.e_off * h) * max(r)
        u = [_exp(m * h) * rg + c for m, rg in zip(mu, r, strict=True)]
        Bu = (self.B @ np.array(u)).tolist()
        return float(sum(a * b for a, b in zip(u, Bu, strict=True))) * (1.0 + 1e-12)

    def sup4_rows(self, v2: FloatArray, growth: FloatArray, c: float | FloatArray) -> FloatArray:
        """:meth:`sup4` on arrays: ``v2`` (m × steps), ``growth`` e^{μ_g⁺ h} (m × 1 or
        m × steps) and ``c`` e^{μ⁺_max h}(e^{ē h} − 1) (a float or per step)."""
        r = np.sqrt(v2) + self.spill * np.sqrt(v2.sum(axis=0))
        u = growth * r + c * r.max(axis=0)
        out: FloatArray = np.einsum("gs,gs->s", u, self.B @ u) * (1.0 + 1e-12)
        return out


class LinearFlow:
    """The augmented linear flow of one design and one exosystem disturbance."""

    def __init__(self, design: Design, dist: Disturbance) -> None:
        n = design.n
        q = dist.q
        A = design.A
        N = 2 * n + q
        M = np.zeros((N, N))
        M[:n, :n] = design.Abar  # dx/dt = A x + B K (x − x_e) + v
        M[:n, n : 2 * n] = -(design.B @ design.K)
        M[n : 2 * n, n : 2 * n] = A  # dx_e/dt = A x_e + v, whatever the controller does (5b)
        if q:
            M[:n, 2 * n :] = dist.E
            M[n : 2 * n, 2 * n :] = dist.E
            M[2 * n :, 2 * n :] = dist.S
        self.design = design
        self.n, self.q, self.N = n, q, N
        self.M = M
        P = design.P
        C = np.zeros((n, N))
        C[:, :n] = np.eye(n)
        CM = C @ M
        CM2 = CM @ M
        self.CM = CM
        self.PC = P @ C
        # V = z'C'PCz; V' = 2 z'C'P CM z; V'' = z'H z; V''' = z'(M'H + HM) z
        G1 = C.T @ P @ CM
        self.G1 = G1 + G1.T
        Hh = C.T @ P @ CM2
        H = 2.0 * CM.T @ P @ CM + Hh + Hh.T
        self.H = 0.5 * (H + H.T)
        H3 = M.T @ self.H + self.H @ M  # V''' = z'H3 z
        H3 = 0.5 * (H3 + H3.T)
        # the spectral quantities and the Taylor powers depend on (M, P) only: kept with
        # the factorization of M, shared by every flow of the same loop
        fac = factorization(M)
        self._fac = fac

        def make_facts() -> tuple[
            float, float, float, float, FloatArray, tuple[ModalWeight, ...], BlockBound | None
        ]:
            H4 = M.T @ H3 + H3 @ M  # V'''' = z'H4 z
            # the same four levels of products on absolute values: H4's formation error is
            # below γ_{8N+16} of it (BlockBound)
            aM, aP, aCM = np.abs(M), np.abs(P), np.abs(CM)
            Habs = 2.0 * aCM.T @ aP @ aCM + 2.0 * np.abs(C).T @ aP @ (aCM @ aM)
            H3abs = aM.T @ Habs + Habs @ aM
            H4abs = aM.T @ H3abs + H3abs @ aM
            pw_list = [np.eye(N)]
            for _ in range(_TAYLOR_MAX):
                pw_list.append(M @ pw_list[-1])
            return (
                float(np.linalg.norm(H3, 2)),
                float(np.linalg.norm(H4, 2)),
                float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T)))),
                float(np.linalg.norm(M, 2)),
                np.array(pw_list).reshape(_TAYLOR_MAX + 1, N * N),
                ModalWeight.all_of(M, H4),
                BlockBound.of(M, H4, H4abs),
            )

        facts = fac.slot(("facts", P.tobytes()), make_facts)
        self.norm_H3, self.norm_H4, self.mu, normM, self._Mpow, weights, blocks = facts
        #: the block-by-block bound of V'''' (None: M's eigenvector basis is not usable)
        self.blocks: BlockBound | None = blocks
        #: the weighted norms of the bound of V'''' (none: the 2-norm alone)
        self.weights: tuple[ModalWeight, ...] = weights
        #: each weight's G_err (the rounding of ‖W z‖² relative to ‖z‖²)
        self._G_err = np.array([w.G_err for w in weights])
        self._G_err_list = tuple(w.G_err for w in weights)
        self._taylor_ok = bool(np.all(np.isfinite(self._Mpow)))  # M^24 may overflow
        # one product gives P C z, C M z, H z and H3 z (the point's quadratic forms)
        self._stack = np.vstack([self.PC, CM, self.H, H3])
        self.normA_inf = float(np.max(np.sum(np.abs(A), axis=1)))
        # the batched capability's d_e = ‖Φ‖∞ δ + ν (e^{‖A‖τ} − 1)/‖A‖ of (26a)
        self.normA = design.normA
        self.nu = design.nu
        self.scheme = design.coding
        #: the batched detector applies (a capability of the scheme)
        self.batched = self.scheme.batched
        self.best = best_spec(design)
        # the ladder's natural scale: 16 / ‖M‖, but at least one time unit of the flow in
        # the norm where it is nearly normal (a large gain makes ‖M‖ overstate its speed);
        # its top is HEADROOM levels above
        top = 16.0 / max(normM, 1e-3)
        for w in weights:
            top = max(top, 1.0 / max(w.norm, 1e-3))
        self.h_top = 2.0 ** (math.floor(math.log2(top)) + HEADROOM)
        #: the coarsest level a walk may use (:func:`coarsest_level`)
        self.j_min = coarsest_level(self.h, self.growth_log)
        # the dyadic ladder and its powers depend on M (and n) only: kept with its
        # factorization, shared by every flow of the same loop
        self._key = (n, self.h_top)
        self._ladder: list[FloatArray | None] = fac.slot(
            ("ladder", *self._key), lambda: [None] * LEVELS
        )
        self._pow: list[FloatArray | None] = fac.slot(
            ("powers", *self._key), lambda: [None] * LEVELS
        )
        self.A = A
        self.normA2_inf = float(np.max(np.sum(np.abs(A @ A), axis=1)))
        # e^{Mσ} for small σ: the Taylor polynomial from the stacked powers M^k, with a
        # degree whose truncation error is below 1e-17 relative (see :meth:`step`)
        self.normM_inf = float(np.max(np.sum(np.abs(M), axis=1)))
        self._cache = Memo(self._expm, 8192)
        # per level: the x_e blocks of the powers, the steps' times k h_j, and per batch
        # shape the certificate's factors of the steps' lengths (functions of M, P and the
        # ladder alone: kept with the factorization, at most LEVELS, LEVELS and
        # LEVELS (BATCH + 1)^2 entries, shared by every run of the loop)
        self._powA: dict[int, FloatArray] = fac.slot(("powA", *self._key), dict)
        self._hks: dict[int, FloatArray] = fac.slot(("hks", *self._key), dict)
        self._factors: dict[tuple[int, int, int], tuple[float | FloatArray, StepFactors]] = (
            fac.slot(("factors", P.tobytes(), *self._key), dict)
        )
        # the quadratic forms of V and its first three derivatives and the squared norm
        G0 = C.T @ P @ C
        # and the weights' ‖W z‖² (ModalWeight): one product z ⊗ z against all of them
        forms = [G0, self.G1, self.H, H3, np.eye(N), *(w.G for w in weights)]
        # V = (z ⊗ z)·vec(G0): a product z_i z_j, its product with P_ij and the sum of the
        # n² nonzero terms (adding G0's exact zeros rounds nothing)
        self._absP = np.abs(P)
        self._V_terms = n * n + 1
        self._Q5 = np.array([f.ravel() for f in forms]).T
        # |x|ᵀ|P||x| = |z ⊗ z|·vec(|P| on the x block): the amplitude of V's rounding
        absG0 = np.zeros((N, N))
        absG0[:n, :n] = self._absP
        self._absG0 = absG0.ravel()
        self._Vr_factor = gamma_k(self._V_terms)
        #: what :mod:`bitrate_etc.jit` keeps of this flow for its compiled kernels, set at
        #: the flow's first certified batch (its packed data, or ``jit.UNUSED``)
        self.compiled: Any = None
        self._smooth_view: LinearFlow | None = None
        #: the conditions the batched walk last walked and their coefficients, (conds,
        #: ``events._Coef``): the trigger's are the same tuple at every event of a run
        self.coef_memo: tuple[Any, Any] | None = None

    def smooth_view(self) -> LinearFlow:
        """This flow for a walk whose conditions have no term in the scheme's ε-numerator N
        (every γ = 0: the finite trigger's (19)), whatever the scheme: the batched walk of
        the hypercube, its N taken as 0 (no ν-term, a scheme whose points have N = 0). It
        shares this flow's exponentials and caches (the same M), and is made once and kept
        here; the points it gives have no box (the caller forms those it returns with this
        flow's own :meth:`point`)."""
        view = self._smooth_view
        if view is None:
            view = copy.copy(self)
            view.nu = 0.0
            view.scheme = _NO_NUMERATOR  # type: ignore[assignment]
            view.batched = True
            view.best = None
            view.compiled = None  # jit.data decides for the view itself
            view._smooth_view = view
            self._smooth_view = view
        return view

    # ------------------------------------------------------------------ exponentials
    def _expm(self, tau: float) -> FloatArray:
        """e^{Mτ} with the block structure of M kept exactly: the rows of (x_e, w) do not
        depend on x, so they are e^{M_e τ} of their own block M_e = [[A, E], [0, S]] and
        zeros (scipy's expm of the whole M mixes rounding of the x rows into them, an
        error of the size of x, not of x_e); and the x block is e^{Āτ} of its own block
        (M is block upper triangular), not a part of the whole: over a long step of an
        unstable A the coupling block grows like e^{Aτ}, and its rounding, mixed into
        e^{Āτ}, put the plant's x̂ = x − x_e 1e-3 of x away from the decoder's e^{Āτ} x̂;
        the x rows' other blocks follow from these two (:meth:`_tie`)."""
        n = self.n
        E = np.zeros((self.N, self.N))
        E[n:, n:] = expm(self.M[n:, n:] * tau)
        E[:n, :n] = expm(self.M[:n, :n] * tau)
        return self._tie(E)

    def _tie(self, E: FloatArray) -> FloatArray:
        """e^{Mτ} (or a stack of them) with the x rows' other blocks set from the exact
        identity: x̂ = x − x_e obeys dx̂/dt = Ā x̂ alone, so

            e^{Mτ} = [[e^{Āτ}, e^{Aτ} − e^{Āτ}, W(τ)], [0, e^{Aτ}, W(τ)], [0, 0, e^{Sτ}]],

        the coupling block the difference of the two diagonal blocks and the x rows' w
        block the x_e rows' own. Each is then exact to the rounding of its blocks' entries:
        scipy's expm of the whole M, and products of its powers, round the coupling with
        the size of ‖B K‖ τ (3e-8 of x over one ladder step of a gain ‖K‖ = 1e4, 4e-5 by
        t = 1.1 s, ``examples/reliability/large-gain-3state.toml``). In place; returned."""
        n = self.n
        E[..., :n, n : 2 * n] = E[..., n : 2 * n, n : 2 * n] - E[..., :n, :n]
        E[..., :n, 2 * n :] = E[..., n : 2 * n, 2 * n :]
        return E

    def step_matrix(self, j: int) -> FloatArray:
        """e^{M h_j}, h_j = h_top / 2^j."""
        E = self._ladder[j]
        if E is None:
            E = self._expm(math.ldexp(self.h_top, -j))
            self._ladder[j] = E
        return E

    def h(self, j: int) -> float:
        return math.ldexp(self.h_top, -j)

    def growth_log(self, tau: float) -> float:
        """An upper bound of ln ‖e^{Mτ}‖₂ (τ ≥ 0): μ⁺ τ with μ the log-norm of M, or
        ln κ(W) + μ_W⁺ τ in the norm of each :class:`ModalWeight` (‖e^{Mτ}‖₂ ≤ κ(W)
        ‖e^{Mτ}‖_W), the smallest."""
        out = max(self.mu, 0.0) * tau
        for w in self.weights:
            out = min(out, w.log_cond + max(w.mu, 0.0) * tau)
        return out

    @property
    def h_scale(self) -> float:
        """The ladder's natural scale, :data:`HEADROOM` levels below its top: 16 / ‖M‖, or
        one time unit of the flow in a norm where it is nearly normal."""
        return self.h(HEADROOM)

    def step_at_most(self, sigma: float) -> tuple[float, FloatArray]:
        """A step σ' ≤ σ and e^{Mσ'}, without a new matrix exponential: σ itself with its
        Taylor polynomial where ‖Mσ‖∞ is small (:meth:`step`), else k h_j from the
        ladder's cached powers, h_j the level with σ/32 < h_j ≤ σ/16 (so σ' ≥ 16/17 σ; at
        most 32 h_top). For detectors that may shorten the steps they propose."""
        if self.normM_inf * sigma <= _REACH[_TAYLOR_MAX] and self._taylor_ok:
            return sigma, self.step(sigma)
        j = self.level_below(sigma / 16.0)
        k = min(BATCH, max(1, int(sigma // self.h(j))))
        while k > 1 and k * self.h(j) > sigma:
            k -= 1
        return k * self.h(j), self.powers(j)[k]

    def level_below(self, h: float) -> int:
        """The smallest level j with h_j ≤ h (capped to the ladder's levels j_min .. LEVELS − 1)."""
        if h <= 0.0:
            return LEVELS - 1
        j = max(self.j_min, math.ceil(math.log2(self.h_top / h)))
        while j < LEVELS - 1 and self.h(j) > h:
            j += 1
        return min(j, LEVELS - 1)

    def powers(self, j: int) -> FloatArray:
        """e^{M k h_j}, k = 0..BATCH, stacked: products of e^{M h_j} (BATCH roundings at most)."""
        P = self._pow[j]
        if P is None:
            E = self.step_matrix(j)
            out = [np.eye(self.N)]
            for _ in range(BATCH):
                out.append(E @ out[-1])
            P = self._tie(np.array(out))
            self._pow[j] = P
        return P

    def _powers_A(self, j: int) -> FloatArray:
        """The x_e blocks e^{A k h_j} of :meth:`powers` (rows and columns n..2n), stacked."""
        PA = self._powA.get(j)
        if PA is None:
            n = self.n
            Pw = self.powers(j)[:, n : 2 * n, n : 2 * n]
            PA = self._powA[j] = np.ascontiguousarray(Pw).reshape(-1, n)
        return PA

    def expm(self, tau: float) -> FloatArray:
        """e^{Mτ}, memoized by τ (:class:`~bitrate_etc._linalg.Memo`)."""
        E: FloatArray = self._cache(tau)
        return E

    def step(self, sigma: float) -> FloatArray:
        """e^{Mσ} (σ < 0 too): for ‖Mσ‖∞ ≤ 1.8 the Taylor polynomial of the least degree
        whose remainder bound ‖Mσ‖^{m+1}/(m+1)! e^{‖Mσ‖} is below 1e-17 ‖e^{Mσ}‖ (the
        truncation is below rounding; one small product with the stacked powers M^k);
        beyond, or if M^k overflows, :meth:`expm`."""
        x = self.normM_inf * abs(sigma)
        if x > _REACH[_TAYLOR_MAX] or not self._taylor_ok:
            return self._expm(sigma) if sigma < 0.0 else self.expm(sigma)
        m = _taylor_degree(x)
        coef = [1.0]
        c = 1.0
        for k in range(1, m + 1):
            c = c * sigma / k
            coef.append(c)
        N = self.N
        return (np.array(coef) @ self._Mpow[: m + 1]).reshape(N, N)

    def phi_sup(self, Pa: float, Pb: float, h: float) -> float:
        """An upper bound of ‖Φ(t)‖∞ on a step [t_a, t_b] of length h from its ends.

        The smaller of √(‖Φ_a‖‖Φ_b‖) e^{‖A‖∞ h/2} and an interpolation bound: each entry
        is within h²/8 sup|Φ''| of its chord, the row sums of |chord| are convex, and
        Φ'' = A²Φ, so with q = ‖A²‖∞ h²/8 < 1,
        sup ‖Φ‖∞ ≤ max(‖Φ_a‖, ‖Φ_b‖) + q (‖Φ_a‖ + ‖Φ_b‖) / (1 − q).
        """
        old = math.sqrt(Pa * Pb) * _exp(0.5 * self.normA_inf * h)
        q = self.normA2_inf * h * h / 8.0
        if q < 0.5:
            return min(old, max(Pa, Pb) + q * (Pa + Pb) / (1.0 - q))
        return old

    def phi_falling(self, Pa: float, Pb: float, h: float) -> tuple[float, float] | None:
        """Where ‖Φ‖∞ falls over the step (‖Φ_b‖ < ‖Φ_a‖): (E_a, E_b), the ends of an
        affine upper bound of ‖Φ(t)‖∞ on it; ``None`` elsewhere.

        The interpolation argument of :meth:`phi_sup` bounds every row sum pointwise by its
        convex chord, (1 − s) ‖Φ_a‖ + s ‖Φ_b‖ at t = t_a + s h, plus the remainder
        R = q (‖Φ_a‖ + ‖Φ_b‖) / (1 − q); so E = chord + R. A falling E times the falling,
        convex √V_d is convex, hence below its own chord: the d_e term of the trigger is
        bounded by the line through E_a √V_d(t_a) and E_b √V_d(t_b), which near a crossing
        is far tighter at t_b than the constant sup (it does not carry ‖Φ_a‖ to t_b).
        Returned only where E_a is at most the other bound of :meth:`phi_sup`, so that E
        is below it on the whole step."""
        if not Pb < Pa:
            return None
        q = self.normA2_inf * h * h / 8.0
        if not q < 0.5:
            return None
        R = q * (Pa + Pb) / (1.0 - q)
        if not Pa + R <= math.sqrt(Pa * Pb) * _exp(0.5 * self.normA_inf * h):
            return None
        return Pa + R, Pb + R

    def advance(
        self, z: FloatArray, Phi: FloatArray, E: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        n = self.n
        return E @ z, E[n : 2 * n, n : 2 * n] @ Phi

    # ------------------------------------------------------------------ the flow interface
    # (shared with :class:`bitrate_etc.numerical.NumericalFlow`)
    exact = True

    def ladder(
        self, t: float, z: FloatArray, Phi: FloatArray, j: int
    ) -> tuple[FloatArray, FloatArray]:
        """The loop after the dyadic step h_j from (t, z, Φ)."""
        return self.advance(z, Phi, self.step_matrix(j))

    def propagate(
        self, t: float, z: FloatArray, Phi: FloatArray, tau: float
    ) -> tuple[FloatArray, FloatArray]:
        """The loop τ ≥ 0 after (t, z, Φ)."""
        if tau <= 0.0:
            return z, Phi
        return self.advance(z, Phi, self.expm(tau))

    def steps(self, sigmas: list[float]) -> FloatArray:
        """e^{Mσ} for each σ, stacked: :meth:`step` for all of them in one product when
        every ‖Mσ‖∞ is within the Taylor polynomial's reach."""
        N = self.N
        x = self.normM_inf * max(map(abs, sigmas), default=0.0)
        if x > _REACH[_TAYLOR_MAX] or not self._taylor_ok:
            return np.array([self.step(sg) for sg in sigmas]).reshape(-1, N, N)
        m = _taylor_degree(x)
        sg = np.asarray(sigmas, dtype=float)
        coef = np.empty((len(sigmas), m + 1))
        coef[:, 0] = 1.0
        for k in range(1, m + 1):
            coef[:, k] = coef[:, k - 1] * sg / k
        return (coef @ self._Mpow[: m + 1]).reshape(-1, N, N)

    def rows(
        self,
        starts: list[tuple[FloatArray, FloatArray]],
        offsets: list[float],
        counts: list[int],
        h: float,
    ) -> tuple[FloatArray, FloatArray]:
        """The loop at ``offsets[s] + k h``, k < ``counts[s]``, after each start (z_s, Φ_s),
        all segments at once: (Σ counts × N states, Σ counts × n × n matrices Φ), both
        C-contiguous. Offsets are below h or so (:meth:`steps`).

        Two levels of powers: row k = L c + r of a segment is e^{M r h} (e^{M L h})^c
        applied to its start, with L ≤ 64 (a power of 2 near the mean segment length, so
        that short segments waste little). z and Φ ride in one N × (1 + n) block
        [z, (0; Φ; 0)], whose rows n..2n of the last n columns are e^{Ah} Φ. Rounding
        compounds over fewer than L + max(counts)/L products. The powers are shared by
        every flow of the same M (like the ladder).
        """
        n, N = self.n, self.N
        total = sum(counts)
        if total == 0:
            return np.zeros((0, N)), np.zeros((0, n, n))
        L = 1 << max(0, min(6, math.floor(math.log2(max(1.0, total / len(counts))))))
        key = ("rows", *self._key, h, L)

        def make_rows() -> tuple[FloatArray, FloatArray, list[FloatArray]]:
            E = self._expm(h)
            pw = [np.eye(N)]
            for _ in range(L - 1):
                pw.append(E @ pw[-1])
            # (e^{M r h})ᵀ side by side: rows (k, column of Y) times columns (r, state)
            PrT = np.ascontiguousarray(self._tie(np.array(pw)).transpose(2, 0, 1).reshape(N, L * N))
            EL = self._expm(L * h) if L > 1 else E
            return PrT, EL, [np.eye(N)]

        hit = self._fac.slot(key, make_rows)
        PrT, EL, chunk_pows = hit
        C = -(-max(counts) // L)  # chunks of the longest segment
        while len(chunk_pows) < C:  # (e^{MLh})^c, only as many as a segment needs
            chunk_pows.append(self._tie(EL @ chunk_pows[-1]))
        Pc = np.array(chunk_pows[:C]).reshape(C * N, N)
        # each segment's first row, then its chunk starts, (chunk, column of Y, state):
        # one product per segment
        Y0 = np.zeros((len(starts), N, 1 + n))
        for i, (z, Phi) in enumerate(starts):
            Y0[i, :, 0] = z
            Y0[i, n : 2 * n, 1:] = Phi
        Y0 = self.steps(offsets) @ Y0
        blocks = []
        for Y, m in zip(Y0, counts, strict=True):
            if m == 0:
                continue
            c = -(-m // L)
            blocks.append((Pc[: c * N] @ Y).reshape(c, N, 1 + n).transpose(0, 2, 1))
        Ych = np.concatenate(blocks)
        K = Ych.shape[0]
        # every row of every chunk in one product: out[k, col, r, :] = e^{M r h} Y_k[:, col]
        out = (Ych.reshape(K * (1 + n), N) @ PrT).reshape(K, 1 + n, L, N)
        # the rows to keep, the first m of each segment's chunks, gathered in one copy: row
        # i of a segment whose chunks start at chunk b is chunk b + i // L, row i % L
        cnt = np.asarray(counts, dtype=np.intp)
        first = np.cumsum(cnt) - cnt  # each segment's first row among all
        chunk0 = np.cumsum(-(-cnt // L)) - (-(-cnt // L))  # and its first chunk
        local = np.arange(total) - np.repeat(first, cnt)
        k_idx = np.repeat(chunk0, cnt) + local // L
        # as rows of out.reshape(-1, N), (k, col, r) is row (k (1 + n) + col) L + r: one
        # integer index per row (and per entry of Φ, in Φ's own layout), which np.take
        # gathers without advanced indexing's machinery
        base = k_idx * ((1 + n) * L) + local % L
        Z = np.take(out.reshape(-1, N), base, axis=0)
        ij = (L * N) * np.arange(1, n + 1)[None, :] + np.arange(n, 2 * n)[:, None]  # Φ[i, j]
        Phi = np.take(out.reshape(-1), (base * N)[:, None, None] + ij)
        return Z, Phi

    def eA(self, tau: float) -> FloatArray:
        """e^{Aτ} (the x_e block of e^{Mτ})."""
        n = self.n
        return self.expm(tau)[n : 2 * n, n : 2 * n]

    def smooth_sup(
        self,
        alpha: float,
        kappa: float,
        a: Point,
        b: Point,
        h: float,
        la: float = 0.0,
        lb: float = 0.0,
        supV2: float | None = None,
        slopes: tuple[float, float, float] | None = None,
    ) -> float:
        """An upper bound of s + ℓ on [t_a, t_b] (h = t_b − t_a), s = α V + κ V_d and ℓ
        the affine function with ℓ(t_a) = la, ℓ(t_b) = lb (ℓ'' = 0: same L), or with
        ``slopes`` = (ℓ'(t_a), ℓ'(t_b), sup |ℓ''|) a C² one (:meth:`de_product`).

        Convex Taylor bounds from both ends with L ≥ sup |s''| (+ sup |ℓ''|), where
        sup |V''| is :meth:`sup_V2` (``supV2``, when the caller has it already) and
        |V_d''| ≤ β² (V_d(t_a) − V0).
        """
        d = self.design
        beta, V0 = d.beta, d.V0
        if supV2 is None:
            supV2 = self.sup_V2(a, b, h)
        L = alpha * supV2 + abs(kappa) * beta * beta * (a.Vd - V0)
        sa = alpha * a.V + kappa * a.Vd
        sb = alpha * b.V + kappa * b.Vd
        dsa = alpha * a.dV - kappa * beta * (a.Vd - V0)
        dsb = alpha * b.dV - kappa * beta * (b.Vd - V0)
        if slopes is not None:
            dla, dlb, curv = slopes
            sa, sb, dsa, dsb = sa + la, sb + lb, dsa + dla, dsb + dlb
            L += curv
        elif la or lb:
            dl = (lb - la) / h
            sa, sb, dsa, dsb = sa + la, sb + lb, dsa + dl, dsb + dl
        return taylor_sup(sa, dsa, sb, dsb, L, h)

    def de_product(
        self, a: Point, b: Point, h: float, delta: float
    ) -> tuple[float, float, tuple[float, float, float]] | None:
        """d_e √V_d on a step below a quadratic, wherever ‖Φ‖∞ goes: (its values at both
        ends, (its slopes at both ends, |its second derivative|)) for :meth:`smooth_sup`;
        ``None`` where the interpolation bound does not apply (q ≥ 1/2).

        ‖Φ(t)‖∞ is below chord + R (the argument of :meth:`phi_falling`, rising or
        falling), the ν-term ν (e^{‖A‖τ} − 1)/‖A‖ below its chord (it is convex), so d_e is
        below an affine D(t); √V_d is below its chord c(t) (convex); both are positive, so
        d_e √V_d ≤ D c, a quadratic. Where d_e rises while V falls (a channel event driven by
        the growth of the box), the constant sup of :meth:`phi_sup` with the ν-term at t_b
        gives the bound no slope at t_b and over-reaches by about |s'| h / 2 there: near a
        crossing the refinement then halves the gap every two steps (a linear approach,
        40 steps on paper/delayed-disturbed). Multiplied by γ/c by the caller."""
        Pa, Pb = a.Phi_inf, b.Phi_inf
        q = self.normA2_inf * h * h / 8.0
        if not q < 0.5:
            return None
        R = q * (Pa + Pb) / (1.0 - q)
        Da = (Pa + R) * delta + (a.de - Pa * delta)  # the ν-term at each end
        Db = (Pb + R) * delta + (b.de - Pb * delta)
        ra, rb = math.sqrt(a.Vd), math.sqrt(b.Vd)
        dD, dc = (Db - Da) / h, (rb - ra) / h
        return Da * ra, Db * rb, (dD * ra + Da * dc, dD * rb + Db * dc, abs(2.0 * dD * dc))

    def sup_V2(self, a: Point, b: Point, h: float, blocks: bool = False) -> float:
        """sup |V''| on [t_a, t_b] ≤ (|V''(t_a)| + |V''(t_b)| + h sup |V'''|) / 2 bounded
        from V'' and V''' at both ends and sup |V''''| ≤ ‖H4‖ e^{2 max(μ,0) h} ‖z(t_a)‖²,
        or its weighted form (:class:`ModalWeight`) where that is smaller, and with
        ``blocks`` the block-by-block one (:class:`BlockBound`; the certificates ask for it
        only where a step is refused without it: it costs more, and is needed only where
        the state lies in slow modes of a fast M)."""
        sup4 = self.norm_H4 * _exp(2.0 * max(self.mu, 0.0) * h) * a.z2
        for w, w2 in zip(self.weights, a.w2, strict=True):  # the smallest bound (ModalWeight)
            sup4 = min(sup4, w.H4 * _exp(2.0 * max(w.mu, 0.0) * h) * w2)
        K4h = sup4 * h * h / 8.0
        base = max(abs(a.d2V) + 0.5 * abs(a.d3V) * h, abs(b.d2V) + 0.5 * abs(b.d3V) * h)
        # block by block (BlockBound) where the V'''' term is the larger part
        if blocks and self.blocks is not None and K4h > base:
            K4h = min(K4h, self.blocks.sup4(self.blocks.v2(a.z, a.z2), h) * h * h / 8.0)
        return base + K4h

    def batch(
        self, a: Point, j: int, count: int, delta: float, t_ref: float, tail: int = 0
    ) -> Batch:
        """The loop at t_a + k h_j, k = 0..count ≤ BATCH, vectorized (index 0 is ``a``),
        then ``tail`` ≤ BATCH further steps of h_{j−1} = 2 h_j (``B.h``: each step's length).
        The rows after the times are compiled where :mod:`bitrate_etc.jit` serves the flow
        and n < SLICES_BELOW (where :func:`~bitrate_etc._linalg.row_sums` adds in order:
        the same values)."""
        n = self.n
        d = self.design
        m = count + tail
        t = np.empty(m + 1)
        np.add(a.t, self._hk(j)[: count + 1], out=t[: count + 1])
        if tail:
            np.add(t[count], self._hk(j - 1)[1 : tail + 1], out=t[count + 1 :])
        h, hc = self._step_factors(j, count, tail)
        Vd = np.exp((t - d.t0) * -d.beta)
        Vd *= d.Vd0 - d.V0
        Vd += d.V0
        Vd[0] = a.Vd  # index 0 keeps the start point's own values (those it was certified with)
        grow: FloatArray | None = None
        if self.nu:
            # beyond binary64 the growth is inf: the certificate refuses it and the loop
            # stops at the box's range (a documented stop), so the overflow is no warning
            with np.errstate(over="ignore"):
                grow = self.nu * (np.expm1(self.normA * (t - t_ref)) / self.normA)
        P = self.powers(j)[: count + 1].reshape(-1, self.N)
        PA = self._powers_A(j)[: (count + 1) * n]
        fd = self.compiled
        if fd is not None and fd is not UNUSED and n < SLICES_BELOW:
            Z, Ph, F, Phi_inf, de, Vr, w2 = fd.batch_rows(
                P, PA, self._tail_powers(j, tail), a, delta, grow
            )
            F = F.T
        else:
            Z, Ph, F, Phi_inf, de, Vr, w2 = self._batch_rows(P, PA, j, count, tail, a, delta, grow)
        return Batch(t, Z, Ph, F[0], F[1], F[2], F[3], F[4], Phi_inf, Vd, grow, de, h, hc, Vr, w2)

    def _tail_powers(self, j: int, tail: int) -> tuple[FloatArray, FloatArray]:
        """The stacked e^{M k h_{j−1}} and their x_e blocks, k = 1..tail (:meth:`batch`)."""
        n, N = self.n, self.N
        if not tail:
            return np.zeros((0, N)), np.zeros((0, n))
        return (
            self.powers(j - 1)[1 : tail + 1].reshape(-1, N),
            self._powers_A(j - 1)[n : (tail + 1) * n],
        )

    def _batch_rows(
        self,
        P: FloatArray,
        PA: FloatArray,
        j: int,
        count: int,
        tail: int,
        a: Point,
        delta: float,
        grow: FloatArray | None,
    ) -> tuple[FloatArray, ...]:
        """:meth:`batch`'s rows with numpy (the reference of the compiled ones)."""
        n, N = self.n, self.N
        m = count + tail
        Z = np.empty((m + 1, N))
        Ph = np.empty((m + 1, n, n))
        # stacked products as one matrix-vector / matrix-matrix product each
        np.matmul(P, a.z, out=Z[: count + 1].reshape(-1))  # row 0: I z = z
        np.matmul(PA, a.Phi, out=Ph[: count + 1].reshape(-1, n))
        if tail:
            P2, PA2 = self._tail_powers(j, tail)
            np.matmul(P2, Z[count], out=Z[count + 1 :].reshape(-1))
            np.matmul(PA2, Ph[count], out=Ph[count + 1 :].reshape(-1, n))
        # V, its first three derivatives, the squared norm and the weights' ‖W z‖²: z ⊗ z
        # against the forms
        ZZ = (Z[:, :, None] * Z[:, None, :]).reshape(m + 1, -1)
        F = (ZZ @ self._Q5).T
        Phi_inf = inf_norms(Ph)
        # index 0 keeps the start point's own values (the ones it was certified with)
        F[:5, 0] = (a.V, a.dV, a.d2V, a.d3V, a.z2)
        Phi_inf[0] = a.Phi_inf
        de = Phi_inf * delta + grow if grow is not None else Phi_inf * delta
        de[0] = a.de
        # the rounding bound of V (_linalg.quadratic_form_rounding's, from z ⊗ z)
        Vr = (np.abs(ZZ) @ self._absG0) * self._Vr_factor
        Vr[0] = a.Vr
        w2 = F[5:] + self._G_err[:, None] * F[4]
        if self.weights:
            w2[:, 0] = a.w2
        return Z, Ph, F, Phi_inf, de, Vr, w2

    def _step_factors(
        self, j: int, count: int, tail: int
    ) -> tuple[float | FloatArray, StepFactors]:
        """The steps' lengths of a batch (``count`` of h_j, then ``tail`` of 2 h_j) and the
        certificate's factors that depend on them alone, cached per shape."""
        key = (j, count, tail)
        hit = self._factors.get(key)
        if hit is None:
            hj = math.ldexp(self.h_top, -j)
            h: float | FloatArray = hj
            if tail:
                h = np.concatenate((np.full(count, hj), np.full(tail, 2.0 * hj)))
            qf = self.normA2_inf * h * h / 8.0
            interp = bool(np.max(qf) < 0.5)
            half, h2_8 = 0.5 * h, h * h / 8.0
            exp_half = _exps(0.5 * self.normA_inf * h)
            q_ratio = qf / (1.0 - qf) if interp else qf
            with np.errstate(over="ignore"):  # beyond binary64 the bound is inf: it certifies
                # nothing, and the other bounds of V'''' (weighted, block by block) may
                k4 = self.norm_H4 * _exps(2.0 * max(self.mu, 0.0) * h) * h * h / 8.0
                k4w = tuple(
                    w.H4 * _exps(2.0 * max(w.mu, 0.0) * h) * h * h / 8.0 for w in self.weights
                )
            per_step = np.empty((STEP_ROWS, count + tail))
            per_step[F_HALF], per_step[F_H2_8], per_step[F_EXP_HALF] = half, h2_8, exp_half
            per_step[F_Q_RATIO], per_step[F_K4], per_step[F_H] = q_ratio, k4, h
            k4w_rows = np.empty((len(k4w), count + tail))
            k4w_rows[:] = np.asarray(k4w, dtype=float).reshape(len(k4w), -1) if k4w else 0.0
            hc = StepFactors(interp, per_step, k4w_rows, **self._block_factors(h))
            hit = self._factors[key] = (h, hc)
        return hit

    def _block_factors(self, h: float | FloatArray) -> dict[str, Any]:
        """The block bound's factors of the steps' lengths (:class:`StepFactors`)."""
        bb = self.blocks
        if bb is None:
            return {}
        with np.errstate(over="ignore"):  # beyond binary64: inf, which certifies nothing
            hs = np.asarray(h, dtype=float).reshape(1, -1)
            growth = np.exp(bb.mu[:, None] * hs)
            c = np.exp(float(np.max(bb.mu)) * hs[0]) * np.expm1(bb.e_off * hs[0])
        return {"blk_growth": growth, "blk_c": float(c[0]) if np.ndim(h) == 0 else c}

    def _hk(self, j: int) -> FloatArray:
        """h_j k, k = 0..BATCH (exact: h_j is a power of 2)."""
        hk = self._hks.get(j)
        if hk is None:
            hk = self._hks[j] = math.ldexp(self.h_top, -j) * np.arange(BATCH + 1, dtype=float)
        return hk

    # ------------------------------------------------------------------ evaluation
    def kernel_inputs(self) -> dict[str, Any]:
        """What :meth:`step` (its Taylor polynomial) and :meth:`point` compute with, for
        the compiled refinement (:mod:`bitrate_etc.jit`), which evaluates them in the same
        order: the stacked powers M^k (``Mpow``; ``taylor_ok``: finite), the degrees'
        reach (``reach``), the forms of V, its derivatives and the weights (``Q5``, in its
        own layout), V's rounding (``absG0``, ``Vr_factor``), the weights' ``G_err``,
        ``H4`` and ``mu``, and the certificate's norms."""
        return {
            "Mpow": self._Mpow,
            "taylor_ok": self._taylor_ok,
            "reach": np.array(_REACH, dtype=float),
            "reach_max": _REACH[_TAYLOR_MAX],
            "Q5": self._Q5,
            "absG0": self._absG0,
            "Vr_factor": self._Vr_factor,
            "G_err": np.array(self._G_err_list, dtype=float),
            "wH4": np.array([w.H4 for w in self.weights], dtype=float),
            "wmu": np.array([w.mu for w in self.weights], dtype=float),
            "A": np.ascontiguousarray(self.A, dtype=float),
            "nu": self.nu,
            "normA": self.normA,
            "normA_inf": self.normA_inf,
            "normA2_inf": self.normA2_inf,
            "normM_inf": self.normM_inf,
            "norm_H4": self.norm_H4,
            "mu": self.mu,
        }

    def point(self, t: float, z: FloatArray, Phi: FloatArray, delta: Any, t_ref: float) -> Point:
        """The loop at t from its state (z, Φ), with what the trigger and its certificate
        need (compiled where :mod:`bitrate_etc.jit` serves the flow: the same fields)."""
        fd = self.compiled
        if fd is not None and fd is not UNUSED:
            p: Point | None = fd.point(t, z, Phi, delta, t_ref)
            if p is not None:
                return p
        d = self.design
        # V and its first three derivatives and the squared norm of z: one product
        zz = np.multiply.outer(z, z).reshape(-1)
        V, dV, d2V, d3V, z2, *w2 = (zz @ self._Q5).tolist()
        Phi_inf, imax = inf_norm_row(Phi)  # the row: the slopes' d/dt ‖Φ‖∞
        de, best, aux = self.scheme.point_values(Phi, Phi_inf, delta, t - t_ref, self.best)
        return Point(
            t=t,
            z=z,
            Phi=Phi,
            V=V,
            dV=dV,
            d2V=d2V,
            d3V=d3V,
            z2=z2,
            Phi_inf=Phi_inf,
            Vd=d.Vd(t),
            de=de,
            de_best=best,
            aux=aux,
            imax=imax,
            # the rounding bound of V (_linalg.quadratic_form_rounding's, from z ⊗ z)
            Vr=float(np.abs(zz) @ self._absG0) * self._Vr_factor,
            w2=tuple(v + e * z2 for v, e in zip(w2, self._G_err_list, strict=True)),
        )


def best_spec(design: Design) -> BestSpec | None:
    """What the best-allocation numerator needs, for schemes that use it with a bounded
    trigger (``None`` otherwise)."""
    if not design.coding.uses_best or design.trigger not in ("bounded", "delayed"):
        return None
    return BestSpec(design.n * design.pbar, design.coding.best_weights(design.trigger, design.T_M))
