"""Whether the package's compiled kernels may run: numba imports and the environment
variable ``BITRATE_ETC_JIT`` is not ``0`` (read at each call, so a test or a user can
switch them off for the runs that follow). Each kernel module adds its own conditions
(:func:`bitrate_etc.jit.enabled`: numba's BLAS products equal numpy's)."""

from __future__ import annotations

import os

__all__ = ["available"]


def available() -> bool:
    """numba imports and ``BITRATE_ETC_JIT`` is not ``0``."""
    if os.environ.get("BITRATE_ETC_JIT", "1") == "0":
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True
