"""Benchmark of ``bitrate-etc sweep`` (a script, not a timed test).

Measures, in one process, on a 400-run sweep of the paper's pbar = 12 scenario
(4 values of pbar x 2 of beta_fraction x 50 initial states sampled in a box, 40 s
horizon, output grid 200):

* ``plain``: the 400 ``simulate()`` calls alone, on experiments built beforehand, in a
  plain loop (BLAS limited to one thread, as in the sweep's workers);
* ``sweep -w 1``: the whole sweep in this process (expansion, experiment updates,
  batching, Parquet parts with fsync, consolidation);
* ``sweep -w 2``: the same with a pool of 2 worker processes (pool start included).

Prints the speed-up ``w1 / w2`` (target >= 1.7 on 2 cores) and the sweep's overhead per
run ``(w1 - plain) / 400`` relative to a run ``plain / 400`` (target < 10 %), in wall
time and in this process's CPU time (which other load on the machine disturbs less).

Also prints a calibration of the machine at that moment: the speed-up of two processes
running a pure-Python loop over one. On a shared or hyper-threaded host it is below 2,
and bounds what any process pool can reach there.

Run: ``PYTHONPATH=src python benchmarks/bench_sweep.py [--runs-per-point 50] [--repeat 4]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# the compiled kernels as a benchmark measures them: compiled here where numba's cache
# lacks them, not left to a background compilation (bitrate_etc._numba)
os.environ.setdefault("BITRATE_ETC_JIT", "1")

SWEEP = """
title = "benchmark: pbar x beta x 50 initial states"
base = "paper:inst-p12"
mode = "product"
[grid]
"channel.pbar" = [12, 16, 20, 24]
"performance.beta_fraction" = [0.5, 0.8]
[monte_carlo]
runs = {runs}
seed = 2026
[monte_carlo.sample]
"initial.x0" = {{ box = [[-6.0, 6.0], [-6.0, 6.0]] }}
[run]
output_grid = 200
"""


_LOOP = "s = 0\nfor i in range(6_000_000):\n    s += i\n"


def _idle_fraction(seconds: float = 1.0) -> float:
    """Share of CPU time idle over ``seconds`` (Linux /proc/stat; 1.0 elsewhere)."""

    def read() -> tuple[int, int]:
        with open("/proc/stat") as fh:
            v = [int(x) for x in fh.readline().split()[1:]]
        return v[3] + v[4], sum(v)

    try:
        i0, t0 = read()
        time.sleep(seconds)
        i1, t1 = read()
    except OSError:
        return 1.0
    return (i1 - i0) / max(1, t1 - t0)


def wait_idle(limit: float = 180.0) -> float:
    """Wait (up to ``limit`` s) until the machine is at least 90 % idle; return the share."""
    end = time.monotonic() + limit
    idle = _idle_fraction()
    while idle < 0.9 and time.monotonic() < end:
        idle = _idle_fraction()
    return idle


def calibration() -> float:
    """Wall time of one pure-Python loop / of two such loops in parallel processes x 2."""

    def wall(k: int) -> float:
        t = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _LOOP]) for _ in range(k)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t

    one = min(wall(1) for _ in range(2))
    two = min(wall(2) for _ in range(2))
    return 2 * one / two


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs-per-point", type=int, default=50)
    ap.add_argument(
        "--repeat",
        type=int,
        default=4,
        help="rounds of the three timings, in alternating order; medians are kept",
    )
    ap.add_argument(
        "--wait-idle",
        action="store_true",
        help="before each timing, wait until the machine is idle (a shared machine)",
    )
    args = ap.parse_args()

    from bitrate_etc import simulate
    from bitrate_etc.sweep import expand_runs, loads_sweep, open_executor, run_sweep
    from bitrate_etc.sweep.runner import limit_blas_threads

    limit_blas_threads()
    sweep = loads_sweep(SWEEP.format(runs=args.runs_per_point), source="<bench>")
    runs = expand_runs(sweep)
    n = len(runs)
    grid = sweep.spec.run.output_grid
    exps = [sweep.base.with_updates(r.params) for r in runs]
    simulate(exps[0], grid=grid)  # warm up imports

    def plain() -> tuple[float, float]:
        t, c = time.perf_counter(), time.process_time()
        for exp, r in zip(exps, runs, strict=True):
            simulate(exp, grid=grid, seed=r.seed)
        return time.perf_counter() - t, time.process_time() - c

    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))

    def sweep_time(workers: int) -> tuple[float, float, int, float]:
        out = tmp / f"w{workers}"
        shutil.rmtree(out, ignore_errors=True)
        t, c = time.perf_counter(), time.process_time()
        with open_executor(workers) as h:
            o = run_sweep(sweep, out, executor=h)
        dt, dc = time.perf_counter() - t, time.process_time() - c
        assert o.rows == n, o
        return dt, dc, o.tasks, o.simulate_seconds

    idles: list[float] = []

    def settle() -> None:
        if args.wait_idle:
            idles.append(wait_idle())

    try:
        settle()
        cal = calibration()
        p_runs, r1s, r2s = [], [], []
        # interleaved rounds in alternating order (plain, w1, w2; then w2, w1, plain): on a
        # shared or thermally limited host whatever runs first in a round runs faster, and a
        # fixed order turns that into a bias (measured: 31 % "overhead" in one order, 3 % in
        # the other)
        for i in range(args.repeat):
            steps = [
                lambda: p_runs.append(plain()),
                lambda: r1s.append(sweep_time(1)),
                lambda: r2s.append(sweep_time(2)),
            ]
            for step in steps if i % 2 == 0 else steps[::-1]:
                settle()
                step()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    t_plain = statistics.median(p[0] for p in p_runs)
    c_plain = statistics.median(p[1] for p in p_runs)
    t1 = statistics.median(r[0] for r in r1s)
    c1 = statistics.median(r[1] for r in r1s)
    tasks1 = r1s[0][2]
    sim1 = statistics.median(r[3] for r in r1s)
    t2 = statistics.median(r[0] for r in r2s)
    tasks2 = r2s[0][2]
    inner = (t1 - sim1) / n  # measured within one sweep: insensitive to drifting load
    per_run = t_plain / n
    overhead = (t1 - t_plain) / n
    c_overhead = (c1 - c_plain) / n
    print(
        f"cores: {os.cpu_count()}, runs: {n}, output grid: {grid}, median of {args.repeat} rounds"
    )
    if idles:
        print(f"idle share before the timings: {', '.join(f'{x:.2f}' for x in idles)}")
    print(f"machine calibration : 2 pure-Python processes run {cal:.2f}x faster than 1 (ideal 2)")
    print(f"plain simulate loop : {t_plain:7.3f} s  ({1e3 * per_run:.2f} ms per run)")
    print(f"sweep --workers 1   : {t1:7.3f} s  ({tasks1} tasks)")
    print(f"sweep --workers 2   : {t2:7.3f} s  ({tasks2} tasks, pool start included)")
    print(f"speed-up w1 / w2    : {t1 / t2:7.3f}   (target >= 1.7)")
    print(
        f"overhead per run    : {1e3 * overhead:7.3f} ms = {100 * overhead / per_run:.2f} % "
        "of a run, wall time   (target < 10 %)"
    )
    print(
        f"                      {1e3 * c_overhead:7.3f} ms = "
        f"{100 * c_overhead / (c_plain / n):.2f} % of a run, CPU time of this process"
    )
    print(
        f"                      {1e3 * inner:7.3f} ms = {100 * inner / (sim1 / n):.2f} % of a run, "
        "wall time of sweep -w 1 outside simulate() over the time inside it"
    )


if __name__ == "__main__":
    main()
