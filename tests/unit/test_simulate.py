"""simulate(): policies, disturbances, channels, monitors and outputs."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc.disturbance import (
    CallableDisturbance,
    ConstantDisturbance,
    Exosystem,
    RandomPiecewiseConstant,
    Rotating,
)
from bitrate_etc.errors import InvalidPolicy
from bitrate_etc.export import write_simulation
from bitrate_etc.paper import scenario_path
from bitrate_etc.triggers import CHANNEL_MARGIN


def exp(name: str = "inst-p12", **updates: object) -> be.Experiment:
    e = be.load_experiment(scenario_path(name))
    return e.with_updates(dict(updates)) if updates else e


def short(name: str = "inst-p12", horizon: float = 8.0, **updates: object) -> be.Experiment:
    return exp(name, **{"simulation.horizon": horizon, "simulation.grid": 400, **updates})


def test_result_structure_and_summary() -> None:
    r = be.simulate(short())
    assert r.success and r.status == "success" and r.flow == "exact"
    s = r.summary
    ts = r.times()
    assert s.count == len(r.transmissions) == ts.size
    assert s.mean_inter_transmission == pytest.approx(np.mean(np.diff(ts)))
    assert s.min_inter_transmission == pytest.approx(np.min(np.diff(ts)))
    assert (
        s.total_bits
        == sum(t.bits for t in r.transmissions)
        == 2 * sum(t.p for t in r.transmissions)
    )
    assert [t.k for t in r.transmissions] == list(range(1, s.count + 1))
    assert all(t.r == t.t for t in r.transmissions)  # instantaneous
    assert {m.name for m in r.monitors} >= {
        "performance",
        "encoding_error",
        "bits",
        "encoder_decoder_sync",
    }
    df = r.to_pandas()
    assert list(df["k"]) == [t.k for t in r.transmissions]
    assert r.trajectory.to_pandas().shape[0] == r.trajectory.t.size


def test_trajectory_rows_grid_and_jumps() -> None:
    r = be.simulate(short(horizon=5.0, **{"simulation.grid": 100}))
    tr = r.trajectory
    flow = [i for i, p in enumerate(tr.phase) if p == "flow"]
    assert len(flow) == 101
    np.testing.assert_allclose(tr.t[flow], np.linspace(0, 5, 101), rtol=0, atol=1e-14)
    assert tr.phase.count("pre") == tr.phase.count("post") == r.summary.count
    for i, p in enumerate(tr.phase):
        if p == "pre":
            assert tr.phase[i + 1] == "post" and tr.t[i + 1] == tr.t[i]
            np.testing.assert_array_equal(tr.x[i], tr.x[i + 1])  # x is continuous
            assert tr.de[i + 1] < tr.de[i]  # d_e jumps down (12b)
    assert np.all(np.diff(tr.t) >= 0)


def test_bit_policy_max_and_schedule() -> None:
    r = be.simulate(short("inst-p20"), bits="max")
    assert all(t.p == 20 for t in r.transmissions)
    r2 = be.simulate(short("inst-p20"), bits=[18, 19])
    ps = [t.p for t in r2.transmissions]
    assert ps[:2] == [18, 19]
    assert all(t.p == max(1, t.p_lower) for t in r2.transmissions[2:])
    assert r.success and r2.success


def test_bit_policy_callable_receives_context() -> None:
    seen: list[be.BitContext] = []

    def policy(ctx: be.BitContext) -> int:
        seen.append(ctx)
        return min(ctx.pbar or 52, ctx.p_lower + 1)

    r = be.simulate(short("inst-p20"), bits=policy)
    assert r.success and len(seen) == r.summary.count
    assert [t.p for t in r.transmissions] == [min(20, c.p_lower + 1) for c in seen]
    assert seen[1].history == (r.transmissions[0].p,)
    ps = tuple(t.p for t in r.transmissions)
    assert [c.history for c in seen] == [ps[:k] for k in range(len(ps))]
    assert all(type(c.history) is tuple for c in seen)


@pytest.mark.parametrize(
    "bad,match",
    [
        (lambda c: c.pbar + 1, "above pbar"),
        (lambda c: 0, "below the lower bound"),
        (lambda c: 2.5, "integer"),
    ],
)
def test_bit_policy_refused(bad, match: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InvalidPolicy, match=match):
        be.simulate(short(), bits=bad)


def test_schedule_above_pbar_is_refused() -> None:
    with pytest.raises(InvalidPolicy, match=r"p_1 = 13.*pbar = 12"):
        be.simulate(short(), bits=[13])


def test_finite_trigger_theorem_IV3() -> None:
    r = be.simulate(short(**{"simulation.trigger": "finite"}))
    assert r.success
    assert all(t.reason == "performance" for t in r.transmissions)
    assert all(t.p == max(1, t.p_lower) for t in r.transmissions)
    assert "bits" not in {m.name for m in r.monitors}  # no channel bound in Theorem IV.3


def test_delayed_reception_and_sync() -> None:
    r = be.simulate(short("delayed-disturbed"))
    assert r.success
    d = r.design
    for t in r.transmissions:
        assert t.r == pytest.approx(t.t + d.T_M, abs=1e-15)
    sync = next(m for m in r.monitors if m.name == "encoder_decoder_sync")
    assert sync.ok and sync.worst <= 1e-9


def test_rate_limited_channel() -> None:
    e = short(
        "delayed-sim1",
        **{"channel.delay": 0.0, "channel.rate_bps": 40_000.0, "channel.latency": 1e-4},
    )
    r = be.simulate(e)
    assert r.success
    for t in r.transmissions:
        assert t.r - t.t == pytest.approx(1e-4 + t.bits / 40_000.0, rel=1e-12)


def test_disturbances_are_exact_and_bounded() -> None:
    d = be.design_from_experiment(short("delayed-disturbed"))
    for dist in (
        Rotating(2, 0.01, 0.5),
        ConstantDisturbance(2, 0.01, [1.0, 1.0]),
        Exosystem(
            [[0.0, 1.0], [-1.0, 0.0]], [[0.01, 0.0], [0.0, 0.01]], [0.6, 0.8], 0.01, horizon=8.0
        ),
        RandomPiecewiseConstant(2, 0.01, 0.3, 8.0, seed=7),
    ):
        r = be.simulate(d, disturbance=dist, horizon=8.0, grid=200)
        assert r.success, (dist.kind, r.message)
        for t in (0.1, 2.0, 5.5):
            assert np.linalg.norm(dist.v(t)) <= 0.01 * (1 + 1e-12)


def test_exosystem_bound_is_checked() -> None:
    with pytest.raises(be.InvalidExperiment, match=r"reaches .* > nu"):
        Exosystem([[0.0, 1.0], [-1.0, 0.0]], np.eye(2), [1.0, 0.0], 0.01)
    # a growing exosystem, e^{0.01 t}: the bound holds up to t = 18.2 (nu = 1.2), so it
    # is checked up to the horizon's end, and the largest value found is e^{0.01 horizon}
    grow = ([[0.01]], [[1.0]], [1.0])
    Exosystem(*grow, 1.2, horizon=18.0)
    with pytest.raises(be.InvalidExperiment, match=r"reaches 1\.20925 > nu = 1\.2 on \[0, 19"):
        Exosystem(*grow, 1.2, horizon=19.0)
    with pytest.raises(be.InvalidExperiment, match=r"reaches nan"):
        Exosystem([[0.0]], [[1.0]], [math.nan], 1.0)


def test_random_disturbance_is_seeded_and_recorded() -> None:
    e = short("delayed-disturbed", **{"disturbance.signal": "random", "disturbance.hold": 0.25})
    r1 = be.simulate(e, seed=11)
    r2 = be.simulate(e, seed=11)
    r3 = be.simulate(e, seed=12)
    assert r1.seed == 11 and r1.disturbance["seed"] == 11
    assert np.array_equal(r1.times(), r2.times())
    assert not np.array_equal(r1.times(), r3.times())
    unseeded = be.simulate(e)
    assert isinstance(unseeded.seed, int)  # drawn, and recorded
    again = be.simulate(e, seed=unseeded.seed)
    assert np.array_equal(again.times(), unseeded.times())


def test_callable_disturbance_is_numerical_and_flagged() -> None:
    d = be.design_from_experiment(short("delayed-disturbed"))
    cd = CallableDisturbance(lambda t: 0.01 * np.array([np.sin(0.5 * t), np.cos(0.5 * t)]), 0.01)
    rn = be.simulate(d, disturbance=cd, horizon=6.0, grid=60)
    rx = be.simulate(d, disturbance=Rotating(2, 0.01, 0.5), horizon=6.0, grid=60)
    assert rn.flow == "numerical" and rn.disturbance["kind"] == "callable"
    assert rn.success
    # the first events agree with the exact flow to the integrator's accuracy (later ones
    # drift apart: quantization amplifies the integrator's 1e-10 differences)
    np.testing.assert_allclose(rn.times()[:2], rx.times()[:2], rtol=0, atol=1e-8)
    np.testing.assert_allclose(rn.times()[:3], rx.times()[:3], rtol=0, atol=1e-6)


def test_monitor_violation_is_loud() -> None:
    """A disturbance beyond the design's nu breaks the guarantee and the run says so."""
    d = be.design_from_experiment(short("delayed-disturbed"))
    big = ConstantDisturbance(2, 3.0, [0.0, 1.0])
    r = be.simulate(d, disturbance=big, horizon=8.0, grid=400)
    assert r.status == "violation" and not r.success
    assert "GUARANTEE VIOLATED" in r.message
    # each failed monitor dates its first violation: the first grid row or event beyond its
    # limit, never after the worst one; a monitor that held has none
    perf = next(m for m in r.monitors if m.name == "performance")
    tr = r.trajectory
    rows = tr.t[tr.b > 1.0 + 1e-12]
    events = [tx.t for tx in r.transmissions if tx.b > 1.0]
    assert perf.first == min([*events, *rows[:1]]) and perf.first <= perf.where
    assert all(m.first is None for m in r.monitors if m.ok)
    failed = {m.name: m for m in r.monitors if not m.ok}
    assert {"performance", "encoding_error", "bits_exist"} <= set(failed)
    xe = failed["encoding_error"]  # the box was lost long before its worst excess
    assert xe.first is not None and xe.where is not None and xe.first < xe.where
    assert failed["bits_exist"].first == failed["bits_exist"].where == tr.t[-1]  # the stop
    with pytest.raises(be.GuaranteeViolated):
        be.simulate(d, disturbance=big, horizon=8.0, grid=400, throw=True)


