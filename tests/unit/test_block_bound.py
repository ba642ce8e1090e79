"""The block-by-block bound of V'''' on a step (:class:`bitrate_etc.flow.BlockBound`).

It must bound the exact sup |V''''| over a step from the state at its start: checked here
against V'''' = 2 x''''ᵀP x + 8 x'''ᵀP x' + 6 x''ᵀP x'' of the exact flow x(t) = C e^{Mt} z
in 50-digit arithmetic (mpmath; H4 is not used, so its own formation error is tested
too) on a grid of each step, for random pole placements, states in slow modes of
a fast M, and the plants of the reliability examples. Where the state lies in slow modes
it is orders of magnitude tighter than the scalar weights of
:class:`~bitrate_etc.flow.ModalWeight`.
"""

from __future__ import annotations

import math
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest
from scipy.signal import place_poles

import bitrate_etc as be
from bitrate_etc.disturbance import ZeroDisturbance
from bitrate_etc.flow import BlockBound, LinearFlow

ROOT = Path(__file__).resolve().parents[2]


def _exact_sup_V4(flow: LinearFlow, z0: np.ndarray, h: float, points: int = 48) -> float:
    """max |V''''| on a grid of [0, h] along the exact flow of the flow's M (50 digits)."""
    mp.mp.dps = 50
    n, N = flow.n, flow.N
    M = mp.matrix(flow.M.tolist())
    P = mp.matrix(flow.design.P.tolist())
    C = mp.zeros(n, N)
    for i in range(n):
        C[i, i] = 1
    Mk = [mp.eye(N)]
    for _ in range(4):
        Mk.append(M * Mk[-1])
    z = mp.matrix(z0.tolist())
    best = mp.mpf(0)
    for k in range(points + 1):
        zt = mp.expm(M * (mp.mpf(h) * k / points)) * z
        x = [C * (Mk[j] * zt) for j in range(5)]  # x, x', x'', x''', x''''
        v4 = 2 * (x[4].T * P * x[0])[0] + 8 * (x[3].T * P * x[1])[0] + 6 * (x[2].T * P * x[2])[0]
        best = max(best, abs(v4))
    return float(best)


def _flow(path: str) -> LinearFlow:
    d = be.design_from_experiment(be.load_experiment(ROOT / "examples" / path))
    return LinearFlow(d, ZeroDisturbance(d.n))


def _bound(flow: LinearFlow, z0: np.ndarray, h: float) -> float:
    bb = flow.blocks
    assert bb is not None
    return bb.sup4(bb.v2(z0, float(z0 @ z0) * (1.0 + 1e-15)), h)


def _slow_states(flow: LinearFlow, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """States mostly in M's slowest modes: eigenvector coordinates scaled by 1/|λ|^3."""
    lam, S = np.linalg.eig(flow.M)
    out = []
    for _ in range(count):
        y = rng.standard_normal(lam.size) / np.maximum(np.abs(lam), 1e-3) ** 3
        z = np.real(S @ y)
        out.append(z / np.max(np.abs(z)))
    return out


EXAMPLES = [
    "reliability/modal-cancel-5state.toml",
    "reliability/finite-late-3state.toml",
    "reliability/bounded-3state.toml",
    "paper/inst-p12.toml",
]


@pytest.mark.parametrize("path", EXAMPLES)
def test_the_block_bound_holds_on_the_examples(path: str) -> None:
    flow = _flow(path)
    assert flow.blocks is not None
    rng = np.random.default_rng(7)
    states = [rng.standard_normal(flow.N) for _ in range(2)] + _slow_states(flow, rng, 2)
    for z0 in states:
        for h in (flow.h_scale / 16, flow.h_scale / 2):
            assert _exact_sup_V4(flow, z0, h) <= _bound(flow, z0, h)


def test_the_block_bound_holds_for_random_pole_placements() -> None:
    """Random plants, their poles placed at random: the bound holds from random states and
    from states in slow modes."""
    rng = np.random.default_rng(19)
    checked = 0
    for _ in range(8):
        n = int(rng.integers(2, 4))
        A = rng.standard_normal((n, n))
        B = rng.standard_normal((n, 1))
        poles = -rng.uniform(0.5, 4.0, n)
        try:
            design = be.build_design(
                be.Plant(A, B),
                -np.array(place_poles(A, B, poles).gain_matrix),
                np.eye(n),
                x0=rng.standard_normal(n).tolist(),
                beta_fraction=0.5,
                strict=False,
            )
        except be.BitrateEtcError:
            continue
        flow = LinearFlow(design, ZeroDisturbance(n))
        if flow.blocks is None:
            continue
        for z0 in [rng.standard_normal(flow.N), *_slow_states(flow, rng, 1)]:
            for h in (1e-3, 0.05, 0.5):
                assert _exact_sup_V4(flow, z0, h, points=32) <= _bound(flow, z0, h)
                checked += 1
    assert checked >= 24


def test_slow_states_of_a_fast_flow_are_bounded_far_tighter() -> None:
    """modal-cancel-5state: the scalar weights' bound is 1e10 times the true V'''' at the
    run's states; block by block it is within a few hundred times."""
    exp = be.load_experiment(ROOT / "examples" / "reliability" / "modal-cancel-5state.toml")
    flow = _flow("reliability/modal-cancel-5state.toml")
    traj = be.simulate(exp, grid=50).trajectory
    assert traj.xe is not None and 2 * flow.n == flow.N  # z = (x, x_e)
    h = flow.h_scale / 64
    rows = range(10, len(traj.t), max(1, len(traj.t) // 4))
    checked = 0
    for i in rows:
        z0 = np.concatenate([traj.x[i], traj.xe[i]])
        true = _exact_sup_V4(flow, z0, h, points=16)
        scalar = flow.norm_H4 * math.exp(2 * flow.mu * h) * float(z0 @ z0)
        for w in flow.weights:
            wz = w.W @ z0
            scalar = min(scalar, w.H4 * math.exp(2 * max(w.mu, 0.0) * h) * float(wz @ wz))
        block = _bound(flow, z0, h)
        assert true <= block < 1e-4 * scalar
        checked += 1
    assert checked >= 3


def test_a_jordan_block_is_one_block() -> None:
    """A Jordan block: no eigenvector basis; its generalized eigenspace is one block, whose
    rate is the log-norm of M in an orthonormal basis (above the eigenvalue)."""
    M = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    bb = BlockBound.of(M, np.eye(3), np.eye(3))
    assert bb is not None and len(bb.blocks) == 1
    assert float(bb.mu[0]) >= float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T)))) - 1e-12


def test_rows_and_points_agree() -> None:
    """sup4_rows (the batched certificate's) and sup4 (the single steps') are one bound."""
    flow = _flow("reliability/modal-cancel-5state.toml")
    bb = flow.blocks
    assert bb is not None
    rng = np.random.default_rng(5)
    Z = rng.standard_normal((6, flow.N))
    z2 = np.einsum("ij,ij->i", Z, Z)
    for h in (1e-3, 0.1):
        hc = flow._block_factors(h)
        rows = bb.sup4_rows(bb.v2_rows(Z, z2), hc["blk_growth"], hc["blk_c"])
        single = [bb.sup4(bb.v2(z, float(s)), h) for z, s in zip(Z, z2, strict=True)]
        np.testing.assert_allclose(rows, single, rtol=1e-12)
