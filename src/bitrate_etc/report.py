"""Reproduce the paper's Section VI: run every scenario, draw its figures, compare its numbers.

:func:`reproduce` writes, atomically (whole or not at all), into ``out_dir``::

    report.md            the published numbers beside ours, the facts, the guarantees, figures
    report.json          the same, for machines
    figures/fig1..5.png  the paper's Fig. 1-5 (and .pdf)
    experiments/*.toml   the experiment files used (copied from the package)
    runs/<scenario>/     each run: result.json, trajectory.csv, transmissions.csv

and returns a :class:`ReproductionResult` whose ``success`` is true only when every
guarantee held and every published number (:data:`bitrate_etc.paper.PUBLISHED`) and fact
(:data:`bitrate_etc.paper.FACTS`) is matched within its stated tolerance.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from ._version import __version__
from .paper import (
    FACTS,
    PLACEMENTS,
    PUBLISHED,
    SCENARIOS,
    Published,
    PublishedFact,
    scenario_text,
)
from .result import SimulationResult

__all__ = [
    "FactCheck",
    "GuaranteeCheck",
    "NumberCheck",
    "ReproductionResult",
    "compare",
    "draw_paper_figures",
    "reproduce",
    "run_scenarios",
]

#: ``progress(done, total, what)`` is called before each step and once at the end.
Progress = Callable[[int, int, str], None]

FIGURES: tuple[tuple[str, str], ...] = (
    ("fig1", "Fig. 1: V and V_d, instantaneous communication, (a) pbar = 12, (b) pbar = 20"),
    (
        "fig2",
        "Fig. 2: (a) bits per transmission, pbar = 20; (b) cumulative bits, pbar = 12 and 20, "
        "with the necessary bound of Proposition III.2 and the sufficient bound of Corollary V.7",
    ),
    (
        "fig3",
        "Fig. 3: delayed communication with disturbance, (a) V and V_d, "
        "(b) inter-transmission times",
    ),
    ("fig4", "Fig. 4: the same run, (a) bits per transmission, (b) cumulative bits"),
    (
        "fig5",
        "Fig. 5: delayed communication, no disturbance, (a) bits per transmission of Sim2, "
        "(b) cumulative bits of Sim1 and Sim2 with the bounds",
    ),
)


# ============================================================================ results


@dataclass(frozen=True)
class NumberCheck:
    """One published number beside ours."""

    key: str
    scenario: str | None
    what: str
    published: float
    ours: float
    abs_tol: float
    ok: bool
    source: str
    why: str
    #: the other reading of an average (horizon / count), shown beside ours
    alternative: float | None = None
    note: str = ""
    #: (event_rtol, our value) at every event placement, the default first (empty for
    #: numbers that do not depend on the trajectory)
    placements: tuple[tuple[float, float], ...] = ()

    @property
    def diff(self) -> float:
        return abs(self.ours - self.published)


@dataclass(frozen=True)
class FactCheck:
    key: str
    statement: str
    source: str
    check: str
    ok: bool
    detail: str
    #: (event_rtol, holds, what we found) at every event placement, the default first
    placements: tuple[tuple[float, bool, str], ...] = ()


@dataclass(frozen=True)
class GuaranteeCheck:
    scenario: str
    name: str
    ok: bool
    message: str


@dataclass(frozen=True)
class ReproductionResult:
    """What :func:`reproduce` found; ``success`` decides the exit code of the CLI."""

    out_dir: Path | None
    numbers: tuple[NumberCheck, ...]
    facts: tuple[FactCheck, ...]
    guarantees: tuple[GuaranteeCheck, ...]
    figures: tuple[Path, ...] = ()
    elapsed_s: float = 0.0
    results: Mapping[str, SimulationResult] = field(default_factory=dict, repr=False)

    @property
    def success(self) -> bool:
        return (
            all(c.ok for c in self.numbers)
            and all(f.ok for f in self.facts)
            and all(g.ok for g in self.guarantees)
        )

    def failures(self) -> list[str]:
        """One line per failed number, fact or guarantee."""
        out = [
            f"{c.key} ({c.what}, {c.scenario or 'design'}): ours {c.ours:.6g}, paper "
            f"{c.published:.6g}, |diff| {c.diff:.3g} > tolerance {c.abs_tol:g}"
            + (f" at each of the {len(c.placements)} event placements" if c.placements else "")
            for c in self.numbers
            if not c.ok
        ]
        out += [
            f"{f.key}: {f.statement}: not reproduced ({f.detail})" for f in self.facts if not f.ok
        ]
        out += [
            f"guarantee {g.name} failed on {g.scenario}: {g.message}"
            for g in self.guarantees
            if not g.ok
        ]
        return out

    def to_dict(self) -> dict[str, Any]:
        def clean(d: dict[str, Any]) -> dict[str, Any]:
            return {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()
            }

        return {
            "tool": "bitrate-etc",
            "version": __version__,
            "success": self.success,
            "elapsed_s": self.elapsed_s,
            "numbers": [clean({**asdict(c), "diff": c.diff}) for c in self.numbers],
            "facts": [asdict(f) for f in self.facts],
            "guarantees": [asdict(g) for g in self.guarantees],
            "figures": [str(p) for p in self.figures],
            "failures": self.failures(),
        }


# ============================================================================ running


def run_scenarios(
    progress: Progress | None = None,
    total: int | None = None,
    *,
    event_rtol: float | None = None,
    step: int = 0,
) -> dict[str, Any]:
    """Simulate every Section VI scenario from its shipped experiment file."""
    from .experiment import loads_experiment
    from .simulate import simulate

    out: dict[str, SimulationResult] = {}
    total = len(SCENARIOS) if total is None else total
    where = "" if event_rtol is None else f" (event_rtol {event_rtol:g})"
    for i, sc in enumerate(SCENARIOS):
        if progress is not None:
            progress(step + i, total, f"simulating {sc.name}{where}")
        exp = loads_experiment(scenario_text(sc.name), source=f"examples/paper/{sc.name}.toml")
        out[sc.name] = simulate(exp, event_rtol=event_rtol)
    return out


def run_placements(
    progress: Progress | None = None, total: int | None = None
) -> dict[float, dict[str, SimulationResult]]:
    """Every scenario at every event placement of :data:`~bitrate_etc.paper.PLACEMENTS`
    (``{event_rtol: {scenario: result}}``, the default placement first)."""
    total = len(SCENARIOS) * len(PLACEMENTS) if total is None else total
    return {
        rtol: run_scenarios(progress, total, event_rtol=rtol, step=i * len(SCENARIOS))
        for i, rtol in enumerate(PLACEMENTS)
    }


# ============================================================================ comparing


def _design_value(results: Mapping[str, SimulationResult], key: str, scenario: str | None) -> float:
    d = results[scenario or "inst-p12"].design
    return {
        "P11": float(d.P[0, 0]),
        "P12": float(d.P[0, 1]),
        "P22": float(d.P[1, 1]),
    }[key]


def _ours(
    pub: Published, results: Mapping[str, SimulationResult]
) -> tuple[float, float | None, str]:
    """Our value of a published number, the other reading (or None), and a note."""
    key = pub.key
    if key in ("P11", "P12", "P22"):
        return _design_value(results, key, pub.scenario), None, ""
    if pub.scenario is None or pub.scenario not in results:
        raise KeyError(key)
    r = results[pub.scenario]
    d, s = r.design, r.summary
    if key.startswith("gamma1"):
        return float(d.gamma1), None, ""
    if key.startswith("V0"):
        return float(d.V0), None, ""
    if key.startswith("T_M"):
        return float(d.T_M), None, ""
    if key.startswith("count"):
        return float(s.count), None, f"first at t = {s.first_transmission:.4g} s"
    if key.startswith("mean"):
        return (
            float(s.mean_inter_transmission),
            float(s.horizon_over_count),
            "ours: mean of t_{k+1} - t_k over k >= 1; other reading: horizon / count",
        )
    if key.startswith("min"):
        return float(s.min_inter_transmission), None, "min of t_{k+1} - t_k over k >= 1"
    raise KeyError(key)


def _interp_cumulative(r: SimulationResult) -> Callable[[np.ndarray], np.ndarray]:
    """The paper's interpolated cumulative bits: linear through (t0, 0), (t_k, C_k)."""
    t = np.concatenate([[r.design.t0], r.times()])
    c = np.concatenate([[0.0], r.cumulative_bits()])

    def f(x: np.ndarray) -> np.ndarray:
        return np.interp(x, t, c)

    return f


