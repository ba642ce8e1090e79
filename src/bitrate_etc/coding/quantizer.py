"""The cells of the hypercube quantizer (13), exact: an error → its cell index and residual.

The box S(x̂(t_k^-), d_e(t_k^-)) = {ξ : ‖ξ − x̂‖∞ ≤ d_e}, widened by the relative
:data:`GUARD` (:func:`guarded`), is cut, along each coordinate, into 2^p equal cells; the
encoder sends the index of the cell that holds x_i(t_k), counted from the lower edge, and
both ends take its centroid. The error left is then at most half a cell,
(1 + GUARD) d_e / 2^p (:func:`post_bound`, (12b) guarded).

Tie rule (the common deterministic rule the paper asks for): a coordinate on an interior
cell boundary goes to the upper cell; the upper edge x̂_i + d_e belongs to the top cell.
A coordinate outside the box (impossible when ‖x_e‖∞ ≤ d_e holds) is clipped to the
nearest cell, and the encoder reports it.
"""

from __future__ import annotations

import math

__all__ = ["GUARD", "P_MAX", "cell", "guarded", "post_bound"]

#: The most bits per coordinate a packet's header can carry (one unsigned byte).
P_MAX = 255

#: Relative widening of the box the cells cut, (1 + GUARD) d_e(t_k^-), and so of the
#: post-transmission bound δ_k = (1 + GUARD) d_e(t_k^-) / 2^{p_k}. When (12) is attained
#: (n = 1, a diagonal A, a constant disturbance along the worst direction) the error reaches
#: d_e(t_k^-) up to rounding: x_e and d_e are computed along different paths (the flow, and
#: ‖e^{Aτ}‖∞ δ_k plus the ν-term), and their ratio exceeds 1 by a few ulps. The widened box
#: contains such an error with a margin of 2^-30 of d_e, for any p_k, so the residual never
#: exceeds δ_k; encoder and decoder cut the same box, and the triggers and the p_k bounds
#: account for the factor (docs/numerics.md).
GUARD = 2.0**-30


def guarded(bound: float) -> float:
    """The half-width of the box the cells cut: (1 + GUARD) bound."""
    return bound * (1.0 + GUARD)


def post_bound(bound: float, p: int) -> float:
    """A bound after quantizing with p bits: half a cell of the guarded box,
    (1 + GUARD) bound / 2^p, (12b) guarded."""
    return math.ldexp(guarded(bound), -p)


def cell(e: float, half: float, p: int) -> tuple[int, float]:
    """The cell of the error e ∈ [−half, half] among 2^p equal cells, decided exactly, and
    the error left after the centroid: e − half (2i + 1 − 2^p) / 2^p.

    Exact rational arithmetic on the doubles' own values (integers over powers of two): the
    index is floor((e + half) 2^p / (2 half)) with the tie rule of (13) (a boundary goes to
    the upper cell, the upper edge to the top cell, an e outside the box to the nearest
    cell), and the residual is the exact difference rounded once (Python's integer true
    division rounds correctly), so it keeps its own relative precision for any p.
    """
    en, ed = float(e).as_integer_ratio()
    hn, hd = float(half).as_integer_ratio()
    two_p = 1 << p
    # (e + half) 2^p / (2 half) = (en hd + hn ed) 2^p / (2 hn ed), hn > 0
    i = min(max(((en * hd + hn * ed) << p) // (2 * hn * ed), 0), two_p - 1)
    # e − half m / 2^p = (en hd 2^p − hn ed m) / (ed hd 2^p)
    return i, (((en * hd) << p) - hn * ed * (2 * i + 1 - two_p)) / ((ed * hd) << p)
