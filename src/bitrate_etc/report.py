"""Reproduce the paper's Section VI: run every scenario, draw its figures, compare its numbers.

:func:`reproduce` writes into ``out_dir`` (nothing half-written; other files there are kept)::

    report.md            the published numbers beside ours, the facts, the guarantees, figures
    report.json          the same, for machines (with every member of the ensemble)
    figures/fig1..5.png  the paper's Fig. 1-5 (and .pdf), from the default runs
    experiments/*.toml   the experiment files used (copied from the package)
    runs/<scenario>/     each default run: result.json, trajectory.csv, transmissions.csv

Design constants are compared with the paper at the default run. What depends on the
trajectory (counts, inter-transmission times, the statements of the paper about its runs)
is reported at the default run and over an ensemble fixed in advance
(:func:`bitrate_etc.paper.ensemble`: event placements and perturbed x(t0)): its median,
its central 95 % range and where the paper's value falls, judged with the ensemble's
sampling error (:mod:`bitrate_etc.verdict`), so that the headline is the same on every
machine. :class:`ReproductionResult.success` is true when every guarantee held on every
run and every design constant matches.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from . import plots
from ._version import __version__
from .calculator import PlantParts
from .environment import numerical_environment
from .experiment import Experiment, loads_experiment
from .export import FIGURE_SUFFIXES, atomic_dir, simulation_owned, write_simulation
from .loop import simulate
from .paper import (
    ENSEMBLE_SEED,
    FACTS,
    PLACEMENTS,
    PUBLISHED,
    SCENARIOS,
    X0_PERTURBATION,
    Member,
    Published,
    PublishedFact,
    ensemble,
    scenario_text,
)
from .result import SimulationResult
from .verdict import (
    CENTRAL,
    CONFIDENCE,
    FENCE,
    RARE,
    Placement,
    Position,
    Share,
    place,
    share,
    share_interval,
)

__all__ = [
    "Ensemble",
    "FactCheck",
    "GuaranteeCheck",
    "NumberCheck",
    "ReproductionResult",
    "Spread",
    "check_against_paper",
    "draw_paper_figures",
    "reproduce",
    "run_ensemble",
    "run_scenarios",
    "summarize_members",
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


def _quantile(values: Sequence[float], q: float) -> float:
    """A sample quantile that is one of the values (inverted CDF): counts stay integers."""
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return math.nan
    return float(np.quantile(np.asarray(v, dtype=float), q, method="inverted_cdf"))


@dataclass(frozen=True)
class Spread:
    """One trajectory-sensitive quantity over the ensemble (one value per member, the
    default run first) and where a published value falls in it (:mod:`bitrate_etc.verdict`:
    each edge of the ensemble with its sampling error)."""

    values: tuple[float, ...]

    @property
    def default(self) -> float:
        return self.values[0]

    @property
    def median(self) -> float:
        return _quantile(self.values, 0.5)

    @property
    def central(self) -> tuple[float, float]:
        """The sample's central range (:data:`~bitrate_etc.verdict.CENTRAL`: 2.5 % to
        97.5 %)."""
        q = (1.0 - CENTRAL) / 2.0
        return _quantile(self.values, q), _quantile(self.values, 1.0 - q)

    @property
    def lo(self) -> float:
        return _quantile(self.values, 0.0)

    @property
    def hi(self) -> float:
        return _quantile(self.values, 1.0)

    def place(self, value: float, resolution: float = 0.0) -> Placement:
        """Where ``value``, standing for [value - resolution, value + resolution] (the
        paper's printed digits), falls: inside the central range, at the edge of the
        ensemble, or outside it, each decided with the ensemble's sampling error."""
        return place(self.values, value, resolution)

    def distance(self, value: float, resolution: float = 0.0) -> float:
        """How far ``value`` lies outside [min, max] of the ensemble (0 inside)."""
        return max(0.0, self.lo - resolution - value, value - resolution - self.hi)


@dataclass(frozen=True)
class NumberCheck:
    """One published number beside ours."""

    key: str
    scenario: str | None
    what: str
    published: float
    #: our value at the default run
    ours: float
    abs_tol: float
    #: the default run's value is within the tolerance
    ok: bool
    source: str
    why: str
    #: the other reading of an average (horizon / count), shown beside ours
    alternative: float | None = None
    note: str = ""
    #: our value at every member of the ensemble, the default first (trajectory-sensitive
    #: numbers only; design constants do not depend on the run)
    ensemble: Spread | None = None
    #: the other reading of an average over the ensemble
    alternative_ensemble: Spread | None = None
    #: half a unit of the paper's last printed digit
    resolution: float = 0.0

    @property
    def diff(self) -> float:
        return abs(self.ours - self.published)

    @property
    def deterministic(self) -> bool:
        return self.ensemble is None

    @property
    def placement(self) -> Placement | None:
        """Where the paper's value falls in the ensemble (None for deterministic numbers)."""
        if self.ensemble is None:
            return None
        return self.ensemble.place(self.published, self.resolution)

    @property
    def position(self) -> str:
        """``"inside"``, ``"edge"`` or ``"outside"`` (:class:`~bitrate_etc.verdict.Position`;
        ``"n/a"`` for deterministic numbers)."""
        p = self.placement
        return "n/a" if p is None else str(p.position)

    @property
    def reproduced(self) -> bool:
        """Deterministic: matched within the tolerance; trajectory-sensitive: the paper's
        value is not outside the ensemble (inside its central range or at its edge)."""
        return self.ok if self.ensemble is None else self.position != Position.OUTSIDE


@dataclass(frozen=True)
class FactCheck:
    key: str
    statement: str
    source: str
    check: str
    #: holds at the default run
    ok: bool
    detail: str
    #: holds at each member of the ensemble, the default first
    ensemble: tuple[bool, ...] = ()

    @property
    def held(self) -> int:
        return sum(self.ensemble)

    @property
    def share(self) -> Share:
        """How often it holds over the ensemble, with the share's sampling error
        (:func:`bitrate_etc.verdict.share`; the default run alone when there is no
        ensemble)."""
        runs = self.ensemble or (self.ok,)
        return share(sum(runs), len(runs))

    @property
    def reproduced(self) -> bool:
        """It holds on more than :data:`~bitrate_etc.verdict.RARE` of the runs, at the
        confidence of the share's interval: the paper's run is not a rare sample."""
        return self.share is Share.CLEAR


@dataclass(frozen=True)
class GuaranteeCheck:
    """One guarantee on one scenario: at the default run and over the ensemble."""

    scenario: str
    name: str
    ok: bool
    message: str
    #: runs of the ensemble it was checked on, and those where it held
    runs: int = 1
    held: int = 1
    #: labels of the members where it failed
    failed_on: tuple[str, ...] = ()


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
    members: tuple[Member, ...] = ()

    @property
    def success(self) -> bool:
        """Every guarantee held on every run and every deterministic number matches; the
        trajectory-sensitive numbers and the facts are reported, not gated."""
        return all(c.ok for c in self.numbers if c.deterministic) and all(
            g.ok for g in self.guarantees
        )

    def headline(self) -> str:
        """One line of verdicts that do not depend on the machine: the design constants,
        where the paper's trajectory-sensitive numbers fall in the ensemble and how often
        its statements hold there (each judged with the ensemble's sampling error), and the
        guarantees on every run. The default run's own values are in the report."""
        det = [c for c in self.numbers if c.deterministic]
        sens = [c for c in self.numbers if not c.deterministic]
        pos = [c.position for c in sens]
        shares = [f.share for f in self.facts]
        checks = sum(g.runs for g in self.guarantees)
        held = sum(g.held for g in self.guarantees)
        runs = len(self.members) * len(self.results) if self.members else len(self.results)
        numbers = [
            f"{pos.count(Position.INSIDE)}/{len(sens)} inside the ensemble's central "
            f"{100 * CENTRAL:g} % range"
        ]
        if Position.EDGE in pos:
            numbers.append(f"{pos.count(Position.EDGE)} at its edge")
        if Position.OUTSIDE in pos:
            numbers.append(f"{pos.count(Position.OUTSIDE)} outside it")
        rare = f"{100 * RARE:g} %"
        facts = [f"{shares.count(Share.CLEAR)}/{len(shares)} hold on more than {rare} of the runs"]
        if Share.EDGE in shares:
            facts.append(f"{shares.count(Share.EDGE)} on about {rare} (at the edge)")
        if Share.RARE in shares:
            facts.append(f"{shares.count(Share.RARE)} on fewer")
        parts = [
            f"design constants {sum(c.ok for c in det)}/{len(det)}",
            "trajectory numbers " + ", ".join(numbers),
            "the paper's statements: " + ", ".join(facts),
            f"guarantees {held}/{checks} on {runs} runs",
        ]
        return "; ".join(parts)

    def failures(self) -> list[str]:
        """One line per failed deterministic number or guarantee (what decides success)."""
        out = [
            f"{c.key} ({c.what}, {c.scenario or 'design'}): ours {c.ours:.6g}, paper "
            f"{c.published:.6g}, |diff| {c.diff:.3g} > tolerance {c.abs_tol:g}"
            for c in self.numbers
            if c.deterministic and not c.ok
        ]
        out += [
            f"guarantee {g.name} failed on {g.scenario}"
            + (f" ({g.runs - g.held} of {g.runs} runs: {', '.join(g.failed_on[:5])})")
            + f": {g.message}"
            for g in self.guarantees
            if not g.ok
        ]
        return out

    def not_reproduced(self) -> list[str]:
        """One line per trajectory-sensitive number outside the ensemble and per statement
        that holds on a rare share of its runs (reported, not gated)."""
        out = []
        for c in self.numbers:
            p = c.placement
            if c.ensemble is not None and p is not None and p.position is Position.OUTSIDE:
                e = c.ensemble
                least, run = (e.lo, "least") if p.side == "below" else (e.hi, "greatest")
                out.append(
                    f"{c.key} ({c.what}, {c.scenario}): paper {c.published:g} lies outside "
                    f"the ensemble: {e.distance(c.published, c.resolution):.3g} {p.side} its "
                    f"{run} run ({least:.6g}), beyond its outer fence ({p.end_bound:.6g})"
                )
        out += [
            f"{f.key}: {f.statement}: {f.share.phrase} ({f.held} of {len(f.ensemble)})"
            for f in self.facts
            if f.share is Share.RARE
        ]
        return out

    def to_dict(self) -> dict[str, Any]:
        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)

        def spread(e: Spread | None) -> dict[str, Any] | None:
            if e is None:
                return None
            c_lo, c_hi = e.central
            return {
                "default": num(e.default),
                "median": num(e.median),
                "central": [num(c_lo), num(c_hi)],
                "min": num(e.lo),
                "max": num(e.hi),
                "values": [num(v) for v in e.values],
            }

        def placed(p: Placement | None) -> dict[str, Any] | None:
            if p is None:
                return None
            return {
                "position": str(p.position),
                "detail": p.detail,
                "side": p.side,
                "beyond": p.beyond,
                "range_edge": [num(v) for v in p.range_edge],
                "end_bound": num(p.end_bound),
            }

        numbers = []
        for c in self.numbers:
            d = {
                k: v for k, v in asdict(c).items() if k not in ("ensemble", "alternative_ensemble")
            }
            d.update(
                ours=num(c.ours),
                alternative=num(c.alternative),
                diff=num(c.diff),
                deterministic=c.deterministic,
                position=c.position,
                placement=placed(c.placement),
                reproduced=c.reproduced,
                ensemble=spread(c.ensemble),
                alternative_ensemble=spread(c.alternative_ensemble),
            )
            numbers.append(d)
        facts = [
            {
                **asdict(f),
                "ensemble": list(f.ensemble),
                "held": f.held,
                "share": str(f.share),
                "share_interval": list(share_interval(f.held, len(f.ensemble)))
                if f.ensemble
                else None,
                "reproduced": f.reproduced,
            }
            for f in self.facts
        ]
        return {
            "tool": "bitrate-etc",
            "version": __version__,
            "success": self.success,
            "headline": self.headline(),
            "elapsed_s": self.elapsed_s,
            "environment": numerical_environment(),
            "verdict": {
                "central": CENTRAL,
                "confidence": CONFIDENCE,
                "fence": FENCE,
                "rare": RARE,
            },
            "ensemble": {
                "x0_perturbation": X0_PERTURBATION,
                "seed": ENSEMBLE_SEED,
                "members": [
                    {
                        "index": m.index,
                        "label": m.label,
                        "event_rtol": m.event_rtol,
                        "x0_factors": list(m.x0_factors),
                        "x0_ulps": m.x0_ulps,
                    }
                    for m in self.members
                ],
            },
            "numbers": numbers,
            "facts": facts,
            "guarantees": [{**asdict(g), "failed_on": list(g.failed_on)} for g in self.guarantees],
            "figures": [str(p) for p in self.figures],
            "failures": self.failures(),
            "not_reproduced": self.not_reproduced(),
        }


