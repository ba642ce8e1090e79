"""Invariants of the design over random stabilizable plants (n = 1 to 6)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import stabilizable_plants

import bitrate_etc as be
from bitrate_etc import bounds as bd

SETTINGS = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


def _design(A, B, K, nu: float, bf: float) -> be.Design:  # type: ignore[no-untyped-def]
    n = A.shape[0]
    return be.build_design(
        be.Plant(A, B), K, np.eye(n), x0=np.ones(n), beta_fraction=bf, nu=nu, pbar=52, strict=False
    )


@SETTINGS
@given(stabilizable_plants(), st.sampled_from([0.0, 0.01, 0.5]), st.sampled_from([0.2, 0.8]))
def test_P_solves_the_lyapunov_equation(plant, nu: float, bf: float) -> None:  # type: ignore[no-untyped-def]
    """(6): P Ā + Āᵀ P = −Q to 1e-10 (relative to ‖P‖‖Ā‖), P symmetric positive definite."""
    d = _design(*plant, nu, bf)
    res = d.P @ d.Abar + d.Abar.T @ d.P + d.Q
    scale = np.linalg.norm(d.P, 2) * np.linalg.norm(d.Abar, 2) + 1.0
    assert np.max(np.abs(res)) <= 1e-10 * scale
    assert np.allclose(d.P, d.P.T, rtol=0, atol=0)
    assert np.linalg.eigvalsh(d.P)[0] > 0


@SETTINGS
@given(stabilizable_plants(), st.sampled_from([0.0, 0.01, 0.5]), st.sampled_from([0.2, 0.8]))
def test_V0_of_15b_makes_lemma_IV2_derivative_negative(plant, nu: float, bf: float) -> None:  # type: ignore[no-untyped-def]
    """Proof of Lemma IV.2(i): with V0 from (15b), −w + W + c1 < 0 and Γ1(1, 1) > 0."""
    d = _design(*plant, nu, bf)
    assert -d.w + d.W + d.c1 < 0
    assert d.gamma1 > 0


@SETTINGS
@given(
    stabilizable_plants(), st.sampled_from([0.0, 0.01]), st.floats(0.0, 1.0), st.floats(0.0, 50.0)
)
def test_gamma1_is_the_first_crossing(plant, nu: float, b0: float, e0: float) -> None:  # type: ignore[no-untyped-def]
    """(17): b̃ < 1 on (0, Γ1), b̃(Γ1) = 1 (to 1e-10) with db̃/dτ ≥ 0 there."""
    d = _design(*plant, nu, 0.6)
    k = d.constants
    g = bd.gamma1(k, b0, e0)
    if g == 0.0:
        assert b0 == 1.0 or bd.dbtilde_dtau(k, 0.0, b0, e0) >= 0
        return
    if not np.isfinite(g):
        taus = np.geomspace(1e-6, 1e2, 200)
        assert all(bd.btilde(k, float(t), b0, e0) < 1 for t in taus)
        return
    assert bd.btilde(k, g, b0, e0) == pytest.approx(1.0, abs=1e-10)
    assert bd.dbtilde_dtau(k, g, b0, e0) >= -1e-8
    taus = np.linspace(0, g, 300)[1:-1]
    assert max(bd.btilde(k, float(t), b0, e0) for t in taus) <= 1.0 + 4e-16
