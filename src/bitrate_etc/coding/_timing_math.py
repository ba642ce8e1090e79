"""Design math of the timing-based coding scheme: pure functions, no state.

The derivation, with every constant, is ``docs/theory/timing-scheme.md``; the section
numbers (§n) below refer to it. Nothing here touches the simulator: the functions take
numbers (or a read-only :class:`~bitrate_etc.design.Design` and the modal form of its A)
and return numbers, so that the integration can call them from any coding interface.

Summary of the scheme (§2). In modal coordinates y = T⁻¹x the encoding error of block g,
z_g = (T⁻¹(x − x̂))_g, obeys ż_g = J_g z_g + (T⁻¹v)_g between receptions. A block with
θ_g = μ_g + β/2 > 0 is *active*: the sensor sends a packet at the first time t_x after
the block's previous reception at which ‖z_g(t_x)‖ = J_g(t_x) := j_g √V_d(t_x); one packet
is in flight at a time (a crossing while the channel is busy waits for the acknowledgement).
The packet carries the block's prefix codeword, the sign (real block) or q phase bits
(complex pair), and t ≥ 0 timing bits: the index, modulo N = 2^t, of the cell of width δ
that contains t_x. The decoder, at the reception time t_c, knows a window [a, t_c] ∋ t_x
(:func:`window_start`), narrows it with the cell index (:func:`decode_cell`) and jumps its
estimate by the midpoint of the magnitudes compatible with it (:func:`magnitude_range`).
Blocks with θ_g ≤ 0 are *passive* (no packets after t0). At t0 one zoom packet quantizes
every block's initial box so that each active block starts below its threshold (§6).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import bounds as bd
from .._linalg import gamma_k
from ..checks import Check
from ..modal import ModalForm, modal_form
from .modal import leak_factors

__all__ = [
    "LN2",
    "TimingCheck",
    "TimingDesign",
    "TimingMode",
    "admissible_gamma",
    "block_column_norms",
    "box_norm",
    "canonical_codewords",
    "cell_width",
    "check_block_kinds",
    "check_envelope",
    "check_initial_condition",
    "check_lemma_derivative",
    "check_precision",
    "check_residuals",
    "check_timing_code",
    "check_zoom_capture",
    "check_zoom_flight",
    "clocked_delay_bound",
    "critical_delay",
    "decode_cell",
    "design_checks",
    "encode_cell",
    "eps_bar",
    "expected_cycle",
    "expected_rate_bps",
    "expm1_over",
    "huffman_lengths",
    "magnitude_range",
    "magnitude_spread_bound",
    "min_inter_event_time",
    "mode_bits",
    "nu_rel",
    "phase_decode",
    "phase_encode",
    "predicted_rate_bps",
    "residual_ratio",
    "sub_window_length",
    "timing_design",
    "value_of_timing",
    "vd",
    "window_start",
    "zoom_allocation",
    "zoom_post_bound",
]

FloatArray = NDArray[np.float64]

LN2 = math.log(2.0)
#: rounding margin (§4): the decoder's windows are widened by WINDOW_TOL γ + 4 ulp(t_c)
#: (a fresh packet's t_c − γ may exceed its t_x by an ulp, a queued packet's gap may exceed
#: γ by one), and the design evaluates every window length and cell width with this
#: relative slack, which covers the widening while 4 ulp(t_c) ≤ 1e-7 γ
SLACK = 1.0 + 1e-6
WINDOW_TOL = 1e-9
#: the envelope (§6) is filled to (1 − ENVELOPE_MARGIN) of its budget √n c
ENVELOPE_MARGIN = 1e-6
#: ε̄ is (1 − EPS_MARGIN) (w − c1)/W (§1): the invariance of b ≤ 1 needs only ε ≤ (w − c1)/W
EPS_MARGIN = 1e-3
#: at most this many bits per coordinate in the zoom packet (binary64 resolution)
ZOOM_BITS_MAX = 52


# ============================================================================ §1 V_d
def vd(t: float, *, Vd0: float, V0: float, beta: float, t0: float = 0.0) -> float:
    """V_d(t) = (V_d(t0) − V0) e^{−β(t − t0)} + V0, eq. (7) of the paper.

    Parameters
    ----------
    t : float
        Time (s).
    Vd0, V0, beta, t0 : float
        V_d(t0), the steady-state value V0 ≥ 0, the rate β > 0 and t0.

    Returns
    -------
    float
        V_d(t).
    """
    return (Vd0 - V0) * math.exp(-beta * (t - t0)) + V0


def _brentq(f: Callable[[float], float], a: float, b: float, **options: Any) -> float:
    """:func:`scipy.optimize.brentq`, imported at its first call (``import scipy.optimize``
    takes about 0.25 s, which ``import bitrate_etc`` does not pay)."""
    from scipy.optimize import brentq

    return float(brentq(f, a, b, **options))


def expm1_over(rate: float, s: float) -> float:
    """(e^{rate·s} − 1) / rate, with its limit s at rate = 0.

    Parameters
    ----------
    rate : float
        Exponent (1/s), any sign.
    s : float
        Duration (s), ≥ 0.

    Returns
    -------
    float
        ∫₀^s e^{rate·u} du, the gain of a bounded disturbance over s seconds (§3); +inf
        where it is beyond binary64 (:func:`bitrate_etc.bounds.expm1_over`).
    """
    return bd.expm1_over(rate, s)  # one coding: +inf beyond binary64, never an OverflowError


def eps_bar(design: Any) -> float:
    """ε̄ = (1 − EPS_MARGIN) (w − c1)/W: the largest ε the invariance of b ≤ 1 allows (§1).

    Parameters
    ----------
    design : Design
        Read: w, W, c1 (Lemma IV.1).

    Returns
    -------
    float
        ḃ ≤ −w b + (W ε + c1) √b, so while ε ≤ (w − c1)/W, ḃ < 0 wherever b > 1 and b cannot
        cross 1. (w − c1)/W = 1 + ((a − 1)β − c1)/W ≥ 1 under (15a)-(15b); the paper's
        ε ≤ 1 is the special case a → 1. Not positive when w ≤ c1 (then nothing works).
    """
    return (1.0 - EPS_MARGIN) * (design.w - design.c1) / design.W


def clocked_delay_bound(gamma: float, tick: float | None) -> float:
    """The delay bound both ends live with when they read reception times on a clock of
    resolution ``tick`` (§0 item 1): γ + tick.

    Parameters
    ----------
    gamma : float
        The channel's delay bound γ: Δ_k = t_c − t_s ∈ [0, γ].
    tick : float or None
        The reception clock's tick h (``None``: exact reception times).

    Returns
    -------
    float
        γ + h (γ without a tick). A packet that arrives at t_c is taken in at the clock's
        next reading t̂_c ∈ [t_c, t_c + h) (:func:`bitrate_etc.channel.clock_reading`), so
        t̂_c − t_s ∈ [0, γ + h): every bound of the scheme (windows, cells, residuals, the
        zoom packet's flight) holds with γ + h in place of γ, and the design is made for it.
    """
    return float(gamma) if tick is None else float(gamma) + float(tick)


# ============================================================================ §3 magnitudes
def magnitude_range(
    lam: float,
    *,
    t_c: float,
    d_lo: float,
    d_hi: float,
    j: float,
    Vd0: float,
    V0: float,
    beta: float,
    t0: float = 0.0,
) -> tuple[float, float]:
    """Range of m(Δ) = J(t_c − Δ) e^{λΔ} over Δ ∈ [d_lo, d_hi] (§3).

    m(Δ) is the magnitude, at the reception time t_c, of an undisturbed error that crossed
    its threshold J(t) = j √V_d(t) at t_x = t_c − Δ. The decoder's estimate is the midpoint
    of this range.

    Parameters
    ----------
    lam : float
        Growth rate of the block (its eigenvalue, or the real part of a complex pair).
    t_c : float
        Reception time.
    d_lo, d_hi : float
        The delays compatible with what the decoder knows, 0 ≤ d_lo ≤ d_hi.
    j : float
        Threshold scale j_g (J_g(t) = j_g √V_d(t)).
    Vd0, V0, beta, t0 : float
        The V_d of (7).

    Returns
    -------
    (float, float)
        (min, max) of m over [d_lo, d_hi].

    Notes
    -----
    With V_d(t_c − Δ) = a e^{βΔ} + V0 (a = (V_d0 − V0) e^{−β(t_c − t0)}), d ln m²/dΔ has the
    sign of (λ + β/2) a e^{βΔ} + λ V0, increasing in Δ when θ = λ + β/2 > 0: m decreases then
    increases, so its maximum is at an end point and its minimum at an end point or at the
    stationary point e^{βΔ*} = −2λV0 / (a(β + 2λ)) (only when λ < 0 < V0). For λ ≥ 0, m is
    increasing and the range is [m(d_lo), m(d_hi)].
    """

    def m(d: float) -> float:
        return j * math.sqrt(vd(t_c - d, Vd0=Vd0, V0=V0, beta=beta, t0=t0)) * math.exp(lam * d)

    lo_v, hi_v = m(d_lo), m(d_hi)
    vmin, vmax = min(lo_v, hi_v), max(lo_v, hi_v)
    a = (Vd0 - V0) * math.exp(-beta * (t_c - t0))
    if lam < 0.0 < V0 and a > 0.0 and beta + 2.0 * lam > 0.0:
        e = -2.0 * lam * V0 / (a * (beta + 2.0 * lam))
        if e > 0.0:
            ds = math.log(e) / beta
            if d_lo < ds < d_hi:
                vmin = min(vmin, m(ds))
    return vmin, vmax


def magnitude_spread_bound(lam: float, theta: float, V0: float, d_hi: float, ell: float) -> float:
    """Upper bound of (max m − min m) / J(t_c) over a sub-window [d_hi − ℓ, d_hi] (§3).

    Parameters
    ----------
    lam, theta : float
        λ and θ = λ + β/2 > 0 of the block.
    V0 : float
        Steady-state value of V_d (the bound is exact in shape when V0 = 0 or λ ≥ 0).
    d_hi : float
        Largest delay compatible with the decoder's knowledge.
    ell : float
        Length of the sub-window of compatible delays, 0 ≤ ℓ ≤ d_hi.

    Returns
    -------
    float
        e^{θ d_hi} (1 − e^{−θℓ}) when m is monotone (λ ≥ 0 or V0 = 0), else the Lipschitz
        bound ℓ max(θ, −λ) e^{θ d_hi}.

    Notes
    -----
    m(Δ)/J(t_c) = e^{λΔ} r(Δ), r(Δ) = √(V_d(t_c − Δ)/V_d(t_c)) ≤ e^{βΔ/2}, and
    0 ≤ r' ≤ (β/2) r, so its derivative lies in [λ e^{λΔ} r, θ e^{λΔ} r] ⊂ [λ e^{θΔ}, θ e^{θΔ}].
    """
    if lam >= 0.0 or V0 == 0.0:
        return math.exp(theta * d_hi) * -math.expm1(-theta * ell)
    return ell * max(theta, -lam) * math.exp(theta * d_hi)


# ============================================================================ §4 timing code
def cell_width(L_max: float, timing_bits: int, slack: float = SLACK) -> float:
    """Width δ of the timing cells for t ≥ 1 timing bits (§4).

    Parameters
    ----------
    L_max : float
        Longest decoder window (Gγ for G active blocks).
    timing_bits : int
        t ≥ 1; the packet carries the cell index modulo N = 2^t.
    slack : float
        Factor ≥ 1 against rounding.

    Returns
    -------
    float
        δ = slack · L_max / (N − 1): a closed window of length ≤ L_max meets at most N cells
        [t0 + iδ, t0 + (i+1)δ), so the index modulo N identifies the cell. ``inf`` for
        t = 1 (one cell bit can only say which of two slots of width L_max holds t_x).
    """
    if timing_bits < 1:
        raise ValueError("cell_width needs timing_bits >= 1")
    N = 1 << timing_bits
    return slack * L_max / (N - 1) if N > 2 else slack * L_max


def sub_window_length(L: float, L_max: float, timing_bits: int, slack: float = SLACK) -> float:
    """Worst-case length ℓ of the delays left compatible after the timing bits (§4).

    Parameters
    ----------
    L : float
        Length of the decoder's window (γ for a fresh packet, up to L_max).
    L_max : float
        Longest window, which sizes the cells.
    timing_bits : int
        t ≥ 0.
    slack : float
        As in :func:`cell_width`.

    Returns
    -------
    float
        min(L, δ) (δ of :func:`cell_width`); L when t = 0.
    """
    if timing_bits == 0:
        return L
    return min(L, cell_width(L_max, timing_bits, slack))


def encode_cell(t_x: float, *, t0: float, width: float, timing_bits: int) -> int:
    """The timing code: ⌊(t_x − t0)/δ⌋ mod 2^t (§4).

    Parameters
    ----------
    t_x : float
        Crossing time.
    t0 : float
        Start of the zoom-in stage (the grid's origin, common knowledge).
    width : float
        δ of :func:`cell_width`.
    timing_bits : int
        t ≥ 1.

    Returns
    -------
    int
        Code in [0, 2^t).
    """
    return math.floor((t_x - t0) / width) % (1 << timing_bits)


def decode_cell(
    code: int, *, a: float, t_c: float, t0: float, width: float, timing_bits: int
) -> tuple[float, float]:
    """The sub-window of crossing times compatible with the code and the window [a, t_c].

    Parameters
    ----------
    code : int
        Received code (:func:`encode_cell`).
    a, t_c : float
        The decoder's window (:func:`window_start`).
    t0, width, timing_bits
        As in :func:`encode_cell`.

    Returns
    -------
    (float, float)
        [lo, hi] = [t0 + iδ, t0 + (i+1)δ] ∩ [a, t_c], i the unique index in
        [⌊(a − t0)/δ⌋, ⌊(t_c − t0)/δ⌋] with i ≡ code (mod 2^t).

    Raises
    ------
    ValueError
        If no index of the window has that residue, or more than one (the window is
        longer than the cells allow).
    """
    N = 1 << timing_bits
    i_lo = math.floor((a - t0) / width)
    i_hi = math.floor((t_c - t0) / width)
    if i_hi - i_lo + 1 > N:
        raise ValueError(f"window [{a!r}, {t_c!r}] meets {i_hi - i_lo + 1} > {N} cells")
    i = i_lo + ((code - i_lo) % N)
    if i > i_hi:
        raise ValueError(f"no cell of [{a!r}, {t_c!r}] has code {code}")
    return max(a, t0 + i * width), min(t_c, t0 + (i + 1) * width)


def window_start(
    t_c: float,
    receptions: Sequence[float],
    t_mode_prev: float,
    gamma: float,
    G: int,
) -> float:
    """Start a of the decoder's window [a, t_c] for the crossing time t_x (§4).

    Parameters
    ----------
    t_c : float
        Reception time of the packet.
    receptions : sequence of float
        The reception times of the earlier packets since (and including) the zoom packet's,
        oldest first (at least the zoom packet's).
    t_mode_prev : float
        Reception time of the block's previous packet (the zoom packet's for its first).
    gamma : float
        Delay bound γ.
    G : int
        Number of active blocks.

    Returns
    -------
    float
        a = max(t_mode_prev, t_c^{k−q̄} − γ), q̄ = min(q, G − 1), q the number of consecutive
        gaps ≤ γ between the latest receptions (t_c^k = t_c); a packet that waited behind
        q' packets was sent at the previous reception, so each of those gaps is ≤ γ, and it
        crossed after the packet in flight at its crossing was sent (≥ t_c^{k−q'} − γ).
        t_c − a ≤ Gγ.

    Notes
    -----
    The zoom packet ends the chain: no block is armed before its reception. Rounding:
    gaps are compared with γ + tol and a is lowered by tol, tol = WINDOW_TOL γ + 4 ulp(t_c)
    (a wider window is always valid; the design's SLACK covers it).
    """
    times = [*receptions, t_c]
    tol = WINDOW_TOL * gamma + 4.0 * math.ulp(max(abs(t_c), 1.0))
    q = 0
    k = len(times) - 1
    while q < G - 1 and k - q - 1 >= 1 and times[k - q] - times[k - q - 1] <= gamma + tol:
        q += 1
    return max(t_mode_prev, times[k - q] - gamma - tol)


def phase_encode(z: FloatArray, phase_bits: int) -> int:
    """Sector index ⌊φ 2^q / 2π⌋ of the direction φ of a 2-vector (§3, complex pairs)."""
    phi = math.atan2(float(z[1]), float(z[0])) % (2.0 * math.pi)
    return min(int(phi * (1 << phase_bits) / (2.0 * math.pi)), (1 << phase_bits) - 1)


def phase_decode(code: int, phase_bits: int) -> FloatArray:
    """Unit vector at the centre of sector ``code`` (angle error ≤ π/2^q)."""
    ang = (code + 0.5) * 2.0 * math.pi / (1 << phase_bits)
    return np.array([math.cos(ang), math.sin(ang)])


# ============================================================================ §3-4 residual
def residual_ratio(
    *,
    lam: float,
    theta: float,
    V0: float,
    L: float,
    ell: float,
    nu_rel: float = 0.0,
    omega: float = 0.0,
    phase_bits: int | None = None,
) -> float:
    """ρ: bound of ‖z_g(t_c⁺)‖ / J_g(t_c) after the decoder's jump (§3, §4).

    Parameters
    ----------
    lam, theta : float
        Growth rate of the block and θ = λ + β/2 > 0.
    V0 : float
        Steady-state value of V_d.
    L : float
        Length of the decoder's window (the delay Δ = t_c − t_x lies in [0, L]).
    ell : float
        Length of the sub-window left by the timing bits (:func:`sub_window_length`).
    nu_rel : float
        ν_g / (j_g √V0): the disturbance bound of the block over its smallest threshold
        (0 without disturbance).
    omega : float
        Rotation rate of a complex pair (0 for a real block).
    phase_bits : int or None
        q for a complex pair (``None`` for a real block, whose sign is exact).

    Returns
    -------
    float
        Real block: ½ S + ν_rel E, complex pair: ½ S + e^{θL} 2 sin(min(π, π/2^q + |ω|ℓ/2)/2)
        + ν_rel E, with S = :func:`magnitude_spread_bound` (λ, θ, V0, L, ℓ) and
        E = (e^{λL} − 1)/λ.

    Notes
    -----
    The worst sub-window is the one at the longest delays (S increases with d_hi).
    """
    spread = 0.5 * magnitude_spread_bound(lam, theta, V0, L, ell)
    rho = spread + nu_rel * expm1_over(lam, L)
    if phase_bits is not None:
        ang = min(math.pi, math.pi / (1 << phase_bits) + abs(omega) * ell / 2.0)
        rho += math.exp(theta * L) * 2.0 * math.sin(ang / 2.0)
    return rho


def min_inter_event_time(rho: float, lam: float, theta: float, eta: float = 0.0) -> float:
    """Lower bound on the time from a reception to the block's next crossing (§5).

    Parameters
    ----------
    rho : float
        Residual bound ρ < 1 of :func:`residual_ratio`.
    lam, theta : float
        λ and θ = λ + β/2 > 0.
    eta : float
        ν_g / (j_g √V0) (0 without disturbance).

    Returns
    -------
    float
        The smallest τ ≥ 0 with ρ e^{λτ} + η (e^{λτ} − 1)/λ ≥ e^{−βτ/2} (the error's bound
        reaches the threshold's lower bound J(t_c) e^{−βτ/2}); ln(1/ρ)/θ when η = 0.
    """
    if rho >= 1.0:
        return 0.0
    if rho <= 0.0:
        return math.inf
    if eta == 0.0:
        return math.log(1.0 / rho) / theta
    beta = 2.0 * (theta - lam)

    def f(tau: float) -> float:
        return rho * math.exp(lam * tau) + eta * expm1_over(lam, tau) - math.exp(-beta * tau / 2)

    hi = max(math.log(1.0 / rho) / theta, 1e-12)
    while f(hi) < 0.0:
        hi *= 2.0
        if hi > 1e9:
            return math.inf
    return float(_brentq(f, 0.0, hi, xtol=1e-15, rtol=1e-13))


# ============================================================================ §5 mode code
def huffman_lengths(weights: Sequence[float]) -> tuple[int, ...]:
    """Codeword lengths of a binary Huffman code for the block index (§5).

    Parameters
    ----------
    weights : sequence of float
        Event rates of the active blocks (any positive scale).

    Returns
    -------
    tuple of int
        Lengths ℓ_g (a prefix code exists by Kraft); () for no block, (0,) for one (the
        packet then carries no index).
    """
    G = len(weights)
    if G <= 1:
        return (0,) * G
    heap: list[tuple[float, int, list[int]]] = [(float(w), i, [i]) for i, w in enumerate(weights)]
    heapq.heapify(heap)
    lengths = [0] * G
    tie = G
    while len(heap) > 1:
        w1, _, s1 = heapq.heappop(heap)
        w2, _, s2 = heapq.heappop(heap)
        for i in s1 + s2:
            lengths[i] += 1
        heapq.heappush(heap, (w1 + w2, tie, s1 + s2))
        tie += 1
    return tuple(lengths)


def canonical_codewords(lengths: Sequence[int]) -> tuple[str, ...]:
    """The canonical prefix code with the given lengths (Kraft sum ≤ 1), as bit strings.

    Parameters
    ----------
    lengths : sequence of int
        Codeword lengths, e.g. from :func:`huffman_lengths`.

    Returns
    -------
    tuple of str
        Codewords in the input's order; shorter codewords get the smaller values, ties by
        position (the decoder rebuilds the same code from the lengths alone).
    """
    if sum(2.0**-ell for ell in lengths) > 1.0 + 1e-12:
        raise ValueError(f"lengths {tuple(lengths)} violate Kraft's inequality")
    order = sorted(range(len(lengths)), key=lambda i: (lengths[i], i))
    out = [""] * len(lengths)
    code = 0
    prev = 0
    for i in order:
        ell = lengths[i]
        code <<= ell - prev
        out[i] = format(code, f"0{ell}b") if ell else ""
        code += 1
        prev = ell
    return tuple(out)


# ============================================================================ §6 envelope
def block_column_norms(T: FloatArray, blocks: Sequence[tuple[int, int]]) -> tuple[float, ...]:
    """‖T_g‖₂ of the columns of every block g of size ≥ 2 (0 for a scalar block): the
    factors of those blocks in :func:`box_norm`, which a caller evaluating it for many M
    computes once."""
    return tuple(
        0.0 if hi - lo == 1 else float(np.linalg.norm(T[:, lo:hi], 2)) for lo, hi in blocks
    )


#: :func:`box_norm` takes v·v of every sign vector in Python up to this many, beyond it
#: only of those an einsum of them all leaves in contention
_ROWS_PRUNED = 8


def box_norm(
    T: FloatArray,
    blocks: Sequence[tuple[int, int]],
    M: Sequence[float],
    norms: Sequence[float] | None = None,
) -> float:
    """Φ(M) = max ‖T z‖₂ over ‖z_g‖₂ ≤ M_g for every block g (upper bound, §6).

    Parameters
    ----------
    T : array (n, n)
        The modal basis (x = T y).
    blocks : sequence of (start, stop)
        Column ranges of the blocks.
    M : sequence of float
        Bounds M_g ≥ 0.
    norms : sequence of float, optional
        :func:`block_column_norms` of T and ``blocks`` (computed when omitted).

    Returns
    -------
    float
        Exact for scalar blocks (the maximum of a convex function on a box is at a vertex:
        max over signs of ‖Σ s_g M_g T_g‖); blocks of size ≥ 2 enter through the triangle
        inequality, M_g ‖T_g‖₂.
    """
    n = T.shape[0]
    if norms is None:
        norms = block_column_norms(T, blocks)
    base = np.zeros(n)
    extra = 0.0
    scal: list[FloatArray] = []
    for (lo, hi), m, norm in zip(blocks, M, norms, strict=True):
        if hi - lo == 1:
            scal.append(float(m) * T[:, lo])
        else:
            extra += float(m) * norm
    if not scal:
        return extra
    if len(scal) > 16:
        return float(sum(np.linalg.norm(v) for v in scal)) + extra
    # every Σ s_g M_g T_g at once, summed in block order as one vector at a time would be
    # (v ± u is exact negation-wise: the same roundings); the largest ‖v‖₂ = √ of the
    # largest v·v (sqrt is monotone), each v·v the product np.linalg.norm takes
    V = (base + scal[0])[None, :]
    for u in scal[1:]:
        V = np.concatenate((V + u, V - u))
    if V.shape[0] > _ROWS_PRUNED:
        # only the rows whose v·v can be the largest: two roundings of a sum of n squares
        # are each within γ_{n+1} of its exact value, whatever their order (Higham, §3.1),
        # so the row of the largest v.dot(v) has an einsum value of at least
        # (1 − γ)² / (1 + γ)² > 1 − 4γ times the largest; the margin is twice that
        sq = np.einsum("ij,ij->i", V, V)
        top = float(sq.max())
        if math.isfinite(top):  # NaN or inf: every row, as below
            V = V[sq >= top * (1.0 - 8.0 * gamma_k(n + 1))]
    best = max(float(v.dot(v)) for v in V)
    return math.sqrt(best) + extra


def zoom_post_bound(d0: float, size: int, bits: int, mu: float, nu_g: float, gamma: float) -> float:
    """Bound of ‖z_g‖ at the zoom packet's reception, worst delay γ (§6).

    Parameters
    ----------
    d0 : float
        Common-knowledge bound ‖z_g(t0)‖₂ ≤ d0.
    size : int
        m_g, the block size (the box [−d0, d0]^{m_g} is cut into 2^p cells per coordinate).
    bits : int
        p ≥ 0 bits per coordinate (m_g p in the packet).
    mu : float
        Log-norm of the block (‖e^{J_g s}‖ ≤ e^{μ s}).
    nu_g : float
        ‖(T⁻¹)_g‖₂ ν.
    gamma : float
        Delay bound.

    Returns
    -------
    float
        e^{μ⁺γ} √m_g d0 (2^{−p} + 2^{−50}) + ν_g (e^{μ⁺γ} − 1)/μ⁺ (d0 in place of the
        cell error when p = 0), μ⁺ = max(μ, 0); 2^{−50} d0 is the centre's rounding.
    """
    mup = max(mu, 0.0)
    return math.exp(mup * gamma) * _zoom_cell_error(d0, size, bits) + nu_g * expm1_over(mup, gamma)


def _zoom_cell_error(d0: float, size: int, bits: int) -> float:
    """√m_g (d0 2^{−p} + 2^{−50} d0): the cell centre's error with a rounding allowance
    (the centre −d0 + (i + ½) 2d0/2^p is formed in binary64 with an error of a few ulp(d0));
    d0 when p = 0 (no bits: the centre is 0)."""
    if bits == 0:
        return d0
    return math.sqrt(size) * (math.ldexp(d0, -bits) + math.ldexp(d0, -50))


# ============================================================================ design objects
#: a design condition of the timing scheme is a checked assumption like any other
TimingCheck = Check


@dataclass(frozen=True)
class TimingMode:
    """One block of the real modal form as the timing scheme uses it.

    Attributes
    ----------
    block : index in the :class:`~bitrate_etc.modal.ModalForm`.
    kind : ``"real"`` or ``"complex"``.
    size : m_g (1 or 2).
    lam : growth rate μ_g (eigenvalue, or real part of the pair).
    omega : rotation rate of a pair (0 for a real block).
    theta : λ + β/2; the block is active iff θ > 0.
    active : whether the block sends packets after t0.
    d0 : common-knowledge bound ‖z_g(t0)‖₂ ≤ d0 (from ‖x_e(t0)‖∞ ≤ d_e(t0)).
    nu_g : ‖(T⁻¹)_g‖₂ ν.
    zoom_bits : p_g, bits per coordinate in the zoom packet.
    j : threshold scale, J_g(t) = j √V_d(t) (0 for a passive block).
    envelope : m_g, bound of sup_t ‖z_g(t)‖/√V_d(t) after the zoom packet's reception.
    code_len : length of the block's prefix codeword.
    timing_bits : t_g (a real block's packet has g = 1 + t_g bits after its block codeword).
    phase_bits : q_g for a pair (0 for a real block).
    width : timing cell width δ (inf without timing bits).
    rho : residual bound for a fresh packet (window γ).
    rho_max : residual bound for the longest window L_max = Gγ.
    tau_min : lower bound on reception-to-next-crossing time (fresh packets).
    """

    block: int
    kind: str
    size: int
    lam: float
    omega: float
    theta: float
    active: bool
    d0: float
    nu_g: float
    zoom_bits: int = 0
    j: float = 0.0
    envelope: float = 0.0
    code_len: int = 0
    timing_bits: int = 0
    phase_bits: int = 0
    width: float = math.inf
    rho: float = math.inf
    rho_max: float = math.inf
    tau_min: float = 0.0

    @property
    def payload_bits(self) -> int:
        """Bits of one packet of this block: codeword, sign or phase, timing."""
        return self.code_len + (1 if self.kind == "real" else self.phase_bits) + self.timing_bits

    @property
    def event_rate(self) -> float:
        """Upper bound 1/τ_min on the block's packets per second (fresh packets)."""
        if not self.active:
            return 0.0
        return math.inf if self.tau_min <= 0.0 else 1.0 / self.tau_min


@dataclass(frozen=True)
class TimingDesign:
    """The timing scheme's constants for one design and one delay bound γ (§7).

    Attributes
    ----------
    gamma : delay bound γ (s).
    L_max : longest decoder window, G γ.
    modes : one :class:`TimingMode` per block of the modal form.
    zoom_bits : bits of the zoom packet at t0.
    budget : √n c ε̄, the envelope's budget (ε ≤ ε̄, §1, §6).
    envelope : Φ(m), the envelope's value.
    eps0 : ε(t0) = d_e(t0) / (c √V_d(t0)) (paper's constants).
    gamma1_0 : Γ1(b(t0), ε(t0)), the zoom-flight limit on γ.
    necessary_rate_bps : (tr A + nβ/2) log2 e (Proposition III.2).
    checks : the design conditions (:func:`design_checks`).
    """

    gamma: float
    L_max: float
    modes: tuple[TimingMode, ...]
    zoom_bits: int
    budget: float
    envelope: float
    eps0: float
    gamma1_0: float
    b0: float
    necessary_rate_bps: float
    beta: float
    V0: float
    Vd0: float
    t0: float
    n: int
    nu: float
    form: ModalForm = field(repr=False)
    checks: tuple[TimingCheck, ...] = ()

    @property
    def active(self) -> tuple[TimingMode, ...]:
        return tuple(m for m in self.modes if m.active)

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks if c.binding)

    def J(self, g: int, t: float) -> float:
        """Threshold J_g(t) = j_g √V_d(t) of block g."""
        return self.modes[g].j * math.sqrt(
            vd(t, Vd0=self.Vd0, V0=self.V0, beta=self.beta, t0=self.t0)
        )


# ============================================================================ §5 bit choice
def mode_bits(
    *,
    lam: float,
    theta: float,
    V0: float,
    gamma: float,
    L_max: float,
    code_len: int,
    nu_rel: float = 0.0,
    omega: float = 0.0,
    complex_pair: bool = False,
    timing_max: int = 12,
    phase_max: int = 16,
    slack: float = SLACK,
) -> tuple[int, int, float, float]:
    """The timing (and phase) bits of one active block that minimize its payload rate (§5).

    Parameters
    ----------
    lam, theta, V0, gamma, L_max, nu_rel, omega
        As in :func:`residual_ratio` (fresh window γ; cells sized by L_max).
    code_len : int
        Length of the block's codeword.
    complex_pair : bool
        Whether the block is a complex pair (then q ≥ 2 phase bits).
    timing_max, phase_max : int
        Largest t and q considered.
    slack : float
        As in :func:`cell_width`.

    Returns
    -------
    (int, int, float, float)
        (t, q, ρ, rate): the choice with the smallest bits / τ_min among those whose
        residual bound is < 1 for the longest window L_max as well; rate = ``inf`` (and
        t = q = 0) when none is.
    """
    best = (0, 0, math.inf, math.inf)
    qs = range(2, phase_max + 1) if complex_pair else (None,)
    for q in qs:
        for t in range(timing_max + 1):
            if t == 1:
                continue  # a single cell bit never narrows the worst-case window (§4)
            kw: dict[str, Any] = dict(lam=lam, theta=theta, V0=V0, nu_rel=nu_rel, omega=omega)
            kw["phase_bits"] = q
            Lf, Lm = slack * gamma, slack * L_max  # windows as the decoder computes them
            rho = residual_ratio(L=Lf, ell=sub_window_length(Lf, L_max, t, slack), **kw)
            rho_max = residual_ratio(L=Lm, ell=sub_window_length(Lm, L_max, t, slack), **kw)
            if not (rho_max < 1.0 and rho < 1.0):
                continue
            tau = min_inter_event_time(rho, lam, theta, nu_rel)
            bits = code_len + (1 if q is None else q) + t
            rate = bits / tau
            if rate < best[3]:
                best = (t, 0 if q is None else q, rho, rate)
    return best


# ============================================================================ §6 zoom
def zoom_allocation(
    form: ModalForm,
    modes: Sequence[TimingMode],
    *,
    gamma: float,
    L_max: float,
    budget: float,
    Vd0: float,
    V0: float,
    beta: float,
    t0: float = 0.0,
) -> tuple[tuple[int, ...], tuple[float, ...], tuple[float, ...], float] | None:
    """Bits per coordinate of the zoom packet, thresholds and envelope (§6).

    Parameters
    ----------
    form : ModalForm
        The modal form (T and the blocks).
    modes : sequence of TimingMode
        The blocks (``active``, ``lam``, ``theta``, ``d0``, ``nu_g``, ``size`` are read).
    gamma, L_max : float
        Delay bound and longest window.
    budget : float
        √n c ε̄ (Φ(m) must not exceed it).
    Vd0, V0, beta, t0 : float
        The V_d of (7).

    Returns
    -------
    (p, j, m, Φ) or None
        Bits per coordinate p_g, threshold scales j_g (0 for passive blocks), envelope
        constants m_g, and Φ(m) ≤ (1 − ENVELOPE_MARGIN) budget; ``None`` if no allocation
        of at most ZOOM_BITS_MAX bits per coordinate fits (the disturbance terms alone
        exceed the budget).

    Notes
    -----
    Active g: j_g ≥ zoom_post_bound / √V_d(t0 + γ) (the block starts below its threshold),
    m_g = j_g e^{θ_g L_max} + ν_g (e^{λ L_max} − 1)/(λ √V0). Passive g (θ_g ≤ 0), with
    e0 = √m_g d0 / 2^p: m_g = e0/√V_d(t0) without disturbance, else
    √2 max(e0/√(V_d(t0) − V0), ν_g/(|μ_g| √V0)). Greedy: add the bit that lowers Φ most per
    bit until Φ ≤ (1 − margin) budget, then drop bits that are not needed; then scale the
    active j_g up by a common factor until Φ reaches (1 − margin) budget (larger
    thresholds lower the disturbance's relative residual; without disturbance they change
    nothing but the numbers' scale).
    """
    G = len(modes)
    target = (1.0 - ENVELOPE_MARGIN) * budget
    norms = block_column_norms(form.T, form.blocks)
    sq_vdg = math.sqrt(vd(t0 + gamma, Vd0=Vd0, V0=V0, beta=beta, t0=t0))

    def nu_term(md: TimingMode) -> float:
        if md.nu_g == 0.0:
            return 0.0
        if V0 <= 0.0:
            return math.inf
        return md.nu_g * expm1_over(md.lam, L_max) / math.sqrt(V0)

    def j_min(md: TimingMode, p: int) -> float:
        return zoom_post_bound(md.d0, md.size, p, md.lam, md.nu_g, gamma) / sq_vdg

    # the parts of env that depend on (block, bits) alone, made once per call: the active
    # blocks' j_min and the passive blocks' envelope (the greedy asks for the same ones
    # again and again, with one block's bits changed)
    growth = [math.exp(md.theta * L_max) for md in modes]
    nu_terms = [nu_term(md) for md in modes]
    parts: dict[tuple[int, int], float] = {}

    def part(g: int, p: int) -> float:
        hit = parts.get((g, p))
        if hit is None:
            md = modes[g]
            hit = parts[(g, p)] = j_min(md, p) if md.active else passive_env(md, p)
        return hit

    def passive_env(md: TimingMode, p: int) -> float:
        e0 = _zoom_cell_error(md.d0, md.size, p)
        if md.nu_g == 0.0:
            return e0 / math.sqrt(Vd0)
        if V0 <= 0.0 or Vd0 <= V0 or md.lam >= 0.0:
            return math.inf
        return math.sqrt(2.0) * max(e0 / math.sqrt(Vd0 - V0), md.nu_g / (-md.lam * math.sqrt(V0)))

    def env(g: int, p: int, scale: float = 1.0) -> float:
        if modes[g].active:
            return scale * part(g, p) * growth[g] + nu_terms[g]
        return part(g, p)

    def phi(p: Sequence[int], scale: float = 1.0) -> float:
        M = [env(g, pg, scale) for g, pg in enumerate(p)]
        if not all(math.isfinite(v) for v in M):
            return math.inf
        with np.errstate(over="ignore"):  # a box beyond binary64 is inf: above any target
            return box_norm(form.T, form.blocks, M, norms)

    p = [0] * G
    cur = phi(p)
    while cur > target:
        best_g, best_gain, best_phi = -1, 0.0, cur
        for g in range(G):
            if p[g] >= ZOOM_BITS_MAX:
                continue
            p[g] += 1
            cand = phi(p)
            gain = (cur - cand) / modes[g].size
            p[g] -= 1
            if gain > best_gain:
                best_g, best_gain, best_phi = g, gain, cand
        if best_g < 0:
            return None
        p[best_g] += 1
        cur = best_phi  # Φ of the allocation just chosen, as its candidate computed it
    changed = True
    while changed:  # drop any bit the envelope does not need
        changed = False
        for g in range(G):
            if p[g] > 0:
                p[g] -= 1
                if phi(p) <= target:
                    changed = True
                else:
                    p[g] += 1
    # fill the budget with a common scale of the active thresholds
    scale = 1.0
    if any(md.active for md in modes):
        lo, hi = 1.0, 2.0
        while phi(p, hi) <= target and hi < 1e12:
            lo, hi = hi, 2.0 * hi
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if phi(p, mid) <= target:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-13 * lo:
                break
        scale = lo
    j = tuple(scale * part(g, pg) if modes[g].active else 0.0 for g, pg in enumerate(p))
    m = tuple(env(g, pg, scale) for g, pg in enumerate(p))
    return tuple(p), j, m, box_norm(form.T, form.blocks, m, norms)


# ============================================================================ §7 design
def _initial_block_bounds(form: ModalForm, de0: float) -> tuple[float, ...]:
    """d_g(t0) = max over ‖ξ‖∞ ≤ d_e(t0) of ‖(T⁻¹ξ)_g‖₂ (bounded by rows_Tinv_l1 d_e(t0))."""
    return tuple(float(r) * de0 for r in form.rows_Tinv_l1)


def timing_design(
    design: Any,
    gamma: float,
    *,
    form: ModalForm | None = None,
    timing_max: int = 12,
    phase_max: int = 16,
    slack: float = SLACK,
) -> TimingDesign:
    """The timing scheme's constants for a checked paper design and a delay bound γ (§7).

    Parameters
    ----------
    design : bitrate_etc.design.Design
        A design with the paper's (hypercube) constants, read only: A, β, W, w, c, c1, V0,
        V_d(t0), t0, ν, d_e(t0), b(t0), ``constants`` and the necessary rate are used.
    gamma : float
        Delay bound γ > 0 of the channel (Δ ∈ [0, γ], unknown to both ends).
    form : ModalForm, optional
        The modal form of A (computed when omitted).
    timing_max, phase_max : int
        Largest timing and phase bits considered.
    slack : float
        As in :func:`cell_width`.

    Returns
    -------
    TimingDesign
        With ``checks`` from :func:`design_checks`; ``ok`` says whether all binding ones
        hold. Never raises for an infeasible γ: the checks say what failed.
    """
    if design.coding.name != "hypercube":
        raise ValueError("timing_design needs the paper's (hypercube) design constants")
    form = modal_form(design.A) if form is None else form
    beta, V0, Vd0, t0 = design.beta, design.V0, design.Vd0, design.t0
    d0s = _initial_block_bounds(form, design.de0)
    base: list[TimingMode] = []
    for g, ((lo, hi), kind) in enumerate(zip(form.blocks, form.kinds, strict=True)):
        Jg = form.J[lo:hi, lo:hi]
        lam = float(form.mu[g])
        omega = float(Jg[0, 1]) if kind == "complex" else 0.0
        theta = lam + beta / 2.0
        base.append(
            TimingMode(
                block=g,
                kind=kind,
                size=hi - lo,
                lam=lam,
                omega=omega,
                theta=theta,
                active=theta > 0.0,
                d0=d0s[g],
                nu_g=float(form.rows_Tinv[g]) * design.nu,
            )
        )
    G = sum(1 for m in base if m.active)
    L_max = max(G, 1) * gamma
    budget = math.sqrt(design.n) * design.c * eps_bar(design)
    eps0 = design.de0 / (design.c * math.sqrt(Vd0))
    g1 = bd.gamma1(design.constants, min(design.b0, 1.0), eps0)
    modes = list(base)
    zoom_bits = 0
    envelope = math.inf
    if "cluster" not in form.kinds:
        alloc = zoom_allocation(
            form, base, gamma=gamma, L_max=L_max, budget=budget, Vd0=Vd0, V0=V0, beta=beta, t0=t0
        )
        if alloc is not None:
            p, j, m, envelope = alloc
            zoom_bits = sum(md.size * pg for md, pg in zip(base, p, strict=True))
            modes = [
                _replace(md, zoom_bits=pg, j=jg, envelope=mg)
                for md, pg, jg, mg in zip(base, p, j, m, strict=True)
            ]
            modes = _choose_bits(modes, gamma, L_max, V0, timing_max, phase_max, slack)
    td = TimingDesign(
        gamma=gamma,
        L_max=L_max,
        modes=tuple(modes),
        zoom_bits=zoom_bits,
        budget=budget,
        envelope=envelope,
        eps0=eps0,
        gamma1_0=g1,
        b0=design.b0,
        necessary_rate_bps=float(design.necessary_rate_bps),
        beta=beta,
        V0=V0,
        Vd0=Vd0,
        t0=t0,
        n=design.n,
        nu=design.nu,
        form=form,
    )
    return _replace(td, checks=design_checks(design, td))


def _replace(obj: Any, **kw: Any) -> Any:
    import dataclasses

    return dataclasses.replace(obj, **kw)


def nu_rel(md: TimingMode, V0: float) -> float:
    """The block's disturbance bound relative to its threshold, ν_g / (j_g √V0) (§5):
    0 without disturbance, ``inf`` where the threshold has no steady part."""
    if md.nu_g == 0.0:
        return 0.0
    if V0 <= 0.0 or md.j <= 0.0:
        return math.inf
    return md.nu_g / (md.j * math.sqrt(V0))


def _choose_bits(
    modes: list[TimingMode],
    gamma: float,
    L_max: float,
    V0: float,
    timing_max: int,
    phase_max: int,
    slack: float,
) -> list[TimingMode]:
    """Fixed point of (Huffman code of the block index) ↔ (rate-optimal bits per block)."""
    act = [i for i, m in enumerate(modes) if m.active]
    if not act:
        return modes
    lengths = huffman_lengths([1.0] * len(act))
    # the first code's bits even where no rate is finite (γ beyond the steady-state
    # limit: the checks say so), so that the modes always carry a prefix code
    best: tuple[float, list[TimingMode]] | None = None
    seen: set[tuple[int, ...]] = set()
    for _ in range(10):
        if lengths in seen:
            break
        seen.add(lengths)
        out = list(modes)
        rates = []
        total = 0.0
        for i, ell in zip(act, lengths, strict=True):
            md = modes[i]
            nr = nu_rel(md, V0)
            t, q, rho, rate = mode_bits(
                lam=md.lam,
                theta=md.theta,
                V0=V0,
                gamma=gamma,
                L_max=L_max,
                code_len=ell,
                nu_rel=nr,
                omega=md.omega,
                complex_pair=md.kind == "complex",
                timing_max=timing_max,
                phase_max=phase_max,
                slack=slack,
            )
            kw: dict[str, Any] = dict(lam=md.lam, theta=md.theta, V0=V0, nu_rel=nr)
            kw.update(omega=md.omega, phase_bits=q if md.kind == "complex" else None)
            rho_max = (
                residual_ratio(
                    L=slack * L_max, ell=sub_window_length(slack * L_max, L_max, t, slack), **kw
                )
                if math.isfinite(rate)
                else math.inf
            )
            tau = min_inter_event_time(rho, md.lam, md.theta, nr) if rho < 1 else 0.0
            out[i] = _replace(
                md,
                code_len=ell,
                timing_bits=t,
                phase_bits=q,
                width=cell_width(L_max, t, slack) if t >= 1 else math.inf,
                rho=rho,
                rho_max=rho_max,
                tau_min=tau,
            )
            rates.append(1.0 / tau if tau > 0 else math.inf)
            total += rate
        if best is None or total < best[0]:
            best = (total, out)
        if not all(math.isfinite(r) for r in rates):
            break
        lengths = huffman_lengths(rates)
    return modes if best is None else best[1]


# ============================================================================ §8 checks
def check_lemma_derivative(design: Any) -> TimingCheck:
    """−w + W + c1 < 0: at b = 1 and ε ≤ 1, db/dt < 0 (§1, proof of Lemma IV.2(i))."""
    v = -design.w + design.W + design.c1
    return TimingCheck(
        "timing_lemma_derivative",
        "proof of Lemma IV.2(i)",
        v,
        0.0,
        "<",
        v < 0.0,
        f"-w + W + c1 = {v:.6g} is not negative: b can cross 1 even with eps <= 1",
    )


def check_initial_condition(design: Any) -> TimingCheck:
    """b(t0) = V(x(t0))/V_d(t0) ≤ 1 (every theorem of the paper assumes it)."""
    return TimingCheck(
        "timing_b0",
        "V(x(t0)) <= V_d(t0)",
        design.b0,
        1.0,
        "<=",
        design.b0 <= 1.0,
        f"b(t0) = {design.b0:.6g} > 1",
    )


def check_zoom_flight(td: TimingDesign) -> TimingCheck:
    """γ ≤ Γ1(b(t0), ε(t0)): b stays ≤ 1 while the zoom packet is in flight (§6).

    During [t0, t_c⁰] the decoder knows only the initial box, ‖x_e‖₂ ≤ √n d_e(t0) e^{‖A‖τ},
    and Lemma IV.1 bounds b by b̃(τ, b(t0), ε(t0)); t_c⁰ − t0 ≤ γ.
    """
    return TimingCheck(
        "timing_zoom_flight",
        "Lemma IV.1 during the zoom packet's flight",
        td.gamma,
        td.gamma1_0,
        "<=",
        td.gamma <= td.gamma1_0,
        f"gamma = {td.gamma:.6g} s exceeds Gamma1(b(t0), eps(t0)) = {td.gamma1_0:.6g} s: b can "
        f"exceed 1 before the zoom packet (eps(t0) = {td.eps0:.6g}) is received; lower the "
        "delay bound or the initial uncertainty d_e(t0)",
    )


def check_block_kinds(td: TimingDesign) -> TimingCheck:
    """Every block is a real eigenvalue or a complex pair (no cluster / Jordan block)."""
    n_cl = sum(1 for k in td.form.kinds if k == "cluster")
    return TimingCheck(
        "timing_block_kinds",
        "timing scheme: scalar and rotation blocks",
        float(n_cl),
        0.0,
        "==",
        n_cl == 0,
        f"{n_cl} cluster block(s) (repeated or close eigenvalues): the threshold crossing of "
        "a Jordan block does not determine its direction; use the modal quantizer",
    )


def check_envelope(td: TimingDesign) -> TimingCheck:
    """Φ(m) ≤ √n c ε̄: after the zoom packet, ‖x_e(t)‖₂ ≤ √n c ε̄ √V_d(t), i.e. ε(t) ≤ ε̄
    (§1, §6)."""
    return TimingCheck(
        "timing_envelope",
        "eps(t) <= eps_bar = (w - c1)/W after the zoom packet",
        td.envelope,
        td.budget,
        "<=",
        td.budget > 0.0 and td.envelope <= td.budget,
        f"Phi(m) = {td.envelope:.6g} exceeds sqrt(n) c eps_bar = {td.budget:.6g}: no zoom "
        "allocation within 52 bits per coordinate keeps the error envelope inside the "
        f"budget over the window L_max = {td.L_max:.6g} s (G gamma): "
        + (
            "the disturbance terms nu_g (e^(lam L) - 1)/(lam sqrt(V0)) alone are too large: "
            "raise V0 or lower `channel.delay_bound`"
            if td.nu > 0
            else "lower `channel.delay_bound`"
        ),
    )


def check_zoom_capture(td: TimingDesign) -> tuple[TimingCheck, ...]:
    """Every active block is at most its threshold at the zoom packet's reception (§6)."""
    out = []
    sq = math.sqrt(vd(td.t0 + td.gamma, Vd0=td.Vd0, V0=td.V0, beta=td.beta, t0=td.t0))
    for m in td.active:
        post = zoom_post_bound(m.d0, m.size, m.zoom_bits, m.lam, m.nu_g, td.gamma)
        lim = m.j * sq
        out.append(
            TimingCheck(
                f"timing_zoom_capture_{m.block}",
                "zoom packet: ||z_g(t_c0)|| <= J_g(t_c0)",
                post,
                lim,
                "<=",
                post <= lim * (1.0 + 1e-12),
                f"block {m.block}: after {m.zoom_bits} zoom bits per coordinate the error bound "
                f"{post:.6g} exceeds the threshold {lim:.6g} at t0 + gamma",
            )
        )
    return tuple(out)


def check_residuals(td: TimingDesign) -> tuple[TimingCheck, ...]:
    """ρ_max < 1 for every active block: after any reception the block is below its
    threshold, and the next crossing is at least τ > 0 later (no Zeno, §4)."""
    return tuple(
        TimingCheck(
            f"timing_residual_{m.block}",
            "residual after the jump, longest window",
            m.rho_max,
            1.0,
            "<",
            m.rho_max < 1.0,
            f"block {m.block}: the residual bound {m.rho_max:.6g} for a window of "
            f"{td.L_max:.6g} s is not below 1 with {m.timing_bits} timing bits",
        )
        for m in td.active
    )


#: how many times binary64's rounding of a block's modal coordinates the smallest error the
#: scheme must resolve in that block has to be (the flow's and the decoder's few roundings
#: each reach the block amplified by ‖(|T⁻¹| |T|)_g‖)
PRECISION_FACTOR = 2.0**8


def check_precision(td: TimingDesign) -> tuple[TimingCheck, ...]:
    """The errors the scheme must resolve are above binary64's rounding (docs/numerics.md).

    The loop forms x_e after a jump as the difference of numbers of the size of the error
    before it, and the modal coordinates z = T⁻¹ x_e of the result carry that rounding,
    eps |x_e| componentwise, amplified in block g by ℓ_g = ‖(|T⁻¹| |T|)_g‖₂
    (:func:`~bitrate_etc.coding.modal.leak_factors`). So block g can be resolved to about
    eps ℓ_g ‖z‖ only: at the zoom packet's reception the cell half-width d0_g 2^{-p_g}
    against ‖z(t0)‖ ≤ √(Σ m_g d0_g²); after an event's jump the residual ρ_max,g J_g
    against the blocks at their thresholds, √(Σ m_g J_g²) (all J_g scale with √V_d).
    Each must be :data:`PRECISION_FACTOR` times the floor: a design whose zoom needs
    nearly all of binary64's 53 bits (or whose residual bound is below the rounding of
    the modal transform) would start a block above its threshold, its first event
    immediate, and the decoder's jump would leave a residual far above ρ_max."""
    eps = float(np.finfo(float).eps)
    leak = leak_factors(td.form)
    z0 = math.sqrt(sum(m.size * m.d0 * m.d0 for m in td.modes))
    jz = math.sqrt(sum(m.size * m.j * m.j for m in td.active))
    out = []
    for m in td.active:
        floor_g = PRECISION_FACTOR * eps * float(leak[m.block])
        need = math.inf
        what = ""
        if m.zoom_bits:
            rel = math.ldexp(m.d0, -m.zoom_bits) / z0
            need, what = rel, f"the zoom cells' half-width {math.ldexp(m.d0, -m.zoom_bits):.3g}"
        rel_res = m.rho_max * m.j / jz if jz > 0 else math.inf
        if rel_res < need:
            need, what = rel_res, f"the residual bound rho_max J_g = {m.rho_max:.3g} J_g"
        out.append(
            TimingCheck(
                f"timing_precision_{m.block}",
                "binary64 precision (docs/numerics.md)",
                need,
                floor_g,
                ">=",
                need >= floor_g,
                f"block {m.block}: {what} is {need:.3g} of the modal error's size, below "
                f"{PRECISION_FACTOR:g} eps ||(|T^-1||T|)_g|| = {floor_g:.3g}, the rounding "
                "binary64 leaves in the block's coordinates: the scheme cannot resolve it "
                "(a smaller initial box `initial.de0_factor`, a larger `channel.delay_bound`, "
                "or the paper's triggers over a known delay with `quantizer.kind = "
                '"modal"`)',
            )
        )
    return tuple(out)


def check_timing_code(td: TimingDesign) -> tuple[TimingCheck, ...]:
    """(N − 1) δ ≥ L_max: the cell index modulo N is unique in every window (§4)."""
    out = []
    for m in td.active:
        if m.timing_bits == 0:
            continue
        N = 1 << m.timing_bits
        cover = (N - 1) * m.width if N > 2 else m.width
        out.append(
            TimingCheck(
                f"timing_code_{m.block}",
                "timing cells: a window meets at most N cells",
                cover,
                td.L_max,
                ">=",
                cover >= td.L_max,
                f"block {m.block}: (N - 1) delta = {cover:.6g} < L_max = {td.L_max:.6g}",
            )
        )
    return tuple(out)


def check_passive(td: TimingDesign) -> tuple[TimingCheck, ...]:
    """Passive blocks: μ_g ≤ −β/2, and μ_g < 0 under a disturbance (§6)."""
    out = []
    for m in td.modes:
        if m.active:
            continue
        need_strict = td.nu > 0.0
        ok = m.lam < 0.0 if need_strict else m.theta <= 0.0
        out.append(
            TimingCheck(
                f"timing_passive_{m.block}",
                "passive block decays at least as fast as sqrt(V_d)",
                m.theta,
                0.0,
                "<=",
                ok,
                f"block {m.block}: mu = {m.lam:.6g} does not decay fast enough",
            )
        )
    return tuple(out)


def check_rate(td: TimingDesign) -> TimingCheck:
    """Informational: predicted payload rate against Proposition III.2's (§5)."""
    r = predicted_rate_bps(td)
    return TimingCheck(
        "timing_rate_vs_prop_III2",
        "Proposition III.2",
        r,
        td.necessary_rate_bps,
        "<=",
        r <= td.necessary_rate_bps,
        f"predicted payload rate {r:.6g} bit/s is above the necessary rate "
        f"{td.necessary_rate_bps:.6g} bit/s of Proposition III.2: timing does not pay here",
        binding=False,
    )


def design_checks(design: Any, td: TimingDesign) -> tuple[TimingCheck, ...]:
    """All the conditions of §8 for ``td`` (binding ones first, then the rate)."""
    return (
        check_lemma_derivative(design),
        check_initial_condition(design),
        check_block_kinds(td),
        check_zoom_flight(td),
        check_envelope(td),
        *check_zoom_capture(td),
        *check_residuals(td),
        *check_precision(td),
        *check_timing_code(td),
        *check_passive(td),
        check_rate(td),
    )


# ============================================================================ §5 rates
def predicted_rate_bps(td: TimingDesign, *, worst_window: bool = False) -> float:
    """Steady-state payload rate bound Σ_g bits_g / τ_g (bits per second, §5).

    Parameters
    ----------
    td : TimingDesign
    worst_window : bool
        Use ρ_max (every packet decoded with the longest window) instead of ρ (fresh
        packets): a bound for any delay pattern, queues included.

    Returns
    -------
    float
        Without the zoom packet's bits (a constant, not a rate). ``inf`` if some block has
        no admissible bits.
    """
    total = 0.0
    for m in td.active:
        rho = m.rho_max if worst_window else m.rho
        if not rho < 1.0:
            return math.inf
        tau = min_inter_event_time(rho, m.lam, m.theta, nu_rel(m, td.V0))
        total += m.payload_bits / tau
    return total


def expected_cycle(
    theta: float, gamma: float, timing_bits: int, width: float, *, points: int = 400
) -> float:
    """Mean time from one crossing of a real block to its next, under Δ ~ U[0, γ] (§5).

    Parameters
    ----------
    theta : float
        θ = λ + β/2 > 0 of the block.
    gamma : float
        Delay bound; the packet is fresh (window [t_c − γ, t_c]).
    timing_bits : int
        t; with t ≥ 2 the crossing's offset in its cell is taken uniform on [0, 1).
    width : float
        Cell width δ (ignored for t = 0).
    points : int
        Midpoint-rule points per dimension.

    Returns
    -------
    float
        E[Δ + ln(1/r)/θ], r = |e^{θΔ} − (e^{θΔ_lo} + e^{θΔ_hi})/2| the residual over the
        threshold (exact without disturbance and with V0 = 0, where m(Δ)/J(t_c) = e^{θΔ}).
        With i.i.d. delays the crossings of one block form a renewal process, so its packet
        rate is 1/E[cycle] (queues between blocks ignored).
    """
    ds = (np.arange(points) + 0.5) / points * gamma
    if timing_bits == 0:
        us = np.array([0.0])
        lo = np.zeros_like(ds)[None, :]
        hi = np.full_like(ds, gamma)[None, :]
    else:
        us = (np.arange(points) + 0.5) / points
        lo = np.maximum(0.0, ds[None, :] - (1.0 - us[:, None]) * width)
        hi = np.minimum(gamma, ds[None, :] + us[:, None] * width)
    est = 0.5 * (np.exp(theta * lo) + np.exp(theta * hi))
    r = np.abs(np.exp(theta * ds)[None, :] - est)
    r = np.maximum(r, 1e-300)
    cyc = ds[None, :] + np.log(1.0 / r) / theta
    return float(np.mean(cyc))


def expected_rate_bps(td: TimingDesign, *, points: int = 400) -> float:
    """Payload rate estimate under uniform delays, Σ_g bits_g / E[cycle_g] (§5).

    Valid as an estimate for ν = 0, V0 = 0 and rare queues (each block a renewal process,
    :func:`expected_cycle`); the bound is :func:`predicted_rate_bps`.
    """
    total = 0.0
    for m in td.active:
        if m.kind != "real":
            raise ValueError("expected_rate_bps covers real blocks only")
        total += m.payload_bits / expected_cycle(
            m.theta, td.gamma, m.timing_bits, m.width, points=points
        )
    return total


def value_of_timing(design: Any, gammas: Sequence[float], **kw: Any) -> list[dict[str, float]]:
    """Predicted payload rate over Proposition III.2's rate against the delay bound (§9).

    Parameters
    ----------
    design : Design
        As in :func:`timing_design`.
    gammas : sequence of float
        Delay bounds.
    **kw
        Passed to :func:`timing_design`.

    Returns
    -------
    list of dict
        Per γ: ``gamma``, ``theta_max_gamma`` (max_g θ_g γ), ``rate_bps``, ``ratio``
        (fresh-packet bound), ``ratio_worst`` (longest-window bound), ``bits`` (payload bits
        per packet of the fastest block), ``zoom_bits``, ``ok`` (the binding checks hold).
    """
    rows = []
    form = modal_form(design.A)
    for gm in gammas:
        td = timing_design(design, float(gm), form=form, **kw)
        act = td.active
        th = max((m.theta for m in act), default=0.0)
        r = predicted_rate_bps(td)
        rw = predicted_rate_bps(td, worst_window=True)
        fast = max(act, key=lambda m: m.theta) if act else None
        rows.append(
            {
                "gamma": float(gm),
                "theta_max_gamma": th * float(gm),
                "rate_bps": r,
                "ratio": r / td.necessary_rate_bps,
                "ratio_worst": rw / td.necessary_rate_bps,
                "bits": float(fast.payload_bits) if fast else 0.0,
                "timing_bits": float(fast.timing_bits) if fast else 0.0,
                "zoom_bits": float(td.zoom_bits),
                "ok": float(td.ok),
            }
        )
    return rows


def _ok_ignoring_zoom_flight(td: TimingDesign) -> bool:
    return all(c.ok for c in td.checks if c.binding and c.name != "timing_zoom_flight")


def admissible_gamma(
    design: Any, *, gamma_max: float = 10.0, rtol: float = 1e-6, **kw: Any
) -> dict[str, float]:
    """The largest delay bound for which the design's binding checks hold (§8).

    Parameters
    ----------
    design : Design
        As in :func:`timing_design`.
    gamma_max : float
        Upper end of the search.
    rtol : float
        Relative resolution of the bisection.
    **kw
        Passed to :func:`timing_design` (e.g. ``timing_max``).

    Returns
    -------
    dict
        ``zoom_flight``: Γ1(b(t0), ε(t0)) (the initial uncertainty's limit);
        ``steady``: the largest γ ≤ gamma_max at which every other binding check holds
        (bisection from a feasible small γ; ``gamma_max`` if all of [.., gamma_max] is);
        ``admissible``: the smaller of the two.
    """
    form = modal_form(design.A)
    eps0 = design.de0 / (design.c * math.sqrt(design.Vd0))
    zf = bd.gamma1(design.constants, min(design.b0, 1.0), eps0)

    def ok(gm: float) -> bool:
        return _ok_ignoring_zoom_flight(timing_design(design, gm, form=form, **kw))

    lo = 1e-9
    if not ok(lo):
        return {"zoom_flight": zf, "steady": 0.0, "admissible": 0.0}
    if ok(gamma_max):
        steady = gamma_max
    else:
        hi = gamma_max
        while hi - lo > rtol * hi:
            mid = math.sqrt(lo * hi) if hi / lo > 4 else 0.5 * (lo + hi)
            if ok(mid):
                lo = mid
            else:
                hi = mid
        steady = lo
    return {"zoom_flight": zf, "steady": steady, "admissible": min(zf, steady)}


def critical_delay(design: Any, *, gamma_max: float = 10.0, rtol: float = 1e-6, **kw: Any) -> float:
    """The smallest delay bound at which the predicted payload rate reaches Proposition
    III.2's rate (§9): beyond it, timing no longer beats the data-rate bound.

    Parameters
    ----------
    design : Design
        As in :func:`timing_design`.
    gamma_max : float
        Upper end of the search (returned if the ratio stays below 1).
    rtol : float
        Relative resolution.
    **kw
        Passed to :func:`timing_design`.

    Returns
    -------
    float
        γ* (s), by bisection on the fresh-packet ratio (increasing in γ in every case
        tried; the function checks the bracket's ends, not monotonicity).
    """
    form = modal_form(design.A)

    def ratio(gm: float) -> float:
        td = timing_design(design, gm, form=form, **kw)
        return predicted_rate_bps(td) / td.necessary_rate_bps

    lo, hi = 1e-9, gamma_max
    if ratio(hi) < 1.0:
        return gamma_max
    while hi - lo > rtol * hi:
        mid = math.sqrt(lo * hi) if hi / lo > 4 else 0.5 * (lo + hi)
        if ratio(mid) < 1.0:
            lo = mid
        else:
            hi = mid
    return hi
