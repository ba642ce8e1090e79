"""The modal scheme's greedy allocation and per-block ν-terms compiled with numba
(imported at their first use: this module imports numba): :meth:`ModalScheme.greedy
<bitrate_etc.coding.modal.ModalScheme.greedy>` with its ``_skip_periods`` and
``_next_step``, and :meth:`ModalScheme.dist <bitrate_etc.coding.modal.ModalScheme.dist>`
(:func:`bitrate_etc.bounds.nu_term` per block), operation for operation (Python's
``max`` and ``min`` as :mod:`bitrate_etc._jit_ops` has them, its sums of lists in
order from 0, libm's ``exp``, ``expm1`` and ``log`` as Python's ``math`` calls them), so
that their results are the reference's bit for bit (``tests/unit/test_jit.py`` and
``tests/unit/test_modal.py`` compare the two on random inputs)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._jit_ops import pmax, pmin


@njit(cache=True)
def _total(sq: np.ndarray) -> float:
    """Python's sum(sq) of the list: from 0, in order."""
    out = 0.0
    for v in sq:
        out += v
    return out


@njit(cache=True)
def _next_step(
    g: int, p0: int, sq: float, scaled: float, first: np.ndarray, ml: np.ndarray,
    p_max: int, guard: float, gain: np.ndarray, cost: np.ndarray, new: np.ndarray,
    live: np.ndarray,
) -> None:  # fmt: skip
    """ModalScheme._next_step into block g's slots (``live[g]`` False: None)."""
    if sq == 0.0:
        live[g] = False
        return
    p1 = p0 + 1 if p0 > 0 else first[g]
    if p1 > p_max:
        live[g] = False
        return
    c = ml[g] * (p1 - p0)
    nb = math.ldexp(scaled * (1.0 + guard), -p1)  # quantizer.post_bound
    gain[g], cost[g], new[g], live[g] = (sq - nb * nb) / c, c, nb, True