# ============================================================================ running


def run_scenarios(
    progress: Progress | None = None,
    total: int | None = None,
    *,
    event_rtol: float | None = None,
    member: Member | None = None,
    step: int = 0,
    experiments: Mapping[str, Experiment] | None = None,
    parts: PlantParts | None = None,
) -> dict[str, Any]:
    """Simulate every Section VI scenario from its shipped experiment file (at one
    ``member`` of the ensemble, or at ``event_rtol``, or as shipped); ``experiments``: the
    files parsed already (:func:`scenario_experiments`), and ``parts`` the scenarios'
    plant-level design parts (:class:`~bitrate_etc.calculator.PlantParts`), for a caller
    that runs many members."""
    if experiments is None:
        experiments = scenario_experiments()
    out: dict[str, SimulationResult] = {}
    total = len(SCENARIOS) if total is None else total
    if member is not None:
        event_rtol = member.event_rtol
    where = "" if event_rtol is None else f" (event_rtol {event_rtol:g})"
    if member is not None:
        where = f" ({member.label})"
    for i, sc in enumerate(SCENARIOS):
        if progress is not None:
            progress(step + i, total, f"simulating {sc.name}{where}")
        exp = experiments[sc.name]
        if member is not None and member.moves_x0:
            exp = exp.with_updates({"initial.x0": member.x0(exp.initial.x0)})
        out[sc.name] = simulate(exp, event_rtol=event_rtol, parts=parts)
    return out


