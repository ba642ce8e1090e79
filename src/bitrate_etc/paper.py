"""The paper's Section VI in one place: its scenarios and its published numbers.

Each :class:`Published` number carries where it is printed and the tolerance we hold
ourselves to, with the reason for that tolerance. Scenario files live in
``examples/paper/`` and ship inside the package (see :func:`scenario_path`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import InvalidExperiment

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = [
    "ENSEMBLE_SEED",
    "FACTS",
    "PERTURBED_RUNS",
    "PLACEMENTS",
    "PUBLISHED",
    "SCENARIOS",
    "X0_PERTURBATION",
    "Member",
    "Published",
    "PublishedFact",
    "Scenario",
    "ensemble",
    "scenario_path",
    "scenario_text",
]


@dataclass(frozen=True)
class Scenario:
    name: str  # file stem in examples/paper/
    label: str
    figures: tuple[str, ...]


SCENARIOS: tuple[Scenario, ...] = (
    Scenario("inst-p12", "instantaneous, no disturbance, pbar = 12", ("Fig. 1a", "Fig. 2b")),
    Scenario(
        "inst-p20", "instantaneous, no disturbance, pbar = 20", ("Fig. 1b", "Fig. 2a", "Fig. 2b")
    ),
    Scenario(
        "delayed-disturbed",
        "delayed (Delta_k = T_M), nu = 0.01, pbar = 20",
        ("Fig. 3a", "Fig. 3b", "Fig. 4a", "Fig. 4b"),
    ),
    Scenario("delayed-sim1", "delayed, no disturbance, Sim1 (p_k minimal)", ("Fig. 5b",)),
    Scenario(
        "delayed-sim2",
        "delayed, no disturbance, Sim2 (p_k = pbar for k <= 4)",
        ("Fig. 5a", "Fig. 5b"),
    ),
)


@dataclass(frozen=True)
class Published:
    """One number printed in the paper and how closely we must match it."""

    key: str
    scenario: str | None  # None: a design constant common to the scenario named in `what`
    what: str
    value: float
    abs_tol: float
    source: str
    why: str

    def matches(self, ours: float) -> bool:
        return abs(ours - self.value) <= self.abs_tol

    #: half a unit of the last printed digit (0 for counts): the paper's value stands for
    #: [value - resolution, value + resolution] when it is placed within the ensemble
    resolution: float = 0.0

    @property
    def trajectory_sensitive(self) -> bool:
        """Counts and inter-transmission times depend on the trajectory, which quantization
        makes sensitive to rounding (design constants do not): judged over the ensemble
        (:func:`ensemble`)."""
        return self.key.startswith(("count", "mean", "min"))


#: Event placements (the detector's time tolerance ``event_rtol``): the first members of
#: the ensemble (:func:`ensemble`) over which `reproduce` judges what depends on the
#: trajectory. Every one is a correct simulation: each event sits within ``event_rtol``
#: max(1, t) (plus the certificate's resolution) before its true crossing. Quantization
#: amplifies those differences (a 1e-12 shift of one event moves the next ones by orders of
#: magnitude more), so counts, inter-transmission times and the paper's statements about one
#: trajectory are only defined up to this spread. The first is the default
#: (:data:`bitrate_etc.events.RTOL`); the others are log-spaced around it, fixed here once
#: and not chosen by their outcome.
PLACEMENTS: tuple[float, ...] = (1e-12, 1e-10, 1e-11, 1e-13, 1e-14)

#: The x(t0) perturbations of the ensemble: each coordinate of x(t0) is multiplied by
#: 1 + X0_PERTURBATION u, u uniform in [-1, 1] from ``numpy.random.default_rng(ENSEMBLE_SEED)``,
#: PERTURBED_RUNS times, at the default placement. 1e-6 relative is far below the precision
#: of the published x(t0) = (6, -4) and far above the detector's 1e-12; quantization
#: amplifies such a difference at every transmission, so these runs sample the spread that
#: rounding alone gives the trajectory.
X0_PERTURBATION = 1e-6
#: 295 perturbed runs and the 5 placements make 300 members: the size at which the
#: verdicts on Section VI's numbers are the same on every machine but about 1 in 100 (with
#: 100 members the least inter-transmission time for pbar = 20, near the distribution's
#: 10 % quantile, fell on either side of the central range's edge in 1 sample of 8;
#: docs/numerics.md, "What is reproducible where")
PERTURBED_RUNS = 295
ENSEMBLE_SEED = 2014


@dataclass(frozen=True)
class Member:
    """One run of every scenario in the ensemble: an event placement and an x(t0) factor."""

    index: int
    event_rtol: float
    #: x(t0) is multiplied coordinate by coordinate by these factors (all 1: unperturbed)
    x0_factors: tuple[float, ...]
    #: then each coordinate is moved by this many units in the last place (0: not moved)
    x0_ulps: int = 0

    @property
    def placed(self) -> bool:
        """One of the event placements at the published x(t0) (not an x(t0) perturbation)."""
        return all(f == 1.0 for f in self.x0_factors)

    @property
    def label(self) -> str:
        moved = f", x0 moved {self.x0_ulps:+d} ulp" if self.x0_ulps else ""
        if self.placed:
            return f"event_rtol {self.event_rtol:g}{moved}"
        return f"x0 perturbed #{self.index - len(PLACEMENTS) + 1}{moved}"

    @property
    def moves_x0(self) -> bool:
        """Whether x(t0) differs from the scenario's."""
        return not self.placed or self.x0_ulps != 0

    def x0(self, x0: Sequence[float]) -> list[float]:
        """The member's x(t0) from the scenario's."""
        import numpy as np

        if len(x0) != len(self.x0_factors):
            raise ValueError(f"x0 has {len(x0)} coordinates; the member has {self.x0_factors}")
        out = []
        for v, f in zip(x0, self.x0_factors, strict=True):
            y = float(v) * f
            for _ in range(abs(self.x0_ulps)):
                y = float(np.nextafter(y, math.copysign(math.inf, self.x0_ulps)))
            out.append(y)
        return out