@njit(cache=True)
def _skip_periods(
    alloc: np.ndarray, sq: np.ndarray, gain: np.ndarray, cost: np.ndarray, new: np.ndarray,
    live: np.ndarray, spent: int, lim: float, wl: np.ndarray, dl: np.ndarray,
    sm: np.ndarray, first: np.ndarray, ml: np.ndarray, p_max: int, guard: float,
) -> int:  # fmt: skip
    """ModalScheme._skip_periods."""
    G = alloc.shape[0]
    top = 0.0
    seen = False
    for g in range(G):
        if live[g]:
            top = gain[g] if not seen else pmax(top, gain[g])
            seen = True
    if not seen:
        return spent
    cycle = np.zeros(G, dtype=np.bool_)
    for g in range(G):
        if live[g] and gain[g] > 0.25 * top:
            cycle[g] = True
            if alloc[g] == 0:
                return spent
    low = 0.0
    rest = 0.0
    per = 0
    first_c = True
    first_r = True
    room = p_max  # min(P_MAX - 1 - alloc[g]) over the cycle, below
    tiny_sq = 0.0
    for g in range(G):
        if cycle[g]:
            low = gain[g] if first_c else pmin(low, gain[g])
            tiny_sq = sq[g] if first_c else pmin(tiny_sq, sq[g])
            r = p_max - 1 - alloc[g]
            room = r if first_c else min(room, r)
            per += ml[g]
            first_c = False
        elif live[g]:
            rest = gain[g] if first_r else pmax(rest, gain[g])
            first_r = False
    if first_c:  # no gain above a quarter of the largest (NaN): the reference's min() of none
        raise ValueError("min() arg is an empty sequence")
    rounds = int((lim - spent) // per) if math.isfinite(lim) else p_max
    rounds = min(rounds, room)
    tiny = pmin(low, tiny_sq)
    rounds = min(rounds, max(0, (math.frexp(tiny)[1] + 900) // 2 - 1))
    while rounds > 0 and not rest < math.ldexp(low, -2 * (rounds - 1)):
        rounds = min(rounds - 1, max(0, (math.frexp(low)[1] - math.frexp(rest)[1]) // 2 + 1))
    if rounds < 1:
        return spent
    for g in range(G):
        if cycle[g]:
            alloc[g] += rounds
            sq[g] = math.ldexp(sq[g], -2 * rounds)
            scaled = sm[g] * wl[g] * dl[g]
            _next_step(g, alloc[g], sq[g], scaled, first, ml, p_max, guard, gain, cost, new, live)
    return spent + rounds * per


@njit(cache=True)
def greedy(
    dl: np.ndarray, wl: np.ndarray, target: float, lim: float, fill: bool, scale: float,
    ml: np.ndarray, sm: np.ndarray, first: np.ndarray, p_max: int, guard: float,
) -> tuple[bool, np.ndarray, float]:  # fmt: skip
    """ModalScheme.greedy on its floats (``lim``: the budget, inf for none). Returns
    (an allocation was found, the allocation, the weighted numerator reached)."""
    G = dl.shape[0]
    alloc = np.zeros(G, dtype=np.int64)
    sq = np.empty(G)
    for g in range(G):
        x = wl[g] * dl[g]
        sq[g] = x * x
    total = _total(sq)
    spent = 0
    if target < math.inf:
        q = target / scale
        t2 = q * q
    else:
        t2 = math.inf
    gain = np.zeros(G)
    cost = np.zeros(G, dtype=np.int64)
    new = np.zeros(G)
    live = np.zeros(G, dtype=np.bool_)
    for g in range(G):
        _next_step(g, 0, sq[g], sm[g] * wl[g] * dl[g], first, ml, p_max, guard, gain, cost,
                   new, live)  # fmt: skip
    while True:
        if not fill and total <= t2:
            return True, alloc, scale * math.sqrt(pmax(total, 0.0))
        best_g, best_gain = -1, 0.0
        for g in range(G):
            if not live[g] or spent + cost[g] > lim:
                continue
            if gain[g] > best_gain:
                best_g, best_gain = g, gain[g]
        if best_g < 0:
            reached = scale * math.sqrt(pmax(total, 0.0))
            return (fill or total <= t2), alloc, reached
        g = best_g
        c, nb = cost[g], new[g]
        alloc[g] = alloc[g] + 1 if alloc[g] > 0 else first[g]
        spent += c
        sq[g] = nb * nb
        total = _total(sq)
        _next_step(g, alloc[g], sq[g], sm[g] * wl[g] * dl[g], first, ml, p_max, guard, gain,
                   cost, new, live)  # fmt: skip
        if fill:
            spent = _skip_periods(alloc, sq, gain, cost, new, live, spent, lim, wl, dl, sm,
                                  first, ml, p_max, guard)  # fmt: skip
            total = _total(sq)


@njit(cache=True, inline="always")
def _nu_term(nu: float, rate: float, tau: float, log_domain: float) -> float:
    """bounds.nu_term(ν, μ, τ) in its arithmetic (bounds.expm1_over below ``log_domain``,
    the log domain above; +inf beyond binary64)."""
    if nu == 0.0:
        return 0.0
    x = rate * tau
    if x <= log_domain:
        return nu * (tau if abs(rate * tau) < 1e-300 else math.expm1(rate * tau) / rate)
    return math.exp(x + math.log(nu) - math.log(rate))


@njit(cache=True)
def nu_terms(nu_g: np.ndarray, mu_g: np.ndarray, tau: float, log_domain: float) -> np.ndarray:
    """ModalScheme.dist: bounds.nu_term(ν_g, μ_g, τ) of every block."""
    G = nu_g.shape[0]
    out = np.empty(G)
    for g in range(G):
        out[g] = _nu_term(nu_g[g], mu_g[g], tau, log_domain)
    return out


@njit(cache=True)
def nu_terms_rows(
    nu_g: np.ndarray, mu_g: np.ndarray, taus: np.ndarray, log_domain: float
) -> np.ndarray:
    """ModalScheme.dist_rows: :func:`nu_terms` at every τ (a row of zeros where τ ≤ 0)."""
    G, R = nu_g.shape[0], taus.shape[0]
    out = np.zeros((R, G))
    for r in range(R):
        tau = taus[r]
        if tau > 0.0:
            for g in range(G):
                out[r, g] = _nu_term(nu_g[g], mu_g[g], tau, log_domain)
    return out


#: the kernels called from Python (:func:`bitrate_etc._numba.ready` asks numba's cache
#: for each)
ENTRY_POINTS = (greedy, nu_terms, nu_terms_rows)
