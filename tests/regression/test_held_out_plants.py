"""The failures a held-out campaign found on plants the project's generator did not draw
(fast modes, n up to 8, many inputs, sampled sensing): each refused, stopped or run as the
paper says, never an internal error (docs/reliability.md)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc import bounds as bd
from bitrate_etc.errors import InfeasibleDesign
from bitrate_etc.paper import scenario_path

ROOT = Path(__file__).resolve().parents[2]


def _w_negative(kind: str) -> be.Experiment:
    """a = 2 with beta_fraction = 0.6: W = (1 - a beta_fraction) lambda_m(Q)/lambda_M(P) < 0."""
    return be.load_experiment(scenario_path("delayed-sim1")).with_updates(
        {
            "performance.a": 2.0,
            "performance.beta_fraction": 0.6,
            "channel.T_M": "auto",
            "channel.delay": "T_M",
            "quantizer.kind": kind,
        }
    )


@pytest.mark.parametrize("kind", ["hypercube", "modal"])
@pytest.mark.parametrize("strict", [True, False])
def test_w_not_positive_is_refused_before_T_M_is_chosen(kind: str, strict: bool) -> None:
    # the modal scheme's T_M = "auto" probed Gamma1 with eps(t0) < 0 (c < 0 from W < 0)
    with pytest.raises(InfeasibleDesign, match=r"W = .* is not positive") as info:
        be.design_from_experiment(_w_negative(kind), strict=strict)
    assert info.value.parameter == "performance.beta"
    assert info.value.rule == "(15a)"


def test_phi_and_T_star_beyond_binary64_are_infinite() -> None:
    # theta tau past 709: expm1 overflowed inside T*'s bracket search
    k = be.design_from_experiment(be.load_experiment(scenario_path("inst-p12"))).constants
    assert bd.phi(k, 200.0, 2.0**-12) == math.inf  # was nan: 0 * inf with c2 = 0
    assert bd.phi(k, 1e4, 2.0**-12) == math.inf
    assert bd.expm1_over(k.theta, 1e4) == math.inf
    assert 0.0 < bd.T_star(k) < math.inf


def test_sampled_sensor_never_fires_twice_at_one_instant() -> None:
    # a sensor that samples once (h = 1e308) fired 175 times at t = 0, then violated
    exp = be.load_experiment(scenario_path("inst-p12")).with_updates(
        {"simulation.sensor_period": 1e308}
    )
    r = be.simulate(exp)
    assert r.status == "stopped"
    assert [m.name for m in r.monitors if not m.ok] == ["sensor_period"]
    assert r.summary.count == 1
    assert "simulation.sensor_period" in r.message


@pytest.mark.parametrize("kind", ["hypercube", "modal"])
def test_sampled_bounded_trigger_progresses_or_stops(kind: str) -> None:
    exp = be.load_experiment(scenario_path("inst-p12")).with_updates(
        {"simulation.sensor_period": 0.6, "simulation.horizon": 20.0, "quantizer.kind": kind}
    )
    r = be.simulate(exp)
    times = np.array([t.t for t in r.transmissions])
    assert r.status in ("success", "stopped")
    assert np.all(np.diff(times) > 0)


def _timing(**updates: object) -> be.Experiment:
    return be.load_experiment(ROOT / "examples/timing/paper-uniform-1ms.toml").with_updates(
        dict(updates)
    )


def test_timing_beyond_its_limit_is_refused_not_strict_too() -> None:
    # gamma = 3 s leaves no zoom allocation: the block code had lengths (0, 0) (Kraft)
    exp = _timing(**{"channel.delay_bound": 3.0, "initial.x0": [1e-3, -1e-3]})
    for strict in (True, False):
        with pytest.raises(InfeasibleDesign) as info:
            be.design_from_experiment(exp, strict=strict)
        assert info.value.parameter is not None


def test_timing_run_past_max_transmissions_is_refused_before_it_starts() -> None:
    exp = _timing(**{"simulation.horizon": 40.0})
    d = be.design_from_experiment(exp)
    most = d.coding.max_transmissions(40.0)
    r = be.simulate(exp)
    assert r.status == "success"
    assert r.summary.count <= most  # the bound holds on the run
    with pytest.raises(InfeasibleDesign, match=r"simulation\.max_transmissions") as info:
        be.simulate(exp.with_updates({"simulation.max_transmissions": int(most) - 1}))
    assert info.value.parameter == "simulation.max_transmissions"


def test_sampled_sensor_never_fires_at_each_reception() -> None:
    # delayed trigger, Delta_k = T_M = 8.15e-6 s, sensor period 0.1 s (campaign seed 2027):
    # the grid restarts at r_k and the crossing lay within a period of it, so the sensor
    # fired at every r_k with 0-bit packets, every T_M (the cap of 400 stopped it before)
    exp = be.load_experiment(ROOT / "examples/reliability/sampled-delayed-modal.toml")
    r = be.simulate(exp.with_updates({"simulation.max_transmissions": 400}))
    assert r.status == "stopped"
    assert [m.name for m in r.monitors if not m.ok] == ["sensor_period"]
    assert r.summary.count == 3 and r.transmissions[-1].bits == 0
    assert "the reception at r = " in r.message and "simulation.sensor_period" in r.message


def test_timing_zoom_at_binary64_resolution_is_refused() -> None:
    """The zoom packet needed 52 bits per coordinate: the rounding of the modal
    coordinates exceeded its cells, the first event came at once and the residual after
    the decoder's jump read 2.8e8 times its bound (a violation). Refused now, naming the
    scheme, with the numbers (examples/reliability/timing-precision-3state.toml)."""
    exp = be.load_experiment(ROOT / "examples" / "reliability" / "timing-precision-3state.toml")
    rule = r"binary64 leaves in the block.s coordinates"
    with pytest.raises(InfeasibleDesign, match=rule) as info:
        be.design_from_experiment(exp)
    assert info.value.parameter == "quantizer.kind"
    assert "9.39e-13" in str(info.value)  # the cells, with the numbers


@pytest.mark.parametrize(
    ("trigger", "kind"),
    [
        ("bounded", "hypercube"),
        ("delayed", "hypercube"),
        ("delayed", "modal"),
        ("bounded", "modal"),
    ],
)
@pytest.mark.parametrize("event_rtol", [1e-12, 1e-14])
def test_error_on_its_bound_stays_in_the_guarded_box(
    trigger: str, kind: str, event_rtol: float
) -> None:
    """n = 1 with a constant disturbance: (12) is attained and the error reaches d_e up to
    rounding at every transmission, with 49 bits per coordinate. With cells cut from
    [-d_e, d_e] the error left its box at the 25th (examples/reliability/
    edge-constant-1state.toml, campaign seed 2066): a ZeroDivisionError, V/V_d = 1.009."""
    updates: dict[str, object] = {
        "simulation.trigger": trigger,
        "quantizer.kind": kind,
        "simulation.event_rtol": event_rtol,
    }
    if trigger == "delayed":
        updates |= {"channel.delay": 0.0, "channel.T_M": "auto"}
    exp = be.load_experiment(ROOT / "examples/reliability/edge-constant-1state.toml")
    r = be.simulate(exp.with_updates(updates))
    assert r.success, r.message
    assert [m.name for m in r.monitors if not m.ok] == []
    assert len(r.transmissions) > 25
    assert {t.bits for t in r.transmissions} == {49}


def test_p_not_positive_definite_gates_the_design(monkeypatch: pytest.MonkeyPatch) -> None:
    """P of (6) not positive definite as computed: a non-strict design stops at the
    P_positive_definite gate (rule (6)) instead of taking √λm(P) in c and V0 of (15b), a
    ValueError (wide campaign seed 2077, the generator's non-strict V0 probe)."""
    from bitrate_etc import calculator as calc

    not_definite = np.diag([1.0, -1.0])
    monkeypatch.setattr(calc.Quantities, "P", property(lambda self: not_definite))
    exp = be.load_experiment(scenario_path("inst-p12"))
    for strict in (True, False):
        with pytest.raises(InfeasibleDesign, match="P of \\(6\\), solved in binary64") as info:
            be.design_from_experiment(exp, strict=strict)
        assert info.value.parameter == "controller" and info.value.rule == "(6)"


def test_unreachable_modes_at_zero_are_refused_strict_or_not() -> None:
    """Two modes of A at 0 that B does not reach, left within rounding of 0 by the gain
    (examples/reliability/unreachable-zero-7state.toml): refused, strict or not, by
    whichever check the rounding reaches first (the LQR solve, the PBH test, A + BK
    Hurwitz or P of (6) positive definite: it depends on the BLAS kernel), never by an
    internal error."""
    exp = be.load_experiment(ROOT / "examples/reliability/unreachable-zero-7state.toml")
    for strict in (True, False):
        with pytest.raises(InfeasibleDesign) as info:
            be.design_from_experiment(exp, strict=strict)
        assert info.value.parameter in ("plant", "controller.lqr", "controller.K", "controller")