def _fact(fact: PublishedFact, results: Mapping[str, SimulationResult]) -> FactCheck:
    def done(ok: bool, detail: str) -> FactCheck:
        return FactCheck(fact.key, fact.statement, fact.source, fact.check, bool(ok), detail)

    if fact.key == "pk_eq_pbar_p12":
        r = results["inst-p12"]
        pbar = r.design.pbar
        eq = sum(tx.p == pbar for tx in r.transmissions)
        n = len(r.transmissions)
        return done(n > 0 and eq >= n - 1, f"p_k = {pbar} on {eq} of {n} transmissions")
    if fact.key == "pk_lt_pbar_p20":
        r = results["inst-p20"]
        pbar = r.design.pbar
        lt = sum(tx.p < pbar for tx in r.transmissions)
        n = len(r.transmissions)
        ps = [tx.p for tx in r.transmissions]
        return done(
            n > 0 and lt == n,
            f"p_k < {pbar} on {lt} of {n} transmissions (p_k from {min(ps)} to {max(ps)})",
        )
    if fact.key == "gap_p20_p12":
        r12, r20 = results["inst-p12"], results["inst-p20"]
        c12 = _interp_cumulative(r12)
        t20, cum20 = r20.times(), r20.cumulative_bits()
        gaps = cum20 - c12(t20)
        early = float(np.max(gaps[:4]))
        k = int(np.argmax(gaps[:4]))
        early_rel = early / float(c12(t20[k]))
        end = float(cum20[-1] - r12.cumulative_bits()[-1])
        end_rel = end / float(r12.cumulative_bits()[-1])
        return done(
            early > 0 and end_rel < early_rel,
            f"largest gap at pbar = 20's first four transmissions {early:+.1f} bits "
            f"({100 * early_rel:+.1f}%); at the horizon {end:+.0f} bits ({100 * end_rel:+.1f}%: "
            f"{cum20[-1]:.0f} against {r12.cumulative_bits()[-1]:.0f})",
        )
    if fact.key == "sim2_vs_sim1":
        r1, r2 = results["delayed-sim1"], results["delayed-sim2"]
        c1 = _interp_cumulative(r1)
        t2, cum2 = r2.times(), r2.cumulative_bits()
        gaps = cum2 - c1(t2)
        if gaps.size < 5:
            return done(False, f"Sim2 has only {gaps.size} transmissions")
        before = bool(np.all(gaps[:4] > 0))
        after = bool(np.all(gaps[4:] <= 0))
        return done(
            before and after,
            "C2 - C1 at Sim2's t_k: "
            + ", ".join(f"{g:+.0f}" for g in gaps)
            + f"; totals Sim1 {r1.cumulative_bits()[-1]:.0f}, Sim2 {cum2[-1]:.0f} bits",
        )
    return done(False, "no check is implemented for this fact")


