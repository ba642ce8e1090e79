"""The plant dx/dt = A x + B u + v of (2), with its checks."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._linalg import FloatArray, as_matrix, factorization, matrix_key
from .errors import InfeasibleDesign, InvalidExperiment

__all__ = ["Plant", "design_gain"]


@dataclass(frozen=True, eq=False)
class Plant:
    """A linear time-invariant plant ``dx/dt = A x + B u + v`` (eq. (2)).

    The pair (A, B) must be stabilizable (Section II); this is checked with the
    Popov-Belevitch-Hautus test on every eigenvalue of ``A`` with a non-negative real part.

    Parameters
    ----------
    A : (n, n) array
        The plant's state matrix.
    B : (n, m) array
        The plant's input matrix.
    """

    A: FloatArray
    B: FloatArray

    def __post_init__(self) -> None:
        A = as_matrix(self.A, "plant.A", (None, None))
        if A.shape[0] != A.shape[1]:
            raise InvalidExperiment(
                f"`plant.A` must be square; got shape {A.shape[0]}x{A.shape[1]}",
                parameter="plant.A",
            )
        B = as_matrix(self.B, "plant.B", (A.shape[0], None))
        A.setflags(write=False)
        B.setflags(write=False)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        return int(self.B.shape[1])

    @classmethod
    def from_statespace(cls, sys: Any) -> Plant:
        """Build from a ``control.StateSpace`` (only its A and B are used)."""
        return cls(np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float))

    @classmethod
    def coerce(cls, obj: Any) -> Plant:
        if isinstance(obj, Plant):
            return obj
        if hasattr(obj, "A") and hasattr(obj, "B"):
            return cls.from_statespace(obj)
        raise InvalidExperiment(
            f"expected a Plant or a control.StateSpace; got {type(obj).__name__}",
            parameter="plant",
        )

    def uncontrollable_unstable_modes(self, tol: float = 1e-9) -> list[complex]:
        """Eigenvalues with Re >= 0 that fail the PBH rank test (empty when stabilizable)."""
        bad: list[complex] = []
        n = self.n
        scale = max(1.0, float(np.linalg.norm(self.A)), float(np.linalg.norm(self.B)))
        for lam in np.linalg.eigvals(self.A):
            if lam.real < 0:
                continue
            pbh = np.hstack([self.A - lam * np.eye(n), self.B.astype(complex)])
            s = np.linalg.svd(pbh, compute_uv=False)
            if s[-1] <= tol * scale:
                bad.append(complex(lam))
        return bad

    def check_stabilizable(self) -> None:
        bad = self.uncontrollable_unstable_modes()
        if bad:
            raise InfeasibleDesign(
                "(A, B) is not stabilizable (Section II assumes it is): the eigenvalue(s) "
                + ", ".join(f"{z.real:.6g}{z.imag:+.6g}j" for z in bad)
                + " of A with Re >= 0 are uncontrollable (PBH test)",
                parameter="plant",
                rule="Section II (stabilizability)",
            )


def design_gain(
    plant: Plant,
    *,
    poles: list[complex] | None = None,
    lqr: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Design ``K`` (with ``u = K x``, so ``A + B K`` is Hurwitz) with python-control.

    ``control.place`` and ``control.lqr`` return ``K`` for ``u = -K x``; the sign is
    flipped here to match the paper's convention ``Abar = A + B K``. A gain is kept with
    the factorization of A (:meth:`~bitrate_etc._linalg.Factorization.slot`, keyed by B
    and the poles or the weights), so the designs of one plant (an ensemble, a sweep, a
    campaign's triggers and quantizers) compute it once; each call returns its own copy.
    """
    if (poles is None) == (lqr is None):
        raise InvalidExperiment(
            "give exactly one of `controller.poles` or `controller.lqr`", parameter="controller"
        )
    if poles is not None:
        if len(poles) != plant.n:
            raise InvalidExperiment(
                f"`controller.poles` must have n = {plant.n} entries; got {len(poles)}",
                parameter="controller.poles",
            )
        key_p = ("gain: poles", matrix_key(plant.B), tuple(complex(z) for z in poles))
        placed: FloatArray = factorization(plant.A).slot(key_p, lambda: _placed(plant, poles))
        return placed.copy()
    if lqr is None:  # unreachable: exactly one of the two was checked above
        raise InvalidExperiment("`controller.lqr` is missing", parameter="controller.lqr")
    Qc, Rc = lqr
    _check_lqr_weight(Qc, "controller.lqr.Q", definite=False)
    _check_lqr_weight(Rc, "controller.lqr.R", definite=True)
    key = ("gain: lqr", matrix_key(plant.B), matrix_key(Qc), matrix_key(Rc))
    optimal: FloatArray = factorization(plant.A).slot(key, lambda: _lqr(plant, Qc, Rc))
    return optimal.copy()


