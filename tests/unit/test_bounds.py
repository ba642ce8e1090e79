"""The functions of bounds.py against their definitions in the paper."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bitrate_etc import bounds as bd
from bitrate_etc.channel import ConstantDelay
from helpers import paper_design


@pytest.fixture(scope="module")
def k0() -> bd.LemmaConstants:
    return paper_design().constants


@pytest.fixture(scope="module")
def kd() -> bd.LemmaConstants:
    return paper_design(
        nu=0.01, pbar=20, trigger="delayed", channel=ConstantDelay(1.09e-3)
    ).constants


def test_btilde_at_zero_is_b0(k0: bd.LemmaConstants) -> None:
    for b0, e0 in [(0.3, 2.0), (1.0, 1.0), (0.0, 0.0)]:
        assert bd.btilde(k0, 0.0, b0, e0) == pytest.approx(b0, abs=1e-15)


@pytest.mark.parametrize("which", ["k0", "kd"])
def test_btilde_solves_its_comparison_system_32(which: str, request: pytest.FixtureRequest) -> None:
    """db̃/dτ of (32) equals the derivative of the closed form (16)."""
    k = request.getfixturevalue(which)
    for tau in [0.01, 0.2, 0.5]:
        h = 1e-5
        fd = (bd.btilde(k, tau + h, 0.7, 1.3) - bd.btilde(k, tau - h, 0.7, 1.3)) / (2 * h)
        assert bd.dbtilde_dtau(k, tau, 0.7, 1.3) == pytest.approx(fd, rel=1e-7, abs=1e-10)


def test_btilde_coefficients_are_affine(kd: bd.LemmaConstants) -> None:
    a_b, a_e, a_0 = bd.btilde_coefficients(kd, 0.01)
    for b0, e0 in [(0.2, 3.0), (0.9, 0.5)]:
        assert bd.btilde(kd, 0.01, b0, e0) == pytest.approx(a_b * b0 + a_e * e0 + a_0, rel=1e-14)


@pytest.mark.parametrize("b0,e0", [(1.0, 1.0), (0.5, 1.0), (0.9, 5.0), (0.0, 0.1), (0.99, 30.0)])
def test_gamma1_is_the_first_crossing_17(k0: bd.LemmaConstants, b0: float, e0: float) -> None:
    g1 = bd.gamma1(k0, b0, e0)
    assert math.isfinite(g1) and g1 > 0
    assert bd.btilde(k0, g1, b0, e0) == pytest.approx(1.0, abs=1e-10)
    assert bd.dbtilde_dtau(k0, g1, b0, e0) >= -1e-9
    taus = np.linspace(0, g1, 400, endpoint=False)[1:]
    assert max(bd.btilde(k0, float(t), b0, e0) for t in taus) < 1.0


def test_gamma1_monotone_lemma_IV2(k0: bd.LemmaConstants) -> None:
    """Lemma IV.2(ii): Γ1 decreases in both arguments."""
    assert bd.gamma1(k0, 0.5, 1.0) >= bd.gamma1(k0, 0.9, 1.0) >= bd.gamma1(k0, 0.9, 2.0)


def test_gamma1_rho_bound_lemma_IV2_iii(k0: bd.LemmaConstants) -> None:
    """ε0 ≤ ρ_T(b0) implies Γ1(b0, ε0) ≥ min{Γ1(1,1), T}."""
    g11 = bd.gamma1(k0, 1.0, 1.0)
    for b0 in [0.0, 0.3, 0.8, 0.99, 1.0]:
        e0 = bd.rho_T(k0, b0)
        assert bd.gamma1(k0, b0, e0) >= min(g11, k0.T) * (1 - 1e-12)


def test_gamma1_edge_cases(k0: bd.LemmaConstants) -> None:
    assert bd.gamma1(k0, 1.0, 100.0) == 0.0  # b̃ increasing at 0: already at 1
    assert bd.gamma1(k0, 0.5, 0.0) == math.inf  # no uncertainty, no disturbance
    with pytest.raises(ValueError):
        bd.gamma1(k0, -0.1, 1.0)


def test_rho_T_18(k0: bd.LemmaConstants) -> None:
    assert bd.rho_T(k0, 1.0) == 1.0
    assert bd.rho_T(k0, 0.0) == pytest.approx(
        1 + (k0.w + k0.theta) / (k0.W * math.expm1((k0.w + k0.theta) * k0.T))
    )
    assert bd.rho_T(k0, 1.0 + 2.0 / k0.c3) < 0  # notes, item 2
    assert bd.h_ch(k0, 1.0, 1.0 + 2.0 / k0.c3) == math.inf


def test_hbar_ch_at_zero_is_h_ch(kd: bd.LemmaConstants) -> None:
    """h̄_ch(0, b0, ε0, ε0) = ε0 / ρ_T(b0) = h_ch (Lemma IV.6 at τ = 0)."""
    assert bd.hbar_ch(kd, 0.0, 0.6, 2.0, 2.0) == pytest.approx(bd.h_ch(kd, 2.0, 0.6), rel=1e-14)


def test_gamma2_tilde_is_the_crossing_27(kd: bd.LemmaConstants) -> None:
    g = bd.gamma2_tilde(kd, 0.5, 1.0, 1.0 / 2**20)
    assert bd.hbar_ch(kd, g, 0.5, 1.0, 1.0 / 2**20) == pytest.approx(1.0, rel=1e-9)
    assert bd.hbar_ch(kd, 0.999 * g, 0.5, 1.0, 1.0 / 2**20) < 1.0


def test_gamma2_reaches_2_to_pbar(k0: bd.LemmaConstants) -> None:
    g = bd.gamma2(k0, 0.5, 1.0, 1.0)
    assert bd.hbar_ch(k0, g, 0.5, 1.0, 1.0) == pytest.approx(2.0**k0.pbar, rel=1e-9)


def test_T_star_phi_crossing(kd: bd.LemmaConstants) -> None:
    ts = bd.T_star(kd)
    assert bd.phi(kd, ts, 2.0**-kd.pbar) == pytest.approx(1.0, rel=1e-9)
    assert bd.phi(kd, 0.5 * ts, 2.0**-kd.pbar) < 1.0


def test_phi_bounds_hbar_25(kd: bd.LemmaConstants) -> None:
    """(25): h̄_ch(τ, b0, ε0, ψ0) ≤ φ(τ, ψ0/ρ_T(b0)) for ε0 ≤ ρ_T(b0), τ ≤ min{Γ1(1,1), T}."""
    tmax = min(bd.gamma1(kd, 1.0, 1.0), kd.T)
    for b0 in [0.0, 0.5, 0.95]:
        e0 = bd.rho_T(kd, b0)
        for tau in np.linspace(0, tmax, 7):
            lhs = bd.hbar_ch(kd, float(tau), b0, e0, e0)
            assert lhs <= bd.phi(kd, float(tau), e0 / bd.rho_T(kd, b0)) * (1 + 1e-12)


@pytest.mark.parametrize(
    "x,y",
    [
        (1.0, 1.0),
        (4096.0, 1.0),
        (4096.0000001, 1.0),
        (3.0, 7.0),
        (1e-300, 1.0),
        (2.0**40, 2.0**-3),
        (357.0, 0.087),
    ],
)
def test_smallest_power_of_two_is_exact(x: float, y: float) -> None:
    p = bd.smallest_power_of_two(x, y)
    assert x <= math.ldexp(y, p)
    assert x > math.ldexp(y, p - 1)


def test_smallest_power_of_two_rejects_nonpositive() -> None:
    with pytest.raises(ValueError):
        bd.smallest_power_of_two(0.0, 1.0)


def test_pk_lower_bounds(k0: bd.LemmaConstants, kd: bd.LemmaConstants) -> None:
    finite, bounded = bd.post_condition(k0, "finite"), bd.post_condition(k0, "bounded")
    assert bd.pk_lower(finite, 0.5, 1000.0) == 10  # ⌈log2 1000⌉ (20)
    assert bd.pk_lower(bounded, 1.0, 1000.0) == 10  # ρ_T(1) = 1 (24)
    assert bd.pk_lower(bounded, 1.0, 1024.0) == 10  # 1024 ≤ 2^10 exactly
    assert bd.pk_lower(bounded, 1.0, 1024.0, 2.0**-30) == 11  # the guard tips it over
    delayed = bd.post_condition(kd, "delayed", 1.09e-3)
    p = bd.pk_lower(delayed, 0.9, 3000.0)  # (29)
    assert p is not None
    assert bd.hbar_ch(kd, 1.09e-3, 0.9, 3000.0, 3000.0 / 2**p) <= 1.0
    assert bd.hbar_ch(kd, 1.09e-3, 0.9, 3000.0, 3000.0 / 2 ** (p - 1)) > 1.0


def test_post_condition_is_hbar_ch_and_rho_T(kd: bd.LemmaConstants) -> None:
    """weight ψ ≤ room(b, ε) is h̄_ch(T_M, b, ε, ψ) ≤ 1 of (22), and ψ ≤ ρ_T(b) for (24)."""
    T_M = 1.09e-3
    cond = bd.post_condition(kd, "delayed", T_M)
    for b, eps, psi in [(0.9, 3000.0, 0.4), (0.2, 10.0, 0.9), (0.99, 1.0, 1.2)]:
        rho = bd.rho_T(kd, bd.btilde(kd, T_M, b, eps))
        num = cond.weight * psi + bd.alpha(kd, T_M)
        assert cond.room(b, eps) == pytest.approx(rho - bd.alpha(kd, T_M), rel=1e-12)
        assert bd.hbar_ch(kd, T_M, b, eps, psi) == pytest.approx(num / rho, rel=1e-12)
    bounded = bd.post_condition(kd, "bounded")
    assert bounded.room(0.3, 5.0) == pytest.approx(bd.rho_T(kd, 0.3), rel=1e-15)
    assert bd.pk_lower(cond, 1e6, 1e6) is None  # no room: no number of bits would do