def scenario_experiments() -> dict[str, Experiment]:
    """Every Section VI scenario's shipped experiment file, parsed."""
    return {
        sc.name: loads_experiment(scenario_text(sc.name), source=f"examples/paper/{sc.name}.toml")
        for sc in SCENARIOS
    }


@dataclass(frozen=True)
class MemberSummary:
    """What the comparison needs from one member's runs (the runs themselves are dropped)."""

    numbers: Mapping[str, tuple[float, float | None]]  # key -> (ours, other reading)
    facts: Mapping[str, tuple[bool, str]]
    guarantees: tuple[GuaranteeCheck, ...]

    @classmethod
    def of(cls, results: Mapping[str, SimulationResult]) -> MemberSummary:
        numbers: dict[str, tuple[float, float | None]] = {}
        for pub in PUBLISHED:
            if pub.trajectory_sensitive:
                try:
                    ours, alt, _ = _ours(pub, results)
                except KeyError:
                    ours, alt = math.nan, None
                numbers[pub.key] = (ours, alt)
        facts = {}
        for fact in FACTS:
            f = _fact(fact, results)
            facts[fact.key] = (f.ok, f.detail)
        return cls(numbers, facts, tuple(_guarantees(results)))


@dataclass(frozen=True)
class Ensemble:
    """The runs of every scenario at every member of :func:`~bitrate_etc.paper.ensemble`:
    the default member's runs whole, the others summarized."""

    members: tuple[Member, ...]
    default: Mapping[str, SimulationResult]
    summaries: tuple[MemberSummary, ...]  # one per member, the default first

    @classmethod
    def of(cls, results: Mapping[str, SimulationResult]) -> Ensemble:
        """An ensemble of the default member alone (``results``)."""
        return cls(ensemble()[:1], results, (MemberSummary.of(results),))


