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
* the **ensemble** reaches, on this side, its least run ``x_(1)`` and Tukey's outer fence
  ``Q1 - 3 IQR`` (:func:`outer_fence`: beyond it a value is "far out" of the distribution
  the quartiles describe, Tukey 1977), whichever is farther. The quartiles have a small
  sampling error (a few percent of the IQR at n = 200), where the least run or a bound
  extrapolated from the few least runs has a large one: the least inter-transmission
  times are set by rare close pairs of events, a tail heavier than an exponential model
  of the spacings assumes (measured on a 600-run ensemble of Section VI, docs/numerics.md).

A value ``v`` is then (:class:`Position`):

* ``inside`` the central range when ``v >= x_(u)``: every sample of this size is likely to
  put it there;
* ``outside`` the ensemble when ``v`` lies beyond both the least run and the outer
  fence: no run of the loop is likely to give it;
* ``at the edge`` of the ensemble in between: in its tails, or beyond its least run but
  within the fence. :class:`Placement` says which.

A published value that stands for an interval (its printed digits) is placed at the point
of that interval nearest the median. Every threshold is a rank or a spacing, so the verdict
does not depend on the unit of the values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

__all__ = [
    "CENTRAL",
    "CONFIDENCE",
    "FENCE",
    "RARE",
    "Placement",
    "Position",
    "Share",
    "outer_fence",
    "place",
    "quantile_ranks",
    "share",
    "share_interval",
]

#: The central range whose edges are judged: 95 %, from the 2.5 % to the 97.5 % quantile.
CENTRAL = 0.95
#: The confidence of the order-statistic interval of each edge of the central range, and of
#: the interval of a share (:func:`share_interval`).
CONFIDENCE = 0.99
#: Tukey's outer fence, in interquartile ranges beyond the quartile (:func:`outer_fence`).
FENCE = 3.0


def _pct(share: float) -> str:
    return f"{100 * share:g} %"


class Position(StrEnum):
    """Where a value falls in an ensemble (see the module's docstring)."""

    INSIDE = "inside"
    EDGE = "edge"
    OUTSIDE = "outside"

    @property
    def phrase(self) -> str:
        """The report's words for it."""
        return {
            Position.INSIDE: f"inside the central {_pct(CENTRAL)} range",
            Position.EDGE: "at the edge of the ensemble",
            Position.OUTSIDE: "outside the ensemble",
        }[self]


def _binom_pmf(n: int, p: float) -> list[float]:
    """P(B = i), i = 0..n, for B ~ Binomial(n, p), from logarithms (no overflow for any n)."""
    if p <= 0.0 or p >= 1.0:
        return [float(i == (0 if p <= 0.0 else n)) for i in range(n + 1)]
    lp, lq, ln = math.log(p), math.log1p(-p), math.lgamma(n + 1)
    return [
        math.exp(ln - math.lgamma(i + 1) - math.lgamma(n - i + 1) + i * lp + (n - i) * lq)
        for i in range(n + 1)
    ]


def _binom_cdf(k: int, n: int, p: float) -> float:
    """P(B <= k) for B ~ Binomial(n, p)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    return min(1.0, math.fsum(_binom_pmf(n, p)[: k + 1]))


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
    below = [0.0]  # below[r] = P(B <= r - 1), r = 0..n
    for x in _binom_pmf(n, q)[:n]:
        below.append(min(1.0, below[-1] + x))
    lower = [r for r in range(1, n + 1) if below[r] <= a]
    upper = [r for r in range(1, n + 1) if 1.0 - below[r] <= a]
    return (max(lower) if lower else 1), (min(upper) if upper else n)


def outer_fence(x: Sequence[float], fence: float = FENCE) -> float:
    """Tukey's outer fence below the sorted sample ``x``: ``Q1 - fence (Q3 - Q1)``, the
    quartiles being values of the sample (inverted CDF)."""
    n = len(x)
    if n == 0:
        return math.nan
    q1, q3 = x[math.ceil(0.25 * n) - 1], x[math.ceil(0.75 * n) - 1]
    return float(q1 - fence * (q3 - q1))


def share_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Clopper-Pearson interval of the share of runs on which a statement holds, from
    ``k`` of ``n``: the shares ``p`` with ``P(B >= k) > a`` and ``P(B <= k) > a`` for
    ``B ~ Binomial(n, p)``, ``a = (1 - confidence) / 2``.

    Its ends are quantiles of beta distributions (``P(B >= k) = I_p(k, n - k + 1)``, the
    regularized incomplete beta function), inverted by :func:`scipy.special.betaincinv`.
    """
    from scipy.special import betaincinv

    if not 0 <= k <= n or n < 1:
        raise ValueError(f"a share needs 0 <= k <= n and n >= 1; got k = {k}, n = {n}")
    a = (1.0 - confidence) / 2.0
    low = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, a))
    high = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1.0 - a))
    return low, high


class Share(StrEnum):
    """How often a statement about one run holds over the ensemble, judged against
    :data:`RARE` with the share's interval (:func:`share_interval`)."""

    CLEAR = "clear"
    EDGE = "edge"
    RARE = "rare"

    @property
    def phrase(self) -> str:
        """The report's words for it."""
        return {
            Share.CLEAR: f"holds on more than {_pct(RARE)} of the runs",
            Share.EDGE: f"holds on about {_pct(RARE)} of the runs (at the edge)",
            Share.RARE: f"holds on fewer than {_pct(RARE)} of the runs",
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
    #: how far the ensemble reaches on this side: its least run or its outer fence
    #: (:func:`outer_fence`), whichever is farther
    end_bound: float

    @property
    def detail(self) -> str:
        """Where within its class, in words."""
        if self.position is Position.INSIDE:
            return self.position.phrase
        if self.position is Position.OUTSIDE:
            return (
                f"outside the ensemble ({self.side} every run and its outer fence, "
                f"{self.end_bound:.5g})"
            )
        # one wording whatever the count, so that a page masking the numbers reads the same
        return (
            f"at the edge: {self.side} the central {_pct(CENTRAL)} range; runs beyond it: "
            f"{self.beyond}; reach of the ensemble {self.end_bound:.5g}"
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
    end = min(x[0], outer_fence(x))
    if v >= x[u - 1]:
        pos = Position.INSIDE
    elif v >= end:
        pos = Position.EDGE
    else:
        pos = Position.OUTSIDE
    edge = sorted((sign * x[l - 1], sign * x[u - 1]))
    return Placement(pos, side, sum(t < v for t in x), (edge[0], edge[1]), sign * end)
