"""Where a value falls in an ensemble of runs, decided with the ensemble's sampling error.

An ensemble of ``n`` runs is a sample: another machine (another BLAS kernel, another
rounding) draws another sample of the same distribution, and its quantiles and extremes
fall elsewhere. A verdict read at the exact edge of one sample ("inside the 5-95 % range",
"outside the ensemble") flips when the value lies near that edge. Here each edge is
replaced by the values it can take over another sample of the same size, and a value
within that uncertainty is reported *at the edge* of the ensemble, not on one side of it.

On each side of the median (the low side shown; the high side is its mirror image), with
``x_(1) <= ... <= x_(n)`` the sorted sample:

* the **central range** of the distribution, [ξ_q, ξ_(1-q)] with ``q = (1 - CENTRAL) / 2``
  (2.5 %), has on this side the edge ξ_q, whose distribution-free confidence interval
  (:data:`CONFIDENCE`) is ``[x_(l), x_(u)]`` (:func:`quantile_ranks`: binomial order
  statistics);
* the **end** of the distribution lies, at level :data:`ALPHA`, at or above
  ``x_(1) - c (x_(j) - x_(1))`` (:func:`endpoint_bound`: near an end where the density is
  positive, the distance of ``x_(1)`` to the end and the spacings up to ``x_(j)`` are
  asymptotically independent exponentials; ``j = 2`` is Robson and Whitlock's interval).
  ``j`` is :func:`extreme_rank`: another sample of ``n`` has its least value above
  ``x_(j)`` with probability at most :data:`ALPHA`.

A value ``v`` is then (:class:`Position`):

* ``inside`` the central range when ``v >= x_(u)``: every sample of this size is likely to
  put it there;
* ``outside`` the ensemble when ``v`` lies below the end's bound: no sample is likely to
  reach it;
* ``at the edge`` of the ensemble in between: in the tails, or beyond the least run by
  less than the sampling error of the ensemble's end. :class:`Placement` says which.

A published value that stands for an interval (its printed digits) is placed at the point
of that interval nearest the median. Every threshold is a rank or a spacing, so the verdict
does not depend on the unit of the values.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum

__all__ = [
    "ALPHA",
    "CENTRAL",
    "CONFIDENCE",
    "RARE",
    "Placement",
    "Position",
    "Share",
    "endpoint_bound",
    "extreme_rank",
    "place",
    "quantile_ranks",
    "share",
    "share_interval",
]

#: The central range whose edges are judged: 95 %, from the 2.5 % to the 97.5 % quantile.
CENTRAL = 0.95
#: The confidence of the order-statistic interval of each edge of the central range.
CONFIDENCE = 0.95
#: The level of the bound of the distribution's end (:func:`endpoint_bound`).
ALPHA = 0.05


class Position(StrEnum):
    """Where a value falls in an ensemble (see the module's docstring)."""

    INSIDE = "inside"
    EDGE = "edge"
    OUTSIDE = "outside"

    @property
    def phrase(self) -> str:
        """The report's words for it."""
        return {
            Position.INSIDE: f"inside the central {CENTRAL:.0%} range",
            Position.EDGE: "at the edge of the ensemble",
            Position.OUTSIDE: "outside the ensemble",
        }[self]


def _binom_cdf(k: int, n: int, p: float) -> float:
    """P(B <= k) for B ~ Binomial(n, p) (exact sum; n is an ensemble size)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    return math.fsum(math.comb(n, i) * p**i * (1.0 - p) ** (n - i) for i in range(k + 1))


def quantile_ranks(n: int, q: float, confidence: float = CONFIDENCE) -> tuple[int, int]:
    """The ranks ``(l, u)`` (1-based) of the distribution-free confidence interval
    ``[x_(l), x_(u)]`` of the population's ``q``-quantile from a sample of ``n``.

    With ``B ~ Binomial(n, q)`` the number of values below the quantile,
    ``P(x_(l) <= ξ_q <= x_(u)) >= P(l <= B <= u - 1)``; each end leaves out at most
    ``(1 - confidence) / 2``. Where no rank leaves that little out, the interval ends at the
    extreme (``l = 1`` or ``u = n``).
    """
    if n < 1:
        raise ValueError(f"an ensemble needs at least one value; got n = {n}")
    if not 0.0 < q < 1.0 or not 0.0 < confidence < 1.0:
        raise ValueError(f"q and confidence must lie in (0, 1); got {q}, {confidence}")
    a = (1.0 - confidence) / 2.0
    lower = [r for r in range(1, n + 1) if _binom_cdf(r - 1, n, q) <= a]
    upper = [r for r in range(1, n + 1) if 1.0 - _binom_cdf(r - 1, n, q) <= a]
    return (max(lower) if lower else 1), (min(upper) if upper else n)


def extreme_rank(n: int, alpha: float = ALPHA) -> int:
    """The least rank ``j`` such that another sample of ``n`` from the same distribution
    has its least value above ``x_(j)`` with probability at most ``alpha``.

    That event is "the ``j`` least of the ``2n`` pooled values all come from this sample",
    of probability ``C(n, j) / C(2n, j)`` (about ``2^-j``) for any continuous distribution.
    """
    for j in range(1, n + 1):
        if math.comb(n, j) / math.comb(2 * n, j) <= alpha:
            return j
    return n


def endpoint_bound(x: Sequence[float], alpha: float = ALPHA) -> float:
    """A lower bound, at level ``alpha``, of the end of the distribution that the sorted
    sample ``x`` comes from: ``x_(1) - c (x_(j) - x_(1))`` with ``j`` =
    :func:`extreme_rank` and ``c = alpha^(-1/(j-1)) - 1``.

    Near an end where the density is positive, ``x_(1) - end`` and the ``j - 1`` spacings up
    to ``x_(j)`` are asymptotically independent exponentials of one scale, so
    ``P(x_(1) - end > c (x_(j) - x_(1))) = (1 + c)^-(j-1) = alpha``.
    """
    n = len(x)
    if n < 2:
        return x[0] if n else math.nan
    j = min(n, max(2, extreme_rank(n, alpha)))
    c = alpha ** (-1.0 / (j - 1)) - 1.0
    return float(x[0] - c * (x[j - 1] - x[0]))


def share_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Clopper-Pearson interval of the share of runs on which a statement holds, from
    ``k`` of ``n``: the shares ``p`` with ``P(B >= k) > a`` and ``P(B <= k) > a`` for
    ``B ~ Binomial(n, p)``, ``a = (1 - confidence) / 2``, found by bisection."""
    if not 0 <= k <= n or n < 1:
        raise ValueError(f"a share needs 0 <= k <= n and n >= 1; got k = {k}, n = {n}")
    a = (1.0 - confidence) / 2.0

    def root(f: Callable[[float], float]) -> float:
        lo, hi = 0.0, 1.0  # f increases in p: f(lo) < 0 <= f(hi)
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if f(mid) < 0.0 else (lo, mid)
        return 0.5 * (lo + hi)

    low = 0.0 if k == 0 else root(lambda p: (1.0 - _binom_cdf(k - 1, n, p)) - a)
    high = 1.0 if k == n else root(lambda p: a - _binom_cdf(k, n, p))
    return low, high


class Share(StrEnum):
    """How often a statement about one run holds over the ensemble, judged against
    :data:`RARE` with the share's interval (:func:`share_interval`)."""

    CLEAR = "clear"
    EDGE = "edge"
    RARE = "rare"

    @property
    def phrase(self) -> str:
        return {
            Share.CLEAR: f"holds on more than {RARE:.0%} of the runs",
            Share.EDGE: f"holds on about {RARE:.0%} of the runs (at the edge)",
            Share.RARE: f"holds on fewer than {RARE:.0%} of the runs",
        }[self]


#: A statement of the paper about its run counts as reproduced when it holds on more than
#: this share of the ensemble's runs: the paper's run is then a sample that is not rare.
RARE = 0.05


def share(k: int, n: int) -> Share:
    """:class:`Share` of a statement held on ``k`` of ``n`` runs."""
    low, high = share_interval(k, n)
    if low > RARE:
        return Share.CLEAR
    if high < RARE:
        return Share.RARE
    return Share.EDGE


@dataclass(frozen=True)
class Placement:
    """Where a value falls (:func:`place`), and what decided it on its side of the median."""

    position: Position
    #: ``"below"`` or ``"above"`` the median: the side whose edges were used
    side: str
    #: how many runs lie beyond the value, on its side (0: beyond every run)
    beyond: int
    #: the confidence interval of the central range's edge on this side (low, high)
    range_edge: tuple[float, float]
    #: the bound of the distribution's end on this side (:func:`endpoint_bound`)
    end_bound: float

    @property
    def detail(self) -> str:
        """Where within its class, in words (``"in the tails: 3 of 200 runs beyond it"``)."""
        if self.position is Position.INSIDE:
            return self.position.phrase
        where = f"{self.side} the central {CENTRAL:.0%} range"
        if self.position is Position.OUTSIDE:
            return f"outside the ensemble ({self.side} the bound {self.end_bound:.5g} of its end)"
        if self.beyond > 0:
            return f"at the edge: in the tails, {where} ({self.beyond} runs beyond it)"
        return (
            f"at the edge: {self.side} every run, within the sampling error of the "
            f"ensemble's end ({self.end_bound:.5g})"
        )


def place(values: Sequence[float], value: float, resolution: float = 0.0) -> Placement:
    """Where ``value`` (standing for ``[value - resolution, value + resolution]``) falls in
    the ensemble ``values`` (see the module's docstring). Non-finite values are left out;
    an ensemble with none finite places every value outside."""
    x = sorted(v for v in values if math.isfinite(v))
    n = len(x)
    if n == 0:
        return Placement(Position.OUTSIDE, "below", 0, (math.nan, math.nan), math.nan)
    median = x[(n - 1) // 2]
    v = min(max(median, value - resolution), value + resolution)
    side = "below" if v <= median else "above"
    sign = 1.0 if side == "below" else -1.0
    if side == "above":  # the mirror image: the high side's edges are the low side's
        x = [-t for t in reversed(x)]
        v = -v
    l, u = quantile_ranks(n, (1.0 - CENTRAL) / 2.0)
    end = endpoint_bound(x)
    if v >= x[u - 1]:
        pos = Position.INSIDE
    elif v >= end:
        pos = Position.EDGE
    else:
        pos = Position.OUTSIDE
    edge = sorted((sign * x[l - 1], sign * x[u - 1]))
    return Placement(pos, side, sum(t < v for t in x), (edge[0], edge[1]), sign * end)
