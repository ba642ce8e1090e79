"""The modal coding scheme: block form, bounds, allocation, wire format, paper numbers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

import bitrate_etc as be
from bitrate_etc import bounds as bd
from bitrate_etc._linalg import two_norm_2x2, two_norms_2x2
from bitrate_etc.coding.modal import ModalPacket, ModalScheme, modal_design
from bitrate_etc.errors import InfeasibleDesign
from bitrate_etc.modal import modal_form
from bitrate_etc.paper import scenario_path
from helpers import paper_design

PLANTS = {
    "paper": [[1.0, -2.0], [1.0, 4.0]],
    "complex+real": [[0.0, 1.0, 0.0], [-2.0, 0.3, 0.0], [0.0, 0.0, 1.0]],
    "jordan": [[2.0, 1.0], [0.0, 2.0]],
    "repeated": [[2.0, 0.0], [0.0, 2.0]],
    "jordan+real": [[1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.0, 3.0]],
}


@pytest.mark.parametrize("name", list(PLANTS))
def test_block_form_reconstructs_A_and_bounds_block_growth(name: str) -> None:
    A = np.array(PLANTS[name])
    f = modal_form(A)
    assert np.allclose(f.T @ f.J @ f.Tinv, A, atol=1e-10)
    for tau in (0.0, 0.1, 0.7, 2.0):
        gn = f.block_norms(expm(A * tau))
        assert np.allclose(gn, f.block_expm_norms(tau), rtol=1e-9)
        # ‖e^{J_g τ}‖₂ ≤ e^{μ_g τ} (log-norm), the growth used in the constants
        assert np.all(gn <= np.exp(np.array(f.mu) * tau) * (1 + 1e-12))
        for (lo, hi), kind, mu in zip(f.blocks, f.kinds, f.mu, strict=True):
            if kind == "complex":  # a rotation times e^{στ}: exact
                assert math.isclose(
                    np.linalg.norm(expm(f.J[lo:hi, lo:hi] * tau), 2), math.exp(mu * tau)
                )


@settings(max_examples=400, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
    st.lists(st.integers(-150, 150), min_size=4, max_size=4),
    st.sampled_from(["any", "rotation", "jordan"]),
)
def test_two_norm_2x2_is_within_two_ulps_of_the_exact_value(
    m: list[float], exps: list[int], kind: str
) -> None:
    """The closed form of the 2×2 blocks' ‖·‖₂ (complex pairs, Jordan pairs) against the
    exact σ_max = √((F² + √(F⁴ − 4 det²)) / 2) in 60 digits: within 2 ulps at any scale
    (LAPACK's SVD, which it replaces there, is within about 4)."""
    import mpmath as mp

    if kind == "rotation":  # e^{στ} times a rotation: the complex pair's e^{J τ}
        th, r = math.pi * m[0], 2.0 ** exps[0]
        M = [r * math.cos(th), -r * math.sin(th), r * math.sin(th), r * math.cos(th)]
    elif kind == "jordan":
        M = [m[0], math.ldexp(m[1], exps[1] // 2), 0.0, m[0]]
    else:
        M = [math.ldexp(v, e) for v, e in zip(m, exps, strict=True)]
    got = two_norm_2x2(*M)
    with mp.workdps(60):
        a, b, c, d = (mp.mpf(v) for v in M)
        F2, det = a * a + b * b + c * c + d * d, a * d - b * c
        exact = mp.sqrt((F2 + mp.sqrt(F2 * F2 - 4 * det * det)) / 2)
        if exact == 0:
            assert got == 0.0
            return
        # 2 ulps, or a few of the subnormal range's absolute spacing 2^-1074
        allowed = 2 * 2.0**-52 * exact + 4 * 2.0**-1074
        assert abs(mp.mpf(got) - exact) <= allowed
        # the rows' version (numpy's hypot, not always Python's to the last bit)
        Y = np.array([M]).reshape(1, 2, 2)
        assert abs(mp.mpf(float(two_norms_2x2(Y)[0])) - exact) <= allowed


def test_block_kinds() -> None:
    assert modal_form(np.array(PLANTS["paper"])).kinds == ("real", "real")
    assert modal_form(np.array(PLANTS["complex+real"])).kinds == ("complex", "real")
    assert modal_form(np.array(PLANTS["jordan"])).kinds == ("cluster",)


def test_ill_conditioned_T_is_refused_with_a_clear_message() -> None:
    A = np.array([[1.0, 1.0], [0.0, 1.0 + 1e-10]])
    with pytest.raises(InfeasibleDesign, match="condition number"):
        modal_form(A, rtol=1e-14)
    # clustered by the default tolerance instead: one well-conditioned block
    assert modal_form(A).kinds == ("cluster",)


def test_modal_constants_follow_the_derivation() -> None:
    d = paper_design(pbar=20)
    m = modal_design(d)
    k = m.constants
    assert m.quantizer == "modal" and d.quantizer == "hypercube"
    assert k.theta == pytest.approx(3.0 + d.beta / 2)  # θ_m = μ̄ + β/2, μ̄ = 3
    assert k.normA == pytest.approx(3.0)
    assert k.c == d.c and k.W == d.W and k.w == d.w and k.c1 == d.c1
    assert bd.expA_inf(k, 0.5) == pytest.approx(math.exp(1.5))
    assert m.gamma1 > d.gamma1  # the modal b̃ grows slower
    assert m.T == d.T


def _brute_min_bits(sch: ModalScheme, d: np.ndarray, target: float, pmax: int) -> int | None:
    best = None
    for alloc in itertools.product(range(pmax + 1), repeat=sch.G):
        if sch.numerator(sch.post(d, alloc)) <= target:
            bits = sum(p * m for p, m in zip(alloc, sch.sizes, strict=True))
            best = bits if best is None else min(best, bits)
    return best


def test_greedy_allocation_is_optimal_for_scalar_blocks() -> None:
    A = np.diag([1.0, 2.0, 3.5])
    sch = ModalScheme(modal_form(A), 0.0, 3)
    rng = np.random.default_rng(1)
    for _ in range(60):
        d = rng.uniform(0.01, 10.0, 3)
        target = sch.numerator(d) * rng.uniform(1e-3, 0.9)
        alloc, reached = sch.greedy(d, target, None)
        assert alloc is not None and reached <= target
        greedy = sum(alloc)
        assert greedy == _brute_min_bits(sch, d, target, 12)


def test_allocation_respects_the_budget_and_best_is_monotone() -> None:
    sch = ModalScheme(modal_form(np.array(PLANTS["complex+real"])), 0.0, 3)
    d = np.array([3.0, 0.5])
    alloc, _ = sch.greedy(d, 1e-9, 12)
    assert alloc is None
    full, reached = sch.greedy(d, 0.0, 12, fill=True)
    assert full is not None and sum(p * m for p, m in zip(full, sch.sizes, strict=True)) <= 12
    assert sch.best(d * 1.5, 12) >= reached


def _greedy_reference(sch: ModalScheme, d, target, budget, weights=None, fill=False):  # type: ignore[no-untyped-def]
    """The greedy allocation written plainly: every block's next step recomputed in every
    round (the scheme keeps each block's next step until the block takes it)."""
    from bitrate_etc.coding.modal import P_MAX
    from bitrate_etc.coding.quantizer import post_bound

    G = sch.G
    wl = [1.0] * G if weights is None else [float(v) for v in weights]
    dl = [float(v) for v in d]
    alloc, spent = [0] * G, 0
    sq = [(wl[g] * dl[g]) ** 2 for g in range(G)]
    total = sum(sq)
    lim = math.inf if budget is None else budget
    t2 = (target / sch.scale) ** 2 if target < math.inf else math.inf
    while True:
        if not fill and total <= t2:
            return tuple(alloc), sch.scale * math.sqrt(max(total, 0.0))
        best = (-1, 0.0, 0, 0.0)
        for g in range(G):
            if sq[g] == 0.0:
                continue
            p0 = alloc[g]
            p1 = p0 + 1 if p0 > 0 else sch._first[g]
            if p1 > P_MAX:
                continue
            cost = sch._m_int[g] * (p1 - p0)
            if spent + cost > lim:
                continue
            new = post_bound(sch._sqrt_m_list[g] * wl[g] * dl[g], p1)
            gain = (sq[g] - new * new) / cost
            if gain > best[1]:
                best = (g, gain, cost, new)
        g, _gain, cost, new = best
        if g < 0:
            reached = sch.scale * math.sqrt(max(total, 0.0))
            return (tuple(alloc), reached) if fill or total <= t2 else (None, reached)
        alloc[g] = alloc[g] + 1 if alloc[g] > 0 else sch._first[g]
        spent += cost
        sq[g] = new * new
        total = sum(sq)


@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
@pytest.mark.parametrize("name", sorted(PLANTS))
def test_greedy_equals_its_plain_reference(
    name: str, compiled: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Same allocations and numerators, bit for bit, with and without budget, weights and
    fill, on random bounds (ties included: equal bounds in several blocks): the greedy in
    Python (whose whole rounds are counted) and compiled (coding._modal_kernels)."""
    if not compiled:
        monkeypatch.setenv("BITRATE_ETC_JIT", "0")
    A = np.array(PLANTS[name])
    sch = ModalScheme(modal_form(A), 0.0, A.shape[0])
    rng = np.random.default_rng(7)
    skipped = []
    inner = sch._skip_periods

    def counting(*args):  # type: ignore[no-untyped-def]
        before = args[3]
        after = inner(*args)
        skipped.append(after > before)
        return after

    sch._skip_periods = counting  # type: ignore[method-assign]
    for _ in range(400):
        d = rng.uniform(1e-6, 10.0, sch.G)
        if rng.random() < 0.2:
            d[:] = d[0]
        elif rng.random() < 0.2:  # bounds far apart: a block joins the rounds late
            d[0] *= 1e-9
        elif rng.random() < 0.5:  # bounds a few octaves apart: blocks join one by one
            d = 2.0 ** rng.uniform(0.0, 10.0, sch.G)
        w = rng.uniform(0.5, 3.0, sch.G) if rng.random() < 0.5 else None
        budget = None if rng.random() < 0.2 else int(rng.integers(0, 400))
        fill = bool(rng.random() < 0.5)
        target = 0.0 if fill else sch.numerator(d) * float(rng.uniform(1e-6, 1.2))
        assert sch.greedy(d, target, budget, w, fill=fill) == _greedy_reference(
            sch, d, target, budget, w, fill
        )
    if not compiled:  # the whole rounds were taken at once, to the same allocation
        assert sum(skipped) > 20


def test_packet_round_trip_and_layout() -> None:
    sizes = (2, 1, 1)
    pkt = ModalPacket(alloc=(3, 0, 5), indices=(5, 7, 17))
    data = pkt.to_bytes(sizes)
    assert data[:3] == bytes([3, 0, 5])  # header: bits per block, block order
    assert len(data) == 3 + math.ceil((2 * 3 + 5) / 8)
    assert ModalPacket.from_bytes(data, sizes) == pkt
    assert pkt.payload_bits(sizes) == 11


def test_quantizer_error_is_within_the_post_bound() -> None:
    A = np.array(PLANTS["complex+real"])
    f = modal_form(A)
    sch = ModalScheme(f, 0.0, 3)
    rng = np.random.default_rng(3)
    for _ in range(200):
        d = rng.uniform(0.1, 5.0, f.G)
        center = rng.normal(size=3)
        # a point inside every block ball
        yb = []
        for g, (lo, hi) in enumerate(f.blocks):
            v = rng.normal(size=hi - lo)
            yb.append(v / np.linalg.norm(v) * d[g] * rng.uniform(0, 1))
        x = center + f.T @ np.concatenate(yb)
        alloc = tuple(int(p) for p in rng.integers(0, 6, f.G))
        idx, excess, residual = sch.quantize(x - center, d, alloc)
        assert excess <= 1e-12
        xh = sch.decode(idx, center, d, alloc)
        err = f.Tinv @ (x - xh)
        post = sch.post(d, alloc)
        for g, (lo, hi) in enumerate(f.blocks):
            assert np.linalg.norm(err[lo:hi]) <= post[g] * (1 + 1e-12) + 1e-12
        # the residual the encoder reports is the same error, to its own precision
        np.testing.assert_allclose(residual, x - xh, rtol=1e-9, atol=1e-12 * np.max(d))


@pytest.fixture(scope="module")
def paper_modal_200() -> be.SimulationResult:
    exp = be.load_experiment(scenario_path("inst-p20")).with_updates(
        {"quantizer.kind": "modal", "simulation.horizon": 200.0}
    )
    return be.simulate(exp)


def test_paper_plant_modal_tracks_the_necessary_bound(paper_modal_200: be.SimulationResult) -> None:
    """Issue 6: close to B(200, t0) of (10) (it asked for 2%), never below it at any t_k.
    The total depends on the trajectory after its first events, which rounding decides
    (docs/numerics.md): 1.007 to 1.019 x B over 24 runs (other event placements, x(t0)
    perturbed by 1e-6: ``python scripts/doc_spreads.py examples/compare/paper-p20-200s.toml
    --compare``), so one run is held to 1.025 x B (the range's middle plus 1.75 times its
    half-range); the bound itself holds on every run."""
    r = paper_modal_200
    assert r.success, r.message
    d = r.design
    total = r.summary.total_bits
    B = float(d.necessary_bits(200.0))
    assert B <= total <= 1.025 * B
    cum = np.cumsum([tx.bits for tx in r.transmissions])
    for c, tx in zip(cum, r.transmissions, strict=True):
        assert c >= d.necessary_bits(tx.t)
    assert all(tx.bits <= d.n * d.pbar for tx in r.transmissions)


def test_btilde_bounds_b_along_the_modal_run(paper_modal_200: be.SimulationResult) -> None:
    """Lemma IV.1 with the modal constants: b(r_k + τ) ≤ b̃(τ, b(r_k), ε(r_k))."""
    r = paper_modal_200
    d = r.design
    tr = r.trajectory
    posts = [i for i, ph in enumerate(tr.phase) if ph == "post"]
    starts = [(float(tr.t[i]), float(tr.b[i]), float(tr.de[i])) for i in posts]
    starts.insert(0, (d.t0, d.b0, d.coding.numerator(d.coding.initial(d.de0))))
    flows = np.array([ph == "flow" for ph in tr.phase])
    checked = 0
    for j, (t_k, b_k, de_k) in enumerate(starts):
        t_next = starts[j + 1][0] if j + 1 < len(starts) else math.inf
        eps_k = de_k / (d.c * math.sqrt(d.Vd(t_k)))
        sel = flows & (tr.t > t_k) & (tr.t < t_next)
        for t, b in zip(tr.t[sel][::7], tr.b[sel][::7], strict=True):
            assert b <= bd.btilde(d.constants, float(t) - t_k, b_k, eps_k) + 1e-9
            checked += 1
    assert checked > 100


def test_paper_path_is_unchanged_by_the_modal_work() -> None:
    """The default quantizer is the paper's, with no modal state anywhere on its path
    (scripts/check_paper_path.py compares event times and packets with main's)."""
    r = be.simulate(be.load_experiment(scenario_path("inst-p20")))
    assert r.design.quantizer == "hypercube" and r.design.coding.name == "hypercube"
    assert all(len(bytes.fromhex(tx.packet)) == 1 + (2 * tx.p + 7) // 8 for tx in r.transmissions)


@pytest.mark.parametrize("name", list(PLANTS))
def test_step_sup_bounds_hold_inside_every_step(name: str) -> None:
    """The certified detector's modal sup bounds (per block, N and N_best) are true upper
    bounds over the whole step, checked on 50 interior points of random steps."""
    A = np.array(PLANTS[name])
    f = modal_form(A)
    sch = ModalScheme(f, 0.05, A.shape[0])
    rng = np.random.default_rng(7)
    for _ in range(20):
        delta = rng.uniform(0.0, 3.0, f.G)
        ta, h = rng.uniform(0.0, 2.0), rng.uniform(1e-4, 0.5)
        gna, gnb = f.block_norms(expm(A * ta)), f.block_norms(expm(A * (ta + h)))
        sup = sch.sup_bounds(gna, gnb, delta, ta + h, h)
        best_sup = sch.best(sup, 2 * A.shape[0])
        for s in np.linspace(ta, ta + h, 50):
            d = sch.bounds(f.block_norms(expm(A * s)), delta, s - 0.0)
            assert np.all(d <= sup * (1 + 1e-12) + 1e-300)
            assert sch.numerator(d) <= sch.numerator(sup) * (1 + 1e-12)
            assert sch.best(d, 2 * A.shape[0]) <= best_sup * (1 + 1e-12)


def test_modal_scheme_implements_the_contract() -> None:
    from bitrate_etc.coding import CodingScheme

    sch: CodingScheme = ModalScheme(modal_form(np.array(PLANTS["paper"])), 0.0, 2)
    assert isinstance(sch, CodingScheme)
    assert sch.name == "modal" and sch.G == 2 and sch.header_bytes == 2


def test_modal_refuses_bit_policies_it_cannot_honour() -> None:
    d = modal_design(paper_design(pbar=20))
    with pytest.raises(be.InvalidExperiment, match="allocates its own bits"):
        be.simulate(d, bits=[20, 20], horizon=1.0)
    r = be.simulate(d, bits="max", horizon=6.0)
    assert r.success and all(tx.bits <= 40 for tx in r.transmissions)


def test_modal_over_a_rate_limited_channel() -> None:
    """Δ depends on the bits sent: the decoder infers it from the per-block header."""
    exp = be.load_experiment(scenario_path("delayed-sim1")).with_updates(
        {
            "quantizer.kind": "modal",
            "channel.delay": 0.0,
            "channel.rate_bps": 4e5,
            "channel.T_M": 1e-4,
            "simulation.horizon": 10.0,
        }
    )
    r = be.simulate(exp)
    assert r.success, r.message
    for tx in r.transmissions:
        assert tx.r is not None
        assert tx.r - tx.t == pytest.approx(tx.bits / 4e5, rel=1e-12)


def test_block_bounds_have_a_rounding_floor() -> None:
    """No block bound falls below LEAK of the largest: binary64 mixes a few ulps of the
    largest mode into every block, which a stable block beside a fast unstable one would
    otherwise not cover (docs/numerics.md)."""
    from bitrate_etc.coding.modal import LEAK, _floored

    d = np.array([1e-20, 3.0, 1e-3])
    leak = LEAK * np.array([1.0, 1.0, 2.0])
    out = _floored(d, leak)
    assert out[0] == LEAK * 3.0 and out[1] == 3.0 and out[2] == 1e-3
    assert _floored(np.array([1.0, 1e-20]), leak[1:])[1] == 2.0 * LEAK  # its own factor
    assert _floored(np.array([2.0]), leak[:1]) == 2.0


def test_modal_design_reports_norm_A_and_its_modal_rate_apart() -> None:
    """norm_A_2 is ‖A‖₂ for every design; the modal constants' μ̄ has its own name."""
    from pathlib import Path

    paper = Path(__file__).resolve().parents[2] / "examples" / "paper"
    d = be.design_from_experiment(be.load_experiment(paper / "inst-p12.toml"))
    m = modal_design(d)
    norm = float(np.linalg.norm(d.A, 2))
    assert m.to_dict()["norm_A_2"] == d.to_dict()["norm_A_2"] == pytest.approx(norm, rel=1e-15)
    assert d.to_dict()["modal_rate_mu_bar"] is None
    assert m.to_dict()["modal_rate_mu_bar"] == m.constants.normA != norm


def test_block_floors_scale_with_the_rounding_that_T_inverse_carries() -> None:
    """A campaign plant in bad units (entries of A up to 2.4e4): y = T⁻¹ x_e rounded 4e-12
    of the fast block into the small ones, beyond a floor of 2^-40 of it; the encoder
    clipped them and ‖x_e‖∞ / d_e reached 2.6e8 after a 73-bit cell. The floors are now
    2^-40 ‖(|T⁻¹| |T|)_g‖₂ of the largest block."""
    from pathlib import Path

    from bitrate_etc.coding.modal import LEAK, leak_factors

    path = Path(__file__).resolve().parents[2] / "examples/reliability/modal-units-4state.toml"
    exp = be.load_experiment(path)
    scheme = be.design_from_experiment(exp).coding
    factors = leak_factors(scheme.form)
    assert np.all(factors >= 1.0) and float(np.max(factors)) > 100.0
    assert np.array_equal(scheme.leak, LEAK * factors)
    r = be.simulate(exp)
    assert r.status == "success", r.message
    enc = next(m for m in r.monitors if m.name == "encoding_error")
    assert enc.ok and enc.worst <= 1.0  # was 2.6e8
    assert max(t.p for t in r.transmissions) > 60  # the long cells of the fast block
