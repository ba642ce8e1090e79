"""The value of timing, measured (issue 14): payload rate over Proposition III.2's rate
against θ_max γ, for the Section VI plant and a scalar plant, timing scheme against the
hypercube and modal schemes.

For each plant (the initial uncertainty of docs/theory/timing-scheme.md §11, so that the
zoom packet's flight does not bind: x̂(t0) = x(t0) + 7e-5, d_e(t0) = 1e-4) and each
θ_max γ, the timing scheme runs ``--seeds`` times with Δ_k uniform in [0, γ] (unknown to
both ends beforehand) over ``--horizon`` seconds, once with Δ_k = γ (``delay = "worst"``)
and once with Δ_k = 0 (``delay = "zero"``). Every run's payload bits (zoom packet
included) are divided by the necessary bits B(T, t0) of (10) over the same horizon, the
bound Proposition III.2's rate comes from. The design's predictions (nominal and
any-pattern, the longest-window bound, :func:`~bitrate_etc.coding._timing_math.value_of_timing`)
are tabulated beside, and the largest measured ratio against the any-pattern bound. The
hypercube and modal schemes run with the bounded trigger (p̄ = 20) over an instantaneous
channel: their bits with no delay at all, the best case for them, drawn as horizontal lines.
Every run's monitors are checked: the script exits 1 when one fails.

Usage: ``python scripts/value_of_timing.py [--horizon 100] [--seeds 3] [--out docs/figures]``
(prints the Markdown table; writes value-of-timing.png).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import bitrate_etc as be
from bitrate_etc.coding import _timing_math as tm

PLANTS = {
    "Section VI plant": {
        "plant": {"A": [[1.0, -2.0], [1.0, 4.0]], "B": [[0.0], [1.0]]},
        "controller": {"K": [[2.0, -8.0]]},
        "x0": [6.0, -4.0],
    },
    "scalar plant dx/dt = x + u, K = -2": {
        "plant": {"A": [[1.0]], "B": [[1.0]]},
        "controller": {"K": [[-2.0]]},
        "x0": [1.0],
    },
}
THETA_GAMMA = (0.001, 0.01, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0)


def experiment(spec: dict, horizon: float) -> be.Experiment:
    n = len(spec["x0"])
    return be.experiment.parse_experiment(
        {
            "title": "value of timing",
            "plant": spec["plant"],
            "controller": spec["controller"],
            "performance": {"Q": np.eye(n).tolist(), "beta_fraction": 0.8, "Vd0_factor": 1.1},
            "channel": {"pbar": 20},
            "initial": {
                "x0": spec["x0"],
                "xhat0": [v + 7e-5 for v in spec["x0"]],
                "de0": 1e-4,
            },
            "simulation": {"horizon": horizon, "trigger": "bounded"},
        }
    )


FAILED: list[str] = []


def ratio(r: be.SimulationResult, label: str) -> float:
    """The run's payload bits over B(T, t0) of (10), after checking its monitors."""
    bad = [m.name for m in r.monitors if not m.ok]
    if bad:
        FAILED.append(f"{label}: {', '.join(bad)}")
    return r.summary.total_bits / float(r.design.necessary_bits(r.horizon))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--horizon", type=float, default=100.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", default="docs/figures")
    args = ap.parse_args()
    curves = {}
    for name, spec in PLANTS.items():
        exp = experiment(spec, args.horizon)
        paper = be.design_from_experiment(exp.with_updates({"simulation.trigger": "finite"}))
        theta = max(m.theta for m in tm.timing_design(paper, 1e-3).active)
        flat = {
            k: ratio(be.simulate(exp.with_updates({"quantizer.kind": k})), f"{name}, {k}")
            for k in ("hypercube", "modal")
        }
        rows = []
        for tg in THETA_GAMMA:
            gamma = tg / theta
            pred = tm.value_of_timing(paper, [gamma])[0]
            timing = exp.with_updates(
                {
                    "quantizer.kind": "timing",
                    "simulation.trigger": "threshold",
                    "channel.delay": "uniform",
                    "channel.delay_bound": gamma,
                }
            )
            where = f"{name}, theta_max gamma = {tg:g}"
            uni = [
                ratio(
                    be.simulate(timing.with_updates({"simulation.seed": s})), f"{where}, seed {s}"
                )
                for s in range(args.seeds)
            ]
            ends = [
                ratio(be.simulate(timing.with_updates({"channel.delay": d})), f"{where}, {d}")
                for d in ("worst", "zero")
            ]
            rows.append((tg, gamma, pred, uni, ends, int(pred["timing_bits"])))
        curves[name] = (rows, flat)
        print(
            f"\n*{name}* (θ_max = {theta:.4f} 1/s; hypercube {flat['hypercube']:.3f}, "
            f"modal {flat['modal']:.3f} at zero delay)\n"
        )
        print(
            "| θ_max γ | γ (s) | timing bits | predicted (nominal) | predicted (any "
            "pattern) | uniform, mean [min, max] | Δ = γ | Δ = 0 | largest / any-pattern |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for tg, gamma, pred, uni, (w, z), tb in rows:
            top = max(*uni, w, z) / pred["ratio_worst"]
            print(
                f"| {tg:g} | {gamma:.4g} | {tb} | {pred['ratio']:.3f} | "
                f"{pred['ratio_worst']:.3f} | {np.mean(uni):.3f} [{min(uni):.3f}, {max(uni):.3f}] "
                f"| {w:.3f} | {z:.3f} | {top:.3f} |"
            )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, (name, (rows, flat)) in zip(axes, curves.items(), strict=True):
        x = [r[0] for r in rows]
        ax.plot(x, [r[2]["ratio"] for r in rows], "C2--", label="timing: design bound")
        ax.errorbar(
            x,
            [np.mean(r[3]) for r in rows],
            yerr=[
                [np.mean(r[3]) - min(r[3]) for r in rows],
                [max(r[3]) - np.mean(r[3]) for r in rows],
            ],
            fmt="C2o-",
            label="timing: uniform delays (measured)",
        )
        ax.plot(x, [r[4][0] for r in rows], "C2s:", label="timing: Δ = γ (measured)")
        ax.plot(x, [r[2]["ratio_worst"] for r in rows], "C3-.", label="timing: any-pattern bound")
        ax.axhline(flat["hypercube"], color="C0", label="hypercube (no delay)")
        ax.axhline(flat["modal"], color="C1", label="modal (no delay)")
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_xlabel("θ_max γ = (λ_max + β/2) γ")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("payload bits / B(T, t0) of (10)")
    axes[0].legend(fontsize=7)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "value-of-timing.png", dpi=120, bbox_inches="tight")
    print(f"\nfigure: {out / 'value-of-timing.png'}")
    if FAILED:
        print("monitors failed: " + "; ".join(FAILED))
        raise SystemExit(1)
    print("every run's monitors held")


if __name__ == "__main__":
    main()
