"""V = x'Px rounds by up to γ_k |x|ᵀ|P||x|: the detector's margin and the monitor take it.

A campaign plant (``examples/reliability/modal-cancel-5state.toml``: κ(P) = 4e7, the finite
trigger with the modal quantizer) reached an event at a state along P's small eigenvectors
with entries up to 947: |x|ᵀ|P||x| / xᵀPx = 5.7e5, and xᵀPx rounded by 3.6e-11 of itself.
The performance monitor read V/V_d = 1 + 2.4e-11 on that grid row against a fixed 1e-12;
the exact xᵀPx of the state was 1 − 1.2e-11 of V_d (the trigger was not late), but the
certificate's margin, 1e-13 of V_d, did not cover that rounding either. On another
(``examples/reliability/finite-late-3state.toml``: κ(P) = 3e6, the finite trigger with the
hypercube, the batched detector) it did not: the detector's xᵀPx read 1 − 2.3e-12 of V_d
at an event whose exact xᵀPx was 1 + 3.9e-12 of it (a late trigger).
"""

from __future__ import annotations

import itertools
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc._linalg import quadratic_form_rounding, row_sums
from bitrate_etc.disturbance import ZeroDisturbance
from bitrate_etc.flow import LinearFlow

EXAMPLES = Path(__file__).resolve().parents[2] / "examples/reliability"
EXAMPLE = EXAMPLES / "modal-cancel-5state.toml"
#: the state at the event t = 7.4646 of the run before the fix (its grid row's V/V_d - 1
#: read 2.4e-11)
X_EVENT = [-946.6823156347971, 109.87118569300584, 396.1615376309463, 15.785559807528614]
X_EVENT.append(-747.851893943682)


def _exact_V(x: np.ndarray, P: np.ndarray) -> Fraction:
    xs = [Fraction(float(v)) for v in x]
    n = len(xs)
    return sum(
        (xs[i] * Fraction(float(P[i, j])) * xs[j] for i in range(n) for j in range(n)),
        Fraction(0),
    )


def _design() -> be.Design:
    return be.design_from_experiment(be.load_experiment(EXAMPLE))


def test_the_rounding_bound_holds_and_exceeds_the_old_fixed_tolerance() -> None:
    d = _design()
    P, n = d.P, d.n
    x = np.array(X_EVENT)
    exact = _exact_V(x, P)
    # the monitor's rows: row_sums((x P) * x), 2n roundings per term
    row_V = float(row_sums((x[None, :] @ P) * x[None, :])[0])
    bound = float(quadratic_form_rounding(x, np.abs(P), 2 * n))
    assert abs(Fraction(row_V) - exact) <= Fraction(bound)
    assert bound > 1e-12 * float(exact)  # 1e-12 of V_d (about V here) did not cover it
    # the detector's (z ⊗ z)·vec(C'PC), with its own bound
    flow = LinearFlow(d, ZeroDisturbance(n))
    z = np.concatenate([x, np.zeros(n)])
    p = flow.point(7.0, z, np.eye(n), d.coding.initial(1.0), 7.0)
    assert p.Vr > 1e-12 * float(exact)
    assert abs(Fraction(p.V) - exact) <= Fraction(p.Vr)


@pytest.mark.parametrize("name", ["modal-cancel-5state", "finite-late-3state"])
def test_every_event_is_below_V_d_by_its_rounding_bound(name: str) -> None:
    exp = be.load_experiment(EXAMPLES / f"{name}.toml")
    d = be.design_from_experiment(exp)
    r = be.simulate(exp)
    # were performance violations: 1 + 2.4e-11 and 1 + 5.1e-12 on a grid row
    assert all(m.ok for m in r.monitors)
    tr = r.trajectory
    pre = [i for i, ph in enumerate(tr.phase) if ph == "pre"]
    assert len(pre) == r.summary.count == len(r.transmissions)
    absP = np.abs(d.P)
    for tx, i in zip(r.transmissions, pre, strict=True):
        assert tx.r == tx.t == float(tr.t[i])  # the finite trigger, Δ_k = 0: the event state
        x = np.asarray(tr.x[i])
        Vr = float(quadratic_form_rounding(x, absP, d.n * d.n + 1))
        assert tx.b <= 1.0 - Vr / tx.Vd  # the margin covers the rounding of V
        assert _exact_V(x, d.P) < Fraction(float(tr.Vd[i]))  # 1 + 3.9e-12 of it, late
    assert r.status == "success"


def test_an_event_at_the_margin_is_left_after_the_jump() -> None:
    """The same plant with the hypercube (the batched detector): the event at t = 1.6591 sat
    at V/V_d = 1 − 4.87e-9, just inside a margin of 4.84e-9 (twice the rounding bound of
    V); the point after x̂'s jump summed xᵀPx in another order, 5e-11 of V higher, and no
    step from it could be certified: the finite trigger fired again at that instant until
    the box underflowed (1000 packets, then a ZeroDivisionError). x does not jump, so the
    post point keeps the event point's V (kernel.post_point)."""
    exp = be.load_experiment(EXAMPLE).with_updates({"quantizer.kind": "hypercube"})
    r = be.simulate(exp)
    assert r.status == "success", r.message
    times = [tx.t for tx in r.transmissions]
    assert len(times) < 20 and all(b > a for a, b in itertools.pairwise(times))
