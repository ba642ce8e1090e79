"""Small numerical helpers shared by the design, the bounds and the flow."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidExperiment

FloatArray = NDArray[np.float64]

__all__ = [
    "FACTORIZATIONS",
    "ROWS_IN_PYTHON",
    "SLICES_BELOW",
    "Factorization",
    "FloatArray",
    "Memo",
    "as_matrix",
    "expm_small",
    "factorization",
    "gamma_k",
    "inf_norm",
    "inf_norm_row",
    "inf_norms",
    "is_hurwitz",
    "matrix_key",
    "quadratic_form_rounding",
    "remember",
    "row_max",
    "row_sums",
    "single_threaded_blas",
    "small_expm",
    "two_norm",
    "two_norm_2x2",
    "two_norms_2x2",
]

_K = TypeVar("_K")
_V = TypeVar("_V")


def remember(cache: dict[_K, _V], key: _K, make: Callable[[], _V], cap: int) -> _V:
    """``cache[key]``, made by ``make()`` on a miss; once ``cap`` entries are kept, the
    oldest goes. This is the eviction rule of every cache of the package (:class:`Memo`,
    :class:`Factorization`, :data:`FACTORIZATIONS`)."""
    hit = cache.get(key)
    if hit is None:
        if len(cache) >= cap:
            cache.pop(next(iter(cache)))
        hit = cache[key] = make()
    return hit


class Memo:
    """A pure function of one float, memoized: at most ``size`` values are kept, and once
    full the oldest goes (:func:`remember`)."""

    __slots__ = ("_fn", "_size", "_values")

    def __init__(self, fn: Callable[[float], Any], size: int) -> None:
        self._fn, self._size = fn, size
        self._values: dict[float, Any] = {}

    def __call__(self, x: float) -> Any:
        hit = self._values.get(x)
        if hit is None:
            hit = remember(self._values, x, lambda: self._fn(x), self._size)
        return hit


class Factorization:
    """The exponentials of one square matrix M, computed once and shared.

    * :meth:`expm` τ ↦ e^{Mτ} (:func:`expm_small`) and :meth:`expm_inf` τ ↦ ‖e^{Mτ}‖∞,
      each a :class:`Memo` of 4096 values;
    * :meth:`slot`: the data a user derives from M and what its key names (the flow's
      dyadic ladder and its powers; T* of the constants; the gain of B and the poles or
      weights), made once and kept with the factorization.

    Get one with :func:`factorization`: one object per matrix in a process, owned by
    :data:`FACTORIZATIONS`.
    """

    def __init__(self, M: FloatArray) -> None:
        self.M = M
        step = small_expm(M)
        self.expm: Memo = Memo(_read_only(step), 4096)
        self.expm_inf: Memo = Memo(lambda tau: inf_norm(step(tau)), 4096)
        self._slots: dict[Any, Any] = {}

    def slot(self, key: Any, make: Callable[[], _V]) -> _V:
        """The value kept under ``key``, made by ``make()`` the first time (at most 64
        keys; once full the oldest goes)."""
        out: _V = remember(self._slots, key, make, 64)
        return out


#: The owner of every :class:`Factorization`: keyed by the matrix's bytes, at most 64
#: matrices; once full, the oldest goes (:func:`remember`). The flows, the endpoints and
#: the bounds of the same loop share them, so a sweep of runs of one design factors its
#: matrices once.
FACTORIZATIONS: dict[bytes, Factorization] = {}


def _read_only(fn: Callable[[float], FloatArray]) -> Callable[[float], FloatArray]:
    """``fn`` whose arrays cannot be written: a memoized value is every caller's."""

    def out(tau: float) -> FloatArray:
        E = fn(tau)
        E.setflags(write=False)
        return E

    return out


def matrix_key(M: Any) -> bytes:
    """The key of a matrix in the package's caches: its binary64 entries and its shape."""
    X = np.ascontiguousarray(M, dtype=float)
    return X.tobytes() + str(X.shape).encode()


def factorization(M: FloatArray) -> Factorization:
    """The :class:`Factorization` of M (see :data:`FACTORIZATIONS`)."""
    M = np.ascontiguousarray(M, dtype=float)
    return remember(FACTORIZATIONS, matrix_key(M), lambda: Factorization(M), 64)


_EXPM_DEG = 18
#: the largest y with y^19/19! e^{2y} <= 1e-17: the degree-18 Taylor remainder of e^Y,
#: ||Y||_inf = y, relative to ||e^Y|| >= e^{-y}
_EXPM_REACH = 0.917
_EXPM_POWERS: dict[bytes, tuple[float, FloatArray]] = {}


def _expm_powers(A: FloatArray) -> tuple[float, FloatArray]:
    """‖A‖∞ and the normalized powers (A/‖A‖∞)^k, k ≤ 18, stacked (memoized per matrix)."""
    key = matrix_key(A)

    def make() -> tuple[float, FloatArray]:
        n = A.shape[0]
        nrm = inf_norm(A)
        An = A / nrm if nrm > 0.0 else A
        pw = [np.eye(n)]
        for _ in range(_EXPM_DEG):
            pw.append(An @ pw[-1])
        return nrm, np.array(pw).reshape(_EXPM_DEG + 1, n * n)

    return remember(_EXPM_POWERS, key, make, 256)