def _guarantees(results: Mapping[str, SimulationResult]) -> list[GuaranteeCheck]:
    from .plots import cor57_bound

    out: list[GuaranteeCheck] = []
    for name, r in results.items():
        out += [GuaranteeCheck(name, m.name, m.ok, m.message) for m in r.monitors]
        d = r.design
        if d.nu == 0.0 and r.transmissions:
            # Corollary V.7: n(p_lower_k + sum_{i<k} p_i) <= bound_k
            bound = cor57_bound(r)
            prev = np.concatenate([[0.0], r.cumulative_bits()[:-1]])
            lhs = prev + d.n * np.array([tx.p_lower for tx in r.transmissions], dtype=float)
            slack = bound - lhs
            k = int(np.argmin(slack))
            out.append(
                GuaranteeCheck(
                    name,
                    "cor_V7_bits",
                    bool(np.all(slack >= 0)),
                    f"n(p_lower_k + sum_(i<k) p_i) <= Corollary V.7 bound on every transmission; "
                    f"least slack {slack[k]:.3g} bits at k = {k + 1}",
                )
            )
    return out


def compare(
    results: Mapping[str, SimulationResult],
    others: Mapping[float, Mapping[str, SimulationResult]] | None = None,
) -> ReproductionResult:
    """Compare runs of every scenario (``{name: result}``) with the paper. Writes nothing.

    ``others``: the same scenarios at other event placements (``{event_rtol: results}``,
    see :data:`~bitrate_etc.paper.PLACEMENTS`). What depends on the trajectory (counts,
    inter-transmission times, the paper's statements about its runs) then matches when it
    matches at the default placement or at one of the others: the paper's run is one
    admissible trajectory among those, and which one cannot be told from the paper.
    Design constants are judged on ``results`` alone; guarantees must hold on every run.
    """
    others = {} if others is None else dict(others)
    default_rtol = next(iter(results.values())).event_rtol if results else PLACEMENTS[0]
    numbers: list[NumberCheck] = []
    for pub in PUBLISHED:
        try:
            ours, alt, note = _ours(pub, results)
        except KeyError:
            ours, alt, note = math.nan, None, "no run or no rule to compute it"
        ok = math.isfinite(ours) and pub.matches(ours)
        placed: tuple[tuple[float, float], ...] = ()
        if pub.trajectory_sensitive and others:
            values = [(default_rtol, ours)]
            for rtol, res in others.items():
                try:
                    values.append((rtol, _ours(pub, res)[0]))
                except KeyError:
                    values.append((rtol, math.nan))
            placed = tuple(values)
            ok = any(math.isfinite(v) and pub.matches(v) for _, v in values)
        numbers.append(
            NumberCheck(
                pub.key,
                pub.scenario,
                pub.what,
                pub.value,
                ours,
                pub.abs_tol,
                ok,
                pub.source,
                pub.why,
                alt,
                note,
                placed,
            )
        )
    facts = []
    for fact in FACTS:
        f = _fact(fact, results)
        if others:
            found = [(default_rtol, f.ok, f.detail)]
            found += [
                (rtol, g.ok, g.detail)
                for rtol, g in ((r, _fact(fact, res)) for r, res in others.items())
            ]
            f = replace(f, ok=any(ok for _, ok, _ in found), placements=tuple(found))
        facts.append(f)
    guarantees = _guarantees(results)
    for rtol, res in others.items():
        guarantees += [
            replace(g, scenario=f"{g.scenario} (event_rtol {rtol:g})") for g in _guarantees(res)
        ]
    return ReproductionResult(
        None, tuple(numbers), tuple(facts), tuple(guarantees), results=dict(results)
    )


