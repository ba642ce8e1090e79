"""The recovery protocol: the nodes without sockets on every fault path, and the processes
over localhost UDP with faults, injected frames and a killed controller."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bitrate_etc.network.emulator import Faults
from bitrate_etc.network.errors import FrameCRCError
from bitrate_etc.network.frame import FrameKey, FrameKind, decode_frame
from bitrate_etc.network.launcher import run_network
from bitrate_etc.network.node import recovery_of
from bitrate_etc.network.nodes import ControllerNode, SensorNode
from bitrate_etc.network.recovery import (
    BaseState,
    Recovery,
    pack_resync,
    reception_slot,
    unpack_resync,
)
from bitrate_etc.network.runtime import PlantCore, prepare
from bitrate_etc.paper import scenario_path

FAULTS = Faults(loss=0.05, duplication=0.05, reorder=0.05, reorder_delay=0.01, bit_flip_rate=1e-4)


EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "network"


def _nodes(name: str = "delayed-sim1") -> tuple:
    path = EXAMPLES / f"{name}.toml" if name.startswith("paper-") else scenario_path(name)
    spec = prepare(str(path))
    rec = recovery_of(spec)
    plant = PlantCore(spec)
    sensor = SensorNode(spec.design, bits=spec.bits, recovery=rec)
    controller = ControllerNode(spec.design, recovery=rec, horizon=spec.horizon)
    return spec, rec, plant, sensor, controller


def _agree(sensor: SensorNode, controller: ControllerNode) -> None:
    e, d = sensor.encoder, controller.decoder
    assert np.array_equal(e.xhat_r, d.xhat_r)
    assert (e.r, e.t_ref, e.delta) == (d.r, d.t_ref, d.delta)


def _first_event(plant: PlantCore, sensor: SensorNode) -> tuple[float, bytes]:
    ev = plant.advance(sensor.encoder.delta, sensor.encoder.t_ref)
    assert ev is not None
    return ev.t, sensor.transmit(ev.t, ev.xe, ev.V, ev.Vd, ev.reason)


def _give_up_and_resync(
    rec: Recovery, plant: PlantCore, sensor: SensorNode, frame: bytes, t_k: float
) -> tuple[float, bytes]:
    """Every copy of ``frame`` (sent at t_k) times out: 1 + retries sends, then the sensor
    gives up; returns (t_s, the RESYNC it sends at t_s)."""
    t = t_k
    for _ in range(rec.retries):
        t += rec.rto
        assert sensor.timeout(t) == frame
    t += rec.rto
    assert sensor.timeout(t) is None
    enc = sensor.encoder
    ev = plant.sample(t, "resync", enc.delta, enc.t_ref)
    return t, sensor.resync(t, ev.x, ev.V, ev.Vd)


@settings(max_examples=200, deadline=None)
@given(t_k=st.floats(min_value=0.0, max_value=1e4, allow_nan=False))
def test_the_sensor_gives_up_at_the_controllers_expiry(t_k: float) -> None:
    """The sensor's last timer of a frame runs out at Recovery.expires_at(t_k), the value
    the controller refuses slots after (the sum of the rto steps rounds an ulp below it for
    about one t_k in five)."""
    spec = prepare(str(scenario_path("delayed-sim1")))
    rec = recovery_of(spec)
    sensor = SensorNode(spec.design, bits=spec.bits, recovery=rec)
    sensor._send(b"a frame", t_k)  # the timers only: no packet needed
    sensor.pending = (1, t_k)
    for _ in range(rec.retries):
        assert sensor.timeout(sensor.deadline) is not None
    assert sensor.deadline == rec.expires_at(t_k)


def test_slot_and_resync_payload_round_trip() -> None:
    """The slot is the first grid point at or after the arrival; a RESYNC payload carries
    the base state in binary64, exactly."""
    assert reception_slot(1.0, 0.5, 1.5, 1e-3) == (0, 1.5)
    m, r = reception_slot(1.0, 0.5, 1.5000001, 1e-3)
    assert m == 1 and r >= 1.5000001
    base = BaseState(np.array([0.1, -2.5e-7]), 3.25, 1.0 / 3.0, 3.0)
    got, t_s, packet = unpack_resync(pack_resync(base, 4.5, b"\x0c\x01\x02"), 2, True)
    assert np.array_equal(got.xhat_r, base.xhat_r) and (got.r, got.delta, got.t_ref) == (
        3.25,
        1.0 / 3.0,
        3.0,
    )
    assert (t_s, packet) == (4.5, b"\x0c\x01\x02")
    with pytest.raises(ValueError, match="rto"):
        Recovery(slot=1e-3, rto=0.0)


def test_lost_data_is_retransmitted_and_decoded_late_in_agreement() -> None:
    """DATA lost: the timeout retransmits the same bytes; the copy decoded at a later slot
    is acknowledged with it; both ends apply it at that slot; the plant jumps there; an
    outage from the model reception time to the slot is recorded."""
    spec, rec, plant, sensor, controller = _nodes()
    t_k, frame = _first_event(plant, sensor)
    again = sensor.timeout(t_k + rec.rto)
    assert again == frame and sensor.retransmissions == 1
    got = controller.on_frame(again, t_k + rec.rto + spec.design.channel.delay(20))
    assert got.xhat is not None and got.r is not None and got.r > t_k + spec.design.T_M
    plant.update(got.r, got.xhat, controller.decoder.received[-1])
    assert sensor.on_frame(got.ack) == ("ack", 1)
    _agree(sensor, controller)
    assert sensor.transmissions[-1].r == got.r
    (o,) = sensor.outages
    assert o.start == t_k + spec.design.channel.delay(20) and o.end == got.r
    assert plant.loop.plant_gap.value < 1e-9


def test_a_retransmission_within_T_M_is_no_outage() -> None:
    """Δ(p) = 0 < T_M = 0.095 s (examples/network/paper-p12-wall.toml): a lost frame
    retransmitted and decoded at a slot r ≤ t_k + T_M keeps Theorem V.4's premise (both
    ends take the delay r − t_k): no outage; a frame given up on is one (on the virtual
    clock a copy later than t_k + 4 rto < t_k + T_M is refused, so a frame is never
    acknowledged after its deadline there),
    from its earliest slot t_k + Δ(p_k) = t_k to the RESYNC's (the decoder may have
    applied it while the encoder did not)."""
    spec, rec, plant, sensor, controller = _nodes("paper-p12-wall")
    T_M = spec.design.T_M
    assert spec.design.channel.delay(12) == 0.0 < rec.rto < T_M
    t_k, frame = _first_event(plant, sensor)
    again = sensor.timeout(t_k + rec.rto)
    got = controller.on_frame(again, t_k + rec.rto)
    assert got.r is not None and t_k < got.r <= t_k + T_M
    plant.update(got.r, got.xhat, controller.decoder.received[-1])
    assert sensor.on_frame(got.ack) == ("ack", 1)
    assert sensor.outages == []
    t_k, frame = _first_event(plant, sensor)
    t, resync = _give_up_and_resync(rec, plant, sensor, frame, t_k)  # every copy lost
    assert sensor.abandoned == [2]
    got = controller.on_frame(resync, t)
    assert got.r is not None and got.r <= t_k + T_M
    assert sensor.on_frame(got.ack) == ("ack", 3)
    _agree(sensor, controller)
    (o,) = sensor.outages
    assert (o.seq, o.start, o.end, o.restored_by, o.resyncs) == (2, t_k, got.r, 3, 1)


def test_duplicate_is_reacknowledged_not_decoded_and_old_ones_refused() -> None:
    """ACK lost: the retransmitted copy is acknowledged again (same ACK_AT) without decoding
    twice; a corrupted copy fails its CRC and changes nothing."""
    spec, rec, plant, sensor, controller = _nodes()
    t_k, frame = _first_event(plant, sensor)
    a = t_k + spec.design.channel.delay(20)
    first = controller.on_frame(frame, a)
    assert first.xhat is not None
    dup = controller.on_frame(sensor.timeout(t_k + rec.rto), a + rec.rto)
    assert dup.duplicate and dup.ack == first.ack and dup.xhat is None
    assert len(controller.decoder.received) == 1
    bad = bytes([frame[0] ^ 0x10]) + frame[1:]
    assert controller.on_frame(bad, a).xhat is None
    assert controller.refusals["FrameCRCError"] == 1
    with pytest.raises(FrameCRCError):
        sensor.on_frame(bytes([first.ack[0] ^ 1]) + first.ack[1:])
    sensor.on_frame(first.ack)
    _agree(sensor, controller)


def test_give_up_resync_restores_agreement_whether_or_not_the_frame_was_decoded() -> None:
    """The sensor gives up after 1 + retries sends; its RESYNC (the state of the last ACK and
    a packet in the grown box) brings the decoder back to the encoder even when the decoder
    had decoded the frame whose ACKs were all lost; a late copy of it is then refused."""
    spec, rec, plant, sensor, controller = _nodes()
    t_k, frame = _first_event(plant, sensor)
    got = controller.on_frame(frame, t_k + spec.design.channel.delay(20))  # decoded; ACK lost
    plant.update(got.r, got.xhat, controller.decoder.received[-1])
    t, resync = _give_up_and_resync(rec, plant, sensor, frame, t_k)
    assert sensor.abandoned == [1]
    assert decode_frame(resync).kind is FrameKind.RESYNC
    got2 = controller.on_frame(resync, t + spec.design.channel.delay(20))
    assert got2.xhat is not None and got2.base is not None
    plant.update(got2.r, got2.xhat, controller.decoder.received[-1], got2.base)
    assert sensor.on_frame(got2.ack) == ("ack", 2)
    _agree(sensor, controller)
    # the actuator applied frame 1 until the RESYNC's slot: x − x̂_dec is off the model
    ((r, gap),) = plant.resync_gaps
    assert r == got2.r and 0.0 < gap < 0.05
    late = controller.on_frame(frame, t + 2 * rec.rto)
    assert late.xhat is None and late.error
    (o,) = sensor.outages
    assert o.seq == 1 and o.restored_by == 2 and o.resyncs == 1


def test_restarted_controller_asks_and_accepts_only_its_nonce() -> None:
    """A restarted controller answers frames with a RESYNC_REQUEST; a RESYNC that does not
    echo its nonce is refused; the one that does restores the encoder's state."""
    spec, rec, plant, sensor, _ = _nodes()
    fresh = ControllerNode(spec.design, recovery=rec, rejoin=True)
    t_k, frame = _first_event(plant, sensor)
    got = fresh.on_frame(frame, t_k + spec.design.channel.delay(20))
    assert got.xhat is None and decode_frame(got.ack).kind is FrameKind.RESYNC_REQUEST
    kind, nonce = sensor.on_frame(got.ack)
    assert kind == "request" and nonce == fresh.nonce
    enc = sensor.encoder
    ev = plant.sample(t_k + 1e-3, "resync", enc.delta, enc.t_ref)
    wrong = sensor.resync(ev.t, ev.x, ev.V, ev.Vd, echo=(nonce + 1) % 2**32)
    assert fresh.on_frame(wrong, ev.t + 2e-3).xhat is None
    with pytest.raises(FrameCRCError):
        # one byte of the random nonce flipped (a byte set to b"x" left the frame as it
        # was whenever the nonce held 0x78 there, 1 run in 256)
        sensor.on_frame(got.ack[:-5] + bytes([got.ack[-5] ^ 0xFF]) + got.ack[-4:])
    right = sensor.resync(ev.t + 1e-3, ev.x, ev.V, ev.Vd, echo=nonce)
    ok = fresh.on_frame(right, ev.t + 3e-3)
    assert ok.xhat is not None and fresh.nonce is None
    sensor.on_frame(ok.ack)
    _agree(sensor, fresh)


