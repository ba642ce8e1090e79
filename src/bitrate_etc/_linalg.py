"""Small numerical helpers shared by the design, the bounds and the flow."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["FloatArray", "as_matrix", "inf_norm", "is_hurwitz", "single_threaded_blas", "two_norm"]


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
    from .errors import InvalidExperiment

    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidExperiment(
            f"`{name}` must be a matrix of numbers; got {value!r}", parameter=name
        ) from exc
    if arr.ndim == 1 and shape[0] is not None and shape[0] == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2:
        raise InvalidExperiment(
            f"`{name}` must be a 2-D matrix (a list of rows); got an array with "
            f"{arr.ndim} dimension(s)",
            parameter=name,
        )
    for axis, want in enumerate(shape):
        if want is not None and arr.shape[axis] != want:
            raise InvalidExperiment(
                f"`{name}` has shape {arr.shape[0]}x{arr.shape[1]}; expected "
                f"{shape[0] if shape[0] is not None else 'any'}x"
                f"{shape[1] if shape[1] is not None else 'any'}",
                parameter=name,
            )
    if not np.all(np.isfinite(arr)):
        raise InvalidExperiment(f"`{name}` has a non-finite entry: {arr.tolist()}", parameter=name)
    return arr


def two_norm(M: FloatArray) -> float:
    """Induced 2-norm (largest singular value); ``||v||_2`` for vectors."""
    return float(np.linalg.norm(M, 2)) if M.ndim == 2 else float(np.linalg.norm(M))


def inf_norm(M: FloatArray) -> float:
    """Induced infinity norm (largest absolute row sum); ``||v||_inf`` for vectors."""
    if M.ndim == 1:
        return float(np.max(np.abs(M))) if M.size else 0.0
    return float(np.max(np.sum(np.abs(M), axis=1)))


def is_hurwitz(M: FloatArray) -> bool:
    return bool(np.all(np.linalg.eigvals(M).real < 0.0))
