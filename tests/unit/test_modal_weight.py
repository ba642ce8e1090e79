"""The weighted bound of V'''' on a step (:class:`bitrate_etc.flow.ModalWeight`).

The certificate bounds sup |V''''| over a step from the state at its start. In the
2-norm the bound grows like e^{2 μ h}, μ the log-norm of M, which a large gain puts orders
of magnitude above M's eigenvalues; in the norm of M's real eigenvector basis it grows
with those. Both must bound the true V'''' = zᵀ H4 z along the exact flow: checked here on
a fine grid of every step, in 50-digit arithmetic (mpmath), for random plants with large
gains and for a held-out plant of the reliability examples.
"""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc.disturbance import ZeroDisturbance
from bitrate_etc.flow import LinearFlow, ModalWeight

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


def _H4(flow: LinearFlow) -> np.ndarray:
    M = flow.M
    H3 = M.T @ flow.H + flow.H @ M
    H3 = 0.5 * (H3 + H3.T)
    return M.T @ H3 + H3 @ M


def _exact_sup_V4(flow: LinearFlow, z0: np.ndarray, h: float, points: int = 64) -> float:
    """max |zᵀ H4 z| on a grid of [0, h], z = e^{Mτ} z0 in 50 digits (mpmath's expm)."""
    mp.mp.dps = 50
    M = mp.matrix(flow.M.tolist())
    H4 = mp.matrix(_H4(flow).tolist())
    z = mp.matrix(z0.tolist())
    best = mp.mpf(0)
    for k in range(points + 1):
        zt = mp.expm(M * (mp.mpf(h) * k / points)) * z
        best = max(best, abs((zt.T * H4 * zt)[0]))
    return float(best)


def _flows() -> list[LinearFlow]:
    out = []
    for name in ("bounded-3state", "finite-4state"):
        exp = be.load_experiment(ROOT / "examples" / "reliability" / f"{name}.toml")
        d = be.design_from_experiment(exp)
        out.append(LinearFlow(d, ZeroDisturbance(d.n)))
    return out


@pytest.mark.parametrize("flow", _flows(), ids=["bounded-3state", "finite-4state"])
def test_the_weighted_bounds_hold_and_are_far_tighter(flow: LinearFlow) -> None:
    assert len(flow.weights) == 2  # the Lyapunov and the eigenvector weights
    # the gain makes the log-norm of M hundreds of times the real parts of its eigenvalues
    absc = float(np.max(np.linalg.eigvals(flow.M).real))
    assert flow.mu > 500 * absc
    for w in flow.weights:
        assert w.mu <= max(absc, 0.0) + max(1.0, abs(absc))  # alpha for the Lyapunov one
    rng = np.random.default_rng(5)
    for h in (flow.h_scale / 8, flow.h_scale / 64):
        for _ in range(3):
            z0 = rng.standard_normal(flow.N)
            plain = flow.norm_H4 * math.exp(min(2 * max(flow.mu, 0.0) * h, 700)) * float(z0 @ z0)
            true = _exact_sup_V4(flow, z0, h)
            bounds = []
            for w in flow.weights:
                wz = w.W @ z0
                bounds.append(w.H4 * math.exp(2 * max(w.mu, 0.0) * h) * float(wz @ wz))
                assert true <= bounds[-1]
            # on the ladder's top levels e^{2 mu h} makes the 2-norm bound useless (on short
            # steps the 2-norm bound may be the smallest: the certificate takes the smallest)
            if h == flow.h_scale / 8:
                assert min(bounds) < 1e-3 * plain


def test_the_ladder_top_follows_the_weighted_norm() -> None:
    """16/‖M‖ would make the top step far shorter than the flow's time scale; with the
    weights it is at least one time unit of the flow in the norm where it is slowest."""
    for flow in _flows():
        normM = float(np.linalg.norm(flow.M, 2))
        slowest = min(w.norm for w in flow.weights)
        assert flow.h_scale >= 0.5 / slowest > 20 * 16 / normM


def test_random_large_gains_are_bounded() -> None:
    """Random stabilizable plants with large gains: the weighted bound holds on every
    sampled step from a random state."""
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(6):
        n = int(rng.integers(2, 4))
        A = rng.standard_normal((n, n))
        B = rng.standard_normal((n, 1))
        K = -rng.uniform(50, 500) * rng.standard_normal((1, n))
        M = np.zeros((2 * n, 2 * n))
        M[:n, :n] = A + B @ K
        M[:n, n:] = -(B @ K)
        M[n:, n:] = A
        P = np.eye(n)
        H4 = _forms_H4(M, P, n)
        for w in ModalWeight.all_of(M, H4):
            for h in (1e-3, 1e-2):
                z0 = rng.standard_normal(2 * n)
                wz = w.W @ z0
                bound = w.H4 * math.exp(2 * max(w.mu, 0.0) * h) * float(wz @ wz)
                assert _sup_V4(M, H4, z0, h) <= bound
                checked += 1
    assert checked >= 12


def _forms_H4(M: np.ndarray, P: np.ndarray, n: int) -> np.ndarray:
    N = M.shape[0]
    C = np.zeros((n, N))
    C[:, :n] = np.eye(n)
    CM = C @ M
    Hh = C.T @ P @ CM @ M
    H = 2.0 * CM.T @ P @ CM + Hh + Hh.T
    H = 0.5 * (H + H.T)
    H3 = M.T @ H + H @ M
    H3 = 0.5 * (H3 + H3.T)
    return M.T @ H3 + H3 @ M


