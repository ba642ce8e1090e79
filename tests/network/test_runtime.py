"""The networked loop (issue 13): the plant core driven without sockets, and the four
processes over localhost UDP (virtual clock), against :func:`bitrate_etc.simulate`."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc.network.frame import decode_frame
from bitrate_etc.network.launcher import run_network, write_network
from bitrate_etc.network.nodes import ControllerNode, SensorNode
from bitrate_etc.network.runtime import EndpointState, PlantCore, assemble, prepare, to_plain
from bitrate_etc.paper import scenario_path

SCENARIOS = ["inst-p12", "inst-p20", "delayed-disturbed", "delayed-sim1", "delayed-sim2"]


def _same(a: be.SimulationResult, b: be.SimulationResult) -> None:
    assert len(a.transmissions) == len(b.transmissions)
    for x, y in zip(a.transmissions, b.transmissions, strict=True):
        assert (x.k, x.t, x.r, x.p, x.bits, x.payload, x.packet) == (
            y.k,
            y.t,
            y.r,
            y.p,
            y.bits,
            y.payload,
            y.packet,
        )
    assert np.array_equal(a.trajectory.t, b.trajectory.t)
    assert np.array_equal(a.trajectory.x, b.trajectory.x)
    assert [(m.name, m.ok) for m in a.monitors] == [(m.name, m.ok) for m in b.monitors]
    assert a.success and b.success


def _drive(name: str, experiment: be.Experiment | None = None) -> be.SimulationResult:
    """The virtual-clock protocol of the processes, in one process, without sockets (the
    scenario ``name``, or ``experiment``)."""
    spec = prepare(str(scenario_path(name)) if experiment is None else experiment)
    plant = PlantCore(spec)
    sensor = SensorNode(spec.design, bits=spec.bits)
    controller = ControllerNode(spec.design)
    enc, dec = sensor.encoder, controller.decoder
    enc_states, dec_states = [], []
    while (ev := plant.advance(enc.delta, enc.t_ref)) is not None:
        frame = sensor.transmit(ev.t, ev.xe, ev.V, ev.Vd, ev.reason)
        r_k = sensor.transmissions[-1].r
        assert r_k is not None
        if r_k > spec.horizon:
            break
        rec = controller.on_frame(frame, r_k)  # the channel's model time t_k + Δ(p)
        assert rec.xhat is not None and rec.ack is not None
        seq = decode_frame(rec.ack).seq
        plant.update(r_k, rec.xhat, dec.received[-1])
        dec_states.append(EndpointState(seq, dec.r, dec.xhat_r, dec.delta, dec.t_ref).to_message())
        sensor.on_ack(rec.ack)
        enc_states.append(EndpointState(seq, enc.r, enc.xhat_r, enc.delta, enc.t_ref).to_message())
    return assemble(
        spec,
        plant.report(),
        {
            "transmissions": [t.to_dict() for t in sensor.transmissions],
            "states": to_plain(enc_states),
            "out_of_box": [],
        },
        {"states": to_plain(dec_states), "received": [p.hex() for p in dec.received]},
    )


@pytest.mark.parametrize("name", SCENARIOS)
def test_plant_core_without_sockets_is_simulate(name: str) -> None:
    """PlantCore + SensorNode + ControllerNode: the transmissions (t_k, p_k, packets), the
    trajectory and the monitors of simulate, bit for bit, on the paper's five scenarios."""
    _same(_drive(name), be.simulate(be.load_experiment(scenario_path(name))))


@pytest.mark.parametrize("name", ["inst-p12", "delayed-disturbed"])
def test_four_processes_virtual_clock_is_simulate(name: str) -> None:
    """Four OS processes over 127.0.0.1 UDP, virtual clock, no faults: identical to simulate;
    the channel carried one DATA frame per transmission with 80 overhead bits each."""
    path = str(scenario_path(name))
    run = run_network(path, timeout=30)
    sim = be.simulate(be.load_experiment(path))
    _same(run.result, sim)
    bits = run.bits()
    assert bits["payload_bits"] == sim.summary.total_bits
    assert bits["data_frames"] == len(sim.transmissions)
    # a frame is the packet (whole bytes) and 80 bits of version, kind, seq and CRC-32
    assert bits["data_frame_bits"] == sum(80 + 4 * len(tx.packet) for tx in sim.transmissions)


def _sampled(name: str, h: float, lookahead: float = 1e-3) -> be.Experiment:
    return be.load_experiment(scenario_path(name)).with_updates(
        {"simulation.sensor_period": h, "simulation.sensor_lookahead": lookahead}
    )


@pytest.mark.parametrize(("name", "h"), [("inst-p12", 0.01), ("delayed-sim1", 0.005)])
def test_plant_core_samples_as_simulate(name: str, h: float) -> None:
    """`simulation.sensor_period` on the virtual clock: the plant moves each event to the
    sensor's sample at or before it, as simulate does: the same transmissions, trajectory
    and monitors, bit for bit — and not those of continuous sensing."""
    exp = _sampled(name, h)
    sim = be.simulate(exp)
    run = _drive(name, exp)
    _same(run, sim)
    assert run.sensor_period == sim.sensor_period == h
    continuous = be.simulate(be.load_experiment(scenario_path(name)))
    assert [t.t for t in run.transmissions] != [t.t for t in continuous.transmissions]