def test_forged_frames_fail_the_tag() -> None:
    """With a key, a frame made without it is refused by both nodes, never decoded."""
    from bitrate_etc.network.roles.injector import forge_frame

    spec = prepare(str(scenario_path("delayed-sim1")), tag_bits=64)
    rec = recovery_of(spec, 64)
    key = FrameKey(b"k" * 32)
    controller = ControllerNode(spec.design, key=key, recovery=rec)
    sensor = SensorNode(spec.design, bits=spec.bits, key=key, recovery=rec)
    rng = np.random.default_rng(0)
    for _ in range(40):
        target, data = forge_frame(rng, 8)
        if target == "controller":
            assert controller.on_frame(data, 1.0).xhat is None
        else:
            with pytest.raises(Exception):  # noqa: B017 - any FrameError
                sensor.on_frame(data)
    assert controller.refusals["FrameAuthError"] + sum(sensor.refused.values()) == 40
    assert not controller.decoder.received


def test_faults_40s_processes_recover_and_agree() -> None:
    """delayed-sim1, 40 s, 5 % loss, 5 % duplication, reordering, 1e-4 bit flips (seed 1):
    every monitor holds, the encoder and the decoder agree at every ACK, no corrupted copy
    is decoded, the outage is recorded with its recovery time."""
    run = run_network(str(scenario_path("delayed-sim1")), faults=FAULTS, channel_seed=1, timeout=60)
    assert run.result.success, run.result.message
    rec = run.recovery()
    assert rec is not None
    assert rec["sync"]["max_disagreement"] == 0.0 and rec["sync"]["not_decoded"] == 0
    assert rec["corrupted_frames_decoded"] == 0
    assert rec["outages"] and rec["recovery_time_max"] is not None
    assert rec["retransmissions"] >= 1


