"""The paper's published numbers (Section VI), each with its source and tolerance.

Sources are the numbers printed in Section VI of Tallapragada & Cortés (also listed in
shared/paper/README.md); tolerances are those of :data:`bitrate_etc.paper.PUBLISHED`,
which states why each is what it is.
"""

from __future__ import annotations

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc.paper import PUBLISHED, scenario_path

PUB = {p.key: p for p in PUBLISHED}


def design(name: str) -> be.Design:
    return be.design_from_experiment(be.load_experiment(scenario_path(name)))


def test_P_section_VI() -> None:
    """P = [[2.2500, -0.9167], [-0.9167, 0.5833]], printed to 4 decimals."""
    P = design("inst-p12").P
    for key, value in (("P11", P[0, 0]), ("P12", P[0, 1]), ("P22", P[1, 1])):
        assert PUB[key].matches(value), (key, value)
    np.testing.assert_allclose(P, [[2.25, -11 / 12], [-11 / 12, 7 / 12]], rtol=1e-13)


def test_gamma1_without_disturbance() -> None:
    """Γ1(1,1) = 0.5699 with ν = V0 = 0 (Section VI, instantaneous case)."""
    assert PUB["gamma1_nodist"].matches(design("inst-p12").gamma1)


def test_disturbed_design_V0_gamma1_T_M() -> None:
    """ν = 0.01, σ = 0.9: V0 = 5.3942, Γ1(1,1) = 0.0347, T_M = 0.8 min{Γ1, T, T*} ≈ 1.1e-3."""
    d = design("delayed-disturbed")
    assert PUB["V0_dist"].matches(d.V0), d.V0
    assert PUB["gamma1_dist"].matches(d.gamma1), d.gamma1
    assert PUB["T_M_dist"].matches(d.T_M), d.T_M
    assert pytest.approx(0.8 * min(d.gamma1, d.T, d.T_star), rel=1e-15) == d.T_M


def test_data_rates_section_VI_plant() -> None:
    """Proposition III.2 and Corollary IV.4 on the paper's plant: 7.65 and 14.86 bit/s
    (quoted in the issue from the paper's formulas)."""
    d = design("inst-p12")
    assert d.necessary_rate_bps == pytest.approx(7.65, abs=5e-3)
    assert d.sufficient_rate_bps == pytest.approx(14.86, abs=5e-3)


# Counts, inter-transmission times and the statements about one run depend on the
# trajectory, which quantization makes sensitive to rounding: another machine draws another
# sample of their distribution. They are judged over the ensemble of
# bitrate_etc.paper.ensemble() (event placements and x(t0) perturbed by 1e-6), as
# `reproduce` reports them, with the ensemble's sampling error (bitrate_etc.verdict): what
# is asserted here is what every sample of this size gives (the verdicts, the central
# ranges, shares with their binomial intervals, the guarantees on every run, the first
# events), never one run's value after its first events nor an ensemble's extreme.


@pytest.fixture(scope="module")
def judged(scenario_results, ensemble_runs):  # type: ignore[no-untyped-def]
    from bitrate_etc.report import check_against_paper

    rep = check_against_paper(scenario_results, ensemble_runs)
    return {c.key: c for c in rep.numbers}, {f.key: f for f in rep.facts}, rep


def test_the_ensemble_is_fixed_in_advance(ensemble_runs) -> None:  # type: ignore[no-untyped-def]
    from bitrate_etc.paper import PLACEMENTS, ensemble

    members = ensemble()
    assert members == ensemble()  # seeded: the same every time
    assert len(members) == 300 and ensemble_runs.members == members
    assert [m.event_rtol for m in members[:5]] == list(PLACEMENTS)
    assert all(m.x0_factors == (1.0, 1.0) and m.x0_ulps == 0 for m in members[:5])
    factors = np.array([m.x0_factors for m in members[5:]])
    assert np.all(np.abs(factors - 1.0) <= 1e-6) and np.all(factors != 1.0)


def _central_within_tolerance(key: str, c) -> None:  # type: ignore[no-untyped-def]
    lo, hi = c.ensemble.central
    assert PUB[key].matches(lo) and PUB[key].matches(hi), (key, lo, hi)


@pytest.mark.parametrize("key", ["count_p12", "count_p20", "count_delayed"])
def test_transmission_counts(judged, key: str) -> None:  # type: ignore[no-untyped-def]
    """18 (pbar 12), 16 (pbar 20), 22 (delayed, disturbed) transmissions in [0, 40]: inside
    the ensemble's central 95 % range, which lies within +-2 of the paper's count."""
    c = judged[0][key]
    assert c.position == "inside", (c.published, c.ensemble.central)
    _central_within_tolerance(key, c)


@pytest.mark.parametrize("key", ["mean_p12", "mean_p20", "min_p20"])
def test_inter_transmission_times_inside_the_ensemble(judged, key: str) -> None:  # type: ignore[no-untyped-def]
    c = judged[0][key]
    assert c.position == "inside", (c.published, c.placement)
    _central_within_tolerance(key, c)


def test_delayed_average_is_horizon_over_count(judged) -> None:  # type: ignore[no-untyped-def]
    """1.8182 = 40/22: outside the ensemble of the mean of T_k (about 1.87 to 1.92, some
    0.05 below its central range), inside that of horizon / count."""
    c = judged[0]["mean_delayed"]
    assert c.position == "outside", c.placement
    assert 0.03 < c.ensemble.central[0] - c.published < 0.08
    assert c.alternative_ensemble.place(c.published, c.resolution).position == "inside"
    assert c.reproduced is False