# ============================================================================ figures


def draw_paper_figures(
    results: Mapping[str, SimulationResult],
    folder: str | Path,
    *,
    formats: tuple[str, ...] = ("png", "pdf"),
    progress: Progress | None = None,
    step: int = 0,
    total: int = 0,
) -> list[Path]:
    """Draw the paper's Fig. 1-5 from the runs into ``folder`` (``fig1.png`` ...)."""
    from . import plots

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    p12, p20 = results["inst-p12"], results["inst-p20"]
    dd = results["delayed-disturbed"]
    s1, s2 = results["delayed-sim1"], results["delayed-sim2"]
    written: list[Path] = []

    def pair() -> tuple[Any, Any, Any]:
        fig, axs = plots.new_figure(2, 1, width=5.6, height=3.8)
        return fig, axs[0, 0], axs[0, 1]

    def save(fig: Any, name: str, title: str) -> None:
        nonlocal step
        fig.suptitle(title, fontsize="medium")
        written.extend(plots.save_figure(fig, folder / name, formats))
        step += 1

    def tick(name: str) -> None:
        if progress is not None:
            progress(step, total, f"drawing {name}")

    tick("Fig. 1")
    fig, a, b = pair()
    plots.v_vd(p12, a, title=r"(a) $\bar p = 12$")
    plots.v_vd(p20, b, title=r"(b) $\bar p = 20$")
    save(fig, "fig1", "Fig. 1: instantaneous communication, no disturbance")

    tick("Fig. 2")
    fig, a, b = pair()
    plots.bits_per_transmission(p20, a, title=r"(a) bits per transmission, $\bar p = 20$")
    plots.cumulative_bits(
        p12,
        b,
        label=r"$\bar p = 12$",
        color=plots.C_V,
        bounds=("necessary", "cor57"),
        steps=False,
    )
    plots.cumulative_bits(
        p20, b, label=r"$\bar p = 20$", color=plots.C_VD, bounds=("cor57",), steps=False
    )
    b.set_title(r"(b) cumulative bits, interpolated")
    save(fig, "fig2", "Fig. 2: bits, instantaneous communication")

    tick("Fig. 3")
    fig, a, b = pair()
    plots.v_vd(dd, a, title=rf"(a) $V$ and $V_d$ ($V_0 = {dd.design.V0:.4g}$)")
    a.axhline(dd.design.V0, color="0.5", linewidth=0.8, linestyle=":")
    plots.inter_transmission_times(dd, b, title="(b) inter-transmission times")
    save(fig, "fig3", rf"Fig. 3: delay $\Delta_k = T_M$, disturbance $\nu = {dd.design.nu:g}$")

    tick("Fig. 4")
    fig, a, b = pair()
    plots.bits_per_transmission(dd, a, title="(a) bits per transmission")
    plots.cumulative_bits(dd, b, title="(b) cumulative bits, interpolated", steps=False)
    if dd.design.nu > 0:
        b.text(
            0.98,
            0.03,
            "no bound drawn: Prop. III.2 assumes $V_0 = 0$,\nCor. V.7 assumes $\\nu = 0$",
            transform=b.transAxes,
            ha="right",
            va="bottom",
            fontsize="x-small",
            color="0.35",
        )
    save(
        fig, "fig4", rf"Fig. 4: bits, delay $\Delta_k = T_M$, disturbance $\nu = {dd.design.nu:g}$"
    )

    tick("Fig. 5")
    fig, a, b = pair()
    plots.bits_per_transmission(s2, a, title="(a) bits per transmission, Sim2")
    plots.cumulative_bits(
        s1, b, label="Sim1", color=plots.C_V, bounds=("necessary", "cor57"), steps=False
    )
    plots.cumulative_bits(s2, b, label="Sim2", color=plots.C_VD, bounds=("cor57",), steps=False)
    b.set_title("(b) cumulative bits, interpolated")
    save(fig, "fig5", r"Fig. 5: delay $\Delta_k = T_M$, no disturbance, $\bar p = 20$")
    return written


