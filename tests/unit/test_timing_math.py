"""The timing scheme's design math (docs/theory/timing-scheme.md): codes, windows,
residual bounds, envelope, zoom packet, checks, and the paper plant's numbers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bitrate_etc as be
from bitrate_etc.coding import _timing_math as tm
from bitrate_etc.modal import modal_form
from helpers import paper_design

FAST = settings(max_examples=200, deadline=None, suppress_health_check=list(HealthCheck))


def scalar_design(nu: float = 0.0, de0: float = 1e-4) -> be.Design:
    """ẋ = x + u, K = −2, Q = 1 (P = 1/2, β = 1.6, θ = 1.8); x̂(t0) = x(t0) + 7e-5."""
    return be.build_design(
        be.Plant(np.array([[1.0]]), np.array([[1.0]])),
        [[-2.0]],
        [[1.0]],
        x0=[1.0],
        beta_fraction=0.8,
        nu=nu,
        Vd0_factor=1.1,
        xhat0=[1.0 + 7e-5],
        de0=de0,
    )


# ----------------------------------------------------------------------------- §4 timing code
@FAST
@given(
    t0=st.floats(-10.0, 10.0),
    L_max=st.floats(1e-5, 5.0),
    bits=st.integers(2, 12),
    frac_len=st.floats(0.0, 1.0),
    frac_x=st.floats(0.0, 1.0),
    start=st.floats(0.0, 500.0),
)
def test_cell_code_locates_the_crossing_in_every_window(
    t0: float, L_max: float, bits: int, frac_len: float, frac_x: float, start: float
) -> None:
    """A window of length ≤ L_max meets at most N = 2^t cells, so the index modulo N
    identifies the cell of t_x; the sub-window holds t_x and is at most δ long."""
    width = tm.cell_width(L_max, bits)
    a = t0 + start
    t_c = a + frac_len * L_max
    t_x = a + frac_x * (t_c - a)
    code = tm.encode_cell(t_x, t0=t0, width=width, timing_bits=bits)
    lo, hi = tm.decode_cell(code, a=a, t_c=t_c, t0=t0, width=width, timing_bits=bits)
    tol = 1e-12 * max(1.0, abs(t_c))
    assert lo - tol <= t_x <= hi + tol
    assert hi - lo <= width * (1 + 1e-12) + tol
    assert a <= lo <= hi <= t_c


def test_cell_width_and_the_useless_single_bit() -> None:
    # one bit: two slots of width L_max, i.e. no narrowing in the worst case
    assert tm.sub_window_length(1.0, 1.0, 1, slack=1.0) == 1.0
    # t bits: δ = L_max / (2^t − 1) (against L_max / 2^(t−1) for slot parity + bisection)
    for t in range(2, 8):
        assert tm.cell_width(1.0, t, slack=1.0) == pytest.approx(1.0 / (2**t - 1))
    with pytest.raises(ValueError):
        tm.decode_cell(0, a=0.0, t_c=4.5, t0=0.0, width=1.0, timing_bits=2)  # 5 cells > 4


# ----------------------------------------------------------------------------- §4 windows
@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(G=st.integers(1, 4), seed=st.integers(0, 2**31), gamma=st.floats(1e-4, 1.0))
def test_decoder_window_holds_every_crossing_queues_included(
    G: int, seed: int, gamma: float
) -> None:
    """Random crossings (often while the channel is busy) and random delays in [0, γ]:
    the window [a, t_c] of window_start contains t_x, and t_c − a ≤ G γ (+ rounding)."""
    rng = np.random.default_rng(seed)
    t_zoom = float(rng.uniform(0, gamma))
    receptions = [t_zoom]
    t_prev = dict.fromkeys(range(G), t_zoom)
    next_x: dict[int, float | None] = {
        g: t_zoom + float(rng.exponential(0.5 * gamma)) for g in range(G)
    }
    queue: list[tuple[float, int]] = []
    inflight: tuple[int, float, float] | None = None
    crossed: dict[int, float] = {}
    n_queued = 0
    for _ in range(400):
        live = [(tx, g) for g, tx in next_x.items() if tx is not None]
        tx, gx = min(live) if live else (math.inf, -1)
        trec = inflight[2] if inflight else math.inf
        if tx <= trec:
            next_x[gx] = None
            crossed[gx] = tx
            if inflight is None:
                inflight = (gx, tx, tx + float(rng.uniform(0, gamma)))
            else:
                queue.append((tx, gx))
                n_queued += 1
        else:
            assert inflight is not None
            g, _ts, tc = inflight
            a = tm.window_start(tc, receptions, t_prev[g], gamma, G)
            assert a <= crossed[g] <= tc
            assert tc - a <= G * gamma * (1 + 1e-6) + 1e-12
            receptions.append(tc)
            t_prev[g] = tc
            inflight = None
            if queue:
                _tx2, g2 = queue.pop(0)
                inflight = (g2, tc, tc + float(rng.uniform(0, gamma)))
            # re-armed: the next crossing, sometimes at once (residual near the threshold)
            wait = 0.0 if rng.uniform() < 0.2 else float(rng.exponential(0.5 * gamma))
            next_x[g] = tc + wait
    if G > 1:
        assert n_queued > 0  # the test exercises queues


def test_window_of_a_fresh_and_of_a_queued_packet() -> None:
    g = 0.1
    # fresh: previous reception more than γ earlier
    assert tm.window_start(5.0, [1.0, 4.0], 4.0, g, 2) == pytest.approx(4.9, abs=1e-9)
    # possibly queued behind the packet received at 4.95: a = 4.95 − γ
    assert tm.window_start(5.0, [1.0, 4.95], 1.0, g, 2) == pytest.approx(4.85, abs=1e-9)
    # the block's own previous reception bounds the window from below
    assert tm.window_start(5.0, [1.0, 4.95], 4.95, g, 2) == 4.95
    # G = 1: no queue
    assert tm.window_start(5.0, [1.0, 4.95], 1.0, g, 1) == pytest.approx(4.9, abs=1e-9)
    # the zoom packet's reception ends the chain
    assert tm.window_start(1.05, [1.0], 1.0, g, 2) == 1.0


# ----------------------------------------------------------------------------- §3-4 residual
@st.composite
def scalar_modes(draw: st.DrawFn) -> tuple[float, float, float, float, float, float]:
    lam = draw(st.floats(-1.0, 5.0))
    beta = draw(st.floats(0.05, 3.0))
    assume(lam + beta / 2 > 1e-3)
    V0 = draw(st.sampled_from([0.0, 0.3, 2.0]))
    Vd0 = V0 + draw(st.floats(0.1, 200.0))
    t0 = draw(st.floats(0.0, 5.0))
    j = draw(st.floats(1e-4, 10.0))
    return lam, beta, V0, Vd0, t0, j


@FAST
@given(
    mode=scalar_modes(),
    gamma=st.floats(1e-5, 0.5),
    G=st.integers(1, 3),
    bits=st.sampled_from([0, 2, 3, 4, 6, 9]),
    after=st.floats(0.0, 60.0),
    frac_delay=st.floats(0.0, 1.0),
    frac_window=st.floats(0.0, 1.0),
    sign=st.sampled_from([1.0, -1.0]),
    nu_g=st.sampled_from([0.0, 1e-3, 0.1]),
    wsign=st.sampled_from([1.0, -1.0, 0.3]),
)
def test_residual_bound_holds_for_every_delay_and_every_crossing_time(
    mode: tuple[float, float, float, float, float, float],
    gamma: float,
    G: int,
    bits: int,
    after: float,
    frac_delay: float,
    frac_window: float,
    sign: float,
    nu_g: float,
    wsign: float,
) -> None:
    """|z(t_c⁺)| ≤ ρ J(t_c) for every crossing time t_x, delay Δ ∈ [0, γ], window of
    length L ∈ [Δ, Gγ] and disturbance |w| ≤ ν_g (e^{λΔ} − 1)/λ: the decoder's midpoint
    jump never leaves more than residual_ratio promises (§3, §4)."""
    lam, beta, V0, Vd0, t0, j = mode
    assume(nu_g == 0.0 or V0 > 0.0)
    theta = lam + beta / 2
    L_max = G * gamma
    t_x = t0 + after
    delta = frac_delay * gamma
    t_c = t_x + delta
    L = delta + frac_window * (L_max - delta)  # the window [t_c − L, t_c] holds t_x
    a = t_c - L

    def Jt(t: float) -> float:
        return j * math.sqrt(tm.vd(t, Vd0=Vd0, V0=V0, beta=beta, t0=t0))

    w = wsign * nu_g * tm.expm1_over(lam, delta)
    z = sign * Jt(t_x) * math.exp(lam * delta) + w  # the error just before the jump
    if bits:
        width = tm.cell_width(L_max, bits)
        code = tm.encode_cell(t_x, t0=t0, width=width, timing_bits=bits)
        lo, hi = tm.decode_cell(code, a=a, t_c=t_c, t0=t0, width=width, timing_bits=bits)
        lo, hi = min(lo, t_x), max(hi, t_x)  # rounding at a cell edge
    else:
        lo, hi = a, t_c
    mmin, mmax = tm.magnitude_range(
        lam, t_c=t_c, d_lo=t_c - hi, d_hi=t_c - lo, j=j, Vd0=Vd0, V0=V0, beta=beta, t0=t0
    )
    resid = abs(z - sign * 0.5 * (mmin + mmax))
    nu_rel = 0.0 if nu_g == 0.0 else nu_g / (j * math.sqrt(V0))
    rho = tm.residual_ratio(
        lam=lam,
        theta=theta,
        V0=V0,
        L=L * (1 + 1e-12),
        ell=tm.sub_window_length(L, L_max, bits) * (1 + 1e-12),
        nu_rel=nu_rel,
    )
    assert resid <= rho * Jt(t_c) * (1 + 1e-9) + 1e-13 * abs(z)


@FAST
@given(
    sig=st.floats(0.0, 3.0),
    omega=st.floats(-20.0, 20.0),
    beta=st.floats(0.05, 2.0),
    gamma=st.floats(1e-5, 0.05),
    q=st.integers(2, 10),
    bits=st.sampled_from([0, 3, 5]),
    phi=st.floats(0.0, 2 * math.pi),
    frac_delay=st.floats(0.0, 1.0),
    after=st.floats(0.0, 30.0),
)
def test_complex_pair_residual_bound(
    sig: float,
    omega: float,
    beta: float,
    gamma: float,
    q: int,
    bits: int,
    phi: float,
    frac_delay: float,
    after: float,
) -> None:
    """Complex pair: magnitude on ‖z_g‖, q phase bits, the decoder rotates by its delay
    estimate; the residual stays within residual_ratio(…, omega, phase_bits)."""
    from scipy.linalg import expm

    Vd0, V0, t0, j = 50.0, 0.0, 0.0, 0.01
    theta = sig + beta / 2
    Jg = np.array([[sig, omega], [-omega, sig]])
    t_x = t0 + after
    delta = frac_delay * gamma
    t_c = t_x + delta
    a = t_c - gamma

    def Jt(t: float) -> float:
        return j * math.sqrt(tm.vd(t, Vd0=Vd0, V0=V0, beta=beta, t0=t0))

    zx = Jt(t_x) * np.array([math.cos(phi), math.sin(phi)])
    z = expm(Jg * delta) @ zx
    code = tm.phase_encode(zx, q)
    if bits:
        width = tm.cell_width(gamma, bits)
        c = tm.encode_cell(t_x, t0=t0, width=width, timing_bits=bits)
        lo, hi = tm.decode_cell(c, a=a, t_c=t_c, t0=t0, width=width, timing_bits=bits)
        lo, hi = min(lo, t_x), max(hi, t_x)
    else:
        lo, hi = a, t_c
    d_lo, d_hi = t_c - hi, t_c - lo
    mmin, mmax = tm.magnitude_range(
        sig, t_c=t_c, d_lo=d_lo, d_hi=d_hi, j=j, Vd0=Vd0, V0=V0, beta=beta, t0=t0
    )
    dhat = 0.5 * (d_lo + d_hi)
    zhat = 0.5 * (mmin + mmax) * (expm(Jg * dhat) / math.exp(sig * dhat)) @ tm.phase_decode(code, q)
    rho = tm.residual_ratio(
        lam=sig,
        theta=theta,
        V0=V0,
        L=gamma * (1 + 1e-12),
        ell=tm.sub_window_length(gamma, gamma, bits) * (1 + 1e-12),
        omega=omega,
        phase_bits=q,
    )
    assert np.linalg.norm(z - zhat) <= rho * Jt(t_c) * (1 + 1e-9)


def test_sign_only_residual_closed_form() -> None:
    """V0 = 0, no timing bits, fresh window γ: ρ = (e^{θγ} − 1)/2 (§3)."""
    for theta, gamma in [(3.15, 1e-3), (1.8, 0.3), (0.2, 2.0)]:
        rho = tm.residual_ratio(lam=theta - 0.1, theta=theta, V0=0.0, L=gamma, ell=gamma)
        assert rho == pytest.approx(math.expm1(theta * gamma) / 2, rel=1e-12)


# ----------------------------------------------------------------------------- §5 rates, codes
def test_min_inter_event_time() -> None:
    assert tm.min_inter_event_time(1e-3, 2.0, 2.15) == pytest.approx(math.log(1e3) / 2.15)
    lam, theta, rho, eta = 1.0, 1.8, 0.01, 0.05
    tau = tm.min_inter_event_time(rho, lam, theta, eta)
    beta = 2 * (theta - lam)
    lhs = rho * math.exp(lam * tau) + eta * math.expm1(lam * tau) / lam
    assert lhs == pytest.approx(math.exp(-beta * tau / 2), rel=1e-9)
    assert tau < math.log(1 / rho) / theta  # the disturbance shortens it
    assert tm.min_inter_event_time(1.0, lam, theta) == 0.0


def test_expected_cycle_against_monte_carlo() -> None:
    rng = np.random.default_rng(1)
    theta, gamma = 1.8, 0.2
    d = rng.uniform(0, gamma, 200_000)
    r = np.abs(np.exp(theta * d) - 0.5 * (1 + math.exp(theta * gamma)))
    mc = float(np.mean(d + np.log(1 / r) / theta))
    assert tm.expected_cycle(theta, gamma, 0, math.inf, points=4000) == pytest.approx(mc, rel=3e-3)


@given(w=st.lists(st.floats(0.01, 100.0), min_size=1, max_size=7))
@settings(max_examples=100, deadline=None)
def test_huffman_lengths_are_optimal_prefix_codes(w: list[float]) -> None:
    lengths = tm.huffman_lengths(w)
    if len(w) == 1:
        assert lengths == (0,)
        return
    assert sum(2.0**-x for x in lengths) == pytest.approx(1.0)
    cost = sum(wi * li for wi, li in zip(w, lengths, strict=True))
    # no prefix code (Kraft) with lengths up to len(w) does better
    for cand in itertools.product(range(1, len(w)), repeat=len(w)):
        if sum(2.0**-x for x in cand) <= 1.0 + 1e-12:
            assert cost <= sum(wi * li for wi, li in zip(w, cand, strict=True)) + 1e-9
    words = tm.canonical_codewords(lengths)
    assert [len(c) for c in words] == list(lengths)
    for u, v in itertools.permutations(words, 2):
        assert not v.startswith(u)


# ----------------------------------------------------------------------------- §6 envelope, zoom
@FAST
@given(seed=st.integers(0, 2**31), which=st.sampled_from(["paper", "complex", "three"]))
def test_box_norm_bounds_every_error_in_the_box(seed: int, which: str) -> None:
    A = {
        "paper": [[1.0, -2.0], [1.0, 4.0]],
        "complex": [[0.0, 1.0, 0.0], [-2.0, 0.3, 0.0], [0.0, 0.0, 1.0]],
        "three": [[1.0, 0.5, 0.0], [0.0, 2.0, 0.3], [0.1, 0.0, -1.0]],
    }[which]
    f = modal_form(np.array(A))
    rng = np.random.default_rng(seed)
    M = rng.uniform(0.0, 2.0, f.G)
    phi = tm.box_norm(f.T, f.blocks, [float(v) for v in M])
    for _ in range(50):
        z = np.zeros(f.T.shape[0])
        for (lo, hi), m in zip(f.blocks, M, strict=True):
            v = rng.normal(size=hi - lo)
            z[lo:hi] = m * rng.uniform() ** 0.2 * v / np.linalg.norm(v)
        assert np.linalg.norm(f.T @ z) <= phi * (1 + 1e-12)
    if all(k == "real" for k in f.kinds):  # exact: attained at a vertex
        verts = [
            np.linalg.norm(f.T @ (np.array(s) * M))
            for s in itertools.product((1.0, -1.0), repeat=f.G)
        ]
        assert phi == pytest.approx(max(verts))


@FAST
@given(seed=st.integers(0, 2**31), G=st.integers(4, 9), spread=st.integers(0, 12))
def test_box_norm_of_many_scalar_blocks_is_its_largest_vertex_bit_for_bit(
    seed: int, G: int, spread: int
) -> None:
    """Beyond 8 sign vectors box_norm takes v·v only of those an einsum leaves in
    contention: the same float as v·v of every vertex Σ s_g M_g T_g (summed in block
    order, s_0 = +1), whatever the bounds' spread (near-ties included)."""
    rng = np.random.default_rng(seed)
    T = rng.normal(size=(G, G))
    if seed % 3 == 0:  # two columns nearly equal: vertices whose norms nearly tie
        T[:, 1] = T[:, 0] * (1.0 + 1e-15)
    blocks = [(g, g + 1) for g in range(G)]
    M = [float(v) for v in rng.uniform(0.5, 1.0, G) * 10.0 ** rng.integers(-spread, spread + 1, G)]
    V = (np.zeros(G) + M[0] * T[:, 0])[None, :]
    for g in range(1, G):
        u = M[g] * T[:, g]
        V = np.concatenate((V + u, V - u))
    expected = math.sqrt(max(float(v.dot(v)) for v in V))
    assert tm.box_norm(T, blocks, M) == expected


