"""Compile the package's numba kernels into numba's disk cache, in the background.

Started by :func:`bitrate_etc._numba.start_warming` (``python -m bitrate_etc.warm_kernels
LOCK``, ``BITRATE_ETC_JIT=1``) when a process finds numba's cache without them; that
process and the others meanwhile run the reference, whose results are the same bit for
bit. It runs short simulations that call every kernel with the arguments real runs pass
(:func:`warm`), then removes LOCK, or leaves ``failed`` in it where the cache
still lacks a kernel (a cache folder that cannot be written: the kernels then compile in
each process at their first use, as with ``BITRATE_ETC_JIT=1``).
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

__all__ = ["main", "warm"]

#: the horizon (s) of the warming runs: a few events each
HORIZON = 4.0


def warm() -> None:
    """Run the simulations that compile every kernel (:mod:`bitrate_etc.jit`'s and the
    modal scheme's): Section VI's p̄ = 12 scenario, its delayed, disturbed one, and the
    first with the second's disturbance and the modal quantizer."""
    from .experiment import QuantizerSpec, loads_experiment
    from .loop import simulate
    from .paper import scenario_text

    p12 = loads_experiment(scenario_text("inst-p12"))
    delayed = loads_experiment(scenario_text("delayed-disturbed"))
    modal = p12.model_copy(
        update={"disturbance": delayed.disturbance, "quantizer": QuantizerSpec(kind="modal")}
    )
    for exp in (p12, delayed, modal):
        simulate(exp, horizon=HORIZON)


def entry_points() -> tuple[object, ...]:
    """The dispatchers called from Python of every kernel module (what :func:`warm`
    fills)."""
    from . import _jit_kernels
    from .coding import _modal_kernels

    return (*_jit_kernels.ENTRY_POINTS, *_modal_kernels.ENTRY_POINTS)


def main(argv: list[str] | None = None) -> int:
    """Warm the kernels, then settle the lock file ``argv[0]``: removed, or ``failed``."""
    args = sys.argv[1:] if argv is None else argv
    lock = Path(args[0]) if args else None
    if hasattr(os, "nice"):
        os.nice(10)  # the command that started it goes first
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    try:
        warm()
        missing = [getattr(d, "__name__", repr(d)) for d in entry_points() if not _on_disk(d)]
    except Exception as exc:  # recorded in the lock for the processes that follow
        missing = [f"{type(exc).__name__}: {exc}"]
    except BaseException:  # stopped (SIGTERM, SIGINT): the next process starts it again
        if lock is not None:
            lock.unlink(missing_ok=True)
        raise
    if lock is not None:
        if missing:
            lock.write_text(f"failed: {', '.join(missing)}\n", encoding="utf-8")
        else:
            lock.unlink(missing_ok=True)
    return 1 if missing else 0


def _on_disk(dispatcher: object) -> bool:
    """:func:`bitrate_etc._numba.cached` of a fresh dispatcher of the same function (the
    one of this process has compiled it, which says nothing of the disk)."""
    from numba import njit

    from ._numba import cached

    return cached(njit(cache=True)(dispatcher.py_func))  # type: ignore[attr-defined]


if __name__ == "__main__":
    raise SystemExit(main())