def test_injected_frames_and_a_killed_controller(tmp_path: Path) -> None:
    """With a key, a fifth process injects forged and replayed frames: all are dropped (none
    decoded); the controller, killed (SIGKILL) after 6 frames and restarted, rejoins by
    RESYNC_REQUEST/RESYNC; the run finishes, encoder and decoder agree at every ACK, and
    every monitor holds unless the outage (its length set by the restart's real time)
    broke a guarantee, which is then reported after the outage's start."""
    key = tmp_path / "key"
    key.write_bytes(b"0123456789abcdef0123456789abcdef")
    key.chmod(0o600)
    run = run_network(
        str(scenario_path("delayed-sim1")),
        key_file=str(key),
        inject=20,
        inject_seed=3,
        kill_controller_after=6,
        timeout=60,
    )
    rec = run.recovery()
    assert rec is not None
    assert rec["restarts"] and rec["outages"]
    if not run.result.success:
        # the restart takes real time, so how long the controller is down depends on the
        # machine's load: a guarantee may break, but only after the outage began, and the
        # run says so
        first = min(o["start"] for o in rec["outages"])
        failed = [m for m in run.result.monitors if not m.ok]
        assert failed and all(m.where is None or m.where >= first for m in failed), [
            (m.name, m.where, first) for m in failed
        ]
    assert rec["sync"]["max_disagreement"] == 0.0
    inj = rec["injected"]
    assert inj["sent"] == {"forged": 20, "replayed": 20}
    assert "accepted" not in inj["dropped_by_controller"]
    assert "accepted" not in inj["dropped_by_sensor"]
    rates = run.rates()
    assert rates["data_bit_rate"] > rates["data_bit_rate_untagged"]