def summarize_members(members: Sequence[Member]) -> list[MemberSummary]:
    """The summaries of every scenario's runs at each of ``members`` (importable by name:
    the task :func:`run_ensemble` gives its workers)."""
    exps, parts = scenario_experiments(), PlantParts()
    return [
        MemberSummary.of(run_scenarios(member=m, experiments=exps, parts=parts)) for m in members
    ]


def run_ensemble(
    progress: Progress | None = None,
    total: int | None = None,
    *,
    members: Sequence[Member] | None = None,
    workers: int | None = None,
    meanwhile: Callable[[Mapping[str, SimulationResult]], None] | None = None,
) -> Ensemble:
    """Every scenario at every member of the ensemble (default:
    :func:`~bitrate_etc.paper.ensemble`).

    The default member runs in this process (its runs are kept whole); the others in
    ``workers`` processes (default: the machine's cores; 1: all in this process), whose
    summaries come back in the members' order. A member's runs do not depend on the
    process that computes them. ``meanwhile`` is called once with the default member's
    runs: in this process while the workers run the others, or after them when all run
    here (``reproduce`` draws its figures there).
    """
    from .sweep.runner import open_executor

    members = tuple(ensemble() if members is None else members)
    per = len(SCENARIOS)
    total = per * len(members) if total is None else total
    if not members:
        return Ensemble(members, {}, ())
    exps, parts = scenario_experiments(), PlantParts()
    default = run_scenarios(progress, total, member=members[0], experiments=exps, parts=parts)
    summaries = [MemberSummary.of(default)]
    rest = members[1:]
    with open_executor(workers) as handle:
        if handle.executor is None or len(rest) < 2:
            for i, m in enumerate(rest, start=1):
                res = run_scenarios(
                    progress, total, member=m, step=i * per, experiments=exps, parts=parts
                )
                summaries.append(MemberSummary.of(res))
            if meanwhile is not None:
                meanwhile(default)
        else:
            size = max(1, math.ceil(len(rest) / (4 * handle.slots)))  # 4 tasks per worker
            chunks = [rest[i : i + size] for i in range(0, len(rest), size)]
            futures = [handle.executor.submit(summarize_members, c) for c in chunks]
            if meanwhile is not None:
                meanwhile(default)
            done = 1
            for chunk, fut in zip(chunks, futures, strict=True):
                summaries += fut.result()
                done += len(chunk)
                if progress is not None:
                    progress(done * per, total, f"simulating the ensemble ({done} runs)")
    return Ensemble(members, default, tuple(summaries))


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
    out: list[GuaranteeCheck] = []
    for name, r in results.items():
        out += [GuaranteeCheck(name, m.name, m.ok, m.message) for m in r.monitors]
        d = r.design
        if d.nu == 0.0 and r.transmissions:
            # Corollary V.7: n(p_lower_k + sum_{i<k} p_i) <= bound_k
            bound = plots.cor57_bound(r)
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