def ensemble(n: int = 2, *, x0_ulps: int = 0, placement_factor: float = 1.0) -> tuple[Member, ...]:
    """The ensemble `reproduce` judges trajectory-sensitive items over, fixed in advance:
    the five event placements of :data:`PLACEMENTS` at the published x(t0) (the default
    first), then :data:`PERTURBED_RUNS` runs at the default placement with x(t0) perturbed
    by :data:`X0_PERTURBATION` relative (seeded by :data:`ENSEMBLE_SEED`). ``n`` is the
    dimension of x(t0) (2 for every Section VI scenario).

    ``x0_ulps`` and ``placement_factor`` draw another ensemble of the same distribution, as
    another machine's rounding does: every member's x(t0) moved by that many ulp, every
    event placement multiplied by that factor (the headline must not change).
    """
    import numpy as np

    ones = (1.0,) * n
    rtols = [r * placement_factor for r in PLACEMENTS]
    members = [Member(i, rtol, ones, x0_ulps) for i, rtol in enumerate(rtols)]
    u = np.random.default_rng(ENSEMBLE_SEED).uniform(-1.0, 1.0, size=(PERTURBED_RUNS, n))
    for row in u:
        factors = tuple(float(1.0 + X0_PERTURBATION * v) for v in row)
        members.append(Member(len(members), rtols[0], factors, x0_ulps))
    return tuple(members)


_ROUND4 = "printed to 4 decimals"
_TRAJ = (
    "quantization makes trajectories sensitive to rounding (docs/numerics.md); "
    "counts are held to +-2"
)

