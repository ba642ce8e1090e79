"""The comparisons the compiled kernels (:mod:`bitrate_etc._jit_kernels`,
:mod:`bitrate_etc.coding._modal_kernels`) make as their references do, NaN included:
Python's ``max(a, b)`` and ``min(a, b)`` (the first argument unless the second compares
greater or smaller), numpy's ``maximum`` and ``minimum`` (NaN propagates). Imported by
those kernel modules only: this module imports numba."""

from __future__ import annotations

from numba import njit

__all__ = ["npmax", "npmin", "pmax", "pmin"]


@njit(cache=True, inline="always")
def pmax(a: float, b: float) -> float:
    """Python's max(a, b)."""
    return b if b > a else a


@njit(cache=True, inline="always")
def pmin(a: float, b: float) -> float:
    """Python's min(a, b)."""
    return b if b < a else a


@njit(cache=True, inline="always")
def npmax(a: float, b: float) -> float:
    """numpy's maximum(a, b): NaN propagates."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@njit(cache=True, inline="always")
def npmin(a: float, b: float) -> float:
    """numpy's minimum(a, b): NaN propagates."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a <= b else b
