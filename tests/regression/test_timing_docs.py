"""The timing scheme's numbers the docs state (docs/theory/timing-scheme.md, docs/compare.md,
README): design constants, the two ends of the delay interval, and the clock requirement."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import bitrate_etc as be
from bitrate_etc.channel import UnknownDelay
from bitrate_etc.coding import _timing_math as tm

ROOT = Path(__file__).resolve().parents[2]
EXP = ROOT / "examples" / "timing" / "paper-uniform-1ms.toml"


def _paper(nu: float) -> be.Design:
    exp = be.load_experiment(EXP).with_updates(
        {
            "disturbance.nu": nu,
            "disturbance.signal": "rotating" if nu else "zero",
            "simulation.trigger": "finite",
            "quantizer.kind": "hypercube",
            "channel.delay": 0.0,
            "channel.delay_bound": None,
        }
    )
    return be.design_from_experiment(exp)


def test_the_guarantee_and_the_disturbance_cost() -> None:
    v0 = tm.value_of_timing(_paper(0.0), [1e-3])[0]
    assert round(v0["ratio_worst"], 4) == 0.2347 and round(v0["ratio"], 4) == 0.2100
    assert v0["bits"] == 2 and v0["zoom_bits"] == 25
    v1 = tm.value_of_timing(_paper(0.01), [1e-3])[0]
    assert round(v1["ratio"], 2) == 39.06 and round(v1["ratio_worst"], 2) == 42.63
    assert round(v1["ratio"] / v0["ratio"]) == 186


def test_both_ends_of_the_delay_interval_keep_the_guarantee() -> None:
    exp = be.load_experiment(EXP).with_updates({"simulation.horizon": 30.0})
    for pattern in ("zero", "worst"):
        r = be.simulate(exp.with_updates({"channel.delay": pattern}))
        assert r.success, (pattern, r.message)
        assert all(m.ok for m in r.monitors)
        assert r.summary.total_bits / float(r.design.necessary_bits(r.horizon)) < 1.0
    assert UnknownDelay(1e-3, "zero").sampler(None)(5) == 0.0


def test_bytes_on_the_wire_are_whole_bytes_of_the_payload() -> None:
    r = be.simulate(be.load_experiment(EXP).with_updates({"simulation.horizon": 30.0}))
    for t in r.transmissions:
        assert len(t.packet) // 2 == (t.bits + 7) // 8


@pytest.mark.parametrize("factor", [1.02, 1.05])
def test_delays_beyond_gamma_break_the_per_packet_bounds(factor: float) -> None:
    """Reception times are exact and Δ_k ≤ γ: a delay 2 % or 5 % above γ is caught."""
    design = be.design_from_experiment(be.load_experiment(EXP))
    late = dataclasses.replace(design, channel=UnknownDelay(factor * 1e-3, "worst"))
    r = be.simulate(late, horizon=30.0)
    assert not next(m for m in r.monitors if m.name == "threshold_residual").ok
