"""The spread rounding gives the numbers a page shows, measured over a seeded ensemble.

A number of one run after its first few events is decided by rounding (docs/numerics.md):
quantization amplifies a one-ulp difference about 2^p-fold per transmission, so another
CPU or BLAS kernel computes another trajectory. This script stands in for other machines:
it runs the experiment as it is, at other event placements (``simulation.event_rtol``
from 1e-10 to 1e-14: every one a correct simulation) and with x(t0) perturbed by
``--x0-rel`` relative (each coordinate times 1 + rel u, u uniform in [-1, 1] from
``numpy.random.default_rng(--seed)``), and prints, for every field a page shows, the
default run's value, the ensemble's min / median / max and a tolerance for the docs test's
``[X ± T]`` (tests/docs/test_docs.py): X the middle of the range, T about 1.75 times its
half-range rounded up to a readable value ("exact" when every member agrees); a margin
1 − max V/V_d at an event (below 1e-8) as the range from 0, the guarantee, to a round bound
above 1.2 times the largest.

Three kinds of file:

* an experiment file: ``simulate``'s summary (the fields of ``bitrate-etc simulate``'s line);
* an experiment file with ``--compare``: every row of ``bitrate-etc compare``'s table;
* a sweep file (it has ``base``): the statuses and the transmissions of the whole sweep
  (``bitrate-etc sweep``'s last line), each sampled x(t0) perturbed as above.

Usage::

    python scripts/doc_spreads.py EXPERIMENT.toml [--runs 30] [--seed 2026] [--x0-rel 1e-6]
        [--set KEY=VALUE]... [--horizon H] [--compare]
    python scripts/doc_spreads.py examples/sweeps/pbar-beta.toml --runs 10

``--set channel.pbar=8`` applies a dotted key first (the value is read as TOML).
"""

from __future__ import annotations

import argparse
import math
import statistics
import tomllib
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import bitrate_etc as be

#: the event placements of the ensemble (the default, 1e-12, is member 0)
RTOLS = (1e-10, 3e-11, 1e-11, 3e-12, 3e-13, 1e-13, 3e-14, 1e-14)


#: the fields that are a performance margin 1 − max V/V_d
MARGINS = ("margin", "1 - max V/V_d")

#: the readable tolerances: these times a power of ten
STEPS = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)


def nice_ceil(x: float) -> float:
    """The least of :data:`STEPS` times a power of ten that is >= x (x > 0)."""
    e = math.floor(math.log10(x))
    return next(m * 10.0**e for m in STEPS if m * 10.0**e >= x * (1 - 1e-9))


def tolerance(values: Sequence[float], integer: bool = False) -> str:
    """``[X ± T]`` covering ``values`` with a margin (T about 1.75 times the half-range,
    rounded up to a readable value, and at least X's distance to either end), or "exact"."""
    lo, hi = min(values), max(values)
    if hi == lo:
        return "exact"
    T0 = 1.75 * (hi - lo) / 2.0
    e = math.floor(math.log10(T0)) - 1  # X to one digit finer than T
    X = float(round((lo + hi) / 2.0)) if integer else round((lo + hi) / 2.0, -e)
    T = nice_ceil(max(T0, hi - X, X - lo))
    if integer:
        T = max(1.0, math.ceil(T))
        return f"[{X:.0f} ± {T:.0f}]"
    if max(abs(X), T) < 1e-3:
        return f"[{X:.2g} ± {T:.2g}]"
    return f"[{X:.{max(0, -e)}f} ± {T:g}]"


def margin_tolerance(values: Sequence[float]) -> str:
    """``[m ± m]`` for a performance margin 1 − max V/V_d at an event: from 0 (the guarantee)
    to the least 1, 2 or 5 times a power of ten above 1.2 times the largest."""
    top = min(
        m * 10.0**e for e in range(-16, 3) for m in (1, 2, 5) if m * 10.0**e >= 1.2 * max(values)
    )
    return f"[{top / 2:.2g} ± {top / 2:.2g}]"


def perturbations(n: int, runs: int, seed: int, rel: float) -> list[tuple[float, ...]]:
    """``runs`` factors of x(t0), each coordinate 1 + rel u, u uniform in [-1, 1]."""
    u = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(runs, n))
    return [tuple(float(1.0 + rel * v) for v in row) for row in u]


def members(exp: be.Experiment, runs: int, seed: int, rel: float) -> list[tuple[str, Any]]:
    """The ensemble: the experiment, its other placements, its perturbed x(t0)."""
    out: list[tuple[str, Any]] = [("default", exp)]
    out += [(f"event_rtol {r:g}", exp.with_updates({"simulation.event_rtol": r})) for r in RTOLS]
    x0 = list(exp.initial.x0)
    for i, f in enumerate(perturbations(len(x0), runs, seed, rel)):
        perturbed = [x * g for x, g in zip(x0, f, strict=True)]
        out.append((f"x0 #{i}", exp.with_updates({"initial.x0": perturbed})))
    return out