def test_minimum_time_p12_at_the_edge(judged) -> None:  # type: ignore[no-untyped-def]
    """Set by one close pair of events: for pbar = 12 the paper's 0.8585 lies at the
    distribution's 2.5 % quantile (about 1 run in 40 has a pair that close): at the edge of
    the ensemble, in its tails, with runs beyond it."""
    c = judged[0]["min_p12"]
    p = c.placement
    assert p.position == "edge" and p.side == "below" and p.beyond > 0, p
    assert c.published < c.ensemble.central[0] + 0.05
    assert c.reproduced


def test_minimum_time_delayed_at_the_edge(judged) -> None:  # type: ignore[no-untyped-def]
    """Set by one close pair of events: for the delayed case the paper's 1.5739 lies at the
    ensemble's lower end (fewer than 1 run in 100 has a pair that close), within its outer
    fence: at the edge."""
    c = judged[0]["min_delayed"]
    p = c.placement
    assert p.position == "edge" and p.side == "below", p
    assert p.beyond <= 0.02 * len(c.ensemble.values)


def test_facts_over_the_ensemble(judged) -> None:  # type: ignore[no-untyped-def]
    """Every statement holds on a clear share of the runs (more than 5 %, at 99 %
    confidence). pbar = 12's 'p_k = pbar on each transmission' holds on about 60 % (54-62 %
    measured over samples of 100 to 600 runs), the others on most runs."""
    from bitrate_etc.verdict import share_interval

    facts = judged[1]
    assert all(f.share == "clear" and f.reproduced for f in facts.values())
    interval = {k: share_interval(f.held, len(f.ensemble)) for k, f in facts.items()}
    assert interval["pk_eq_pbar_p12"][0] > 0.35 and interval["pk_eq_pbar_p12"][1] < 0.8
    assert interval["pk_lt_pbar_p20"][0] > 0.8 and interval["gap_p20_p12"][0] > 0.9
    assert interval["sim2_vs_sim1"][0] > 0.5


def test_pbar20_below_pbar_at_first(placement_results) -> None:  # type: ignore[no-untyped-def]
    """'In the case pbar = 20 ... p_k < pbar on all transmissions': on the first three at
    every placement (before rounding decides the trajectory; over the whole run the share of
    the ensemble is judged by test_facts_over_the_ensemble)."""
    for results in placement_results.values():
        assert all(t.p < 20 for t in results["inst-p20"].transmissions[:3])


def _sim2_gaps(res) -> list[float]:  # type: ignore[no-untyped-def]
    s1, s2 = res["delayed-sim1"], res["delayed-sim2"]
    t1, c1 = s1.times(), s1.cumulative_bits()
    t2, c2 = s2.times(), s2.cumulative_bits()
    return [float(c2[i] - np.interp(t2[i], t1, c1)) for i in range(len(t2))]


def test_sim2_against_sim1(placement_results) -> None:  # type: ignore[no-untyped-def]
    """Sim2 sends pbar bits per coordinate on its first four transmissions, and its
    cumulative bits exceed Sim1's there, at every placement (what follows is judged over the
    ensemble by test_facts_over_the_ensemble)."""
    for results in placement_results.values():
        s2 = results["delayed-sim2"]
        assert [t.p for t in s2.transmissions[:4]] == [20, 20, 20, 20]
        gaps = _sim2_gaps(results)
        assert all(g > 0 for g in gaps[:4]), gaps


def test_guarantees_hold_on_every_run(judged, placement_results) -> None:  # type: ignore[no-untyped-def]
    rep = judged[2]
    assert rep.success
    assert all(g.ok and g.held == g.runs == 300 for g in rep.guarantees)
    for rtol, results in placement_results.items():
        for name, r in results.items():
            assert r.success, (rtol, name, r.message)
            assert r.event_rtol == rtol
            assert r.summary.max_performance_ratio <= 1.0
            if r.design.trigger != "finite":
                assert r.summary.max_bits <= r.design.n * r.design.pbar


@pytest.mark.slow
def test_the_headline_is_the_same_over_another_sample(judged, ensemble_runs) -> None:  # type: ignore[no-untyped-def]
    """The headline is a property of the distribution, not of one sample: with every
    member's x(t0) moved by 3 ulp each run of the ensemble is another draw (as on another
    machine); with every event placement moved by 3 %, the runs whose events land elsewhere
    in their tolerance window are. The headline is unchanged under both."""
    from bitrate_etc.paper import ensemble
    from bitrate_etc.report import check_against_paper, run_ensemble

    base = judged[2]
    for members, least_moved in ((ensemble(x0_ulps=3), 150), (ensemble(placement_factor=0.97), 1)):
        runs = run_ensemble(members=members)
        other = check_against_paper(dict(runs.default), runs)
        assert other.headline() == base.headline()
        # another draw indeed: trajectories after their first events differ
        moved = sum(
            a.numbers["min_p12"] != b.numbers["min_p12"]
            for a, b in zip(runs.summaries, ensemble_runs.summaries, strict=True)
        )
        assert moved >= least_moved, moved