def check_against_paper(
    results: Mapping[str, SimulationResult], ensemble_runs: Ensemble | None = None
) -> ReproductionResult:
    """Compare the default runs of every scenario (``{name: result}``) with the paper.
    Writes nothing.

    ``ensemble_runs``: the same scenarios at every member of the ensemble
    (:func:`run_ensemble`; its first member stands for ``results``). What depends on the
    trajectory (counts, inter-transmission times, the paper's statements about its runs) is
    reported at the default run and over the ensemble: its median, central 95 % range and
    where the paper's value falls (:mod:`bitrate_etc.verdict`). Design constants are judged
    on ``results`` alone; guarantees must hold on every run.
    """
    ens = Ensemble.of(results) if ensemble_runs is None else ensemble_runs
    others = ens.summaries[1:]
    numbers: list[NumberCheck] = []
    for pub in PUBLISHED:
        try:
            ours, alt, note = _ours(pub, results)
        except KeyError:
            ours, alt, note = math.nan, None, "no run or no rule to compute it"
        ok = math.isfinite(ours) and pub.matches(ours)
        spread = alt_spread = None
        if pub.trajectory_sensitive:
            spread = Spread((ours, *(s.numbers[pub.key][0] for s in others)))
            alts = [alt, *(s.numbers[pub.key][1] for s in others)]
            if all(a is not None for a in alts):
                alt_spread = Spread(tuple(float(a) for a in alts if a is not None))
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
                spread,
                alt_spread,
                pub.resolution,
            )
        )
    facts = []
    for fact in FACTS:
        f = _fact(fact, results)
        facts.append(replace(f, ensemble=(f.ok, *(s.facts[fact.key][0] for s in others))))
    tally: dict[tuple[str, str], list[Any]] = {}  # (scenario, name) -> [runs, held, failed_on]
    for m, s in zip(ens.members[1:], others, strict=True):
        for g in s.guarantees:
            t = tally.setdefault((g.scenario, g.name), [0, 0, []])
            t[0] += 1
            t[1] += int(g.ok)
            if not g.ok:
                t[2].append(m.label)
    guarantees = []
    for g in _guarantees(results):
        runs, held, failed = tally.pop((g.scenario, g.name), [0, 0, []])
        guarantees.append(
            replace(
                g,
                ok=g.ok and held == runs,
                runs=runs + 1,
                held=held + int(g.ok),
                failed_on=(*(() if g.ok else ("default",)), *failed),
            )
        )
    for (scenario, name), (runs, held, failed) in tally.items():  # not checked at the default
        guarantees.append(
            GuaranteeCheck(
                scenario,
                name,
                held == runs,
                "checked on other members only",
                runs,
                held,
                tuple(failed),
            )
        )
    return ReproductionResult(
        None,
        tuple(numbers),
        tuple(facts),
        tuple(guarantees),
        results=dict(results),
        members=ens.members,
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


def _diff(c: NumberCheck) -> str:
    """The difference of a design constant from the paper's, or "< 1e-12" when it is below
    rounding (the last ulps of a constant differ from one BLAS kernel to another)."""
    if c.diff < 1e-12 * max(1.0, abs(c.published)):
        return "< 1e-12"
    return _fmt(c.diff, 3)


def _range(lo: float, hi: float, digits: int = 5) -> str:
    return f"{_fmt(lo, digits)} – {_fmt(hi, digits)}"


def _where(c: NumberCheck) -> str:
    """Where the paper's value falls in the ensemble, in words."""
    p, e = c.placement, c.ensemble
    if p is None or e is None:
        return "n/a"
    if p.position is Position.OUTSIDE:
        return (
            f"**outside** the ensemble, {_fmt(e.distance(c.published, c.resolution), 3)} "
            f"{p.side} it and beyond its outer fence {_fmt(p.end_bound)}"
        )
    return p.detail


def _reason(c: NumberCheck) -> str:
    """The likely reason why a trajectory-sensitive number lies outside the whole ensemble."""
    e, alt = c.ensemble, c.alternative_ensemble
    if e is None or c.position != Position.OUTSIDE:
        return ""
    if c.key.startswith("mean"):
        if alt is not None and alt.place(c.published, c.resolution).position is not (
            Position.OUTSIDE
        ):
            return (
                "the paper does not say how it averages; its value lies within the ensemble of "
                f"the other reading, horizon / count ({_range(alt.lo, alt.hi)}, median "
                f"{_fmt(alt.median)}): the paper most likely averaged that way here"
            )
        return (
            "the paper does not say how it averages, and neither reading's ensemble holds its "
            "value: its run is not among these trajectories"
        )
    if c.key.startswith("min"):
        return (
            "the minimum is set by one close pair of events, the quantity most sensitive to "
            f"rounding; none of the {len(e.values)} runs has a pair that close (or that far), "
            "and the paper gives neither its solver, its tolerances nor its rounding, so the "
            "pair that set its value cannot be located"
        )
    return (
        f"the paper's run is not among these {len(e.values)} trajectories (it gives neither "
        "its solver, its tolerances nor its rounding)"
    )


def _cell(x: object) -> str:
    """Text safe inside a Markdown table cell."""
    return str(x).replace("|", "\\|").replace("\n", " ")


def _ensemble_text(rep: ReproductionResult) -> str:
    n = len(rep.members)
    placed = [m for m in rep.members if m.placed]
    return (
        f"**The ensemble.** Quantization amplifies a small perturbation at every "
        "transmission (a 1e-12 shift of one event moves the next ones by orders of magnitude "
        "more, docs/numerics.md), so after a few events a trajectory is decided by rounding "
        "and one run is one sample of a distribution. Every trajectory-sensitive item "
        "(transmission counts, inter-transmission times, the paper's statements about its "
        "runs) is therefore judged "
        f"over an ensemble of {n} runs of each scenario, fixed in advance "
        "(`bitrate_etc.paper.ensemble()`): the published x(t0) at the "
        f"{len(placed)} event placements "
        + ", ".join(f"{m.event_rtol:g}" for m in placed)
        + f" (`PLACEMENTS`; each event within `event_rtol`·max(1, t) before its true "
        f"crossing; the first, {PLACEMENTS[0]:g}, is the default run), and {n - len(placed)} "
        f"runs at the default placement with each coordinate of x(t0) multiplied by 1 + "
        f"{X0_PERTURBATION:g}·u, u uniform in [−1, 1] (`numpy.random.default_rng("
        f"{ENSEMBLE_SEED})`; the factors of every member are in report.json). Quantiles are "
        "sample quantiles that are values of the ensemble (inverted CDF). A published value "
        "stands for the interval of its printed digits. Items are reported at the default run "
        "(within the tolerance of `bitrate_etc.paper.PUBLISHED`) and over the ensemble; they "
        "do not decide the exit code, which needs every guarantee on every run and every "
        "design constant.\n\n"
        "**The verdicts.** Another machine rounds differently and so draws another sample of "
        "the same distribution: each verdict is decided with the ensemble's sampling error "
        "(`bitrate_etc.verdict`), so that it is the same on every machine. The paper's value "
        f"is *inside* the central {100 * CENTRAL:g} % range when it lies within that range "
        "wherever the range's edge falls in its order-statistic (binomial) "
        f"{100 * CONFIDENCE:g} % confidence interval; *outside* the ensemble when it lies "
        f"beyond every run and beyond Tukey's outer fence ({FENCE:g} interquartile ranges "
        "beyond the quartile); *at the edge* of the ensemble in between (in its tails, or "
        "beyond its least run but within the fence). A statement of the paper holds on a "
        "share of the runs "
        f"whose {100 * CONFIDENCE:g} % (Clopper–Pearson) interval lies above "
        f"{100 * RARE:g} %, or contains it (at the edge), or lies below it. The headline "
        "carries these verdicts only; the default run's values are in the tables."
    )


def _markdown(rep: ReproductionResult, files: list[tuple[str, str]]) -> str:
    import matplotlib
    import scipy

    L: list[str] = []
    verdict = (
        "**REPRODUCED** (exit 0): every guarantee held on every run of the ensemble and every "
        "design constant matches within its tolerance; the trajectory-sensitive items are "
        "reported below, at the default run and over the ensemble."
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
        f"**Headline**: {rep.headline()}.",
        "",
    ]
    missing = rep.not_reproduced()
    if missing:
        L += ["**Not reproduced** (outside the whole ensemble; reported, not gated):", ""]
        L += [f"- {_cell(line)}" for line in missing]
        L += [""]
    L += [
        "## The scenarios",
        "",
        "Plant A = [[1, −2], [1, 4]], B = [0; 1], K = [2, −8], Q = I, V_d(t0) = 1.1 V(x(t0)), "
        "β = 0.8 λ_m(Q)/λ_M(P), a = 1.2, T = 0.5 Γ1(1,1), x(t0) = (6, −4), x̂(t0) = 0, "
        "d_e(t0) = 2‖x(t0) − x̂(t0)‖∞, horizon [0, 40]; the files are in `experiments/` "
        "(`bitrate-etc example NAME` prints them).",
        "",
        "| name | scenario | figures |",
        "|---|---|---|",
        *(f"| `{sc.name}` | {sc.label} | {', '.join(sc.figures)} |" for sc in SCENARIOS),
        "",
        _ensemble_text(rep),
        "",
        "## Design constants",
        "",
        "They do not depend on the trajectory: each must match within its tolerance.",
        "",
        "| key | scenario | quantity | paper | ours | abs. diff | tolerance | match "
        "| why this tolerance |",
        "|---|---|---|---:|---:|---:|---:|:---:|---|",
    ]
    for c in rep.numbers:
        if c.deterministic:
            L.append(
                f"| `{c.key}` | {c.scenario or 'all'} | {_cell(c.what)} | {_fmt(c.published)} "
                f"| {_fmt(c.ours, 6)} | {_diff(c)} | ±{c.abs_tol:g} "
                f"| {'yes' if c.ok else '**NO**'} | {_cell(c.why)} |"
            )
    L += [
        "",
        "## Trajectory-sensitive numbers",
        "",
        "'default' is our value at the default run, 'match' whether it lies within the "
        "tolerance; the ensemble columns are over all its runs. For averages, ours is the mean "
        "of t_{k+1} − t_k over k ≥ 1 (the paper's T_k); the other reading, horizon / count, "
        "is shown beside it.",
        "",
        "| key | scenario | quantity | paper | default | match (tolerance) | ensemble median "
        "| central 95 % | min – max | the paper's value "
        "| horizon / count: default, median, central 95 % |",
        "|---|---|---|---:|---:|:---:|---:|---|---|---|---|",
    ]
    for c in rep.numbers:
        e = c.ensemble
        if e is None:
            continue
        alt = c.alternative_ensemble
        other = (
            f"{_fmt(c.alternative)}, {_fmt(alt.median)}, {_range(*alt.central)}"
            if alt is not None
            else ""
        )
        L.append(
            f"| `{c.key}` | {c.scenario} | {_cell(c.what)} | {_fmt(c.published)} | "
            f"{_fmt(c.ours, 5)} | {'yes' if c.ok else '**no**'} (±{c.abs_tol:g}) | "
            f"{_fmt(e.median)} | {_range(*e.central)} | {_range(e.lo, e.hi)} | "
            f"{_where(c)} | {other} |"
        )
    n = len(rep.members) or 1
    L += [
        "",
        "## Statements of the paper",
        "",
        "| key | the paper says | our test | at the default run | holds on | share, 95 % "
        "| verdict | what we found at the default run |",
        "|---|---|---|:---:|---:|---|---|---|",
    ]
    for f in rep.facts:
        held = share_of = ""
        if f.ensemble:
            lo, hi = share_interval(f.held, len(f.ensemble))
            held = f"{f.held} of {len(f.ensemble)} runs"
            share_of = f"{100 * lo:.0f} – {100 * hi:.0f} %"
        L.append(
            f"| `{f.key}` | {_cell(f.statement)} ({f.source}) | {_cell(f.check)} | "
            f"{'holds' if f.ok else '**does not hold**'} | {held} | {share_of} | "
            f"{f.share.phrase} | {_cell(f.detail)} |"
        )
    L += [
        "",
        "## Guarantees checked on every run",
        "",
        f"Each guarantee on each scenario, checked on every one of the {n} runs of the "
        "ensemble; the detail is the default run's.",
        "",
        "| scenario | guarantee | held on | detail (default run) |",
        "|---|---|---:|---|",
    ]
    for g in rep.guarantees:
        held = f"{g.held} of {g.runs}" if g.ok else f"**{g.held} of {g.runs}**"
        L.append(f"| {g.scenario} | {g.name} | {held} | {_cell(g.message)} |")

    L += [
        "",
        "## Runs (default)",
        "",
        "| scenario | transmissions | bits | bit/s | mean / min T_k (s) |",
    ]
    L += ["|---|---:|---:|---:|---|"]
    for name, r in rep.results.items():
        s = r.summary
        L.append(
            f"| {name} | {s.count} | {s.total_bits} | {s.rate_bps:.4g} | "
            f"{s.mean_inter_transmission:.4g} / {s.min_inter_transmission:.4g} |"
        )
    L += [
        "",
        "Each default run's files (result.json with every packet, trajectory.csv, "
        "transmissions.csv) are in `runs/<scenario>/`; `bitrate-etc plot runs/<scenario>` "
        "draws its standard figures.",
        "",
        "## Where we differ from the paper, and why",
        "",
    ]
    L += _explanations(rep)
    L += ["", "## Figures", "", "The figures are drawn from the default runs.", ""]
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
    for c in rep.numbers:
        if c.ensemble is not None and c.position == Position.OUTSIDE:
            out.append(
                f"- **`{c.key}`** ({c.scenario}, {c.what}): paper {_fmt(c.published)}, ensemble "
                f"{_range(c.ensemble.lo, c.ensemble.hi)}. Likely reason: {_reason(c)}."
            )
    means = [by[k] for k in ("mean_p12", "mean_p20", "mean_delayed") if k in by]
    parts = [
        f"{c.scenario}: paper {c.published:g}; mean of T_k median {_fmt(c.ensemble.median)} "
        f"({_where(c)}); horizon / count median {_fmt(c.alternative_ensemble.median)} "
        f"({_range(*c.alternative_ensemble.central)} central 95 %)"
        for c in means
        if c.ensemble is not None and c.alternative_ensemble is not None
    ]
    if parts:
        out.append(
            "- **Averages.** The paper does not say how its averages of inter-transmission "
            "times are taken. "
            + "; ".join(parts)
            + ". The paper's 1.8182 for the delayed case equals 40/22 (horizon over count), "
            "while its 2.2995 for pbar = 12 is not 40/18 = 2.2222: no single reading fits all "
            "three, so we report both and judge the mean of t_{k+1} − t_k, k ≥ 1."
        )
    counts = [by[k] for k in ("count_p12", "count_p20", "count_delayed") if k in by]
    firsts = []
    for c in counts:
        r = rep.results.get(c.scenario or "")
        if r is not None and r.transmissions:
            tx = r.transmissions[0]
            firsts.append(f"{c.scenario}: t_1 = {tx.t:.4g} s ({tx.reason} trigger)")
    if counts:
        out.append(
            "- **Counts**: "
            + "; ".join(
                f"{c.scenario}: paper {c.published:g}, default {c.ours:g}"
                + (
                    f", ensemble {_range(c.ensemble.lo, c.ensemble.hi)}"
                    if c.ensemble is not None
                    else ""
                )
                for c in counts
            )
            + ". We count every transmission in (t0, 40], including the first one, which "
            "comes shortly after t0 (the zoom-in starts from a large d_e(t0)): "
            + "; ".join(firsts)
            + "."
        )
    for f in rep.facts:
        if f.ensemble:
            out.append(
                f"- **`{f.key}`** holds on {f.held} of the {len(f.ensemble)} runs "
                f"({f.share.phrase}): a statement about one trajectory, judged over the "
                "distribution that rounding gives the trajectories."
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
    out.append(
        "- **The guarded box.** The quantizer cuts its cells from the box of half-width "
        "(1 + 2^-30) d_e(t_k^-) instead of (13)'s d_e(t_k^-), and the post-transmission bound "
        "is (1 + 2^-30) d_e(t_k^-)/2^{p_k} instead of (12b)'s d_e(t_k^-)/2^{p_k}, so that "
        "binary64 rounding can never put the error outside its box, for any p_k "
        "(docs/numerics.md); it changes d_e and the cells by 9.3e-10 relative, and the "
        "trajectories as any such perturbation does."
    )
    return out


# ============================================================================ reproduce


def _owned(rel: PurePosixPath) -> bool:
    """The files of a ``reproduce --out`` folder (other files there are kept)."""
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
    workers: int | None = None,
    members: Sequence[Member] | None = None,
) -> ReproductionResult:
    """Run Section VI from nothing and write the report, figures and runs to ``out_dir``.

    The folder appears whole or not at all (it replaces an existing ``out_dir`` only when
    everything was written). Returns the comparison; ``.success`` is the verdict.
    ``workers``: the processes the ensemble runs in (default: the cores; see
    :func:`run_ensemble`); ``members``: the ensemble (default:
    :func:`bitrate_etc.paper.ensemble`).
    """
    start = time.perf_counter()
    members = tuple(ensemble() if members is None else members)
    n_sc = len(SCENARIOS) * len(members)
    total = n_sc + len(FIGURES) + 1
    out = Path(out_dir)
    # enter first: an --out that is not ours is refused before any work is done
    with atomic_dir(out, owned=_owned, replaces=lambda p: (p / "report.md").is_file()) as tmp:
        figs: list[Path] = []

        def draw(default: Mapping[str, SimulationResult]) -> None:
            # the figures need the default member's runs only: drawn while the workers run
            # (their steps shown after the default member's, where the bar stands then)
            figs.extend(
                draw_paper_figures(
                    default,
                    tmp / "figures",
                    formats=formats,
                    progress=progress,
                    step=len(SCENARIOS),
                    total=total,
                )
            )

        runs = run_ensemble(progress, total, members=members, workers=workers, meanwhile=draw)
        results = dict(runs.default)
        rep = check_against_paper(results, runs)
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
            rep.members,
        )
        (tmp / "report.md").write_text(_markdown(rep, files), encoding="utf-8")
        (tmp / "report.json").write_text(
            json.dumps(rep.to_dict(), indent=1, allow_nan=False) + "\n", encoding="utf-8"
        )
    if progress is not None:
        progress(total, total, "done")
    return rep
