"""The flow's matrix exponentials against 50-digit ones (mpmath).

e^{Mτ} of the augmented M = [[Ā, −BK, E], [0, A, E], [0, 0, S]] is what every run
propagates with: the ladder's steps, their stacked powers and the output grid's powers. A
large gain makes its coupling block −BK large while x̂ = x − x_e obeys dx̂/dt = Ā x̂ alone:
where x̂ is small the plant's x is e^{Aτ} x_e to rounding, and a coupling block rounded with
the size of ‖BK‖ τ puts x far from it (``examples/reliability/large-gain-3state.toml``:
4.1e-5 of x by t = 1.1 s before the coupling was e^{Aτ} − e^{Āτ}).
"""

from __future__ import annotations

from pathlib import Path

import mpmath as mp
import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc.disturbance import ZeroDisturbance
from bitrate_etc.flow import BATCH, HEADROOM, LinearFlow

ROOT = Path(__file__).resolve().parents[2]


def _flow(name: str) -> LinearFlow:
    d = be.design_from_experiment(be.load_experiment(ROOT / "examples" / name))
    return LinearFlow(d, ZeroDisturbance(d.n))


def _exact(M: np.ndarray, tau: float) -> np.ndarray:
    mp.mp.dps = 50
    E = mp.expm(mp.matrix(M.tolist()) * mp.mpf(tau))
    return np.array([[float(E[i, j]) for j in range(E.cols)] for i in range(E.rows)])


def _identity_gap(flow: LinearFlow, E: np.ndarray) -> float:
    """From z0 = (x0, x0) (x̂ = 0): ‖x(τ) − x_e(τ)‖∞ over the rounding floor of the product,
    eps max(|E| |z0|) of the x rows (x̂ stays 0 exactly: x(τ) = x_e(τ) = e^{Aτ} x0)."""
    n = flow.n
    x0 = flow.design.x0
    z0 = np.concatenate([x0, x0])
    z = E @ z0
    floor = np.finfo(float).eps * float(np.max((np.abs(E) @ np.abs(z0))[:n]))
    return float(np.max(np.abs(z[:n] - z[n:]))) / floor


@pytest.mark.parametrize(
    "name",
    [
        "reliability/large-gain-3state.toml",
        "reliability/bounded-3state.toml",
        "paper/inst-p12.toml",
    ],
)
def test_steps_powers_and_rows_keep_xhat_zero_to_rounding(name: str) -> None:
    flow = _flow(name)
    N = flow.N
    for j in range(HEADROOM, HEADROOM + 6):  # from the ladder's natural scale down
        # with the coupling block of expm(M h): up to 2.8e6 and 1.5e9 times the floor
        assert _identity_gap(flow, flow.step_matrix(j)) < 4 * N, (name, j)
        assert _identity_gap(flow, flow.powers(j)[BATCH]) < 4 * N, (name, j)
    # the output grid's two levels of powers, 300 rows of 0.01 s
    x0 = flow.design.x0
    z0 = np.concatenate([x0, x0])
    Z, _ = flow.rows([(z0, np.eye(flow.n))], [0.0], [300], 0.01)
    n = flow.n
    gap = np.max(np.abs(Z[:, :n] - Z[:, n:]), axis=1) / np.max(np.abs(Z), axis=1)
    assert float(np.max(gap)) < 1e-9, name  # 3.9e-6, 2.3e-7 with expm's coupling block


def test_the_large_gain_step_is_exact_to_rounding() -> None:
    """Against 50 digits: the x rows of the ladder's top step at x̂ = 0 (3e-8 of x0 when
    the coupling block came from scipy's expm of the whole M)."""
    flow = _flow("reliability/large-gain-3state.toml")
    n, x0 = flow.n, flow.design.x0
    z0 = np.concatenate([x0, x0])
    for j in range(HEADROOM, HEADROOM + 3):
        exact = _exact(flow.M, flow.h(j)) @ z0
        err = np.max(np.abs((flow.step_matrix(j) @ z0)[:n] - exact[:n])) / np.max(np.abs(x0))
        assert err < 1e-11, j


def test_the_large_gain_plant_keeps_its_controller_state() -> None:
    """The campaign's plant (wide families, seed 2045): 1.18e-5 of the state between the
    plant's x̂ = x − x_e and the decoder's at its first reception, before the fix."""
    exp = be.load_experiment(ROOT / "examples" / "reliability" / "large-gain-3state.toml")
    r = be.simulate(exp)
    assert r.status == "success", r.message
    assert all(m.ok for m in r.monitors)
    assert next(m for m in r.monitors if m.name == "controller_state").worst < 1e-10


def test_a_memoized_exponential_cannot_be_written() -> None:
    """e^{Mτ} of a factorization is every caller's (its memo): read-only, so that no
    caller can change what the next one reads."""
    from bitrate_etc._linalg import factorization

    M = np.array([[1.0, -2.0], [1.0, 4.0]])
    fac = factorization(M)
    E = fac.expm(0.37)
    assert fac.expm(0.37) is E
    with pytest.raises(ValueError, match="read-only"):
        E[0, 0] = 0.0
    assert not fac.expm(0.0).flags.writeable