# ============================================================================ report


def _fmt(x: float | None, digits: int = 5) -> str:
    if x is None:
        return ""
    if isinstance(x, float) and not math.isfinite(x):
        return "n/a"
    if float(x).is_integer() and abs(x) >= 1:
        return str(int(x))
    return f"{x:.{digits}g}"


def _spread(c: NumberCheck) -> str:
    """min–max of our values over the placements, and where the number matched."""
    if not c.placements:
        return "n/a (not trajectory-dependent)"
    vals = [v for _, v in c.placements if math.isfinite(v)]
    hits = sum(1 for _, v in c.placements if math.isfinite(v) and abs(v - c.published) <= c.abs_tol)
    lo, hi = (min(vals), max(vals)) if vals else (math.nan, math.nan)
    return f"{_fmt(lo, 5)} to {_fmt(hi, 5)}; matched at {hits} of {len(c.placements)}"


def _held(f: FactCheck) -> str:
    if not f.placements:
        return ""
    yes = [f"{r:g}" for r, ok, _ in f.placements if ok]
    return f"{len(yes)} of {len(f.placements)}" + (f" ({', '.join(yes)})" if yes else "")


def _cell(x: object) -> str:
    """Text safe inside a Markdown table cell."""
    return str(x).replace("|", "\\|").replace("\n", " ")