def expm_small(A: FloatArray, tau: float) -> FloatArray:
    """e^{Aτ} for a small square A: scaling and squaring of the degree-18 Taylor
    polynomial, whose remainder after scaling is below 1e-17 relative (exact to rounding
    like scipy's Padé, at a fraction of its overhead). The normalized powers (A/‖A‖∞)^k are
    formed once per matrix; n > 8 or ‖Aτ‖∞ > 58 go to ``scipy.linalg.expm``."""
    if A.shape[0] > 8:
        from scipy.linalg import expm

        return np.asarray(expm(A * tau), dtype=float)
    return _expm_scaled(A, _expm_powers(A), tau)


def small_expm(A: FloatArray) -> Callable[[float], FloatArray]:
    """τ ↦ :func:`expm_small` (A, τ) with A's powers looked up once."""
    if A.shape[0] > 8:
        return lambda tau: expm_small(A, tau)
    hit = _expm_powers(A)
    return lambda tau: _expm_scaled(A, hit, tau)


def _expm_scaled(A: FloatArray, hit: tuple[float, FloatArray], tau: float) -> FloatArray:
    n = A.shape[0]
    nrm, pw_arr = hit
    x = nrm * abs(tau)
    if x == 0.0:
        return np.eye(n)
    s = 0 if x <= _EXPM_REACH else math.ceil(math.log2(x / _EXPM_REACH))
    if s > 6:  # ‖Aτ‖∞ > 58: scipy's Padé needs fewer squarings
        from scipy.linalg import expm

        return np.asarray(expm(A * tau), dtype=float)
    y = math.ldexp(nrm * tau, -s)  # exact scaling by a power of 2
    coef = [1.0]
    c = 1.0
    for k in range(1, _EXPM_DEG + 1):
        c = c * y / k
        coef.append(c)
    E: FloatArray = (np.array(coef) @ pw_arr).reshape(n, n)
    for _ in range(s):
        E = E @ E
    return E


_CONTROLLER: Any = None


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Limit BLAS to one thread: the loop's matrices are tiny, and a multi-threaded BLAS
    on a busy machine makes each 4x4 ``expm`` orders of magnitude slower.

    The thread pools are looked up once per process (``threadpool_limits`` scans the
    loaded libraries on every call, about a millisecond)."""
    global _CONTROLLER
    from threadpoolctl import ThreadpoolController

    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    with _CONTROLLER.limit(limits=1, user_api="blas"):
        yield


def as_matrix(value: Any, name: str, shape: tuple[int | None, int | None]) -> FloatArray:
    """Return ``value`` as a finite float matrix of the given shape, or raise.

    ``None`` in ``shape`` accepts any size along that axis.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidExperiment(
            f"`{name}` must be a matrix of numbers; got {value!r}", parameter=name
        ) from exc
    vector = arr.ndim == 1 and shape[0] == 1  # a row given as a flat list (x0, xhat0)
    if vector:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2:
        raise InvalidExperiment(
            f"`{name}` must be a 2-D matrix (a list of rows); got an array with "
            f"{arr.ndim} dimension(s)",
            parameter=name,
        )
    rows, cols = shape
    if (rows is not None and arr.shape[0] != rows) or (cols is not None and arr.shape[1] != cols):
        if vector:
            got, want = f"{arr.shape[1]} entries", f"{cols}"
        else:
            got = f"shape {arr.shape[0]}x{arr.shape[1]}"
            if rows is not None and cols is not None:
                want = f"{rows}x{cols}"
            elif rows is not None:
                want = f"{rows} rows (any number of columns)"
            else:
                want = f"{cols} columns (any number of rows)"
        raise InvalidExperiment(f"`{name}` has {got}; expected {want}", parameter=name)
    if not np.all(np.isfinite(arr)):
        raise InvalidExperiment(f"`{name}` has a non-finite entry: {arr.tolist()}", parameter=name)
    return arr


def two_norm(M: FloatArray) -> float:
    """Induced 2-norm (largest singular value); ``||v||_2`` for vectors."""
    return float(np.linalg.norm(M, 2)) if M.ndim == 2 else float(np.linalg.norm(M))


def two_norm_2x2(a: float, b: float, c: float, d: float) -> float:
    """‖[[a, b], [c, d]]‖₂ in closed form: (|(a + d) + i(c − b)| + |(a − d) + i(b + c)|) / 2.

    The matrix is z₁ w + z₂ w̄ as a map of w ∈ ℂ, with z₁ = ((a + d) + i(c − b)) / 2 and
    z₂ = ((a − d) + i(b + c)) / 2, so its singular values are |z₁| ± |z₂|. Sums of squares
    only (``math.hypot``): within a few ulps of the largest entry, as LAPACK's SVD, at a
    fraction of its cost.
    """
    return 0.5 * (math.hypot(a + d, c - b) + math.hypot(a - d, b + c))


