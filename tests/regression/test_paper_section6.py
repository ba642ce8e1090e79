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
    return be.Design.from_experiment(be.load_experiment(scenario_path(name)))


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


# Counts, inter-transmission times and the statements about one run depend on where,
# within its tolerance, each event is placed (bitrate_etc.paper.PLACEMENTS): a statement
# that holds at every placement is asserted at every one; one that holds only at some is
# asserted as `reproduce` judges it (at one placement at least), and its spread is shown in
# the report.


def at_some(placement_results, pred) -> bool:  # type: ignore[no-untyped-def]
    return any(pred(results) for results in placement_results.values())


@pytest.mark.parametrize(
    "name,key",
    [("inst-p12", "count_p12"), ("inst-p20", "count_p20"), ("delayed-disturbed", "count_delayed")],
)
def test_transmission_counts(placement_results, name: str, key: str) -> None:  # type: ignore[no-untyped-def]
    """18 (pbar 12), 16 (pbar 20), 22 (delayed, disturbed) transmissions in [0, 40], +-2,
    at every event placement."""
    for rtol, results in placement_results.items():
        r = results[name]
        assert r.success, (rtol, r.message)
        assert PUB[key].matches(r.summary.count), (rtol, r.summary.count)


@pytest.mark.parametrize(
    "name,mean_key",
    [("inst-p12", "mean_p12"), ("inst-p20", "mean_p20"), ("delayed-disturbed", "mean_delayed")],
)
def test_mean_inter_transmission_times(placement_results, name, mean_key) -> None:  # type: ignore[no-untyped-def]
    for rtol, results in placement_results.items():
        s = results[name].summary
        assert PUB[mean_key].matches(s.mean_inter_transmission), (rtol, s.mean_inter_transmission)


@pytest.mark.parametrize(
    "name,min_key", [("inst-p20", "min_p20"), ("delayed-disturbed", "min_delayed")]
)
def test_min_inter_transmission_times(placement_results, name, min_key) -> None:  # type: ignore[no-untyped-def]
    for rtol, results in placement_results.items():
        s = results[name].summary
        assert PUB[min_key].matches(s.min_inter_transmission), (rtol, s.min_inter_transmission)


def test_min_inter_transmission_time_p12(placement_results) -> None:  # type: ignore[no-untyped-def]
    """Set by one close pair of events: matched at one placement at least."""
    assert at_some(
        placement_results,
        lambda res: PUB["min_p12"].matches(res["inst-p12"].summary.min_inter_transmission),
    ), [res["inst-p12"].summary.min_inter_transmission for res in placement_results.values()]


def test_pbar12_uses_pbar_on_every_transmission(placement_results) -> None:  # type: ignore[no-untyped-def]
    """'In the case of pbar = 12, it turns out that p_k = pbar for each k': all but at most
    one transmission, at one placement at least."""

    def holds(res) -> bool:  # type: ignore[no-untyped-def]
        ps = [t.p for t in res["inst-p12"].transmissions]
        return sum(p == 12 for p in ps) >= len(ps) - 1

    assert at_some(placement_results, holds)


def test_pbar20_below_pbar_on_all(placement_results) -> None:  # type: ignore[no-untyped-def]
    """'In the case pbar = 20 ... p_k < pbar on all transmissions', at every placement."""
    for results in placement_results.values():
        assert all(t.p < 20 for t in results["inst-p20"].transmissions)


def _sim2_gaps(res) -> list[float]:  # type: ignore[no-untyped-def]
    s1, s2 = res["delayed-sim1"], res["delayed-sim2"]
    t1, c1 = s1.times(), s1.cumulative_bits()
    t2, c2 = s2.times(), s2.cumulative_bits()
    return [float(c2[i] - np.interp(t2[i], t1, c1)) for i in range(len(t2))]


def test_sim2_against_sim1(placement_results) -> None:  # type: ignore[no-untyped-def]
    """Sim2's cumulative bits exceed Sim1's until its 5th transmission (at every placement),
    then come back below (at every later transmission: at one placement at least)."""
    for results in placement_results.values():
        s2 = results["delayed-sim2"]
        assert [t.p for t in s2.transmissions[:4]] == [20, 20, 20, 20]
        gaps = _sim2_gaps(results)
        assert all(g > 0 for g in gaps[:4]), gaps
        assert gaps[4] <= 0, gaps
    assert at_some(placement_results, lambda res: all(g <= 0 for g in _sim2_gaps(res)[4:]))


def test_guarantees_hold_on_every_scenario(placement_results) -> None:  # type: ignore[no-untyped-def]
    for rtol, results in placement_results.items():
        for name, r in results.items():
            assert r.success, (rtol, name, r.message)
            assert r.event_rtol == rtol
            assert r.summary.max_performance_ratio <= 1.0
            if r.design.trigger != "finite":
                assert r.summary.max_bits <= r.design.n * r.design.pbar