def test_failures_are_judged_against_the_declared_outages() -> None:
    """network.json's ``judged``: each failed monitor's first violation against the declared
    intervals (outages, suspended frames): during one, after one, or with none before it
    (``undeclared``: a guarantee broken while the run claimed it)."""
    from types import SimpleNamespace

    from bitrate_etc.network.launcher import NetworkRun
    from bitrate_etc.result import Monitor

    def judged(*monitors: Monitor) -> dict:
        outage = {"seq": 4, "start": 2.0, "end": 2.5, "recovery_time": 0.5, "restored_by": 4}
        run = NetworkRun(
            result=SimpleNamespace(monitors=monitors),  # type: ignore[arg-type]
            channel={"data": [], "ack": []},
            controller={},
            sensor={"outages": [outage]},
            options={},
        )
        return run.judged()

    def failed(name: str, first: float | None, where: float | None) -> Monitor:
        return Monitor(name, "rule", False, 2.0, 1.0, 0.0, where, "message", first)

    held = Monitor("bits", "rule", True, 1.0, 1.0, 0.0, 0.5, "message")
    j = judged(held, failed("performance", 2.25, 3.0), failed("encoding_error", 2.75, 2.8))
    assert [d["seq"] for d in j["declared"]] == [4] and j["undeclared"] == []
    rel = {f["name"]: (f["relation"], f["first"], f["exact"]) for f in j["failures"]}
    assert rel == {"performance": ("during", 2.25, True), "encoding_error": ("after", 2.75, True)}
    j = judged(failed("performance", 1.5, 3.0), failed("controller_state", None, 2.1))
    assert j["undeclared"] == ["performance"]  # it began before the outage: no fault explains it
    (cs,) = [f for f in j["failures"] if f["name"] == "controller_state"]
    assert cs["relation"] == "during" and cs["first"] == 2.1 and not cs["exact"]  # its where
    # an outage open at the end without its start declares nothing (and writes no None)
    run = NetworkRun(
        result=SimpleNamespace(monitors=(failed("performance", 3.0, 3.0),)),  # type: ignore[arg-type]
        channel={"data": [], "ack": []},
        controller={},
        sensor={"outages": [], "open_outage": True, "open_outage_from": None},
        options={},
    )
    assert run.judged()["undeclared"] == ["performance"]
    # a failure with no time at all cannot be placed: it counts as undeclared
    j = judged(failed("inter_transmission", None, None))
    assert j["failures"][0]["relation"] == "undated" and j["undeclared"] == ["inter_transmission"]


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("clock", "wal"),
        ("actuator", "late"),
        ("slot_policy", "first"),
        ("restart", "warm"),
        ("speed", 0.0),
        ("inject", -1),
        ("kill_controller_after", 0),
    ],
)
def test_run_network_refuses_options_out_of_range_before_any_process(
    option: str, value: object
) -> None:
    """Each option out of its range is refused up front, naming it and its value."""
    from bitrate_etc.network.errors import NetworkError

    with pytest.raises(NetworkError, match=f"`{option}` = {value!r}") as exc:
        run_network(str(scenario_path("inst-p12")), **{option: value})  # type: ignore[arg-type]
    assert exc.value.parameter == option


