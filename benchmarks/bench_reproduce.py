"""Benchmark of ``bitrate-etc reproduce`` (a script, not a timed test).

The reproduction's ensemble (300 members x 5 scenarios, ``bitrate_etc.paper.ensemble``)
is most of its cost. Measures, in one process, interleaved over ``--repeat`` rounds:

* ``w1``: ``reproduce(..., workers=1)``, everything in this process (its wall time, and
  its CPU time, which other load on the machine disturbs less);
* ``w2``: ``reproduce(..., workers=2)``, the ensemble's members but the default one in a
  pool of 2 processes (pool start included).

Prints the medians, the speed-up ``w1 / w2`` and the time on 2 idle cores that the CPU time
implies: the whole CPU time (``w1``) over the 2 cores, since this process's part (the
default member, then the figures while the workers run, then the files) overlaps the
members', but at least that part itself. Target: reproduce within 15 s on 2
cores (issue 19; issue 22's target is 3 s).

Also prints a calibration of the machine at that moment: the speed-up of two processes
running a pure-Python loop over one (below 2 on a loaded or hyper-threaded host).

Run: ``PYTHONPATH=src python benchmarks/bench_reproduce.py [--repeat 3]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

# the compiled kernels as a benchmark measures them: compiled here where numba's cache
# lacks them, not left to a background compilation (bitrate_etc._numba)
os.environ.setdefault("BITRATE_ETC_JIT", "1")


def _spin(n: int) -> int:
    s = 0
    for i in range(n):
        s += i * i
    return s


def calibration(n: int = 3_000_000) -> float:
    t = time.perf_counter()
    _spin(n)
    one = time.perf_counter() - t
    with ProcessPoolExecutor(2) as ex:
        list(ex.map(_spin, [10], chunksize=1))  # start the pool
        t = time.perf_counter()
        list(ex.map(_spin, [n, n]))
        two = time.perf_counter() - t
    return 2 * one / two


def one_run(workers: int) -> tuple[float, float]:
    from bitrate_etc.report import reproduce

    with tempfile.TemporaryDirectory() as tmp:
        w0, c0 = time.perf_counter(), time.process_time()
        rep = reproduce(Path(tmp) / "r", workers=workers, write_runs=True)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    if not rep.success:
        raise SystemExit(f"reproduce failed: {rep.failures()}")
    return wall, cpu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    from bitrate_etc.paper import SCENARIOS, ensemble

    members = len(ensemble())
    w1: list[tuple[float, float]] = []
    w2: list[tuple[float, float]] = []
    for _ in range(args.repeat):
        w1.append(one_run(1))
        w2.append(one_run(2))
    m1 = statistics.median(w for w, _ in w1)
    c1 = statistics.median(c for _, c in w1)
    m2 = statistics.median(w for w, _ in w2)
    # this process's CPU in the w2 run (the default member, the figures, the files), which
    # overlaps the members' (the figures are drawn while the workers run)
    own = statistics.median(c for _, c in w2)
    implied = max(own, c1 / 2)
    print(
        f"reproduce, {members} members x {len(SCENARIOS)} scenarios "
        f"(median of {args.repeat} rounds):"
    )
    print(f"  w1: wall {m1:.2f} s, CPU {c1:.2f} s")
    print(f"  w2: wall {m2:.2f} s (CPU in this process {own:.2f} s)")
    print(f"  speed-up w1/w2: {m1 / m2:.2f}")
    print(
        f"  implied on 2 idle cores: {implied:.2f} s "
        f"(all CPU / 2, at least this process's {own:.2f} s)"
    )
    print(f"  per run (w1 CPU): {1e3 * c1 / (members * len(SCENARIOS)):.1f} ms")
    print(f"  calibration, 2 processes over 1: {calibration():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
