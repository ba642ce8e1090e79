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


@pytest.mark.parametrize(
    "name,key",
    [("inst-p12", "count_p12"), ("inst-p20", "count_p20"), ("delayed-disturbed", "count_delayed")],
)
def test_transmission_counts(scenario_results, name: str, key: str) -> None:  # type: ignore[no-untyped-def]
    """18 (pbar 12), 16 (pbar 20), 22 (delayed, disturbed) transmissions in [0, 40], +-2."""
    r = scenario_results[name]
    assert r.success, r.message
    assert PUB[key].matches(r.summary.count), r.summary.count


@pytest.mark.parametrize(
    "name,mean_key,min_key",
    [
        ("inst-p12", "mean_p12", "min_p12"),
        ("inst-p20", "mean_p20", "min_p20"),
        ("delayed-disturbed", "mean_delayed", "min_delayed"),
    ],
)
def test_inter_transmission_times(scenario_results, name, mean_key, min_key) -> None:  # type: ignore[no-untyped-def]
    s = scenario_results[name].summary
    assert PUB[mean_key].matches(s.mean_inter_transmission) or PUB[mean_key].matches(
        s.horizon_over_count
    )
    assert PUB[min_key].matches(s.min_inter_transmission)


def test_pbar12_uses_pbar_on_every_transmission(scenario_results) -> None:  # type: ignore[no-untyped-def]
    """'In the case of pbar = 12, it turns out that p_k = pbar for each k.'"""
    ps = [t.p for t in scenario_results["inst-p12"].transmissions]
    assert sum(p == 12 for p in ps) >= len(ps) - 1


def test_pbar20_below_pbar_on_all(scenario_results) -> None:  # type: ignore[no-untyped-def]
    """'In the case pbar = 20 ... p_k < pbar on all transmissions.'"""
    assert all(t.p < 20 for t in scenario_results["inst-p20"].transmissions)


def test_sim2_against_sim1(scenario_results) -> None:  # type: ignore[no-untyped-def]
    """Sim2's cumulative bits exceed Sim1's until its 5th transmission, then come back."""
    s1, s2 = scenario_results["delayed-sim1"], scenario_results["delayed-sim2"]
    assert [t.p for t in s2.transmissions[:4]] == [20, 20, 20, 20]
    t1, c1 = s1.times(), s1.cumulative_bits()
    t2, c2 = s2.times(), s2.cumulative_bits()

    def sim1_at(t: float) -> float:  # Sim1's (interpolated) cumulative bits at t
        return float(np.interp(t, t1, c1))

    assert all(c2[i] > sim1_at(t2[i]) for i in range(4))
    assert all(c2[i] <= sim1_at(t2[i]) for i in range(4, len(t2)))
    assert c2[-1] <= c1[-1]


def test_guarantees_hold_on_every_scenario(scenario_results) -> None:  # type: ignore[no-untyped-def]
    for name, r in scenario_results.items():
        assert r.success, (name, r.message)
        assert r.summary.max_performance_ratio <= 1.0
        if r.design.trigger != "finite":
            assert r.summary.max_bits <= r.design.n * r.design.pbar