def _sup_V4(M: np.ndarray, H4: np.ndarray, z0: np.ndarray, h: float, points: int = 48) -> float:
    mp.mp.dps = 50
    Mm, Hm, z = mp.matrix(M.tolist()), mp.matrix(H4.tolist()), mp.matrix(z0.tolist())
    best = mp.mpf(0)
    for k in range(points + 1):
        zt = mp.expm(Mm * (mp.mpf(h) * k / points)) * z
        best = max(best, abs((zt.T * Hm * zt)[0]))
    return float(best)


def test_a_defective_flow_has_no_eigenvector_weight() -> None:
    """A Jordan block: no eigenvector basis to working precision; the Lyapunov weight
    exists, with a rate above the eigenvalue."""
    M = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    assert ModalWeight.eigen(M, np.eye(3)) is None
    w = ModalWeight.lyapunov(M, np.eye(3))
    assert w is not None and 1.0 < w.mu <= 1.5 + 1e-9


def test_falling_phi_bound_holds_pointwise() -> None:
    """LinearFlow.phi_falling: where ‖e^{A t}‖∞ falls over a step, the affine bound is
    above it at every point of the step, and its product with √V_d stays below the chord
    of that product (the certificate's use of it)."""
    from scipy.linalg import expm

    rng = np.random.default_rng(3)
    checked = 0
    flows = []
    for path in ("tutorial/oscillator-delayed.toml", "paper/inst-p12.toml"):
        d = be.design_from_experiment(be.load_experiment(ROOT / "examples" / path))
        flows.append(LinearFlow(d, ZeroDisturbance(d.n)))
    # a stable, lightly damped plant: ‖e^{At}‖∞ falls on most steps
    A = np.array([[-0.3, 2.0], [-2.0, -0.3]])
    B = np.array([[0.0], [1.0]])
    stable = be.build_design(
        be.Plant(A, B),
        np.array([[0.0, -0.5]]),
        np.eye(2),
        x0=[1.0, 1.0],
        beta_fraction=0.5,
        strict=False,
    )
    flows.append(LinearFlow(stable, ZeroDisturbance(2)))
    for flow in flows:
        d = flow.design
        A = d.A
        for _ in range(200):
            t_a = float(rng.uniform(0.0, 20.0))
            h = float(rng.uniform(0.01, 1.0)) * flow.h_scale
            Pa = float(np.abs(expm(A * t_a)).sum(axis=1).max())
            Pb = float(np.abs(expm(A * (t_a + h))).sum(axis=1).max())
            ends = flow.phi_falling(Pa, Pb, h)
            if ends is None:
                continue
            Ea, Eb = ends
            ra, rb = math.sqrt(d.Vd(t_a)), math.sqrt(d.Vd(t_a + h))
            for s in np.linspace(0.0, 1.0, 33):
                t = t_a + s * h
                P = float(np.abs(expm(A * t)).sum(axis=1).max())
                E = (1 - s) * Ea + s * Eb
                assert P <= E * (1 + 1e-12)
                assert E * math.sqrt(d.Vd(t)) <= ((1 - s) * Ea * ra + s * Eb * rb) * (1 + 1e-12)
            checked += 1
    assert checked >= 10


def test_a_basis_beyond_binary64_is_no_weight() -> None:
    """An eigenvector basis whose inverse has entries near binary64's limit (a wide
    campaign plant, seed 2044, raised OverflowError squaring its norm): no weight, no
    error."""
    T = np.array([[1.0, 1.0], [0.0, 1e-200]])
    W = np.linalg.inv(T)
    M = np.array([[1.0, 0.0], [0.0, 2.0]])
    assert ModalWeight.from_basis(M, np.eye(2), T, W) is None


@pytest.mark.parametrize(
    "path", ["paper/delayed-disturbed.toml", "tutorial/oscillator-delayed.toml"]
)
def test_de_product_bound_holds_pointwise(path: str) -> None:
    """LinearFlow.de_product: on a step, d_e(t) √V_d(t) with the exact ‖e^{Aτ}‖∞ and the
    ν-term is below the quadratic D(t) c(t) at every point, where ‖Φ‖∞ rises (the
    unstable delayed-disturbed plant, ν > 0) and where it falls (the oscillator), and the
    slopes and curvature returned are that quadratic's."""
    from scipy.linalg import expm

    d = be.design_from_experiment(be.load_experiment(ROOT / "examples" / path))
    flow = LinearFlow(d, ZeroDisturbance(d.n))
    rng = np.random.default_rng(8)
    A, delta, t_ref = d.A, 0.3, 0.0
    z = np.zeros(flow.N)

    def at(t: float) -> object:
        return flow.point(t, z, expm(A * (t - t_ref)), delta, t_ref)

    checked = 0
    for _ in range(60):
        t_a = float(rng.uniform(0.0, 3.0))
        h = float(rng.uniform(0.001, 0.5)) * flow.h_scale
        a, b = at(t_a), at(t_a + h)
        prod = flow.de_product(a, b, h, delta)  # type: ignore[arg-type]
        if prod is None:
            continue
        pa, pb, (dpa, dpb, curv) = prod
        # the quadratic through the ends with those end slopes has that curvature
        assert abs((dpb - dpa) / h) == pytest.approx(curv, rel=1e-6, abs=1e-9 * abs(pa))
        assert pa + 0.5 * (dpa + dpb) * h == pytest.approx(pb, rel=1e-9)  # and its ends
        for s in np.linspace(0.0, 1.0, 17):
            t = t_a + s * h
            p = at(t)
            quad = pa + dpa * (s * h) + 0.5 * ((dpb - dpa) / h) * (s * h) ** 2
            assert p.de * math.sqrt(p.Vd) <= quad * (1 + 1e-12) + 1e-15 * abs(pa)
        checked += 1
    assert checked >= 40