def _markdown(rep: ReproductionResult, files: list[tuple[str, str]]) -> str:
    import matplotlib
    import scipy

    L: list[str] = []
    verdict = (
        "**REPRODUCED**: every guarantee held on every run and every published number and "
        "fact is matched within its stated tolerance (what depends on the trajectory: at one "
        "of the event placements at least, see below)."
        if rep.success
        else "**NOT REPRODUCED**: " + "; ".join(rep.failures())
    )
    L += [
        "# Reproduction of Section VI",
        "",
        "P. Tallapragada and J. Cortés, *Event-Triggered Stabilization of Linear Systems Under "
        "Bounded Bit Rates*, IEEE TAC, Section VI (Simulations).",
        "",
        f"Generated by `bitrate-etc reproduce` (bitrate-etc {__version__}; Python "
        f"{platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"matplotlib {matplotlib.__version__}; {platform.system()} {platform.machine()}) "
        f"in {rep.elapsed_s:.1f} s.",
        "",
        verdict,
        "",
        "## Published numbers",
        "",
        "Tolerances and their reasons live in `bitrate_etc.paper.PUBLISHED`. "
        "'ours' for averages is the mean of t_{k+1} − t_k over k ≥ 1 (the paper's T_k); the "
        "column 'horizon / count' is the other reading of 'average' and is shown for "
        "information (it does not decide the verdict).",
        "",
        "**Event placements.** Every event is placed within `event_rtol`·max(1, t) before its "
        "true crossing. Quantization amplifies where, inside that window, an event sits (a "
        "1e-12 shift moves the next events by orders of magnitude more), so counts, "
        "inter-transmission times and the paper's statements about its runs are defined only "
        "up to the spread of correct simulations. Each scenario is therefore run at "
        + ", ".join(f"{r:g}" for r in PLACEMENTS)
        + f" (`bitrate_etc.paper.PLACEMENTS`, fixed in advance; 'ours' is the default, "
        f"{PLACEMENTS[0]:g}); a trajectory-sensitive number or statement matches when it "
        "matches at one placement at least (the paper's run is one admissible trajectory, "
        "and the paper does not say which). Design constants do not depend on the "
        "placement; the guarantees must hold on every run.",
        "",
        "| key | scenario | quantity | paper | ours | horizon / count | abs. diff | tolerance "
        "| over the placements | match | why this tolerance |",
        "|---|---|---|---:|---:|---:|---:|---:|---|:---:|---|",
    ]
    for c in rep.numbers:
        L.append(
            f"| `{c.key}` | {c.scenario or 'all'} | {_cell(c.what)} | {_fmt(c.published)} | "
            f"{_fmt(c.ours, 6)} | {_fmt(c.alternative, 5)} | {_fmt(c.diff, 3)} | "
            f"±{c.abs_tol:g} | {_spread(c)} | {'yes' if c.ok else '**NO**'} | {_cell(c.why)} |"
        )
    L += [
        "",
        "## Statements of the paper (p_k facts)",
        "",
        "| key | the paper says | our test | match | what we found (default placement) "
        "| holds at the placements |",
        "|---|---|---|:---:|---|---|",
    ]
    for f in rep.facts:
        L.append(
            f"| `{f.key}` | {_cell(f.statement)} ({f.source}) | {_cell(f.check)} | "
            f"{'yes' if f.ok else '**NO**'} | {_cell(f.detail)} | {_held(f)} |"
        )
    others = [f for f in rep.facts if len(f.placements) > 1]
    if others:
        L += ["", "What we found at the other placements:", ""]
        for f in others:
            for rtol, ok, detail in f.placements[1:]:
                L.append(
                    f"- `{f.key}`, event_rtol {rtol:g}: {'holds' if ok else 'does not hold'}"
                    f" ({_cell(detail)})"
                )
    L += [
        "",
        "## Guarantees checked on every run",
        "",
        "| scenario | guarantee | held | detail |",
        "|---|---|:---:|---|",
    ]
    for g in rep.guarantees:
        L.append(
            f"| {g.scenario} | {g.name} | {'yes' if g.ok else '**NO**'} | {_cell(g.message)} |"
        )

    L += ["", "## Runs", "", "| scenario | transmissions | bits | bit/s | mean / min T_k (s) |"]
    L += ["|---|---:|---:|---:|---|"]
    for name, r in rep.results.items():
        s = r.summary
        L.append(
            f"| {name} | {s.count} | {s.total_bits} | {s.rate_bps:.4g} | "
            f"{s.mean_inter_transmission:.4g} / {s.min_inter_transmission:.4g} |"
        )
    L += [
        "",
        "Each run's files (result.json with every packet, trajectory.csv, transmissions.csv) "
        "are in `runs/<scenario>/`; `bitrate-etc plot runs/<scenario>` draws its standard "
        "figures.",
        "",
        "## Where we differ from the paper, and why",
        "",
    ]
    L += _explanations(rep)
    L += ["", "## Figures", ""]
    for name, caption in FIGURES:
        L += [
            f"![{caption}](figures/{name}.png)",
            "",
            f"*{caption}* ([PDF](figures/{name}.pdf))",
            "",
        ]
    L += ["## Experiment files used", "", "| file | sha256 |", "|---|---|"]
    for path, digest in files:
        L.append(f"| `{path}` | `{digest[:16]}…` |")
    L.append("")
    return "\n".join(L)


