"""The attack suite: what a third party on loopback can send to a run, and what it gets.

Each attack of issue 21 is tried against the piece that must refuse it (the frame tag, the
message link, the endpoint, the key file) and, bounded in count and time, against a whole
run: the run is never steered, every datagram is refused and counted, and a run whose
process dies still writes its result, naming the process that failed first.
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import stat
import subprocess
import threading
import time
from pathlib import Path

import pytest

from bitrate_etc.cli import main
from bitrate_etc.network import launcher
from bitrate_etc.network.errors import FrameAuthError, KeyFileError, MessageRefused
from bitrate_etc.network.frame import Frame, FrameKey, decode_frame, encode_frame
from bitrate_etc.network.keys import load_key, new_key, new_session
from bitrate_etc.network.link import Link
from bitrate_etc.network.node import Node, NodeOptions
from bitrate_etc.network.nodes import ControllerNode, SensorNode
from bitrate_etc.network.recovery import Recovery
from bitrate_etc.network.runtime import prepare
from bitrate_etc.network.udp import open_endpoint
from bitrate_etc.paper import scenario_path

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "network" / "paper-delayed-wall.toml"

KEY = FrameKey(bytes(range(32)))
A, B = b"session-A-------", b"session-B-------"


# ---------------------------------------------------------------- frames: session, direction


def test_a_frame_of_another_run_never_verifies() -> None:
    """D1: the tag covers the run's session id, so an ACK_AT recorded in an earlier run under
    the same key fails its tag in this one (the sequence numbers start at 1 in both)."""
    old, new = KEY.with_session(A), KEY.with_session(B)
    recorded = encode_frame(Frame.ack_at(1, 250), key=old)
    assert decode_frame(recorded, key=old).seq == 1
    with pytest.raises(FrameAuthError):
        decode_frame(recorded, key=new)
    design = prepare(str(scenario_path("delayed-sim1"))).design
    sensor = SensorNode(design, key=new, recovery=Recovery(slot=1e-3, rto=3e-3, retries=3))
    with pytest.raises(FrameAuthError):
        sensor.on_frame(recorded)


def test_the_tag_covers_the_direction() -> None:
    """The direction of the frame's kind is in its tag's input: a DATA frame whose kind byte
    is rewritten to an ACK_AT (same bytes otherwise, CRC fixed) does not verify, and the tags
    of the two kinds over the same fields differ."""
    import zlib

    key = KEY.with_session(A)
    wire = bytearray(encode_frame(Frame.data(3, b"\x00\x01"), key=key))
    wire[1] = (wire[1] & 0xF0) | 5
    wire[-4:] = zlib.crc32(bytes(wire[:-4])).to_bytes(4, "big")
    with pytest.raises(FrameAuthError):
        decode_frame(bytes(wire), key=key)
    assert key.tag(b"\x01\x81abc") != key.tag(b"\x01\x85abc")


def test_a_controller_refuses_frames_of_another_run() -> None:
    """A DATA frame of the first event, sealed in session A: decoded in session A, refused
    by its tag in session B."""
    import bitrate_etc as be

    run = be.simulate(be.load_experiment(scenario_path("inst-p12")), horizon=2.0)
    tx, xe = run.transmissions[0], run.trajectory.xe[0]
    for session, decoded in ((A, True), (B, False)):
        sensor = SensorNode(run.design, key=KEY.with_session(A))
        frame = sensor.transmit(tx.t, xe, tx.b * tx.Vd, tx.Vd, tx.reason)
        got = ControllerNode(run.design, key=KEY.with_session(session)).on_frame(frame, tx.r)
        assert (got.xhat is not None) == decoded, got.error
        if not decoded:
            assert "tag" in got.error.lower()


# ---------------------------------------------------------------- the processes' messages


PEERS = {"sensor": ("127.0.0.1", 7002), "controller": ("127.0.0.1", 7003)}


def _pair(key: FrameKey | None = KEY) -> tuple[Link, Link]:
    plant = Link("plant", PEERS, A, key)
    sensor = Link("sensor", {"plant": ("127.0.0.1", 7001)}, A, key)
    return plant, sensor


@pytest.mark.parametrize("key", [KEY, None], ids=["keyed", "unkeyed"])
def test_a_message_opens_once_from_its_peer(key: FrameKey | None) -> None:
    plant, sensor = _pair(key)
    wire = sensor.seal("plant", "advance", {"k": 0, "delta": 1.5, "t_ref": 0.0})
    msg = plant.open(wire, PEERS["sensor"])
    assert (msg["op"], msg["sender"], msg["k"]) == ("advance", "sensor", 0)
    with pytest.raises(MessageRefused) as exc:
        plant.open(wire, PEERS["sensor"])
    assert exc.value.reason == "replayed"
    with pytest.raises(MessageRefused) as exc:  # the sensor's message from another address
        plant.open(sensor.seal("plant", "advance", {}), ("127.0.0.1", 9999))
    assert exc.value.reason == "sender"
    with pytest.raises(MessageRefused) as exc:  # sealed for another receiver
        plant.open(sensor.seal("channel", "frame", {}), PEERS["sensor"])
    assert exc.value.reason == "receiver"


def test_forged_messages_are_refused_by_reason() -> None:
    """D2-D5: what a third party sends without the key: a forged ``update``, an unknown op,
    a malformed array, a ``finish``; a message of another run (session) or another key."""
    plant, _ = _pair()
    attacks = {
        b'{"op": "hello"}': "tag",
        b'{"op": "update", "sender": "controller", "to": "plant", "n": 1}'
        + b"\0"
        + bytes(32): "tag",
        b"\xff\xfe": "tag",
        Link("sensor", {}, B, KEY).seal("plant", "finish", {}): "tag",
        Link("sensor", {}, A, FrameKey(bytes(32))).seal("plant", "finish", {}): "tag",
    }
    for data, reason in attacks.items():
        with pytest.raises(MessageRefused) as exc:
            plant.open(data, PEERS["sensor"])
        assert exc.value.reason == reason, data
    bare = Link("plant", PEERS, A, None)
    unkeyed = {
        b'{"op": "hello"}': "malformed",
        b'{"op": "x", "a": {"array": 5, "shape": 3}}': "malformed",
        b"not json": "malformed",
        Link("sensor", {}, B, None).seal("plant", "finish", {}): "session",
    }
    for data, reason in unkeyed.items():
        with pytest.raises(MessageRefused) as exc:
            bare.open(data, PEERS["sensor"])
        assert exc.value.reason == reason, data


def test_a_node_hears_its_peers_only_under_a_flood() -> None:
    """A node on loopback: 2000 datagrams from a third party's socket (forged messages, a
    forged ``finish``, random bytes) are dropped by the endpoint before its queue, counted by
    source address; a genuine peer's message gets through; nothing else is queued; a wait
    with nothing to read ends at its timeout."""
    spec = prepare(str(scenario_path("delayed-sim1")))

    async def scenario() -> tuple[dict, list[str], dict]:
        ep = await open_endpoint("127.0.0.1", 0)
        peer_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer_sock.bind(("127.0.0.1", 0))
        peer = peer_sock.getsockname()
        opts = NodeOptions(
            role="plant",
            experiment="x",
            listen=ep.local_address,
            peers={"sensor": peer, "controller": ("127.0.0.1", 9)},
            key=KEY,
            session=A,
        )
        node = Node(opts, spec, ep)
        pump = asyncio.create_task(node.pump())
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        forged = [
            b'{"op": "finish", "sender": "sensor", "to": "plant", "n": 1}',
            b'{"op": "hello"}',
            os.urandom(40),
        ]
        for i in range(2000):
            attacker.sendto(forged[i % 3], ep.local_address)
            if i % 20 == 0:  # the event loop reads between bursts
                await asyncio.sleep(0)
        await asyncio.sleep(0.05)
        sensor = Link("sensor", {"plant": ep.local_address}, A, KEY)
        peer_sock.sendto(sensor.seal("plant", "advance", {"k": 0}), ep.local_address)
        peer_sock.sendto(b'{"op": "hello"}', ep.local_address)  # from the peer, no tag
        bad_array = sensor.seal("plant", "x", {"a": {"array": 5, "shape": 3}})
        peer_sock.sendto(bad_array, ep.local_address)  # the peer's, a malformed array
        got = await node.get("advance", timeout=5.0)
        silence = await node.get("advance", timeout=0.05)
        await asyncio.sleep(0.05)
        report = node.link_report()
        node.done = True
        pump.cancel()
        ep.close()
        attacker.close()
        peer_sock.close()
        return got, [silence["op"]], report

    got, silence, report = asyncio.run(scenario())
    assert got["op"] == "advance" and got["sender"] == "sensor"
    assert silence == ["silence"]
    assert report["refused_messages"] == {"tag": 1, "malformed": 1}
    assert 0 < sum(report["refused_sources"].values()) <= 2000
    assert report["dropped_queue_full"] == 0


# ---------------------------------------------------------------- keys


def test_key_new_is_private_and_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "run.key"
    assert main(["key", "new", str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = load_key(path)
    assert len(key.key) == 32
    with pytest.raises(KeyFileError, match="never overwritten"):
        new_key(path)
    assert main(["key", "new", str(path)]) == 2


def test_a_readable_or_missing_key_is_refused_with_the_fix(tmp_path: Path) -> None:
    path = tmp_path / "k"
    path.write_text(os.urandom(32).hex())
    path.chmod(0o644)
    with pytest.raises(KeyFileError, match=r"mode 0644.*chmod 600"):
        load_key(path)
    with pytest.raises(KeyFileError, match="bitrate-etc key new"):
        load_key(tmp_path / "missing")
    path.chmod(0o600)
    path.write_text("abcd")
    with pytest.raises(KeyFileError, match="at least 16"):
        load_key(path)


def test_the_cli_refuses_a_missing_key_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["network", str(scenario_path("delayed-sim1")), "--key-file", str(tmp_path / "none")])
    err = capsys.readouterr().err
    assert rc == 2 and "bitrate-etc key new" in err and "internal error" not in err


def test_a_keyed_node_needs_the_session() -> None:
    with pytest.raises(ValueError, match="--session"):
        NodeOptions(
            role="plant",
            experiment="x",
            listen=("127.0.0.1", 0),
            peers={"sensor": ("127.0.0.1", 1), "controller": ("127.0.0.1", 2)},
            key=KEY,
        )


def test_new_sessions_differ() -> None:
    assert len({new_session() for _ in range(8)}) == 8


# ---------------------------------------------------------------- whole runs, attacked


class _Spawned:
    """Every process a run starts, by role (the launcher's ``subprocess.Popen``)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.ports: list[int] = []
        real_popen, real_ports = subprocess.Popen, launcher.free_ports

        def popen(args, **kw):  # type: ignore[no-untyped-def]
            p = real_popen(args, **kw)
            self.procs.setdefault(args[4], p)
            return p

        def ports(count: int, host: str = "127.0.0.1") -> list[int]:
            got = real_ports(count, host)
            self.ports += got
            return got

        monkeypatch.setattr(launcher.subprocess, "Popen", popen)
        monkeypatch.setattr(launcher, "free_ports", ports)


def _flood(ports: list[int], stop: threading.Event) -> int:
    """A third party: forged messages (an update, an unknown op, a malformed array, a
    finish), random frames and bytes to every port of the run, until ``stop``."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    payloads = [
        b'{"op": "update", "sender": "controller", "to": "plant", "n": 7, "r": 1.0}',
        b'{"op": "hello"}',
        b'{"op": "x", "a": {"array": 5, "shape": 3}}',
        b'{"op": "finish", "sender": "sensor", "to": "channel", "n": 99}',
        encode_frame(Frame.ack_at(1, 250), key=KEY),
        os.urandom(30),
    ]
    sent = 0
    while not stop.is_set() and sent < 200_000:
        for port in list(ports):
            for p in payloads:
                s.sendto(p, ("127.0.0.1", port))
                sent += 1
        time.sleep(0.0005)
    s.close()
    return sent


def test_a_flooded_and_forged_run_is_not_steered(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """D2-D6, D8 in one run (virtual clock, a key): a third party floods every port of the
    run with forged messages and frames while it runs. The run completes with the same
    transmissions as without it, every monitor as without it, no datagram of the flood
    counted in the channel's bits, and each process reports what it refused."""
    key = tmp_path / "k"
    new_key(key)
    exp = str(scenario_path("delayed-sim1"))
    quiet = launcher.run_network(exp, key_file=str(key), horizon=5.0, timeout=60)
    spawned = _Spawned(monkeypatch)
    stop = threading.Event()
    sent = [0]

    def attacker() -> None:
        while len(spawned.ports) < 4 and not stop.is_set():
            time.sleep(0.01)
        sent[0] = _flood(spawned.ports, stop)

    thread = threading.Thread(target=attacker)
    thread.start()
    try:
        run = launcher.run_network(exp, key_file=str(key), horizon=5.0, timeout=90)
    finally:
        stop.set()
        thread.join()
    assert run.status == "completed", run.failure
    assert sent[0] > 0
    assert [t.t for t in run.result.transmissions] == [t.t for t in quiet.result.transmissions]
    assert run.result.status == quiet.result.status
    assert run.bits()["data_frames"] == quiet.bits()["data_frames"]
    links = run.options["links"]
    assert set(links) == {"plant", "sensor", "controller", "channel"}
    assert sum(x["refused_datagrams"] for x in links.values()) > 0
    for role, x in links.items():
        assert x["authenticated"], role


def test_a_killed_sensor_is_named_and_the_result_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """D7 and the result whatever happens: the sensor SIGKILLed mid-run (wall clock). The
    run ends at once (not 30 s later), names the sensor as the process that failed first,
    writes result.json and network.json with a truthful status and the data up to the
    failure."""
    key = tmp_path / "k"
    new_key(key)
    spawned = _Spawned(monkeypatch)
    killed: list[float] = []
    started: list[float] = []
    handshake = launcher._Supervisor.handshake

    def started_at(self, *args):  # type: ignore[no-untyped-def]
        got = handshake(self, *args)
        started.append(time.monotonic())
        return got

    monkeypatch.setattr(launcher._Supervisor, "handshake", started_at)

    def killer() -> None:
        deadline = time.monotonic() + 60
        while not started and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(2.5)  # into the run (5 s real), after its first frames
        spawned.procs["sensor"].kill()
        killed.append(time.monotonic())

    thread = threading.Thread(target=killer)
    thread.start()
    t0 = time.monotonic()
    try:
        run = launcher.run_network(
            str(EXAMPLE),
            clock="wall",
            speed=8.0,
            horizon=40.0,
            key_file=str(key),
            timeout=90,
        )
    finally:
        thread.join()
    assert killed and time.monotonic() - killed[0] < 15.0
    assert run.failure is not None and run.failure["first"] == "sensor", run.failure
    assert run.status == "crashed"
    assert "NETWORK RUN CRASHED" in run.result.message and "sensor" in run.result.message
    assert run.result.status in ("stopped", "violation")
    # the record up to the failure: the plant's trajectory to its last point, then nothing
    end = float(run.result.trajectory.t[-1])
    assert 0.0 < end < 40.0
    assert any(m.name == "network_failure" and not m.ok for m in run.result.monitors)
    out = tmp_path / "out"
    launcher.write_network(run, out, "")
    result = json.loads((out / "result.json").read_text())
    assert result["status"] == str(run.result.status)
    net = json.loads((out / "network.json").read_text())
    assert net["run"]["status"] == "crashed" and net["run"]["failure"]["first"] == "sensor"
    assert time.monotonic() - t0 < 60


# ---------------------------------------------------------------- what the result says


@pytest.fixture(scope="module")
def held() -> object:
    import bitrate_etc as be

    res = be.simulate(be.load_experiment(scenario_path("inst-p12")), horizon=2.0)
    assert res.success and res.message.startswith("all guarantees held")
    return res


def _wall_run(result: object, applied_at: float, failure: dict | None = None):  # type: ignore[no-untyped-def]
    t_k, tm = 1.0, 0.25
    frame = {"seq": 1, "t_k": t_k, "lateness": 0.02, "lateness_vs_T_M": 0.02 - tm}
    applied = {"seq": 1, "k": 1, "a": applied_at, "r": applied_at, "arrival": None}
    return launcher.NetworkRun(
        result=result,  # type: ignore[arg-type]
        channel={"data": [], "ack": []},
        controller={"frames": [frame]},
        sensor={"protocol": "slot", "plant_applied": [applied], "transmissions": []},
        options={"actuator": "arrival", "T_M": tm, "clock": "wall"},
        failure=failure,
    )


def test_a_run_whose_premises_failed_does_not_say_all_guarantees_held(held: object) -> None:
    """One frame 255 ms late against T_M = 0.25 s: every monitor held, but the headline
    says the theorem's premises failed; in time, the message is the simulator's."""
    late = _wall_run(held, 1.0 + 0.255)
    assert late.lateness()["theorem_premises_hold"] is False  # type: ignore[index]
    msg = late.headline().message
    assert "all guarantees held" not in msg and "premises failed for 1 frames" in msg
    assert late.headline().status == "success"
    in_time = _wall_run(held, 1.0 + 0.25)
    assert in_time.headline().message == held.message  # type: ignore[attr-defined]


def test_a_failed_run_says_how_and_who(held: object) -> None:
    failure = {"status": "crashed", "first": "sensor", "error": "killed by signal 9"}
    res = _wall_run(held, 1.25, failure).headline()
    assert res.status == "stopped" and res.summary.status == "stopped"
    assert res.message.startswith("NETWORK RUN CRASHED (the sensor failed first: killed by")


def test_the_virtual_clock_has_no_lateness_line(held: object) -> None:
    """The "2 of 0 frames with the guarantee suspended" line came from a virtual-clock run
    with frames given up on: the virtual clock has no lateness record."""
    run = launcher.NetworkRun(
        result=held,  # type: ignore[arg-type]
        channel={"data": [], "ack": []},
        controller={},
        sensor={"abandoned": [3, 4]},
        options={"clock": "virtual"},
    )
    assert run.lateness() is None


def test_every_wait_ends(monkeypatch: pytest.MonkeyPatch) -> None:
    """D6: a wait for a peer's message that never comes (a flood of refused datagrams does
    not extend it) raises PeerSilent naming the wait and the link's counts."""
    from bitrate_etc.network import node as node_mod
    from bitrate_etc.network.errors import PeerSilent

    monkeypatch.setattr(node_mod, "IDLE_TIMEOUT", 0.3)
    spec = prepare(str(scenario_path("delayed-sim1")))

    async def scenario() -> str:
        ep = await open_endpoint("127.0.0.1", 0)
        opts = NodeOptions(
            role="sensor",
            experiment="x",
            listen=ep.local_address,
            peers={"plant": ("127.0.0.1", 9), "channel": ("127.0.0.1", 10)},
        )
        node = Node(opts, spec, ep)
        pump = asyncio.create_task(node.pump())
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

        async def flood() -> None:
            for _ in range(100):
                attacker.sendto(b'{"op": "event"}', ep.local_address)
                await asyncio.sleep(0.005)

        flooding = asyncio.create_task(flood())
        t0 = time.monotonic()
        try:
            await node.get("event")
        except PeerSilent as exc:
            waited = time.monotonic() - t0
            assert 0.25 < waited < 2.0
            return str(exc)
        finally:
            flooding.cancel()
            node.done = True
            pump.cancel()
            ep.close()
            attacker.close()
        return "no timeout"

    msg = asyncio.run(scenario())
    assert "waited 0.3 s for event" in msg and "datagrams refused" in msg, msg


def test_an_unauthenticated_run_warns(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["network", str(scenario_path("delayed-sim1")), "--horizon", "0.3"])
    err = capsys.readouterr().err
    assert rc in (0, 1) and "UNAUTHENTICATED" in err and "bitrate-etc key new" in err