def test_the_virtual_channel_never_hands_out_a_time_before_its_own() -> None:
    """A delivery left in the virtual channel's schedule from a round that ended early (the
    sensor took an ACK first; a restarted controller's RESYNC_REQUEST came in at that time)
    is handed out in the next round at the channel's time, not at its own past time: a
    sensor that answered it at that past time sent RESYNCs back in time (transmission 12
    at 22.48 s after transmission 11 at 25.31 s, then 230 RESYNCs, an inter-transmission
    time of -2.8 s, in 1 of 10 runs of docs/network.md's all-in-one command)."""
    import asyncio
    from types import SimpleNamespace

    from bitrate_etc.network.clock import VirtualClock
    from bitrate_etc.network.emulator import Faults
    from bitrate_etc.network.roles.channel import _Rounds
    from bitrate_etc.network.runtime import prepare

    sent: list[tuple[str, str, dict]] = []  # type: ignore[type-arg]

    class _Node:
        def __init__(self) -> None:
            self.spec = prepare(str(scenario_path("delayed-sim1")))
            self.opts = SimpleNamespace(faults=Faults(), channel_seed=0, recovery=True)
            self.clock = VirtualClock()
            self.peers: dict[str, object] = {}

        def send(self, to: str, op: str, **kw: object) -> None:
            sent.append((to, op, kw))

        async def get(self, *ops: str, timeout: float | None = None) -> dict:  # type: ignore[type-arg]
            return {"op": "took", "accepted": True}

    async def main() -> None:
        channel = _Rounds(_Node())  # type: ignore[arg-type]
        channel.clock.observe(22.0)
        channel.push("ack", b"request", channel.clock.now())  # due at 22 s, not handed out
        channel.clock.observe(25.0)  # the sensor's next frame, at 25 s
        await channel.round_(26.0)

    asyncio.run(main())
    frames = [kw for to, op, kw in sent if to == "sensor" and op == "frame"]
    assert frames and all(float(kw["t"]) >= 25.0 for kw in frames), frames  # type: ignore[arg-type]