@FAST
@given(
    d0=st.floats(0.1, 100.0),
    p=st.integers(0, 30),
    mu=st.floats(-2.0, 4.0),
    gamma=st.floats(0.0, 0.1),
    u=st.floats(-1.0, 1.0),
    frac=st.floats(0.0, 1.0),
)
def test_zoom_post_bound_holds_for_the_cell_quantizer(
    d0: float, p: int, mu: float, gamma: float, u: float, frac: float
) -> None:
    """Scalar block: the cell centre of z(t0) ∈ [−d0, d0] with 2^p cells, propagated by
    e^{μΔ} (Δ ≤ γ known to the decoder), leaves at most zoom_post_bound."""
    z0 = u * d0
    if p == 0:
        centre = 0.0
        err = abs(z0)
    else:
        w = 2 * d0 / 2**p
        i = min(int((z0 + d0) // w), 2**p - 1)
        centre = -d0 + (i + 0.5) * w
        err = abs(z0 - centre)
    delta = frac * gamma
    post = math.exp(mu * delta) * err
    assert post <= tm.zoom_post_bound(d0, 1, p, mu, 0.0, gamma)


# ----------------------------------------------------------------------------- §7-8 the design
def test_paper_plant_design_numbers() -> None:
    """Section VI plant, γ = 1 ms (docs/theory/timing-scheme.md §10)."""
    d = paper_design()
    td = tm.timing_design(d, 1e-3)
    assert td.ok
    assert [m.kind for m in td.modes] == ["real", "real"]
    assert [m.lam for m in td.active] == pytest.approx([2.0, 3.0])
    assert [m.payload_bits for m in td.active] == [2, 2]  # 1 index bit + the sign
    assert [m.timing_bits for m in td.active] == [0, 0]  # timing bits do not pay at 1 ms
    assert [m.zoom_bits for m in td.modes] == [13, 12]
    assert td.zoom_bits == 25
    # ρ = (e^{θγ} − 1)/2 for fresh windows, about twice that for the 2γ window
    for m in td.active:
        assert m.rho == pytest.approx(math.expm1(m.theta * 1e-3 * tm.SLACK) / 2, rel=1e-9)
        assert m.rho_max == pytest.approx(math.expm1(m.theta * 2e-3 * tm.SLACK) / 2, rel=1e-9)
    assert td.envelope <= td.budget
    assert tm.eps_bar(d) == pytest.approx(0.999 * 5.0)  # (w − c1)/W = 1 + (a − 1)β/W = 5
    assert td.budget == pytest.approx(math.sqrt(2) * d.c * tm.eps_bar(d))
    r = tm.predicted_rate_bps(td)
    assert r / d.necessary_rate_bps == pytest.approx(0.2100, abs=5e-4)
    assert tm.predicted_rate_bps(td, worst_window=True) / d.necessary_rate_bps < 0.25
    assert tm.expected_rate_bps(td) / d.necessary_rate_bps == pytest.approx(0.1824, abs=2e-3)
    # the zoom packet's flight limits γ: Γ1(b(t0), ε(t0)) with the paper's ε(t0) = 3938
    assert td.eps0 == pytest.approx(d.eps0)
    assert td.gamma1_0 == pytest.approx(1.5288e-3, rel=1e-3)


def test_paper_plant_admissible_and_critical_delay() -> None:
    d = paper_design()
    adm = tm.admissible_gamma(d, rtol=1e-3)
    assert adm["admissible"] == pytest.approx(1.5288e-3, rel=1e-3)
    assert adm["steady"] > 1.0  # with up to 12 timing bits, the loop itself allows γ > 1 s
    crit = tm.critical_delay(d, rtol=1e-4)
    assert crit == pytest.approx(0.1457, rel=2e-3)
    bad = tm.timing_design(d, 2e-3)
    failed = [c.name for c in bad.checks if c.binding and not c.ok]
    assert failed == ["timing_zoom_flight"]


def test_scalar_sign_only_critical_delay_is_ln2_over_theta() -> None:
    """Scalar, V0 = 0, sign only: rate/Prop III.2 = ln 2 / ln(2/(e^{θγ} − 1)) = 1 at θγ = ln 2."""
    d = scalar_design()
    theta = 1.0 + d.beta / 2
    crit = tm.critical_delay(d, timing_max=0, rtol=1e-7)
    assert theta * crit == pytest.approx(math.log(2.0), rel=1e-5)
    for x in (0.01, 0.3, 0.6):
        td = tm.timing_design(d, x / theta, timing_max=0)
        ratio = tm.predicted_rate_bps(td) / td.necessary_rate_bps
        assert ratio == pytest.approx(LN2_RATIO(x * tm.SLACK), rel=1e-9)


def LN2_RATIO(x: float) -> float:
    return math.log(2.0) / math.log(2.0 / math.expm1(x))


def test_value_of_timing_rises_through_one() -> None:
    d = scalar_design()
    rows = tm.value_of_timing(d, [1e-3, 0.05, 0.2, 0.5])
    ratios = [r["ratio"] for r in rows]
    assert ratios == sorted(ratios)
    assert ratios[0] < 0.1 and ratios[-1] > 1.0
    assert all(r["ok"] == 1.0 for r in rows)


def test_checks_fail_where_they_should() -> None:
    # a Jordan block: the crossing of ‖z_g‖ does not give the direction
    jd = be.build_design(
        be.Plant(np.array([[2.0, 1.0], [0.0, 2.0]]), np.array([[0.0], [1.0]])),
        [[-20.0, -8.0]],
        np.eye(2),
        x0=[1.0, 1.0],
        beta_fraction=0.5,
    )
    td = tm.timing_design(jd, 1e-3)
    assert not tm.check_block_kinds(td).ok
    assert not td.ok
    # the disturbance: with nu > 0 the thresholds cannot shrink below the nu terms
    dd = paper_design(nu=0.01)
    td = tm.timing_design(dd, 1e-3)
    names = {c.name: c for c in td.checks}
    assert names["timing_lemma_derivative"].ok
    assert td.ok  # feasible, but the disturbance alone fires a packet every J_min / ν_g:
    assert not names["timing_rate_vs_prop_III2"].ok  # informational: timing does not pay
    assert not names["timing_rate_vs_prop_III2"].binding
    # a stable block faster than β/2 is passive: zoom bits only, no packets
    sd = be.build_design(
        be.Plant(np.array([[1.0, 0.0], [0.0, -3.0]]), np.array([[1.0], [1.0]])),
        [[-3.0, 0.0]],
        np.eye(2),
        x0=[1.0, 1.0],
        beta_fraction=0.5,
    )
    td = tm.timing_design(sd, 1e-3)
    kinds = [(m.lam, m.active) for m in td.modes]
    assert (-3.0, False) in [(round(lam, 9), a) for lam, a in kinds]
    assert all(c.ok for c in tm.check_passive(td))


def test_disturbed_scalar_design_accounts_for_nu() -> None:
    """With ν > 0 (V0 from (15b)) the residual has the ν term and the design stays
    feasible for small γ; the rate bound then uses min_inter_event_time with η > 0."""
    d = scalar_design(nu=0.01)
    assert d.V0 > 0
    td = tm.timing_design(d, 1e-3)
    assert td.ok, [c for c in td.checks if not c.ok]
    (m,) = td.active
    eta = m.nu_g / (m.j * math.sqrt(d.V0))
    assert eta > 0
    assert m.rho > tm.residual_ratio(lam=m.lam, theta=m.theta, V0=d.V0, L=1e-3, ell=1e-3)
    assert m.tau_min == pytest.approx(tm.min_inter_event_time(m.rho, m.lam, m.theta, eta))


def test_expm1_over_is_the_bounds_one_and_never_overflows() -> None:
    """The timing scheme's disturbance gain is :func:`bitrate_etc.bounds.expm1_over` (one
    coding): +inf beyond binary64 (rate·s > 709), not an OverflowError; its limit s at 0."""
    import math

    from bitrate_etc import bounds as bd

    assert tm.expm1_over(800.0, 1.0) == math.inf
    assert tm.expm1_over(0.0, 2.0) == 2.0
    for rate, s in ((1.5, 0.3), (-2.0, 4.0), (1e-9, 1.0)):
        assert tm.expm1_over(rate, s) == bd.expm1_over(rate, s) == math.expm1(rate * s) / rate
