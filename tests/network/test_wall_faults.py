"""Faults on the wall clock (docs/network.md, "Authentication against a third process",
"Controller restart"): a fifth process's forged and replayed frames, and a controller
killed (SIGKILL) mid-run and replaced, cold or from a standby, over the slot protocol.

The end-to-end runs are 8 s of examples/network/paper-delayed-wall.toml at speed 8 (about
1 s real after the start). What they assert holds under any load of the machine: nothing
injected is decoded or applied, every frame is accounted for, the encoder and the decoder
agree at every ACK_AT, and a guarantee broken is broken only after the outage began, and
reported."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from bitrate_etc.network.errors import FrameReplayed, NetworkError
from bitrate_etc.network.frame import Frame, FrameKey, encode_frame
from bitrate_etc.network.launcher import run_network
from bitrate_etc.network.node import SENSOR_PERIOD, wall_recovery_of
from bitrate_etc.network.nodes import ControllerNode, SensorNode
from bitrate_etc.network.recovery import SlotRule
from bitrate_etc.network.runtime import PlantCore, prepare
from bitrate_etc.paper import scenario_path

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "network" / "paper-delayed-wall.toml"
KEY = b"0123456789abcdef0123456789abcdef"


@pytest.fixture
def key_file(tmp_path: Path) -> str:
    path = tmp_path / "key"
    path.write_bytes(KEY)
    path.chmod(0o600)  # a key readable by others is refused
    return str(path)


def _agreement(run) -> dict:  # type: ignore[no-untyped-def]
    rec = run.recovery()
    assert rec is not None
    sync = next(m for m in run.result.monitors if m.name == "encoder_decoder_sync")
    assert sync.ok and rec["sync"]["max_disagreement"] == 0.0 and rec["sync"]["not_decoded"] == 0
    return rec


def _broken_only_after(run, start: float) -> None:  # type: ignore[no-untyped-def]
    """Every failed monitor failed at or after ``start`` (a monitor without a time: after)."""
    failed = [m for m in run.result.monitors if not m.ok]
    assert all(m.where is None or m.where >= start for m in failed), [
        (m.name, m.where, start) for m in failed
    ]


def test_restarted_controller_on_slots_asks_and_decodes_the_resync_at_a_slot() -> None:
    """Without sockets: a controller of the slot protocol started with rejoin refuses a DATA
    frame (it has no state) and answers with its RESYNC_REQUEST; the sensor's RESYNC echoing
    the nonce is decoded at the slot the rule picks (r ≤ t_s + T_M), both ends agree, and the
    request repeated afterwards (a replay) is refused by the sensor."""
    spec = prepare(str(EXAMPLE), tag_bits=64)
    d = spec.design
    from bitrate_etc.network.node import NodeOptions

    opts = NodeOptions(
        role="sensor",
        experiment=str(EXAMPLE),
        listen=("127.0.0.1", 1),
        peers={"plant": ("127.0.0.1", 2), "channel": ("127.0.0.1", 3)},
        clock="wall",
        speed=8.0,
        key=FrameKey(KEY),
        session=b"a test session",
    )
    rec = wall_recovery_of(spec, opts)
    key = FrameKey(KEY)
    rule = SlotRule(SENSOR_PERIOD, d.T_M)
    sensor = SensorNode(d, bits=spec.bits, key=key, recovery=rec, slots=rule)
    fresh = ControllerNode(d, key=key, recovery=rec, rejoin=True, slots=rule)
    plant = PlantCore(spec)
    enc = sensor.encoder
    got = plant.predict(enc.delta, enc.t_ref)
    assert got is not None
    ev = plant.sample(got[0] - SENSOR_PERIOD, got[1])
    _k, packet = sensor.transmit_packet(ev.t, ev.xe, ev.V, ev.Vd, ev.reason)
    data = encode_frame(Frame.data(1, bytes(2) + packet), key=key)
    refused = fresh.on_frame(data, ev.t + 0.01)
    assert refused.xhat is None and refused.refusal == "FrameStale" and refused.ack is not None
    kind, nonce = sensor.on_frame(refused.ack)
    assert kind == "request" and nonce == fresh.nonce
    t_s = ev.t + 0.02
    ev2 = plant.sample(t_s, "resync", enc.delta, enc.t_ref)
    frame = sensor.resync(t_s, ev2.x, ev2.V, ev2.Vd, echo=nonce)
    ok = fresh.on_frame(frame, t_s + 0.005, ready=t_s + 0.03)
    assert ok.xhat is not None and ok.slot is not None and fresh.nonce is None
    assert ok.r == t_s + ok.slot * SENSOR_PERIOD and ok.r <= t_s + d.T_M  # the latest slot
    assert sensor.on_frame(ok.ack or b"") == ("ack", 2)
    dec = fresh.decoder
    assert (enc.r, enc.t_ref, enc.delta) == (dec.r, dec.t_ref, dec.delta)
    assert (enc.xhat_r == dec.xhat_r).all()
    with pytest.raises(FrameReplayed):  # its RESYNC was acknowledged: a replay
        sensor.on_frame(refused.ack)
    # the frame given up on could have been decoded no earlier than the latest slot within
    # T_M (the controller's rule, which the sensor holds): the outage runs from there
    (o,) = sensor.outages
    start = rule.earliest(ev.t, 0.0)
    assert start == rule.choose(ev.t, 0.0, ev.t + 0.05)[1] and start <= ev.t + d.T_M
    assert (o.seq, o.start, o.end, o.resyncs) == (1, start, ok.r, 1)


def test_wall_clock_refuses_recovery_without_the_slot_protocol(key_file: str) -> None:
    """An instantaneous design has T_M = 0: on the wall clock no frame may be late, so
    injection (which needs the recovery protocol) is refused, naming the rule."""
    with pytest.raises(NetworkError, match="T_M = 0") as exc:
        run_network(
            str(scenario_path("inst-p12")), clock="wall", speed=8.0, key_file=key_file, inject=5
        )
    assert exc.value.parameter == "clock" and "Theorem V.4" in str(exc.value)


def test_wall_clock_injected_frames_are_all_refused(key_file: str) -> None:
    """With a key, 20 forged and 20 replayed frames (ACK_AT, ACK, RESYNC_REQUEST to the
    sensor; DATA, RESYNC to the controller) from a fifth process on the wall clock: none is
    decoded or applied, each one is read and refused or counted as arriving after its target
    ended; agreement at every ACK_AT; the guarantee as without them (every monitor holds, or
    the suspended frames are listed with their reasons)."""
    run = run_network(
        str(EXAMPLE),
        clock="wall",
        speed=8.0,
        horizon=8.0,
        timeout=40,
        key_file=key_file,
        inject=20,
        inject_seed=3,
    )
    rec = _agreement(run)
    inj = rec["injected"]
    assert inj["sent"] == {"forged": 20, "replayed": 20}
    for target in ("controller", "sensor"):
        t = inj[target]
        assert t["applied"] == 0, t
        assert not {"decoded", "accepted", "answered"} & set(t["read"]), t
        assert sum(t["read"].values()) + t["not_read_after_end"] + t["unaccounted"] == t["sent"]
        assert t["unaccounted"] == 0 and t["not_read_while_down"] == 0
    assert inj["controller"]["sent"] + inj["sensor"]["sent"] == 40
    # a forged frame fails its tag: every forged frame read is refused as such
    auth = sum(inj[t]["read"].get("FrameAuthError", 0) for t in ("controller", "sensor"))
    assert auth <= 20
    late_report = run.lateness()
    assert late_report is not None
    if not all(m.ok for m in run.result.monitors):
        assert late_report["guarantee_suspended"]
        assert all(s["reasons"] for s in late_report["guarantee_suspended"])


def _requests_answered_at_once(run) -> None:  # type: ignore[no-untyped-def]
    """Each RESYNC_REQUEST the sensor took is answered by the next frame it sends, a RESYNC
    echoing it (sent before the next DATA frame's event, whether a frame was in flight or
    not), sampled on the encoder's grid t_s = r_j + m h at or after the request's arrival (or
    before it, by a RESYNC whose sample was awaited when it arrived) and the plant's last
    jump before it."""
    sensor = run.sensor
    txs = sensor["transmissions"]
    h = sensor["sensor_period"]
    for q in sensor["requests_answered"]:
        if "seq" not in q:  # the run ended before its sample
            continue
        tx = txs[q["seq"] - 1]
        assert tx["k"] == q["seq"] and tx["reason"].startswith("resync") and tx["t"] == q["t_s"]
        assert all(x["t"] <= q["at"] for x in txs[: q["seq"] - 1]), (q, txs)
        # at or after the request's arrival, unless it arrived while the sample of a RESYNC
        # the sensor had begun on its own was waited for: that RESYNC answers it
        assert q["at"] <= q["t_s"] or (q["during_sample"] and q["t_s"] <= q["at"]), q
        assert q["at"] <= q["sent"] and q["t_s"] <= q["sent"] == sensor["sends"][str(q["seq"])][0]
        later = [x["t"] for x in txs[q["seq"] :] if not x["reason"].startswith("resync")]
        assert all(q["sent"] < t for t in later)
        jumps = [float(u["a"]) for u in sensor["plant_applied"] if float(u["a"]) <= q["at"]]
        assert q["t_s"] >= max(jumps, default=-math.inf)
        # the grid restarts at the encoder's last reception: the last acknowledged state's r
        before = [st["r"] for st in sensor["states"] if st["k"] < q["seq"]]
        base = before[-1] if before else run.result.design.t0
        m = round((q["t_s"] - base) / h)
        assert m >= 0 and q["t_s"] == base + m * h, (q, base)


def test_request_to_an_idle_sensor_is_answered_at_its_next_sample() -> None:
    """Without sockets: a RESYNC_REQUEST taken while nothing is in flight makes a RESYNC due
    (``asked``); the same nonce again is not answered twice, neither while due nor while its
    RESYNC is in flight; the RESYNC is sampled at the first grid point r_j + m h at or after
    the request and the plant's last jump, and the plant withdraws the DATA sample it
    replaced."""
    from bitrate_etc.network.node import NodeOptions
    from bitrate_etc.network.roles.sensor import _resync_sample

    spec = prepare(str(EXAMPLE), tag_bits=64)
    d, h = spec.design, SENSOR_PERIOD
    key = FrameKey(KEY)
    opts = NodeOptions(
        role="sensor",
        experiment=str(EXAMPLE),
        listen=("127.0.0.1", 1),
        peers={"plant": ("127.0.0.1", 2), "channel": ("127.0.0.1", 3)},
        clock="wall",
        speed=8.0,
        key=key,
        session=b"a test session",
    )
    rule = SlotRule(h, d.T_M)
    sensor = SensorNode(
        d, bits=spec.bits, key=key, recovery=wall_recovery_of(spec, opts), slots=rule
    )
    fresh = ControllerNode(d, key=key, recovery=sensor.recovery, rejoin=True, slots=rule)
    plant = PlantCore(spec)
    enc = sensor.encoder
    got = plant.predict(enc.delta, enc.t_ref)
    assert got is not None
    plant.sample(got[0] - h, got[1])  # the DATA sample the sensor waits for
    assert plant.events == 1
    kind, nonce = sensor.on_frame(fresh.request())
    assert kind == "request" and sensor.pending is None
    assert sensor.ask(nonce) and sensor.asked == nonce and sensor.answering(nonce)
    assert not sensor.ask(nonce)  # due already
    plant.withdraw_sample()
    assert plant.events == 0 and plant.found is None
    since = plant.loop.point.t
    t_s = _resync_sample(enc.r, since + 0.0104, h, 0)
    assert t_s == enc.r + 11 * h and t_s >= since + 0.0104 > t_s - h
    assert _resync_sample(enc.r, enc.r, h, 1) == enc.r + h  # j_min
    ev = plant.sample(t_s, "resync", enc.delta, enc.t_ref)
    frame = sensor.resync(t_s, ev.x, ev.V, ev.Vd, echo=sensor.asked or 0)
    assert sensor.asked is None and sensor.answering(nonce) and not sensor.ask(nonce)
    ok = fresh.on_frame(frame, t_s + 0.005, ready=t_s + 0.03)
    assert ok.xhat is not None and ok.kind is not None and ok.kind.name == "RESYNC"
    assert ok.r == rule.choose(t_s, ok.delay or 0.0, t_s + 0.03)[1]
    assert sensor.on_frame(ok.ack or b"") == ("ack", 1)
    assert sensor.outages == [] and not sensor.answering(nonce)  # nothing was given up


@pytest.mark.parametrize("mode", ["standby", "cold"])
def test_wall_clock_controller_restart(key_file: str, mode: str) -> None:
    """The controller is SIGKILLed after 2 decoded frames and replaced (``standby``: a
    process started and warmed up ahead; ``cold``: a new one, whose imports take about
    0.5-2 s real, i.e. 4-16 s simulated at speed 8, longer than this run). The run finishes;
    the restart is reported (kill, bind, request, and the RESYNC that restored agreement at
    a slot, or none); agreement at every ACK_AT, after the rejoin included; a monitor fails
    only after the kill, and then the outage is reported (closed, or open at the end)."""
    run = run_network(
        str(EXAMPLE),
        clock="wall",
        speed=8.0,
        horizon=8.0,
        timeout=40,
        key_file=key_file,
        kill_controller_after=2,
        restart=mode,
    )
    rec = _agreement(run)
    [r] = rec["restarts"]
    assert r["mode"] == mode and r["decoded_before"] >= 2 and r["killed_at"] is not None
    if r["bound_at"] is not None:
        assert r["bound_at"] >= r["killed_at"] and r["down_real_s"] > 0
    if r["agreement_restored_at"] is not None:  # by a RESYNC echoing its nonce, at a slot
        assert r["restored_by"]["kind"] == "RESYNC" and r["request_at"] is not None
        assert r["agreement_restored_at"] >= r["request_at"] >= r["bound_at"]
        assert r["recovery_time"] == r["agreement_restored_at"] - r["killed_at"]
        frames = [f for f in run.controller["frames"] if f.get("rejoined") and "lateness" in f]
        assert frames and frames[0]["kind"] == "RESYNC"
    _broken_only_after(run, r["killed_at"])
    _requests_answered_at_once(run)
    if r["agreement_restored_at"] is not None:  # by the RESYNC answering its request
        assert any("seq" in q for q in run.sensor["requests_answered"])
    if r["monitors_failed_after_kill"]:  # the outage is reported, closed or open at the end
        assert r["outages"] or rec["outage_open_at_end"]
        suspended = (run.lateness() or {}).get("guarantee_suspended", [])
        assert suspended and all(s["reasons"] for s in suspended)


def test_wall_clock_injected_frames_after_the_end_are_counted(key_file: str) -> None:
    """More injected frames than the run lasts (2 s at speed 8, 0.25 s real; 160 frames, one
    per 5 ms real): those that reach a process after its run ended are counted as such, and
    every frame is accounted for; none is applied."""
    run = run_network(
        str(EXAMPLE),
        clock="wall",
        speed=8.0,
        horizon=2.0,
        timeout=40,
        key_file=key_file,
        inject=80,
        inject_seed=5,
    )
    inj = _agreement(run)["injected"]
    late = 0
    for target in ("controller", "sensor"):
        t = inj[target]
        assert t["applied"] == 0, t
        assert sum(t["read"].values()) + t["not_read_after_end"] + t["unaccounted"] == t["sent"]
        late += t["not_read_after_end"] + t["read"].get("after the end", 0)
    assert inj["controller"]["sent"] + inj["sensor"]["sent"] == 160
    assert late > 0