def _explanations(rep: ReproductionResult) -> list[str]:
    by = {c.key: c for c in rep.numbers}
    out: list[str] = []
    means = [by[k] for k in ("mean_p12", "mean_p20", "mean_delayed") if k in by]
    if means:
        parts = []
        for c in means:
            if c.alternative is None:
                continue
            closer = (
                "mean of T_k"
                if abs(c.ours - c.published) <= abs(c.alternative - c.published)
                else "horizon / count"
            )
            parts.append(
                f"{c.scenario}: paper {c.published:g}, ours {c.ours:.4f}, horizon / count "
                f"{c.alternative:.4f} (closer: {closer})"
            )
        out.append(
            "- **Averages.** The paper does not say how its averages of inter-transmission "
            "times are taken. "
            + "; ".join(parts)
            + ". The paper's 1.8182 for the delayed case equals 40/22 (horizon over count), "
            "while its 2.2995 for pbar = 12 is not 40/18 = 2.2222: no single reading fits all "
            "three, so we report both and judge the mean of t_{k+1} − t_k, k ≥ 1."
        )
    mins = [by[k] for k in ("min_p12", "min_p20", "min_delayed") if k in by]
    if mins:
        worst = max(mins, key=lambda c: c.diff)
        out.append(
            "- **Minimum inter-transmission times** are set by a single close pair of events, "
            "the quantity most sensitive to rounding in the quantizer: "
            + "; ".join(
                f"{c.scenario}: paper {c.published:g}, ours {c.ours:.4f} (|diff| {c.diff:.3f})"
                for c in mins
            )
            + f". The largest difference is for {worst.scenario} ({worst.diff:.3f} s against "
            f"a tolerance of {worst.abs_tol:g} s"
            + (
                f"; over the event placements ours runs from {_spread(worst)}"
                if worst.placements
                else ""
            )
            + "); the paper gives no trajectory to locate the pair of events that sets its "
            "value, so we cannot say more than that."
        )
    counts = [by[k] for k in ("count_p12", "count_p20", "count_delayed") if k in by]
    if counts:
        firsts = []
        for c in counts:
            r = rep.results.get(c.scenario or "")
            if r is not None and r.transmissions:
                tx = r.transmissions[0]
                firsts.append(f"{c.scenario}: t_1 = {tx.t:.4g} s ({tx.reason} trigger)")
        out.append(
            "- **Counts**: "
            + "; ".join(f"{c.scenario}: paper {c.published:g}, ours {c.ours:g}" for c in counts)
            + ". We count every transmission in (t0, 40], including the first one, which "
            "comes shortly after t0 (the zoom-in starts from a large d_e(t0)): "
            + "; ".join(firsts)
            + "."
        )
    out.append(
        "- **Bounds in Fig. 2b and 5b.** The sufficient bound drawn is Corollary V.7's, "
        "evaluated at each t_k with that transmission's b(t_k) and ε(t_k⁻) (for instantaneous "
        "communication, T_M = 0); the paper's text cites Corollary IV.4 and its caption "
        "Corollary V.7 (`bitrate_etc.rates.sufficient_bits_cor44`, a straight line, lies within "
        "a few bits of it here). The necessary bound is B(t, t0) of (10), with E(t0) the "
        "hypercube of half-width d_e(t0). Fig. 4 draws no bound: both assume no disturbance."
    )
    out.append(
        "- **Bit counts** are the paper's n·p_k payload bits; our packets also carry an 8-bit "
        "header with p_k (the decoder cannot infer p_k), reported apart in result.json."
    )
    return out


