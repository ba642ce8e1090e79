"""Hypothesis strategies: random stabilizable plants and designs."""

from __future__ import annotations

import numpy as np
from hypothesis import reject
from hypothesis import strategies as st
from scipy.linalg import solve_continuous_are

import bitrate_etc as be


@st.composite
def stabilizable_plants(draw, n_min: int = 1, n_max: int = 6):  # type: ignore[no-untyped-def]
    """(A, B, K) with (A, B) stabilizable and K an LQR gain (A + BK Hurwitz)."""
    n = draw(st.integers(n_min, n_max))
    m = draw(st.integers(1, min(2, n)))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    scale = draw(st.sampled_from([0.5, 1.0, 2.0]))
    A = rng.normal(size=(n, n)) * scale
    B = rng.normal(size=(n, m))
    X = solve_continuous_are(A, B, np.eye(n), np.eye(m))
    K = -B.T @ X
    return A, B, K


@st.composite
def designs(
    draw,
    n_min: int = 1,
    n_max: int = 6,  # type: ignore[no-untyped-def]
    triggers=("finite", "bounded", "delayed"),
):
    """A feasible Design on a random plant, with the trigger and disturbance drawn too."""
    A, B, K = draw(stabilizable_plants(n_min=n_min, n_max=n_max))
    n = A.shape[0]
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    trigger = draw(st.sampled_from(triggers))
    nu = draw(st.sampled_from([0.0, 0.0, 0.01]))
    x0 = rng.uniform(-5, 5, size=n)
    xhat0 = x0 + rng.uniform(-1.0, 1.0, size=n)
    common = dict(
        x0=x0,
        xhat0=xhat0,
        de0_factor=draw(st.sampled_from([1.3, 2.0, 3.1])),
        beta_fraction=draw(st.sampled_from([0.3, 0.6, 0.8])),
        nu=nu,
        Vd0_factor=draw(st.sampled_from([1.05, 1.5])),
        trigger=trigger,
    )
    probe = be.build_design(be.Plant(A, B), K, np.eye(n), pbar=52, strict=False, **common)
    if probe.Vd0 < 2.0 * probe.V0:  # keep V_d(t0) >= V0 (7): x0 near 0 under disturbance
        common.pop("Vd0_factor")
        common["Vd0"] = 2.0 * probe.V0
        probe = be.build_design(be.Plant(A, B), K, np.eye(n), pbar=52, strict=False, **common)
    try:
        return _final(A, B, K, n, trigger, probe, common)
    except be.InfeasibleDesign:
        reject()


def _final(A, B, K, n, trigger, probe, common):  # type: ignore[no-untyped-def]
    k = probe.constants
    eps0, b0 = probe.eps0, probe.b0
    if trigger == "bounded":
        need = be.bounds.smallest_power_of_two(eps0, be.bounds.rho_T(k, b0))
        return be.build_design(
            be.Plant(A, B), K, np.eye(n), pbar=min(52, max(1, need) + 2), **common
        )
    if trigger == "delayed":
        # T_M small enough for the proof of Theorem V.4 at k = 0 (notes, item 1)
        T_M = min(
            0.8 * min(probe.gamma1, probe.T, probe.T_star), 0.5 * be.bounds.gamma1(k, b0, eps0)
        )
        return be.build_design(
            be.Plant(A, B), K, np.eye(n), pbar=30, T_M=T_M, channel=be.ConstantDelay(T_M), **common
        )
    return be.build_design(be.Plant(A, B), K, np.eye(n), pbar=30, **common)