def test_files_round_trip_exactly(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A reader of trajectory.csv / result.json recomputes what the tool computed."""
    r = be.simulate(short(horizon=4.0, **{"simulation.grid": 50}))
    out = write_simulation(r, tmp_path / "run", ["csv", "netcdf", "mat"])
    data = json.loads((out / "result.json").read_text())
    assert data["summary"]["count"] == r.summary.count
    assert [t["t"] for t in data["transmissions"]] == [t.t for t in r.transmissions]
    assert data["transmissions"][0]["payload"] == r.transmissions[0].payload
    assert data["design"]["P"] == r.design.P.tolist()
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == r.trajectory.t.size
    P = np.array(data["design"]["P"])
    for i in (0, 7, len(rows) - 1):
        x = np.array([float(rows[i]["x1"]), float(rows[i]["x2"])])
        assert float(rows[i]["t"]) == r.trajectory.t[i]
        assert float(rows[i]["V"]) == r.trajectory.V[i]
        assert float(rows[i]["V"]) == pytest.approx(float(x @ P @ x), rel=1e-15)
    assert (out / "transmissions.csv").read_text().count("\n") == r.summary.count + 1
    assert (out / "trajectory.nc").stat().st_size > 0 and (out / "result.mat").stat().st_size > 0


def test_events_sit_just_before_the_crossing() -> None:
    """Notes, item 3: at t_k the trigger is still below its threshold, and 1e-10 later it is not."""
    r = be.simulate(short(horizon=12.0))
    d = r.design
    k = d.constants
    for t in r.transmissions:
        if t.reason == "performance":
            assert t.b < 1.0
            assert t.b > 1.0 - 1e-9
        else:
            h = t.eps_minus / (k.c3 * (1 - t.b) + 1)
            # the channel trigger fires CHANNEL_MARGIN of the size of its terms early
            # (c3 b + c3 + 1 + need ~ 2 c3 + 2 against rho_T(b) ~ 1), and h_ch moves fast
            # near b = 1 (rho_T has slope -c3): 1e-12 s is ~1e-9 in value
            early = CHANNEL_MARGIN * (2.0 * k.c3 + 3.0) * 2.0 + 1e-7
            assert h < 2.0**d.pbar and h > 2.0**d.pbar * (1 - early)
    assert math.isfinite(r.summary.max_performance_ratio) and r.summary.max_performance_ratio < 1


def test_max_transmissions_stops_the_run_loudly() -> None:
    r = be.simulate(short(**{"simulation.max_transmissions": 2}))
    assert r.summary.count == 2 and r.status == "stopped" and not r.success
    assert r.message.startswith("STOPPED at t = ")
    cap = next(m for m in r.monitors if m.name == "transmission_cap")
    assert not cap.ok and "max_transmissions = 2" in cap.message
    # the record ends where the run stopped, at the third event, and holds until there
    assert r.trajectory.t[-1] == cap.where < r.horizon
    assert all(m.ok for m in r.monitors if m.name != "transmission_cap")


def test_a_packet_beyond_the_wire_format_stops_the_run() -> None:
    """The finite trigger bounds nothing: a box 2^300 times c sqrt(V_d) would need more
    bits per coordinate than the header's byte carries; the run stops, clearly."""
    r = be.simulate(short(**{"initial.de0_factor": 1e95, "simulation.trigger": "finite"}))
    assert r.status == "stopped", r.message
    stop = next(m for m in r.monitors if m.name == "wire_format")
    assert "more than the 255 a packet's header carries" in stop.message
    assert r.summary.count == 0


def test_prop_III2_hypothesis_is_reported_not_binding() -> None:
    d = be.build_design(
        be.Plant([[-3.0, 0.0], [0.0, 1.0]], [[1.0], [1.0]]),
        [[0.0, -3.0]],
        np.eye(2),
        x0=[1.0, 1.0],
        beta_fraction=0.5,
        pbar=20,
    )
    chk = next(c for c in d.checks if c.name == "prop_III2_hypothesis")
    assert not chk.ok and not chk.binding
    assert "Proposition III.2" in chk.detail


def test_event_rtol_places_events_within_it_and_is_recorded() -> None:
    default = be.simulate(short())
    assert default.event_rtol == 1e-12 and default.to_dict()["event_rtol"] == 1e-12
    loose = be.simulate(short(**{"simulation.event_rtol": 1e-10}))
    assert loose.event_rtol == 1e-10 and loose.success
    # the first event is the same crossing, placed within the looser window before it
    t_d, t_l = default.transmissions[0].t, loose.transmissions[0].t
    assert t_l <= t_d + 1e-12 * max(1.0, t_d)
    assert t_d - t_l <= 1e-10 * max(1.0, t_d)
    assert be.simulate(short(), event_rtol=1e-10).transmissions[0].t == t_l


@pytest.mark.parametrize("bad", [0.0, -1e-12, 1e-9])
def test_event_rtol_outside_its_range_is_refused(bad: float) -> None:
    with pytest.raises(be.InvalidExperiment, match="event_rtol"):
        be.simulate(short(**{"simulation.event_rtol": bad}))
    with pytest.raises(be.InvalidExperiment, match="event_rtol"):
        be.simulate(short(), event_rtol=bad)


@pytest.mark.parametrize("name", ["inst-p12", "delayed-sim1"])
def test_sampled_sensing_fires_at_samples_never_late(name: str) -> None:
    """simulate(sensor_period=h): every transmission sits on its sensor's sample grid
    r_{k-1} + j h, and every guarantee holds (events move earlier, never later)."""
    exp = be.load_experiment(scenario_path(name))
    h = 0.01
    r = be.simulate(exp, sensor_period=h, horizon=20.0)
    assert r.success, r.message
    assert r.sensor_period == h
    prev = r.design.t0
    for tx in r.transmissions:
        j = (tx.t - prev) / h
        assert abs(j - round(j)) < 1e-6, (tx.k, tx.t, prev)
        prev = tx.r if tx.r is not None else prev


def test_sampled_sensing_needs_nu_zero() -> None:
    exp = be.load_experiment(scenario_path("delayed-disturbed"))
    with pytest.raises(be.InvalidExperiment, match="needs nu = 0"):
        be.simulate(exp, sensor_period=1e-3, horizon=1.0)
    with pytest.raises(be.InvalidExperiment, match="positive time"):
        be.simulate(be.load_experiment(scenario_path("inst-p12")), sensor_period=-1.0)