def _placed(plant: Plant, poles: list[complex]) -> FloatArray:
    """K of ``control.place`` (sign flipped), its accuracy checked."""
    import control  # lazy: python-control is slow to import

    try:
        with warnings.catch_warnings():  # its accuracy is judged below, in one line
            warnings.simplefilter("ignore")
            K = -np.asarray(control.place(plant.A, plant.B, poles), dtype=float)
    except Exception as exc:  # python-control raises several types here
        raise InfeasibleDesign(
            f"`controller.poles` = {poles} cannot be placed: {exc}",
            parameter="controller.poles",
            rule="pole placement",
        ) from exc
    K = K.reshape(plant.m, plant.n)
    _check_placed(plant, K, poles)
    return K


def _lqr(plant: Plant, Qc: FloatArray, Rc: FloatArray) -> FloatArray:
    """K of ``control.lqr`` (sign flipped)."""
    import control  # lazy: python-control is slow to import

    try:
        Kl, _, _ = control.lqr(plant.A, plant.B, Qc, Rc)
    except Exception as exc:
        raise InfeasibleDesign(
            f"`controller.lqr` has no solution: {exc}", parameter="controller.lqr", rule="LQR"
        ) from exc
    return -np.asarray(Kl, dtype=float).reshape(plant.m, plant.n)


def _check_lqr_weight(M: FloatArray, key: str, *, definite: bool) -> None:
    """An LQR weight of the cost ∫ xᵀQx + uᵀRu: symmetric, Q ⪰ 0 and R ≻ 0 (else the
    Riccati solution need not stabilize, or not exist)."""
    M = np.asarray(M, dtype=float)
    scale = max(1.0, float(np.max(np.abs(M)))) if M.size else 1.0
    if not np.allclose(M, M.T, rtol=0.0, atol=1e-12 * scale):
        raise InvalidExperiment(
            f"`{key}` is not symmetric (the LQR cost x'Qx + u'Ru needs symmetric weights)",
            parameter=key,
        )
    lo = float(np.min(np.linalg.eigvalsh(0.5 * (M + M.T))))
    if lo < 0.0 or (definite and lo <= 0.0):
        need = "positive definite" if definite else "positive semidefinite"
        raise InvalidExperiment(
            f"`{key}` is not {need}: its least eigenvalue is {lo:.6g} (the LQR cost "
            "x'Qx + u'Ru needs Q >= 0 and R > 0); use e.g. a diagonal with positive entries",
            parameter=key,
        )


def _check_placed(plant: Plant, K: FloatArray, poles: list[complex]) -> None:
    """The poles of A + BK are the requested ones (to 1e-6 relative); a nearly
    uncontrollable pair makes the placement inaccurate (and K huge), which is refused."""
    got = np.sort_complex(np.linalg.eigvals(plant.A + plant.B @ K))
    want = np.sort_complex(np.asarray(poles, dtype=complex))
    scale = max(1.0, float(np.max(np.abs(want))))
    # match each requested pole to the nearest placed one
    err = max(float(np.min(np.abs(got - w))) for w in want) / scale
    if err > 1e-6:
        raise InfeasibleDesign(
            f"`controller.poles` = {[complex(p) for p in poles]} were placed only to "
            f"{err:.2g} relative (A + BK has eigenvalues "
            f"{', '.join(f'{z.real:.6g}{z.imag:+.6g}j' for z in got)}; ||K|| = "
            f"{np.linalg.norm(K):.3g}): (A, B) is nearly uncontrollable there; use "
            "`controller.lqr`, or poles closer to the open-loop ones",
            parameter="controller.poles",
            rule="pole placement",
        )