# ============================================================================ reproduce


def _owned(rel: PurePosixPath) -> bool:
    """The files of a ``reproduce --out`` folder (other files there are kept)."""
    from .export import FIGURE_SUFFIXES, simulation_owned

    names = {sc.name for sc in SCENARIOS}
    top, rest = rel.parts[0], rel.parts[1:]
    if not rest:
        return top in ("report.md", "report.json")
    if top == "figures" and len(rest) == 1:
        return rel.stem in {name for name, _ in FIGURES} and rel.suffix in FIGURE_SUFFIXES
    if top == "experiments" and len(rest) == 1:
        return rel.suffix == ".toml" and rel.stem in names
    if top == "runs" and len(rest) >= 2 and rest[0] in names:
        return simulation_owned(PurePosixPath(*rest[1:]))
    return False


def reproduce(
    out_dir: str | Path,
    *,
    progress: Progress | None = None,
    formats: tuple[str, ...] = ("png", "pdf"),
    write_runs: bool = True,
) -> ReproductionResult:
    """Run Section VI from nothing and write the report, figures and runs to ``out_dir``.

    The folder appears whole or not at all (it replaces an existing ``out_dir`` only when
    everything was written). Returns the comparison; ``.success`` is the verdict.
    """
    from .export import atomic_dir, write_simulation

    start = time.perf_counter()
    n_sc = len(SCENARIOS) * len(PLACEMENTS)
    total = n_sc + len(FIGURES) + 1
    out = Path(out_dir)
    # enter first: an --out that is not ours is refused before any work is done
    with atomic_dir(out, owned=_owned, replaces=lambda p: (p / "report.md").is_file()) as tmp:
        placed = run_placements(progress, total)
        results = placed.pop(PLACEMENTS[0])
        rep = compare(results, placed)
        figs = draw_paper_figures(
            results, tmp / "figures", formats=formats, progress=progress, step=n_sc, total=total
        )
        if progress is not None:
            progress(total - 1, total, "writing the report")
        files: list[tuple[str, str]] = []
        (tmp / "experiments").mkdir()
        for sc in SCENARIOS:
            text = scenario_text(sc.name)
            rel = f"experiments/{sc.name}.toml"
            (tmp / rel).write_text(text, encoding="utf-8")
            files.append((rel, hashlib.sha256(text.encode("utf-8")).hexdigest()))
            if write_runs:
                write_simulation(
                    results[sc.name], tmp / "runs" / sc.name, ["csv"], experiment_text=text
                )
        rep = ReproductionResult(
            out,
            rep.numbers,
            rep.facts,
            rep.guarantees,
            tuple(out / p.relative_to(tmp) for p in figs),
            time.perf_counter() - start,
            results,
        )
        (tmp / "report.md").write_text(_markdown(rep, files), encoding="utf-8")
        (tmp / "report.json").write_text(
            json.dumps(rep.to_dict(), indent=1, allow_nan=False) + "\n", encoding="utf-8"
        )
    if progress is not None:
        progress(total, total, "done")
    return rep
