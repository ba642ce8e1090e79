"""Data-rate bounds: the necessary bits of Proposition III.2 and the sufficient ones.

* :func:`necessary_bits` — B(t, t0) of (10), the bits any scheme must have sent by t;
* :func:`necessary_rate_bps` — its slope (tr A + nβ/2) log2 e (Proposition III.2);
* :func:`sufficient_rate_bps` — n (‖A‖∞ + β/2) log2 e (Corollary IV.4);
* :func:`sufficient_bits_cor44` — the bound of Corollary IV.4 on the bits up to t_k;
* :func:`sufficient_bits_cor57` — the bound of Corollary V.7 (no disturbance);
* :func:`pk_bound_cor56` — the history bound of Corollary V.6 on p̲_k.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .bounds import LemmaConstants, PostCondition, alpha, post_condition

__all__ = [
    "LOG2E",
    "ellipsoid_constant",
    "necessary_bits",
    "necessary_rate_bps",
    "pk_bound_cor56",
    "sufficient_bits_cor44",
    "sufficient_bits_cor57",
    "sufficient_rate_bps",
]

LOG2E = math.log2(math.e)


def ellipsoid_constant(P: np.ndarray) -> float:
    """c_P = √det(P⁻¹) π^{n/2} / Γ(n/2 + 1), so vol{V ≤ V_d} = c_P V_d^{n/2} (9)."""
    n = P.shape[0]
    _sign, logdet = np.linalg.slogdet(P)
    return float(math.exp(-0.5 * logdet + 0.5 * n * math.log(math.pi) - math.lgamma(n / 2 + 1)))


def necessary_rate_bps(A: np.ndarray, beta: float) -> float:
    """(tr A + nβ/2) log2 e, the asymptotic rate of Proposition III.2 (bits per second).

    Proposition III.2 assumes min Re σ(A + βI) ≥ 0; the design reports whether it holds.
    """
    n = A.shape[0]
    return (float(np.trace(A)) + n * beta / 2.0) * LOG2E


def necessary_bits(
    t: float | np.ndarray,
    t0: float,
    A: np.ndarray,
    beta: float,
    P: np.ndarray,
    de0: float,
    Vd0: float,
) -> float | np.ndarray:
    """B(t, t0) of (10): (tr A + nβ/2) log2(e) (t − t0) + log2(vol E(t0) / (c_P V_d(t0)^{n/2})).

    E(t0) is the hypercube {‖x_e‖∞ ≤ d_e(t0)}, of volume (2 d_e(t0))^n.
    """
    n = A.shape[0]
    offset = n * math.log2(2.0 * de0) - math.log2(ellipsoid_constant(P)) - (n / 2) * math.log2(Vd0)
    return necessary_rate_bps(A, beta) * (np.asarray(t) - t0) + offset


def sufficient_rate_bps(A: np.ndarray, beta: float) -> float:
    """n (‖A‖∞ + β/2) log2 e, the sufficient rate of Corollary IV.4 (bits per second)."""
    n = A.shape[0]
    return n * (float(np.max(np.sum(np.abs(A), axis=1))) + beta / 2.0) * LOG2E


def sufficient_bits_cor44(
    t_k: float | np.ndarray, t0: float, A: np.ndarray, beta: float, eps0: float
) -> float | np.ndarray:
    """Corollary IV.4: n(p̲_k + Σ_{i<k} p_i) ≤ n(‖A‖∞ + β/2) log2(e)(t_k − t0) + n log2 ε(t0) + n.

    Here ε(t0) = d_e(t0) / (c √V_d(t0)). Valid without disturbance.
    """
    n = A.shape[0]
    return sufficient_rate_bps(A, beta) * (np.asarray(t_k) - t0) + n * math.log2(eps0) + n


def sufficient_bits_cor57(
    k: LemmaConstants,
    T_M: float,
    t_k: float,
    t0: float,
    b_minus: float,
    eps_minus: float,
    eps0: float,
    *,
    cond: PostCondition | None = None,
) -> float:
    """Corollary V.7: n(p̲_k + Σ_{i<k} p_i) ≤ n[log2(e^{θ̄T_M}/ρ_T(b̃(T_M, b(t_k^-), ε(t_k^-))))
    + 1 + θ̄ log2(e)(t_k − t0) + log2 ε(t0)] (no disturbance). ``cond``: the delayed
    trigger's post-transmission condition at T_M, ``post_condition(k, "delayed", T_M)``,
    for a caller that evaluates the bound at every transmission of a run."""
    tb = k.theta_bar
    if cond is None:
        cond = post_condition(k, "delayed", T_M)
    r = cond.room(b_minus, eps_minus)  # α(T_M) = 0 here
    return k.n * (
        math.log2(math.exp(tb * T_M) / r) + 1.0 + tb * LOG2E * (t_k - t0) + math.log2(eps0)
    )


def pk_bound_cor56(
    k: LemmaConstants,
    T_M: float,
    times: Sequence[float],
    bits: Sequence[int],
    b_minus: float,
    eps_minus: float,
    eps0: float,
) -> float:
    """Corollary V.6: the history bound on p̲_k.

    ``times`` = (t_0, t_1, ..., t_k) and ``bits`` = (p_1, ..., p_{k−1}); with
    T_i = t_{i+1} − t_i,

    p̲_k ≤ log2(e^{θ̄T_M} / (ρ_T(b̃(T_M, b(t_k^-), ε(t_k^-))) − α(T_M))) + 1
          + log2(e^{θ̄(t_k−t0)}/Π_{j=1}^{k−1} 2^{p_j} ε(t0)
                 + Σ_{i=0}^{k−1} Π_{j=i+1}^{k−1} e^{θ̄T_j}/2^{p_j} α(T_i)).
    """
    tb = k.theta_bar
    kk = len(times) - 1
    if len(bits) != kk - 1:
        raise ValueError(f"need {kk - 1} past bit counts for k = {kk}; got {len(bits)}")
    r = post_condition(k, "delayed", T_M).room(b_minus, eps_minus)  # ρ_T(b̃) − α(T_M)
    first = math.log2(math.exp(tb * T_M) / r) + 1.0
    # log2 of e^{θ̄(t_k − t0)} / Π 2^{p_j} ε(t0), in log2 to avoid overflow
    l2 = tb * LOG2E * (times[kk] - times[0]) - sum(bits) + math.log2(eps0)
    acc = 0.0
    for i in range(kk):
        Ti = times[i + 1] - times[i]
        lp = sum(tb * LOG2E * (times[j + 1] - times[j]) - bits[j - 1] for j in range(i + 1, kk))
        acc += 2.0 ** (lp - l2) * alpha(k, Ti)
    return first + l2 + math.log2(1.0 + acc)