def two_norms_2x2(Y: FloatArray) -> FloatArray:
    """The closed form of :func:`two_norm_2x2` on every matrix of a stack (R, 2, 2), with
    numpy's ``hypot`` (within an ulp of Python's, not always equal to it)."""
    a, b, c, d = Y[:, 0, 0], Y[:, 0, 1], Y[:, 1, 0], Y[:, 1, 1]
    out: FloatArray = 0.5 * (np.hypot(a + d, c - b) + np.hypot(a - d, b + c))
    return out


def inf_norm(M: FloatArray) -> float:
    """Induced infinity norm (largest absolute row sum); ``||v||_inf`` for vectors."""
    if M.ndim == 1:
        if M.size <= 16:  # without numpy's reduction machinery
            vals = [abs(v) for v in M.tolist()]
            total = sum(vals)  # NaN iff some entry is (the terms are ≥ 0)
            return math.nan if total != total else (max(vals) if vals else 0.0)
        return float(np.max(np.abs(M))) if M.size else 0.0
    return inf_norm_row(M)[0]


#: :func:`inf_norm_row` sums the rows in Python, in order, for matrices of at most this
#: many rows and columns (numpy's reduction beyond)
ROWS_IN_PYTHON = 8
#: :func:`row_sums` and :func:`row_max` go slice by slice, in order, for a last axis
#: shorter than this (numpy's reduction, pairwise for sums, from it on)
SLICES_BELOW = 8


def inf_norm_row(M: FloatArray) -> tuple[float, int]:
    """(‖M‖∞, the first row whose absolute sum attains it) of a matrix; (NaN, −1) when a
    row sum is NaN."""
    if M.shape[0] <= ROWS_IN_PYTHON and M.shape[1] <= ROWS_IN_PYTHON and M.size:
        sums = [sum(map(abs, row)) for row in M.tolist()]
        total = sum(sums)  # NaN iff some row sum is (the sums are ≥ 0)
        if total != total:
            return math.nan, -1
        top = float(max(sums))
        return top, sums.index(top)
    sums_a = np.sum(np.abs(M), axis=1)
    r = int(np.argmax(sums_a))
    top = float(sums_a[r])
    return (math.nan, -1) if top != top else (top, r)


def row_sums(X: FloatArray) -> FloatArray:
    """Σ_j X[..., j]. For a last axis shorter than 8, slice by slice, left to right: the
    order numpy's own reduction uses there, several times faster (strided views too)."""
    if X.shape[-1] >= SLICES_BELOW:
        return np.asarray(X.sum(axis=-1))
    out = X[..., 0].copy()
    for j in range(1, X.shape[-1]):
        out += X[..., j]
    return out


def row_max(X: FloatArray) -> FloatArray:
    """max_j X[..., j], slice by slice for a last axis shorter than 8 (NaN propagates)."""
    if X.shape[-1] >= SLICES_BELOW:
        return np.asarray(X.max(axis=-1))
    out = X[..., 0].copy()
    for j in range(1, X.shape[-1]):
        np.maximum(out, X[..., j], out=out)
    return out


def inf_norms(stack: FloatArray) -> FloatArray:
    """‖M_k‖∞ of each matrix of a (k, rows, columns) stack (NaN propagates)."""
    return row_max(row_sums(np.abs(stack)))


def is_hurwitz(M: FloatArray) -> bool:
    return bool(np.all(np.linalg.eigvals(M).real < 0.0))


def quadratic_form_rounding(X: FloatArray, absP: FloatArray, terms: int) -> FloatArray:
    """A bound on the rounding of V = xᵀPx evaluated in binary64 from the rows x of ``X``
    (1-D: one state): γ_k |x|ᵀ|P||x|, γ_k = k u / (1 − k u), u = 2^-53, where ``terms``
    = k counts the roundings any one product z_i P_ij z_j meets on its way into the sum,
    whatever the summation order (Higham, *Accuracy and Stability of Numerical
    Algorithms*, §3.1). Relative to V it is γ_k times |x|ᵀ|P||x| / xᵀPx, the cancellation
    of the form at x: up to κ(P) for a state along P's small eigenvectors with large
    entries (5.7e5 at an event of a campaign plant with κ(P) = 4e7: V off by 3.6e-11
    relative, docs/numerics.md). The event detector's margin and the performance monitor's
    tolerance on grid rows both take it."""
    ax = np.abs(X)
    amp = row_sums((ax @ absP) * ax)
    return np.asarray(amp * gamma_k(terms))


def gamma_k(k: int) -> float:
    """γ_k = k u / (1 − k u), u = 2^-53: the relative rounding of a sum of k terms or a
    product of k factors in binary64 (Higham, §3.1)."""
    ku = k * 2.0**-53
    return ku / (1.0 - ku)
