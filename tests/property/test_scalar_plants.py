"""Scalar plants: the hypercube bound (12) is attained exactly, the hardest case for binary64.

For n = 1 (and a diagonal A) ‖e^{Aτ}‖∞ is attained by the error itself, so x_e/d_e stays
constant between transmissions and each transmission shifts p bits out of the state's
relative position in its box (docs/numerics.md, "exactly tight hypercube bounds").
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from strategies import designs

import bitrate_etc as be


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(designs(n_min=1, n_max=1))
def test_scalar_runs_keep_every_guarantee(design: be.Design) -> None:
    r = be.simulate(design, horizon=30.0, grid=100)
    assert r.success, r.message
    assert all(m.ok for m in r.monitors)