def test_four_processes_virtual_clock_samples_as_simulate(tmp_path: Path) -> None:
    """Four OS processes over 127.0.0.1 UDP, virtual clock, the experiment's sensor period
    h = 10 ms (10 s of inst-p12): identical to simulate, which samples the same way."""
    from bitrate_etc.experiment import dump_experiment

    path = tmp_path / "sampled.toml"
    path.write_text(dump_experiment(_sampled("inst-p12", 0.01)))
    run = run_network(str(path), timeout=30, horizon=10.0)
    sim = be.simulate(be.load_experiment(path), horizon=10.0)
    _same(run.result, sim)
    assert run.result.sensor_period == 0.01


def test_sampled_sensing_is_refused_where_simulate_or_the_network_cannot_run_it(
    tmp_path: Path,
) -> None:
    """ν > 0 is refused as simulate refuses it (exit 2 at the CLI), and the virtual clock's
    recovery protocol (RESYNCs off the sensor's grid) is refused by name before a process
    starts; the wall clock takes the experiment's period as its sensor's (and slots')."""
    from bitrate_etc.experiment import dump_experiment
    from bitrate_etc.network.errors import NetworkUsageError
    from bitrate_etc.network.node import NodeOptions, lookahead_of, sensor_period_of

    disturbed = _sampled("delayed-disturbed", 0.01)
    with pytest.raises(be.InvalidExperiment) as info:
        be.simulate(disturbed)
    with pytest.raises(be.InvalidExperiment) as again:
        prepare(disturbed)
    assert info.value.parameter == again.value.parameter == "simulation.sensor_period"
    path = tmp_path / "sampled.toml"
    path.write_text(dump_experiment(_sampled("inst-p12", 0.01)))
    with pytest.raises(NetworkUsageError, match=r"simulation.sensor_period.* = 0.01 s"):
        run_network(str(path), timeout=30, recovery=True)
    spec = prepare(str(path))
    assert sensor_period_of(spec) == 0.01
    assert sensor_period_of(prepare(str(scenario_path("inst-p12")))) == 1e-3
    here = ("127.0.0.1", 9)
    opts = NodeOptions("sensor", str(path), here, {"plant": here, "channel": here})
    assert lookahead_of(opts, spec) == max(0.01, 4e-3)  # at least h
    slow = prepare(_sampled("inst-p12", 0.01, lookahead=0.05))
    assert lookahead_of(opts, slow) == 0.05 and lookahead_of(opts, slow, slot=True) == 0.05


def test_network_output_keeps_user_files(tmp_path: Path) -> None:
    """The output folder gets the files of simulate plus channel_log.csv and network.json;
    a user's file in it survives a second run."""
    path = str(scenario_path("inst-p12"))
    run = run_network(path, timeout=30, horizon=5.0)
    out = tmp_path / "out"
    write_network(run, out, Path(path).read_text())
    (out / "notes.txt").write_text("mine")
    write_network(run, out, Path(path).read_text())
    names = {p.name for p in out.iterdir()}
    assert {"result.json", "trajectory.csv", "transmissions.csv", "channel_log.csv"} <= names
    assert (out / "notes.txt").read_text() == "mine"
    log = (out / "channel_log.csv").read_text().splitlines()
    assert log[0].startswith("direction,index,t_send")
    assert len(log) == 1 + 2 * len(run.result.transmissions)
    assert json.loads((out / "network.json").read_text())["bits"]["payload_bits"] == (
        run.result.summary.total_bits
    )


def test_four_processes_wall_clock_speed_8() -> None:
    """inst-p12 on the wall clock at speed 8 (10 s of the run: 1.25 s real after the 3 s
    start), the actuator at the model reception times r_k: the sampled sensor (h = 1 ms)
    keeps every monitor on the plant's trajectory; the events lie on the sample grid; each
    frame's lateness is reported; the channel's bits are the frames' (80 overhead + 16 tick
    bits + the packet)."""
    path = str(scenario_path("inst-p12"))
    run = run_network(path, clock="wall", speed=8.0, timeout=30, horizon=10.0, actuator="model")
    res = run.result
    assert res.success, res.message
    assert len(res.transmissions) >= 4
    late = run.lateness()
    assert late is not None and len(late["frames"]) == len(res.transmissions)
    assert all(f["lateness"] >= 0 for f in late["frames"])
    bits = run.bits()
    assert bits["data_frame_bits"] == sum(80 + 16 + 4 * len(tx.packet) for tx in res.transmissions)
    assert bits["payload_bits"] == res.summary.total_bits


