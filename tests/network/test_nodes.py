"""The sensor and controller nodes without sockets: the simulator's encoder and decoder
behind frames (issue 13: protocol cores, sans-I/O)."""

from __future__ import annotations

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc.network import FrameError, FrameKey
from bitrate_etc.network.nodes import ControllerNode, SensorNode
from bitrate_etc.paper import scenario_path


@pytest.fixture(scope="module")
def run() -> be.SimulationResult:
    return be.simulate(be.load_experiment(scenario_path("inst-p12")), horizon=10.0)


def _replay(r: be.SimulationResult, key: FrameKey | None = None):
    """The run's transmissions again, through frames: the sensor is fed the run's own
    measurements at its events (x_e, V, V_d), the controller the frames."""
    d = r.design
    sensor, ctl = SensorNode(d, key=key), ControllerNode(d, key=key)
    posts = [i for i, ph in enumerate(r.trajectory.phase) if ph == "post"]
    pre = [i for i, ph in enumerate(r.trajectory.phase) if ph == "pre"]
    out = []
    for tx, i_pre, i_post in zip(r.transmissions, pre, posts, strict=False):
        # the error the run's sensor measured at t_k: x(t_k) − x̂(t_k^-); at an instantaneous
        # channel the row just before the jump is at t_k itself
        xe = r.trajectory.xe[i_pre]
        frame = sensor.transmit(tx.t, xe, tx.b * tx.Vd, tx.Vd, tx.reason)
        got = ctl.on_frame(frame, tx.r)
        assert got.xhat is not None and got.ack is not None, got.error
        assert sensor.on_ack(got.ack) == tx.k
        out.append((sensor.transmissions[-1], got.xhat, r.trajectory.xhat[i_post]))
    return sensor, ctl, out


def test_frames_carry_the_simulators_packets(run: be.SimulationResult) -> None:
    _s, _c, out = _replay(run)
    assert len(out) == len(run.transmissions) > 3
    for (tx, xhat, xhat_run), ref in zip(out, run.transmissions, strict=True):
        assert (tx.t, tx.p, tx.packet) == (ref.t, ref.p, ref.packet)
        np.testing.assert_allclose(xhat, xhat_run, rtol=1e-9, atol=1e-12)


def test_the_controller_refuses_corrupted_forged_and_replayed_frames(
    run: be.SimulationResult,
) -> None:
    d = run.design
    key = FrameKey(b"k" * 32)
    sensor, ctl = SensorNode(d, key=key), ControllerNode(d, key=key)
    tx = run.transmissions[0]
    xe = run.trajectory.xe[0]
    frame = sensor.transmit(tx.t, xe, tx.b * tx.Vd, tx.Vd, tx.reason)
    flipped = bytes([frame[0] ^ 0x01]) + frame[1:]
    assert ctl.on_frame(flipped, tx.r).xhat is None  # CRC
    forged = ControllerNode(d, key=FrameKey(b"x" * 32)).on_frame(frame, tx.r)
    assert forged.xhat is None and "tag" in forged.error.lower()  # another key
    good = ctl.on_frame(frame, tx.r)
    assert good.xhat is not None
    assert ctl.on_frame(frame, tx.r).xhat is None  # the same sequence number again
    assert len(ctl.refused) == 2
    assert ctl.decoder.k == 1  # refused frames were never decoded
    with pytest.raises(FrameError):  # an ACK for a frame not in flight
        sensor.acknowledged(7)
    assert sensor.on_ack(good.ack or b"") == 1
    assert not sensor.encoder.busy


def test_one_packet_in_flight(run: be.SimulationResult) -> None:
    d = run.design
    sensor = SensorNode(d)
    tx = run.transmissions[0]
    sensor.transmit(tx.t, run.trajectory.xe[0], tx.b * tx.Vd, tx.Vd, tx.reason)
    with pytest.raises(be.BitrateEtcError, match="unacknowledged"):
        sensor.transmit(tx.t + 0.1, run.trajectory.xe[0], tx.b * tx.Vd, tx.Vd, tx.reason)


def test_the_wall_clocks_lossless_decoding_is_in_the_core(run: be.SimulationResult) -> None:
    """ControllerNode(grid=h) without the recovery protocol: a sampled DATA frame (tick,
    packet) arriving late is placed on the sensor's grid and decoded at r_k = t_k + Δ(p_k)
    (an ACK), or with a SlotRule at its slot (an ACK_AT the sensor applies at the same r)."""
    from bitrate_etc.network.recovery import SlotRule

    d, h = run.design, 1e-3
    tx, xe = run.transmissions[0], run.trajectory.xe[0]
    j = int((tx.t - d.t0) / h)
    t_j = d.t0 + j * h
    for slots in (None, SlotRule(h, d.T_M, "earliest")):
        sensor, ctl, ref = SensorNode(d), ControllerNode(d, grid=h, slots=slots), ControllerNode(d)
        frame = sensor.transmit_sampled(j, t_j, xe, tx.b * tx.Vd, tx.Vd, tx.reason)
        r_model = sensor.transmissions[-1].r
        assert r_model is not None
        got = ctl.on_frame(frame, r_model + 2e-3, ready=r_model)
        assert got.xhat is not None and got.ack is not None, got.error
        assert (got.seq, got.t_k, got.r) == (1, t_j, r_model)
        np.testing.assert_array_equal(got.xhat, ref.receive_packet(got.packet, r_model))
        if slots is None:
            assert sensor.on_ack(got.ack) == 1
        else:
            assert sensor.on_ack_at(got.ack, h) == (1, got.slot, got.r)
        assert ctl.on_frame(frame, r_model + 3e-3).xhat is None  # its sequence number again
