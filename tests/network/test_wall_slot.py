"""The wall clock's slot protocol (docs/network.md, "The slot protocol"): a delayed design on
the honest actuator is decoded at the slot after the frame's real arrival, the sensor learns
the slot from ACK_AT, and the plant jumps there; the guarantee of Theorem V.4 holds when every
a_k − t_k ≤ T_M, and a frame later than T_M is reported as suspending it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bitrate_etc import load_experiment, simulate
from bitrate_etc.network.emulator import Faults
from bitrate_etc.network.frame import Frame, encode_frame
from bitrate_etc.network.launcher import run_network
from bitrate_etc.network.node import SENSOR_PERIOD
from bitrate_etc.network.nodes import ControllerNode, SensorNode
from bitrate_etc.network.recovery import choose_slot, reception_slot, slot_time, within_T_M
from bitrate_etc.network.runtime import PlantCore, prepare

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "network"
EXAMPLE = EXAMPLES / "paper-delayed-wall.toml"


def test_choose_slot() -> None:
    """The latest slot r ≤ t_k + T_M when the actuator can still get it, else the first slot
    after ``ready`` (beyond T_M: the frame suspends the guarantee); ``earliest``: always the
    first slot at or after ``ready``."""
    h, t_k = 1e-3, 3.285
    assert choose_slot(t_k, 0.0, 0.25, t_k + 0.0377, h, "latest") == (250, t_k + 250 * h)
    assert choose_slot(t_k, 0.0, 0.25, t_k + 0.0377, h, "earliest") == (38, t_k + 38 * h)
    m, r = choose_slot(t_k, 0.0, 0.25, t_k + 0.2601, h, "latest")
    assert m == 261 and r == t_k + 261 * h and r - t_k > 0.25
    m, r = choose_slot(t_k, 1.1e-3, 1.1e-3, t_k + 0.5e-3, h, "latest")  # Δ = T_M: slot 0
    assert (m, r) == (0, t_k + 1.1e-3)
    for tm in (0.0011, 0.05, 0.095, 0.1, 0.25):
        m, r = choose_slot(t_k, 0.0, tm, t_k, h, "latest")
        assert r <= t_k + tm < t_k + (m + 1) * h and within_T_M(t_k, r, tm)


@settings(max_examples=300, deadline=None)
@given(
    j=st.integers(min_value=0, max_value=400_000),
    tm_ms=st.integers(min_value=2, max_value=300),
    ready_ms=st.integers(min_value=0, max_value=300),
)
def test_latest_slot_meets_the_deadline_the_report_judges(
    j: int, tm_ms: int, ready_ms: int
) -> None:
    """On the 1 ms grid (t_k = j h) the latest slot is the last whose jump the report calls
    within T_M (one predicate, :func:`within_T_M`), whatever the rounding of t_k + m h."""
    h = SENSOR_PERIOD
    t_k, tm = j * h, tm_ms * 1e-3
    ready = t_k + ready_ms * 1e-3
    m, r = choose_slot(t_k, 0.0, tm, ready, h, "latest")
    if within_T_M(t_k, r, tm):
        assert not within_T_M(t_k, slot_time(t_k, 0.0, m + 1, h), tm)
    else:  # no slot within T_M was still ahead of ``ready``: the first after it
        assert (m, r) == reception_slot(t_k, 0.0, ready, h)
    assert r >= ready


def test_slot_decoding_keeps_encoder_and_decoder_identical() -> None:
    """Without processes: the controller decodes each frame at the slot after a late arrival
    (Algorithm 2 for the delay r − t_k), the sensor applies Algorithm 1 at the slot its
    ACK_AT names, and the plant jumps there: the two ends hold the same (x̂(r), r, δ, t_ref)
    bit for bit, and the plant's x_e stays inside the encoder's box (no late jump)."""
    spec = prepare(str(EXAMPLE), horizon=8.0)
    d, h = spec.design, SENSOR_PERIOD
    plant = PlantCore(spec)
    sensor = SensorNode(d, bits=spec.bits)
    controller = ControllerNode(d)
    enc, dec = sensor.encoder, controller.decoder
    for lateness in (0.0123, 0.0871, 0.2004):
        got = plant.predict(enc.delta, enc.t_ref)
        assert got is not None
        t_k = float(np.floor((got[0] - enc.r) / h) * h + enc.r)  # the last sample before t*
        ev = plant.sample(t_k, got[1])
        k, packet = sensor.transmit_packet(ev.t, ev.xe, ev.V, ev.Vd, ev.reason)
        m, r = reception_slot(t_k, 0.0, t_k + lateness, h)
        xhat = dec.receive_at(packet, t_k, r)
        plant.update(r, xhat, packet, arrival=t_k + lateness)  # before its slot
        seq, m_enc, r_enc = sensor.on_ack_at(encode_frame(Frame.ack_at(k, m)), h)
        assert (seq, m_enc, r_enc) == (k, m, r) and r - t_k <= d.T_M
        assert np.array_equal(enc.xhat_r, dec.xhat_r)
        assert (enc.r, enc.delta, enc.t_ref) == (dec.r, dec.delta, dec.t_ref)
        plant.predict(enc.delta, enc.t_ref)  # applies the jump at r
        jump = plant.loop.jumps[-1]
        assert jump.r == r
        assert np.max(np.abs(jump.z_post[d.n : 2 * d.n])) <= jump.de_post
    assert plant.late_jumps == []


@pytest.mark.parametrize(
    ("example", "T_M"), [("paper-delayed-wall.toml", 0.25), ("paper-p12-wall.toml", 0.095)]
)
def test_honest_wall_clock_delayed_design(example: str, T_M: float) -> None:
    """One honest wall-clock run of each example of examples/network (speed 8, 8 s of the
    run: 1 s real after the 5 s start; the pbar = 12 one is the Section VI pbar = 12
    scenario with a lateness allowance T_M), the sensor sampling every 1 ms. Every frame is
    decoded at a slot, both ends agree, each frame's a_k − t_k is reported against T_M, the
    channel's DATA bits are the result's frames' bits, and the run says which frames suspend
    the guarantee. The guarantee's rule is asserted as a conditional, since the timing of
    this machine is not a bound: every monitor holds when no frame is suspended; otherwise
    the suspended frames are listed, each with its reason."""
    run = run_network(str(EXAMPLES / example), clock="wall", speed=8.0, timeout=30, horizon=8.0)
    res, late = run.result, run.lateness()
    assert late is not None
    assert late["protocol"] == "slot" and late["T_M"] == T_M and late["warning"] is None
    assert late["sensor_period"] == SENSOR_PERIOD == 1e-3
    bits = run.bits()  # every DATA frame: 80 frame bits, the 16-bit tick, the packet
    assert bits["data_frames"] == len(res.transmissions)
    assert bits["data_frame_bits"] == sum(80 + 16 + 4 * len(tx.packet) for tx in res.transmissions)
    assert bits["payload_bits"] == res.summary.total_bits
    assert len(late["frames"]) == len(res.transmissions) >= 3
    for f, tx in zip(late["frames"], res.transmissions, strict=True):
        assert f["seq"] == tx.k and f["t_k"] == tx.t
        assert f["r_k"] == f["t_k"] + f["slot"] * SENSOR_PERIOD  # Δ = 0: r = t_k + m h
        assert tx.r is None or tx.r == f["r_k"]  # the sensor's r, from its ACK_AT
        assert f["r_k"] >= f["arrival"]
        if "applied_at" in f:  # its slot is before the horizon
            assert f["applied_at"] == max(f["r_k"], f["plant_arrival"])
            assert f["applied_delay"] == f["applied_at"] - f["t_k"]
    sync = next(m for m in res.monitors if m.name == "encoder_decoder_sync")
    assert sync.ok and run.sync()["max_disagreement"] == 0.0
    # the rule: a frame suspends the guarantee iff a_k − t_k > T_M, its update reached the
    # plant after its slot, or it was sampled after the certified crossing
    suspended = {s["seq"] for s in late["guarantee_suspended"]}
    for f in late["frames"]:
        if "applied_at" not in f:
            continue
        late_jump = f["plant_arrival"] > f["r_k"]
        beyond = not within_T_M(f["t_k"], f["applied_at"], T_M)
        assert (f["seq"] in suspended) == (beyond or late_jump)
    assert late["max_delay"] == max(f["applied_delay"] for f in late["frames"] if "applied_at" in f)
    if not suspended:
        assert late["theorem_premises_hold"] and late["within_budget"]
        assert late["actuator_late_jumps"] == 0  # and every a_k within T_M: none suspended
        assert res.success, res.message
        assert all(m.ok for m in res.monitors), [m.name for m in res.monitors if not m.ok]
        # every frame applied at its slot t_k + T_M: the simulator's loop with Δ = T_M and
        # the same sampled sensor sends the same packets at the same times
        exp = load_experiment(str(EXAMPLES / example))
        worst = exp.model_copy(update={"channel": exp.channel.model_copy(update={"delay": T_M})})
        ref = simulate(worst, horizon=8.0, sensor_period=SENSOR_PERIOD)
        assert [(tx.t, tx.p, tx.packet) for tx in res.transmissions] == [
            (tx.t, tx.p, tx.packet) for tx in ref.transmissions
        ]
    else:  # this machine's timing exceeded T_M or missed a slot: the run says so
        assert not late["theorem_premises_hold"] and not late["within_budget"]
        assert all(s["reasons"] for s in late["guarantee_suspended"])


def test_wall_clock_recovery_under_faults() -> None:
    """The recovery protocol on the wall clock with the slot protocol (docs/network.md,
    "Faults and recovery on the wall clock"): 8 s of the example at S = 8 through a lossy,
    duplicating, reordering, bit-flipping channel (rates above the documented ones, so that
    the retransmission and CRC paths run in 8 s). The run finishes; no copy whose bits were
    flipped is decoded; the encoder and the decoder agree at every ACK_AT; and either every
    monitor holds or the frames that suspended the guarantee are listed with their reasons."""
    faults = Faults(loss=0.2, duplication=0.1, reorder=0.1, reorder_delay=0.01, bit_flip_rate=3e-3)
    run = run_network(
        str(EXAMPLE),
        clock="wall",
        speed=8.0,
        timeout=40,
        horizon=8.0,
        faults=faults,
        channel_seed=3,
    )
    res, late, rec = run.result, run.lateness(), run.recovery()
    assert late is not None and rec is not None and late["protocol"] == "slot"
    assert res.transmissions and run.sensor["transmissions"]
    # no bad-CRC frame decoded: the decoded frames' bytes are none of the corrupted copies
    corrupted = [x for x in run.channel["sent"] if x["direction"] == "data" and x["corrupted"]]
    assert rec["corrupted_frames_decoded"] == 0
    assert rec["controller_refused"].get("FrameCRCError", 0) <= len(corrupted)
    # agreement at every ACK_AT, bit for bit
    sync = next(m for m in res.monitors if m.name == "encoder_decoder_sync")
    assert sync.ok and rec["sync"]["max_disagreement"] == 0.0 and rec["sync"]["not_decoded"] == 0
    assert rec["sync"]["acknowledged"] >= 1
    # a retransmission repeats the frame's bytes: the same seq and tick
    for k, times in run.sensor["sends"].items():
        assert len(times) <= 1 + rec["protocol"]["retries"], k
    # the rule: every monitor holds, or the suspended frames are reported with reasons
    if all(m.ok for m in res.monitors):
        assert res.success
    else:
        assert late["guarantee_suspended"] and not late["theorem_premises_hold"]
        assert all(s["reasons"] for s in late["guarantee_suspended"])
    for o in rec["outages"]:
        assert o["end"] >= o["start"] and o["recovery_time"] >= 0


def test_a_frame_on_its_deadline_does_not_suspend_the_guarantee() -> None:
    """A frame applied at the slot t_k + T_M is within T_M although (t_k + T_M) − t_k
    rounds above T_M (t_k = 3.894, T_M = 0.095: 0.09500000000000020): the report judges
    by the predicate the slot was chosen by; one slot later suspends it."""
    from bitrate_etc.network.launcher import NetworkRun

    t_k, tm, h = 3.894, 0.095, SENSOR_PERIOD
    m, r = choose_slot(t_k, 0.0, tm, t_k + 0.02, h, "latest")
    assert r == t_k + tm and r - t_k > tm  # the rounding this test is about

    def report(a: float) -> dict:
        frame = {"seq": 1, "t_k": t_k, "lateness": 0.02, "lateness_vs_T_M": 0.02 - tm}
        applied = {"seq": 1, "k": 1, "a": a, "r": a, "arrival": t_k + 0.03}
        run = NetworkRun(
            result=None,  # type: ignore[arg-type]  # the report reads the processes' records
            channel={"data": [], "ack": []},
            controller={"frames": [frame]},
            sensor={"protocol": "slot", "plant_applied": [applied]},
            options={"actuator": "arrival", "T_M": tm},
        )
        late = run.lateness()
        assert late is not None
        return late

    assert report(r)["guarantee_suspended"] == [] and report(r)["theorem_premises_hold"]
    later = report(slot_time(t_k, 0.0, m + 1, h))["guarantee_suspended"]
    assert [s["reasons"] for s in later] == [["a_k - t_k > T_M"]]


@pytest.mark.parametrize("example", ["paper-delayed-wall.toml", "paper-p12-wall.toml"])
@pytest.mark.parametrize("speed", [0.25, 1.0, 8.0])
def test_the_latest_slot_is_never_past_the_expiry(example: str, speed: float) -> None:
    """On the wall clock the sensor retransmits until after t_k + T_M before it gives up,
    so the controller never refuses as expired a frame whose latest slot is t_k + T_M (at
    S = 1 with 3 retries it refused every frame of both examples)."""
    from types import SimpleNamespace

    from bitrate_etc.network.node import wall_recovery_of

    spec = prepare(str(EXAMPLES / example))
    rec = wall_recovery_of(spec, SimpleNamespace(key=None, speed=speed))  # type: ignore[arg-type]
    T_M = spec.design.T_M
    assert rec.retries >= 3 and rec.retries * rec.rto <= max(3 * rec.rto, T_M)
    for t_k in (0.0, 1.998, 3.894, 39.9):
        _, r = choose_slot(t_k, 0.0, T_M, t_k + rec.rto, SENSOR_PERIOD, "latest")
        assert r <= t_k + T_M < t_k + rec.expiry