def test_wall_clock_sensor_samples_at_the_experiments_period(tmp_path: Path) -> None:
    """inst-p12 with `simulation.sensor_period` = 5 ms on the wall clock (speed 8, 10 s of
    the run): the sampled sensor's grid is the experiment's, r + j h from each reception
    (instantaneous channel: r = t_k), which network.json and the result record."""
    from bitrate_etc.experiment import dump_experiment

    h = 0.005
    path = tmp_path / "sampled.toml"
    path.write_text(dump_experiment(_sampled("inst-p12", h, lookahead=0.0)))
    run = run_network(
        str(path), clock="wall", speed=8.0, timeout=30, horizon=10.0, actuator="model"
    )
    res, late = run.result, run.lateness()
    assert late is not None and late["sensor_period"] == h and res.sensor_period == h
    assert all(m.ok for m in res.monitors)
    t = [tx.t for tx in res.transmissions]
    assert len(t) >= 4
    steps = [(b - a) / h for a, b in itertools.pairwise(t)]
    assert all(abs(j - round(j)) < 1e-6 for j in steps), steps


def test_plant_core_late_update_holds_the_old_xhat() -> None:
    """An x̂ update applied 1 ms after its model reception time r_k (the wall clock's
    honest plant): x flows with the old x̂ to a = r_k + 1 ms (checked against the closed
    loop (x, x̂) integrated with scipy's expm), and just after a the plant's x_e is
    x(a) − x̂_dec(a), the controller's x̂ flowed from r_k; ε(a) is recorded."""
    from scipy.linalg import expm

    spec = prepare(str(scenario_path("inst-p12")))
    d = spec.design
    plant = PlantCore(spec)
    sensor = SensorNode(d, bits=spec.bits)
    controller = ControllerNode(d)
    enc, dec = sensor.encoder, controller.decoder
    ev = plant.advance(enc.delta, enc.t_ref)
    assert ev is not None
    frame = sensor.transmit(ev.t, ev.xe, ev.V, ev.Vd, ev.reason)
    r_k = sensor.transmissions[-1].r
    assert r_k is not None
    rec = controller.on_frame(frame, r_k)
    assert rec.xhat is not None and rec.ack is not None
    a = r_k + 1e-3
    plant.update(r_k, rec.xhat, dec.received[-1], arrival=a)
    sensor.on_ack(rec.ack)
    assert plant.advance(enc.delta, enc.t_ref) is not None  # applies the jump at a
    jump = plant.loop.jumps[-1]
    assert jump.r == a
    n = d.n
    A, B, K = d.A, d.plant.B, d.K
    F = np.block([[A, B @ K], [np.zeros((n, n)), A + B @ K]])
    xa_xhat = expm(F * (a - ev.t)) @ np.concatenate([ev.x, ev.x - ev.xe])
    assert np.allclose(jump.z_pre[:n], xa_xhat[:n], rtol=1e-12, atol=1e-12)
    xe_after = jump.z_post[n : 2 * n]
    assert np.allclose(xe_after, xa_xhat[:n] - dec.xhat(a), rtol=0, atol=1e-12)
    late = plant.late_jumps[-1]
    assert late["lateness"] == a - r_k and late["eps"] > 0
    # the jump at a misses the encoder's model by ε: x_e leaves the box after it
    assert late["eps_over_de"] > 1.0


def test_wall_clock_honest_actuator_reports_lateness() -> None:
    """The honest plant (the actuator applies x̂ when it arrived): every update's a − r_k is
    recorded with its ε(a) against the box, the lateness budget is the ``lookahead`` asked
    for, and the monitors judge that trajectory (on this runtime a late jump leaves x_e
    outside the encoder's box: the run is judged, not asserted to succeed)."""
    path = str(scenario_path("inst-p12"))
    run = run_network(path, clock="wall", speed=8.0, timeout=30, horizon=2.0, lookahead=0.05)
    late = run.lateness()
    assert late is not None and late["lateness_budget"] == 0.05
    assert late["actuator_late_jumps"] >= 1
    assert all(j["a"] > j["r"] and j["lateness"] > 0 for j in late["actuator"])
    assert late["within_budget"] == (
        late["max_lateness"] <= 0.05 and late["actuator_max_lateness"] <= 0.05
    )
    names = {m.name for m in run.result.monitors}
    assert {"performance", "encoding_error", "controller_state"} <= names
    assert next(m for m in run.result.monitors if m.name == "controller_state").ok
    # an instantaneous design on the honest wall clock is flagged: decoded at r_k, T_M = 0
    # admits no lateness, every late jump suspends the guarantee
    assert late["protocol"] == "model" and late["T_M"] == 0.0
    assert late["warning"] is not None and "admits no lateness" in late["warning"]
    assert len(late["guarantee_suspended"]) >= late["actuator_late_jumps"] >= 1
    assert not late["theorem_premises_hold"]


def test_a_delay_unknown_to_both_ends_is_refused_by_name() -> None:
    """The timing scheme's channel (Δ_k unknown to both ends) has no Delta(p) for the
    network's nodes to compute: ``prepare`` refuses it naming ``channel.delay``, before any
    process starts (it used to end in the channel's ValueError, an internal error)."""
    timing = Path(__file__).resolve().parents[2] / "examples" / "timing" / "paper-uniform-1ms.toml"
    with pytest.raises(be.InvalidExperiment, match=r"`channel.delay` = 'uniform'") as info:
        prepare(str(timing))
    assert info.value.parameter == "channel.delay"