PUBLISHED: tuple[Published, ...] = (
    Published("P11", None, "P[0,0] (Lyapunov solution (6))", 2.2500, 5e-5, "Section VI", _ROUND4),
    Published("P12", None, "P[0,1]", -0.9167, 5e-5, "Section VI", _ROUND4),
    Published("P22", None, "P[1,1]", 0.5833, 5e-5, "Section VI", _ROUND4),
    Published(
        "gamma1_nodist", "inst-p12", "Gamma1(1,1), nu = 0", 0.5699, 5e-5, "Section VI", _ROUND4
    ),
    Published(
        "V0_dist",
        "delayed-disturbed",
        "V0 from (15b), nu = 0.01, sigma = 0.9",
        5.3942,
        5e-5,
        "Section VI",
        _ROUND4,
    ),
    Published(
        "gamma1_dist",
        "delayed-disturbed",
        "Gamma1(1,1), nu = 0.01",
        0.0347,
        5e-5,
        "Section VI",
        _ROUND4,
    ),
    Published(
        "T_M_dist",
        "delayed-disturbed",
        "T_M = 0.8 min{Gamma1(1,1), T, T*}",
        1.1e-3,
        5e-5,
        "Section VI",
        "printed as 1.1e-3 (two significant digits)",
    ),
    Published("count_p12", "inst-p12", "transmissions in [0, 40]", 18, 2, "Section VI", _TRAJ),
    Published("count_p20", "inst-p20", "transmissions in [0, 40]", 16, 2, "Section VI", _TRAJ),
    Published(
        "count_delayed", "delayed-disturbed", "transmissions in [0, 40]", 22, 2, "Section VI", _TRAJ
    ),
    Published(
        "mean_p12",
        "inst-p12",
        "average inter-transmission time (s)",
        2.2995,
        0.25,
        "Section VI",
        "the paper does not say how it averages; trajectory-sensitive",
        resolution=5e-5,
    ),
    Published(
        "min_p12",
        "inst-p12",
        "minimum inter-transmission time (s)",
        0.8585,
        0.6,
        "Section VI",
        "trajectory-sensitive: one close pair of events sets it",
        resolution=5e-5,
    ),
    Published(
        "mean_p20",
        "inst-p20",
        "average inter-transmission time (s)",
        2.63,
        0.25,
        "Section VI",
        "the paper does not say how it averages; trajectory-sensitive",
        resolution=5e-3,
    ),
    Published(
        "min_p20",
        "inst-p20",
        "minimum inter-transmission time (s)",
        2.048,
        0.6,
        "Section VI",
        "trajectory-sensitive: one close pair of events sets it",
        resolution=5e-4,
    ),
    Published(
        "mean_delayed",
        "delayed-disturbed",
        "average inter-transmission time (s)",
        1.8182,
        0.25,
        "Section VI",
        "1.8182 = 40/22; trajectory-sensitive",
        resolution=5e-5,
    ),
    Published(
        "min_delayed",
        "delayed-disturbed",
        "minimum inter-transmission time (s)",
        1.5739,
        0.6,
        "Section VI",
        "trajectory-sensitive: one close pair of events sets it",
        resolution=5e-5,
    ),
)


@dataclass(frozen=True)
class PublishedFact:
    """A statement of Section VI that is not a number: checked by :mod:`bitrate_etc.report`."""

    key: str
    scenarios: tuple[str, ...]
    statement: str  # what the paper says
    source: str
    check: str  # how we read it into a test on our runs


FACTS: tuple[PublishedFact, ...] = (
    PublishedFact(
        "pk_eq_pbar_p12",
        ("inst-p12",),
        "pbar = 12: the minimal p_k equals pbar on each transmission",
        "Section VI, discussion of Fig. 1",
        "p_k == pbar on (nearly) every transmission in [0, 40]: all but at most one, the "
        "reading of the issue; which transmission falls short is trajectory-sensitive",
    ),
    PublishedFact(
        "pk_lt_pbar_p20",
        ("inst-p20",),
        "pbar = 20: p_k < pbar on all transmissions",
        "Section VI, Fig. 2a",
        "p_k < pbar on every transmission in [0, 40]",
    ),
    PublishedFact(
        "gap_p20_p12",
        ("inst-p12", "inst-p20"),
        "pbar = 20 transmits more bits initially than pbar = 12; the gap in the cumulative "
        "bit counts then diminishes",
        "Section VI, Fig. 2b",
        "with C12 the interpolated cumulative bits of pbar = 12 (the paper's reading), "
        "C20(t_k) - C12(t_k) > 0 at some of pbar = 20's first four transmissions, and the "
        "gap at the horizon, relative to C12, is smaller than that largest early relative gap "
        "(Fig. 2b shows the curves on one linear axis: what diminishes there is the relative "
        "gap; the absolute one is a few bits either way and trajectory-sensitive)",
    ),
    PublishedFact(
        "sim2_vs_sim1",
        ("delayed-sim1", "delayed-sim2"),
        "Sim2's cumulative bit count exceeds Sim1's until Sim2's 5th transmission, where the "
        "gap closes; thereafter it stays slightly lower",
        "Section VI, Fig. 5b",
        "with C1 the interpolated cumulative bits of Sim1, C2(t_k) > C1(t_k) at Sim2's "
        "transmissions k = 1..4 and C2(t_k) <= C1(t_k) at every k >= 5",
    ),
)


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario file (``inst-p12``, ``delayed-sim2``, ...)."""
    names = [s.name for s in SCENARIOS]
    if name not in names:
        raise InvalidExperiment(
            f"unknown example {name!r}; choose from {', '.join(names)}", parameter="example"
        )
    ref = resources.files("bitrate_etc") / "examples" / f"{name}.toml"
    return Path(str(ref))


def scenario_text(name: str) -> str:
    return scenario_path(name).read_text(encoding="utf-8")