def report(rows: list[dict[str, Any]], title: str) -> None:
    """min / median / max of every field of ``rows`` (one dict per member, member 0 the
    default run)."""
    print(f"## {title}: {len(rows)} runs")
    print(f"{'field':<26} {'default':>12} {'min':>12} {'median':>12} {'max':>12}  docs")
    for key in rows[0]:
        vals = [r[key] for r in rows]
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
            fv = [float(v) for v in vals if math.isfinite(v)]
            if not fv:
                continue
            med = statistics.median(fv)
            integer = all(isinstance(v, int) for v in vals)
            event_margin = key in MARGINS and min(fv) > 0.0 and max(fv) < 1e-8
            docs = margin_tolerance(fv) if event_margin else tolerance(fv, integer)
            print(
                f"{key:<26} {vals[0]:>12.6g} {min(fv):>12.6g} {med:>12.6g} {max(fv):>12.6g}  {docs}"
            )
        else:
            counts = Counter(map(str, vals))
            print(f"{key:<26} {vals[0]!s:>12}  {dict(counts)}")
    print()


def summary_of(exp: be.Experiment, horizon: float | None) -> dict[str, Any]:
    r = be.simulate(exp, horizon=horizon)
    s = r.summary
    t0, H = r.design.t0, float(exp.simulation.horizon if horizon is None else horizon)
    late = sum(tx.bits for tx in r.transmissions if tx.t > (t0 + H) / 2.0)
    return {
        "status": str(r.status),
        "count": s.count,
        "total_bits": s.total_bits,
        "rate_bps": s.rate_bps,
        "rate_2nd_half_bps": late / ((H - t0) / 2.0),
        "mean_inter_transmission": s.mean_inter_transmission,
        "min_inter_transmission": s.min_inter_transmission,
        "max_inter_transmission": s.max_inter_transmission,
        "max_bits": s.max_bits,
        "margin": 1.0 - s.max_performance_ratio,
        "first_transmission": s.first_transmission,
    }


def compare_rows(exp: be.Experiment, horizon: float | None) -> dict[str, dict[str, Any]]:
    from bitrate_etc.comparison import compare

    out: dict[str, dict[str, Any]] = {}
    for row in compare(exp, horizon=horizon).rows:
        if row.status.startswith("n/a"):
            continue
        out[row.loop] = {
            "status": row.status,
            "bits": row.total_bits,
            "bit/s": row.rate_bps,
            "bit/s, 2nd half": row.rate_second_half_bps,
            "tx": row.transmissions,
            "min gap (s)": row.min_inter_transmission,
            "1 - max V/V_d": 1.0 - row.worst_b,
            "B(H, t0)": row.necessary_bits,
            "bits / B": row.ratio_to_bound,
            "min bits - B": row.min_margin_bits,
        }
    return out


def sweep_totals(path: str, runs: int, seed: int, rel: float) -> list[dict[str, Any]]:
    """The sweep's statuses and transmissions, as it is, at the other placements and with
    every sampled x(t0) perturbed (one factor per member)."""
    from bitrate_etc.sweep import load_sweep
    from bitrate_etc.sweep.spec import expand_runs

    sweep = load_sweep(path)
    settings = sweep.spec.run
    expanded = expand_runs(sweep)
    n = len(sweep.base.initial.x0)
    variants: list[dict[str, Any]] = [{}]  # what each member changes in every run
    variants += [{"simulation.event_rtol": r} for r in RTOLS]
    variants += [{"x0 factors": f} for f in perturbations(n, runs, seed, rel)]
    out = []
    for variant in variants:
        statuses: Counter[str] = Counter()
        transmissions = 0
        for run in expanded:
            params = dict(run.params)
            if "x0 factors" in variant:
                x0 = params.get("initial.x0", list(sweep.base.initial.x0))
                f = variant["x0 factors"]
                params["initial.x0"] = [x * g for x, g in zip(x0, f, strict=True)]
            else:
                params.update(variant)
            try:
                exp = sweep.base.with_updates(params)
                res = be.simulate(exp, grid=settings.output_grid, horizon=settings.horizon)
            except be.InfeasibleDesign:
                statuses["infeasible"] += 1
                continue
            statuses[str(res.status)] += 1
            transmissions += res.summary.count
        out.append(
            {
                "statuses": ", ".join(f"{v} {k}" for k, v in sorted(statuses.items())),
                "transmissions": transmissions,
            }
        )
    return out


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file", help="an experiment file, or a sweep file")
    ap.add_argument("--runs", type=int, default=30, help="runs with x(t0) perturbed")
    ap.add_argument("--seed", type=int, default=2026, help="seed of the perturbations")
    ap.add_argument("--x0-rel", type=float, default=1e-6, help="relative perturbation of x(t0)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--horizon", type=float, default=None)
    ap.add_argument("--compare", action="store_true", help="the rows of `bitrate-etc compare`")
    args = ap.parse_args(argv)
    if "base" in tomllib.loads(Path(args.file).read_text(encoding="utf-8")):
        report(sweep_totals(args.file, args.runs, args.seed, args.x0_rel), args.file)
        return
    exp = be.load_experiment(args.file)
    if args.set:
        updates = {}
        for item in args.set:
            key, _, value = item.partition("=")
            updates[key] = tomllib.loads(f"v = {value}")["v"]
        exp = exp.with_updates(updates)
    ensemble = members(exp, args.runs, args.seed, args.x0_rel)
    if args.compare:
        tables = [compare_rows(e, args.horizon) for _, e in ensemble]
        for loop in tables[0]:
            report([t[loop] for t in tables if loop in t], f"{args.file}: {loop}")
    else:
        report([summary_of(e, args.horizon) for _, e in ensemble], args.file)


if __name__ == "__main__":
    main()
