"""How ``simulate``'s cost grows with the horizon and with the state dimension.

Not a test: prints two markdown tables (for docs/performance.md) and draws
``docs/images/performance-scaling.png``.

* **Horizon.** Two loops that keep transmitting at horizons 40, 400 and 4000 s: Section
  VI's delayed-disturbed scenario (Theorem V.4, ν = 0.01: V_d settles at V0), and its
  instantaneous p̄ = 12 scenario (Theorem IV.7, no disturbance) with the same V0 > 0 in
  place of 0, beside the same loop by ``scipy.integrate.solve_ivp`` (as below; the baseline
  has no delayed trigger and no disturbance). Wall time, transmissions, time per
  transmission and per simulated second: linear cost is a constant time per transmission.
* **Dimension.** Random plants of the campaign's generator (``random_experiment``, n_max =
  10) with the bounded trigger, the hypercube quantizer and no disturbance, ``PER_N``
  accepted designs per n in ``DIMS`` over a 20 s horizon; beside each, the same loop with
  ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-9, terminal events in closed form:
  ``bench_simulate.solve_ivp_loop``). Time per transmission, median over the plants; the
  ratio is per plant, then the median.

* **Examples.** Every experiment in ``examples/`` with n ≤ 6 (paper, compare, reliability,
  timing, tutorial): the whole run's time over its transmissions.

Times are medians of ``--repeat`` runs in this process (BLAS limited to one thread: the
matrices are tiny); ratios are what carries over to another machine.

Run: ``python benchmarks/bench_scaling.py [--repeat 3]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

# the compiled kernels as a benchmark measures them: compiled here where numba's cache
# lacks them, not left to a background compilation (bitrate_etc._numba)
os.environ.setdefault("BITRATE_ETC_JIT", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_simulate import solve_ivp_loop  # noqa: E402

import bitrate_etc as be  # noqa: E402
from bitrate_etc.experiment import parse_experiment  # noqa: E402
from bitrate_etc.paper import scenario_path  # noqa: E402
from bitrate_etc.sweep.campaign import _with_trigger, random_experiment  # noqa: E402

HORIZONS = (40.0, 400.0, 4000.0)
DIMS = (2, 4, 6, 8, 10)
PER_N = 8
SEED = 2026


def _median_time(fn, repeat: int) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    out, ts = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


#: the horizon table's loops: (label, scenario, whether solve_ivp runs it beside)
HORIZON_LOOPS = (
    ("delayed-disturbed", "delayed-disturbed", False),
    ("inst-p12, V0 > 0", "inst-p12", True),
)


def horizon_table(repeat: int) -> list[tuple[str, float, float, int, float | None, int]]:
    """(loop, horizon, simulate's median wall time, its transmissions, solve_ivp's wall time
    or None, its transmissions) for every loop of :data:`HORIZON_LOOPS` and horizon."""
    # V_d settles at delayed-disturbed's V0 (the smallest (15b) allows with nu = 0.01): the
    # instantaneous loop without disturbance keeps sending too (its "auto" V0 is 0, and
    # V_d would leave binary64's range before 4000 s)
    V0 = be.design_from_experiment(be.load_experiment(scenario_path("delayed-disturbed"))).V0
    rows: list[tuple[str, float, float, int, float | None, int]] = []
    for label, name, baseline in HORIZON_LOOPS:
        exp = be.load_experiment(scenario_path(name))
        if baseline:
            exp = exp.with_updates({"performance.V0": V0})
        for h in HORIZONS:
            e = exp.with_updates({"simulation.horizon": h})
            t, r = _median_time(lambda e=e: be.simulate(e), repeat)
            assert r.success, r.message  # type: ignore[attr-defined]
            t_b, k_b = None, 0
            if baseline:
                d = be.design_from_experiment(e)
                t_b, times = _median_time(lambda d=d, h=h: solve_ivp_loop(d, h), 1)
                k_b = len(times)  # type: ignore[arg-type]
            rows.append((label, h, t, r.summary.count, t_b, k_b))  # type: ignore[attr-defined]
    return rows


#: the example folders whose experiments `examples_table` runs (n <= 6; network/ and
#: sweeps/ hold other kinds of files)
EXAMPLE_DIRS = ("paper", "compare", "reliability", "timing", "tutorial")


def examples_table(repeat: int) -> list[tuple[str, int, float, int]]:
    """Every example experiment with n <= 6: (path, n, median wall time, transmissions)."""
    rows = []
    for folder in EXAMPLE_DIRS:
        for path in sorted((ROOT / "examples" / folder).glob("*.toml")):
            exp = be.load_experiment(path)
            n = len(exp.plant.A)
            if n > 6:
                continue
            try:
                be.design_from_experiment(exp)
            except be.InfeasibleDesign:  # an example of a refusal: nothing to time
                continue
            t, r = _median_time(lambda exp=exp: be.simulate(exp), repeat)
            rows.append((f"{folder}/{path.name}", n, t, r.summary.count))  # type: ignore[attr-defined]
    return rows


def _plants(n: int, rng: np.random.Generator) -> list[be.Experiment]:
    found: list[be.Experiment] = []
    for _ in range(4000):
        data = random_experiment(rng, n_max=10)
        if len(data["plant"]["A"]) != n:
            continue
        data = _with_trigger(data, "bounded", "hypercube", 20.0)
        data["disturbance"] = {"nu": 0.0}
        exp = parse_experiment({"title": f"n = {n}", **data}, source="<bench>")
        try:
            d = be.design_from_experiment(exp)
        except be.BitrateEtcError:
            continue
        if np.linalg.cond(np.linalg.eig(d.A)[1]) > 1e6:
            continue  # the baseline's closed form needs a diagonalizable A
        found.append(exp)
        if len(found) == PER_N:
            break
    return found


def dimension_table(repeat: int) -> list[tuple[int, float, float, float, int]]:
    rng = np.random.default_rng(SEED)
    rows = []
    for n in DIMS:
        ours_tx, base_tx, ratios, counts = [], [], [], []
        for exp in _plants(n, rng):
            d = be.design_from_experiment(exp)
            t_o, r = _median_time(lambda exp=exp: be.simulate(exp), repeat)
            if not r.success or r.summary.count < 2:  # type: ignore[attr-defined]
                continue
            t_b, times = _median_time(lambda d=d: solve_ivp_loop(d, 20.0), 1)
            k_o, k_b = r.summary.count, max(1, len(times))  # type: ignore[attr-defined]
            ours_tx.append(t_o / k_o)
            base_tx.append(t_b / k_b)
            ratios.append((t_b / k_b) / (t_o / k_o))
            counts.append(k_o)
        if ours_tx:
            rows.append(
                (
                    n,
                    statistics.median(ours_tx),
                    statistics.median(base_tx),
                    statistics.median(ratios),
                    len(ours_tx),
                )
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--plot", default=str(ROOT / "docs" / "images" / "performance-scaling.png"))
    args = ap.parse_args(argv)
    with threadpool_limits(limits=1, user_api="blas"):
        be.simulate(be.load_experiment(scenario_path("inst-p12")))  # imports, caches
        hrows = horizon_table(args.repeat)
        erows = examples_table(args.repeat)
        nrows = dimension_table(args.repeat)
    print(
        "| loop | horizon (s) | wall (s) | transmissions | ms per transmission "
        "| ms per simulated s | solve_ivp: wall (s) | transmissions | ms per transmission "
        "| ratio per transmission |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, h, t, k, t_b, k_b in hrows:
        ours = f"| {label} | {h:g} | {t:.3f} | {k} | {1e3 * t / k:.2f} | {1e3 * t / h:.2f} |"
        if t_b is None:
            print(ours + " | | | |")
        else:
            ratio = (t_b / max(k_b, 1)) / (t / k)
            print(ours + f" {t_b:.2f} | {k_b} | {1e3 * t_b / max(k_b, 1):.2f} | {ratio:.1f}x |")
    print()
    print("| example | n | wall (ms) | transmissions | ms per transmission |")
    print("|---|---|---|---|---|")
    for name, n, t, k in erows:
        print(f"| {name} | {n} | {1e3 * t:.1f} | {k} | {1e3 * t / max(k, 1):.2f} |")
    print()
    print("| n | plants | simulate, ms per transmission | solve_ivp, ms per transmission | ratio |")
    print("|---|---|---|---|---|")
    for n, o, b, q, m in nrows:
        print(f"| {n} | {m} | {1e3 * o:.2f} | {1e3 * b:.2f} | {q:.1f}x |")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(8.0, 3.2), layout="constrained")
    for i, (label, _, baseline) in enumerate(HORIZON_LOOPS):  # a loop's two lines, one colour
        rs = [r for r in hrows if r[0] == label]
        hs, color = [r[1] for r in rs], f"C{i}"
        a.loglog(hs, [r[2] for r in rs], "o-", color=color, label=f"simulate, {label}")
        if baseline:
            a.loglog(hs, [r[4] for r in rs], "s--", color=color, label=f"solve_ivp, {label}")
    a.set_xlabel("horizon (s)")
    a.set_ylabel("wall time (s)")
    a.set_title("Section VI's loops, V_d settling at V0")
    a.legend(fontsize="small")
    b.semilogy([r[0] for r in nrows], [1e3 * r[1] for r in nrows], "o-", label="simulate")
    b.semilogy([r[0] for r in nrows], [1e3 * r[2] for r in nrows], "s--", label="solve_ivp RK45")
    b.set_xlabel("state dimension n")
    b.set_ylabel("ms per transmission")
    b.set_title("random plants, bounded trigger")
    b.legend()
    Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.plot, dpi=120)
    print(f"\nplot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
