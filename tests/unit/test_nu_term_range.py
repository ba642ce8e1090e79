"""The ν-term of the common bound beyond binary64: where a run stops, never an OverflowError.

A campaign plant (``examples/reliability/modal-range-4state.toml``: a 4x4 Jordan cluster in
bad units, the modal block's log-norm μ_g = 494, ν = 0.01, the finite trigger) took the
modal bound ν_g (e^{μ_g τ} − 1)/μ_g past binary64 at τ = 1.44 s, before V reached V_d:
``math.expm1`` raised inside the detector (an internal error of the campaign).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import bitrate_etc as be
from bitrate_etc import bounds as bd

EXAMPLE = Path(__file__).resolve().parents[2] / "examples/reliability/modal-range-4state.toml"


@pytest.mark.parametrize(
    ("nu", "rate"),
    [(0.01, 493.93), (1e-300, 1e6), (2.0, 1e-9), (1.0, 1e-300), (1e-200, 1.0), (3.0, 0.0)],
)
def test_nu_term_end_is_where_the_term_reaches_its_limit(nu: float, rate: float) -> None:
    tau = bd.nu_term_end(nu, rate)
    assert 0.0 < tau < math.inf
    assert bd.nu_term(nu, rate, tau) == pytest.approx(bd.NU_TERM_MAX, rel=1e-9)
    assert bd.nu_term(nu, rate, 0.999 * tau) < bd.NU_TERM_MAX


def test_nu_term_end_is_infinite_where_the_term_stays_in_range() -> None:
    assert bd.nu_term_end(0.0, 500.0) == math.inf  # no disturbance
    assert bd.nu_term_end(1.0, -2.0) == math.inf  # a stable rate: the term stays below 1/2
    tau = bd.nu_term_end(1e300, -1e-200)  # a stable rate whose limit ν/|rate| is beyond it
    assert bd.nu_term(1e300, -1e-200, tau) == pytest.approx(bd.NU_TERM_MAX, rel=1e-9)


def test_nu_term_beyond_binary64_is_infinite_not_an_error() -> None:
    assert bd.nu_term(0.01, 493.93, 1.5) == math.inf  # math.expm1 raised OverflowError here


@pytest.mark.parametrize("kind", ["modal", "hypercube"])
def test_the_campaign_plant_stops_where_its_bound_leaves_range(kind: str) -> None:
    exp = be.load_experiment(EXAMPLE).with_updates({"quantizer.kind": kind})
    design = be.design_from_experiment(exp)
    tau, what = design.coding.range_end()
    assert tau < 1.44  # before the term overflowed (modal) and before V reaches V_d
    r = be.simulate(exp)  # an OverflowError before
    assert r.status == "stopped"
    assert [m.name for m in r.monitors if not m.ok] == ["binary64_range"]
    assert r.summary.count == 0
    assert float(r.trajectory.t[-1]) == pytest.approx(design.t0 + tau, rel=1e-12)
    assert what in r.message
    assert "`disturbance.nu`" in r.message and "2^500" in r.message
    assert ("mu_g = 493.933" in r.message) == (kind == "modal")
