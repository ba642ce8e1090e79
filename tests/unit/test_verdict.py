"""Where a value falls in an ensemble, with the ensemble's sampling error."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bitrate_etc.verdict import (
    Position,
    Share,
    _binom_cdf,
    outer_fence,
    place,
    quantile_ranks,
    share,
    share_interval,
)


@given(st.integers(1, 400), st.floats(0.01, 0.99), st.sampled_from([0.9, 0.95, 0.99]))
@settings(max_examples=60, deadline=None)
def test_quantile_ranks_cover_the_quantile(n: int, q: float, confidence: float) -> None:
    """P(x_(l) <= ξ_q <= x_(u)) >= P(l <= B <= u - 1), and each end leaves out at most
    (1 - confidence) / 2 unless it is the sample's extreme."""
    l, u = quantile_ranks(n, q, confidence)
    a = (1 - confidence) / 2
    assert 1 <= l <= u <= n
    if l > 1:
        assert _binom_cdf(l - 1, n, q) <= a + 1e-12
    if u < n:
        assert 1 - _binom_cdf(u - 1, n, q) <= a + 1e-12


def test_quantile_ranks_of_the_reproduction() -> None:
    assert quantile_ranks(300, 0.025, 0.99) == (2, 16)
    assert quantile_ranks(100, 0.5, 0.95) == (40, 61)


@pytest.mark.parametrize(("k", "n"), [(0, 10), (1, 10), (60, 100), (193, 300), (300, 300)])
def test_share_interval_is_clopper_pearson(k: int, n: int) -> None:
    """Each end leaves out (1 - confidence) / 2 of the binomial's mass on its side, summed
    from the binomial's terms (not from the beta function the interval is computed with)."""
    lo, hi = share_interval(k, n, 0.99)
    assert 0.0 <= lo < k / n + 1e-12 and k / n - 1e-12 < hi <= 1.0
    if k > 0:  # P(B >= k | p = lo) = a
        assert 1.0 - _binom_cdf(k - 1, n, lo) == pytest.approx(0.005, rel=1e-6)
    else:
        assert lo == 0.0
    if k < n:  # P(B <= k | p = hi) = a
        assert _binom_cdf(k, n, hi) == pytest.approx(0.005, rel=1e-6)
    else:
        assert hi == 1.0


def test_shares() -> None:
    assert share(150, 300) is Share.CLEAR
    assert share(0, 300) is Share.RARE
    assert share(0, 1) is Share.EDGE  # one run that fails says little
    assert share(15, 300) is Share.EDGE


def test_outer_fence() -> None:
    x = sorted(float(v) for v in range(1, 101))  # Q1 = 25, Q3 = 75
    assert outer_fence(x) == 25 - 3 * 50
    assert math.isnan(outer_fence([]))


@given(
    st.lists(st.integers(-(10**6), 10**6), min_size=3, max_size=60),
    st.integers(-2 * 10**6, 2 * 10**6),
    st.sampled_from([0.25, 0.5, 2.0, 1024.0]),
    st.integers(-1000, 1000),
)
@settings(max_examples=100, deadline=None)
def test_the_verdict_does_not_depend_on_units_nor_on_the_side(
    values: list[int], value: int, scale: float, shift: int
) -> None:
    """An affine change of units (exact here: integers, powers of 2) leaves the verdict as
    it is; the mirror image (every value negated) gives the same verdict on the other
    side."""
    x = [float(v) for v in values]
    base = place(x, float(value))
    moved = place([scale * v + shift for v in x], scale * value + shift)
    assert moved.position is base.position and moved.beyond == base.beyond
    mirrored = place([-v for v in x], -float(value))
    median = sorted(x)[(len(x) - 1) // 2]
    if value != median and -value != sorted(-v for v in x)[(len(x) - 1) // 2]:
        assert mirrored.position is base.position


def test_positions_over_a_known_distribution() -> None:
    """Over samples of 300 from a normal law: its median is always inside, a value 6 sigma
    out is always outside, one at the 0.3 % quantile is at the edge, whatever the sample."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        x = rng.normal(size=300).tolist()
        assert place(x, 0.0).position is Position.INSIDE
        assert place(x, -6.0).position is Position.OUTSIDE
        assert place(x, 6.0).position is Position.OUTSIDE
        p = place(x, -2.75)
        assert p.position is Position.EDGE and p.side == "below"
    # a resolution reaching into the range counts: the printed digits' interval
    x = list(range(100))
    assert place(x, -1.0).position is Position.EDGE
    assert place(x, -1.0, resolution=20.0).position is Position.INSIDE


def test_detail_words() -> None:
    x = [float(v) for v in range(1, 301)]
    assert place(x, 2.5).detail.startswith(
        "at the edge: below the central 95 % range; runs beyond it: 2;"
    )
    assert place(x, 2.5).beyond == 2
    assert place(x, 0.5).detail.startswith(
        "at the edge: below the central 95 % range; runs beyond it: 0;"
    )
    assert place(x, -1000.0).detail.startswith("outside the ensemble (below every run")
    assert place(x, 1000.0).side == "above"
    assert place([], 1.0).position is Position.OUTSIDE
