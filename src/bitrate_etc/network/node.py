"""The process framework of the network runtime, shared by every role (:mod:`.roles`).

A process of a networked loop is a :class:`Node`: one UDP endpoint (``--listen``), its peers'
addresses (``--peer ROLE=HOST:PORT``, :data:`PEERS`), the ping/pong start and the message
loop; :class:`NodeOptions` are its command line. The constants and helpers here are those
the roles' mains share: the wall clock's sensor period, lateness budget and margins
(:data:`SENSOR_PERIOD`, :func:`lookahead_of`, :func:`slot_protocol`), the emulated channels
of a design (:func:`channel_configs`) and the recovery protocol both ends derive from it
(:func:`recovery_of`, :func:`wall_recovery_of`).

**Start and end.** A process answers ``ping`` with ``pong`` (``ready`` once its own peers
other than the sensor answered); the sensor starts when the plant and the channel are
ready and ends the run with ``finish``, which the channel passes to the controller. Each
process then writes its report (``--report``) and exits.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .budget import FramedRateLimited
from .clock import WallClock
from .emulator import ChannelConfig, ConstantLatency, Faults
from .errors import FrameError, NetworkUsageError, ReceiveTimeout
from .frame import FrameKey, FrameKind, frame_overhead_bits
from .recovery import SLOT_POLICIES, Recovery
from .runtime import RunSpec, decode_message, encode_message
from .udp import Address, UdpEndpoint

__all__ = [
    "ACTUATORS",
    "ACTUATOR_MARGIN_REAL",
    "CLOCKS",
    "IDLE_TIMEOUT",
    "LATENESS_REAL_BOUND",
    "PEERS",
    "ROLES",
    "RTO_REAL",
    "SENSOR_PERIOD",
    "Node",
    "NodeOptions",
    "channel_configs",
    "lookahead_of",
    "parse_address",
    "raw_counter",
    "recovery_of",
    "slot_protocol",
    "wall_recovery_of",
]


ROLES = ("plant", "sensor", "controller", "channel", "injector")
#: the clocks of a networked run: time advanced by the messages, or real time scaled
CLOCKS = ("virtual", "wall")
#: the wall clock's plant: each x̂ at its real arrival, or at its model reception time
ACTUATORS = ("arrival", "model")
PEERS = {
    "injector": ("sensor", "controller"),
    "plant": ("sensor", "controller"),
    "sensor": ("plant", "channel"),
    "channel": ("sensor", "controller"),
    "controller": ("channel", "plant"),
}
#: real seconds a process waits for a message before it gives up (a peer died)
IDLE_TIMEOUT = 30.0
PING_EVERY = 0.05
#: real seconds a process still reads its socket after its run ended (frames on their way)
END_DRAIN = 0.005


def parse_address(text: str, *, parameter: str) -> Address:
    """``HOST:PORT`` (IPv6 as ``[::1]:PORT``) as a (host, port) pair."""
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise NetworkUsageError(
            f"`{parameter}` = {text!r} must be HOST:PORT (IPv6: [HOST]:PORT)", parameter=parameter
        )
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    return host, int(port)


@dataclass(frozen=True)
class NodeOptions:
    """One process of a networked run.

    Attributes
    ----------
    role : one of :data:`ROLES`.
    experiment : the experiment file (every process loads it: the shared knowledge).
    listen : the local (host, port).
    peers : role -> (host, port) of the peers of :data:`PEERS`.
    clock : ``"virtual"`` or ``"wall"``.
    speed : simulated seconds per real second (wall clock).
    epoch : the real time (``time.time()``) at simulated t0 (wall clock; shared).
    key : the pre-shared frame key (sensor and controller), or None.
    faults : the channel's faults (channel).
    channel_seed : the channel's seed (channel).
    seed : the disturbance's seed (None: the file's).
    report : where the process writes its report at the end.
    horizon : override of ``simulation.horizon``.
    tag_bits : the frames' tag bits (all processes share the framed design; with ``key``,
        the key's).
    recovery : the recovery protocol (:mod:`bitrate_etc.network.recovery`) on the virtual
        clock: the sensor, the controller and the channel must agree on it.
    rejoin : the controller was restarted: it has no state and asks for a RESYNC.
    standby : with ``rejoin``, a standby controller (wall clock): it loads the design and
        warms up, then waits for a line ``go`` on its standard input before it binds
        ``listen`` (free once the launcher killed the active controller) and rejoins; end
        of input without it: it exits without taking over.
    inject : the injector: how many forged and how many replayed frames it sends.
    inject_seed : the injector's seed.
    lookahead : the wall clock's lateness budget L (simulated s): the sampled sensor fires
        unless the trigger is certified negative until the next sample plus L; None:
        :func:`lookahead_of`'s default from the measured lateness (not a bound).
    actuator : the wall clock's plant: ``"arrival"`` applies each x̂ update when it really
        arrived (the honest trajectory), ``"model"`` at its model reception time r_k (a
        channel whose Δ covers the real latency; the trajectory of the model).
    slot_policy : the slot protocol's choice of slot (:func:`choose_slot`): ``"latest"`` or
        ``"earliest"``.
    """

    role: str
    experiment: str
    listen: Address
    peers: dict[str, Address]
    clock: str = "virtual"
    speed: float = 1.0
    epoch: float | None = None
    key: FrameKey | None = None
    faults: Faults = field(default_factory=Faults)
    channel_seed: int = 0
    seed: int | None = None
    report: str | None = None
    horizon: float | None = None
    tag_bits: int = 0
    recovery: bool = False
    rejoin: bool = False
    standby: bool = False
    inject: int = 0
    inject_seed: int = 0
    lookahead: float | None = None
    actuator: str = "arrival"
    slot_policy: str = "latest"

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise NetworkUsageError(
                f"role {self.role!r} is not one of {', '.join(ROLES)}", parameter="role"
            )
        missing = [p for p in PEERS[self.role] if p not in self.peers]
        if missing:
            raise NetworkUsageError(
                f"the {self.role} needs --peer {'=HOST:PORT, --peer '.join(missing)}=HOST:PORT",
                parameter="--peer",
            )
        if self.lookahead is not None and not (
            math.isfinite(self.lookahead) and self.lookahead >= 0
        ):
            raise NetworkUsageError(
                f"`--lookahead` = {self.lookahead!r} must be a finite time >= 0 (simulated s)",
                parameter="--lookahead",
            )
        if self.actuator not in ACTUATORS:
            raise NetworkUsageError(
                f"`--actuator` = {self.actuator!r} must be {' or '.join(ACTUATORS)}",
                parameter="--actuator",
            )
        if self.slot_policy not in SLOT_POLICIES:
            raise NetworkUsageError(
                f"`--slot-policy` = {self.slot_policy!r} must be {' or '.join(SLOT_POLICIES)}",
                parameter="--slot-policy",
            )
        if self.standby and not (self.rejoin and self.role == "controller"):
            raise NetworkUsageError(
                f"`--standby` is a controller's that rejoins (--rejoin); role = {self.role!r}, "
                f"rejoin = {self.rejoin!r}",
                parameter="--standby",
            )
        if self.clock not in CLOCKS:
            raise NetworkUsageError(
                f"`--clock` = {self.clock!r} must be {' or '.join(CLOCKS)}", parameter="--clock"
            )


class Node:
    """A process's endpoint, its peers, the ping/pong start and the message loop."""

    def __init__(self, opts: NodeOptions, spec: RunSpec, ep: UdpEndpoint) -> None:
        self.opts, self.spec, self.ep = opts, spec, ep
        self.role = opts.role
        self.peers = dict(opts.peers)
        self.ready_peers: set[str] = set()
        self.peer_ready: dict[str, bool] = {}
        self.inbox: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
        self.done = False
        self.on_raw: Any = None
        self.clock: WallClock | None = None
        if opts.clock == "wall":
            epoch = time.time() if opts.epoch is None else opts.epoch
            self.clock = WallClock(opts.speed, t0=spec.design.t0, epoch=epoch, time_fn=time.time)

    def now(self) -> float:
        """Simulated time on the wall clock (``nan`` on the virtual clock: messages carry it)."""
        return self.clock.now() if self.clock is not None else math.nan

    def send_raw(self, role: str, data: bytes) -> None:
        self.ep.send(data, self.peers[role])

    def send(self, role: str, op: str, **fields: Any) -> None:
        self.ep.send(encode_message(op, sender=self.role, **fields), self.peers[role])

    @property
    def ready(self) -> bool:
        return all(p in self.ready_peers for p in PEERS[self.role] if p != "sensor")

    async def pump(self) -> None:
        """Receive datagrams; answer pings here, queue everything else."""
        while not self.done:
            try:
                dg = await self.ep.recv(timeout=IDLE_TIMEOUT)
            except ReceiveTimeout:
                await self.inbox.put({"op": "timeout"})
                return
            if dg.data[:1] != b"{":  # a frame (version byte 1), not a local-link message
                # the sender's address: a report tells the run's frames from a third
                # process's (the protocol does not: an address proves nothing)
                await self.inbox.put(
                    {"op": "raw", "data": dg.data, "at": self.now(), "from": dg.addr}
                )
                continue
            try:
                msg = decode_message(dg.data)
            except NetworkUsageError:
                continue  # not ours: dropped
            sender = str(msg.get("sender"))
            if msg["op"] == "ping":
                if sender in self.peers:
                    self.send(sender, "pong", ready=self.ready)
                continue
            if msg["op"] == "pong":
                self.ready_peers.add(sender)
                self.peer_ready[sender] = bool(msg.get("ready"))
                continue
            msg["_at"] = self.now()  # when it arrived (simulated; nan on the virtual clock)
            await self.inbox.put(msg)

    async def ping_peers(self, need_ready: tuple[str, ...] = ()) -> None:
        """Ping every peer until it answered (and, for ``need_ready``, is ready)."""
        while True:
            waiting = [
                p
                for p in PEERS[self.role]
                if p not in self.ready_peers or (p in need_ready and not self.peer_ready.get(p))
            ]
            if not waiting:
                return
            for p in waiting:
                self.send(p, "ping")
            await asyncio.sleep(PING_EVERY)

    async def get(self, *ops: str, timeout: float | None = None) -> dict[str, Any]:
        """The next message (``ops``: one of these). A raw frame that is not asked for goes
        to :attr:`on_raw` (a frame injected by a third process). With ``timeout`` (real s),
        ``{"op": "silence"}`` when nothing came."""
        while True:
            try:
                msg = await asyncio.wait_for(self.inbox.get(), timeout)
            except TimeoutError:
                return {"op": "silence"}
            if msg["op"] == "raw" and "raw" not in ops and self.on_raw is not None:
                self.on_raw(msg)
                continue
            break
        if msg["op"] == "timeout":
            raise NetworkUsageError(
                f"the {self.role} heard nothing for {IDLE_TIMEOUT} s: a peer is gone",
                parameter="--peer",
            )
        if ops and msg["op"] not in ops:
            raise NetworkUsageError(
                f"the {self.role} expected {'/'.join(ops)}, got {msg['op']}", parameter="message"
            )
        return msg

    async def ended(self, counts: dict[str, int], source: str) -> float:
        """The run's loop has ended: the real time of it (``time.time()``), after which the
        frames still on their way are read (a few ms) and those from an address other than
        ``source``'s (a third process) are counted in ``counts`` as ``after the end``, not
        processed. A frame sent later than that finds the port closed."""
        stamp = time.time()
        await asyncio.sleep(END_DRAIN)
        while not self.inbox.empty():
            msg = self.inbox.get_nowait()
            if msg["op"] == "raw" and msg.get("from") != self.peers[source]:
                counts["after the end"] = counts.get("after the end", 0) + 1
        return stamp

    def write_report(self, data: bytes | dict[str, Any]) -> None:
        if self.opts.report is None:
            return
        path = Path(self.opts.report)
        tmp = path.with_name(path.name + ".partial")
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(json.dumps(data, allow_nan=True), encoding="utf-8")
        tmp.replace(path)


def channel_configs(spec: RunSpec, faults: Faults) -> tuple[ChannelConfig, ChannelConfig]:
    """The forward (DATA) and reverse (ACK) channels of a design.

    Forward: the design's Δ as a constant latency when it is constant (instantaneous, or
    Δ ≡ d), so a frame sent at t_k arrives at t_k + Δ exactly; a rate-limited design
    (:class:`~bitrate_etc.network.budget.FramedRateLimited`) gets the emulator's rate limit
    at its rate and its latency, so a frame of b bits arrives b / rate + latency after it
    is sent, its framed Δ(p); the faults on top. Reverse (ACK): instantaneous, or the same
    rate and latency for a rate-limited design, and the same faults."""
    ch = spec.design.channel
    if isinstance(ch, FramedRateLimited):  # the frame leaves bits / rate after t_k
        fwd = ChannelConfig(
            rate_bps=ch.rate_bps, latency=ConstantLatency(ch.latency), faults=faults
        )
        rev = ChannelConfig(
            rate_bps=ch.rate_bps, latency=ConstantLatency(ch.latency), faults=faults
        )
        return fwd, rev
    d0, d1 = ch.delay(1), ch.delay(spec.design.pbar)
    if d0 != d1:
        raise NetworkUsageError(
            f"the channel emulator delivers with a constant latency; the design's channel "
            f"({ch.describe()}) has Δ(1) = {d0!r} != Δ(pbar) = {d1!r}",
            parameter="channel",
        )
    fwd = ChannelConfig(rate_bps=None, latency=ConstantLatency(d0), faults=faults)
    rev = ChannelConfig(rate_bps=None, latency=ConstantLatency(0.0), faults=faults)
    return fwd, rev


#: the sampled sensor's period h (simulated s)
SENSOR_PERIOD = 1e-3


#: a frame's lateness in real seconds on this runtime (loopback, four processes on two
#: cores, one BLAS thread each): about the 95th percentile of a − r_k measured at speeds 1
#: and 8 (2.4-5.2 ms real; maxima 5-9 ms real, see docs/network.md). The default lateness
#: budget L is this times the speed; it is a measurement, not a bound
LATENESS_REAL_BOUND = 4e-3


#: the slot protocol: real seconds the controller leaves between deciding a frame's slot and
#: the slot, for its x̂ update to reach the plant (one local hop, 0.3-0.6 ms real measured,
#: with outliers); an update that reaches the plant after its slot is a late jump, reported
ACTUATOR_MARGIN_REAL = 2e-3


def slot_protocol(opts: NodeOptions, spec: RunSpec) -> bool:
    """The wall clock's slot protocol: with the honest actuator (``--actuator arrival``) and
    a delayed design (Theorem V.4), the controller decodes each frame at a slot
    r = t_k + Δ(p_k) + m h after its real arrival (Algorithm 2 for the delay r − t_k,
    :meth:`~bitrate_etc.coding.endpoints.Decoder.receive_at`), answers ACK_AT(seq, m), the
    sensor applies Algorithm 1 at the same r, and the plant jumps at r. Theorem V.4 then
    covers each frame whose r − t_k ≤ T_M (and whose update reached the plant by r).
    Instantaneous designs (T_M = 0) keep decoding at r_k = t_k + Δ(p_k): no lateness is
    admissible for them, and every late jump is reported as such."""
    return opts.clock == "wall" and opts.actuator == "arrival" and spec.design.trigger == "delayed"


def lookahead_of(opts: NodeOptions, *, slot: bool = False) -> float:
    """The lateness budget L (simulated s) the sampled sensor certifies beyond the next
    sample: ``--lookahead``, else :data:`LATENESS_REAL_BOUND` × speed (at least h); under the
    slot protocol (``slot``) 0 by default: the delayed trigger anticipates T_M already, and
    the sensor fires at the last sample before the certified crossing."""
    if opts.lookahead is not None:
        return opts.lookahead
    if slot:
        return 0.0
    return max(SENSOR_PERIOD, LATENESS_REAL_BOUND * opts.speed)


def recovery_of(spec: RunSpec, tag_bits: int = 0) -> Recovery:
    """The recovery protocol of a run (both ends derive it from the shared design): slot
    1 ms, rto = Δ(p̄) + the ACK_AT's delay + 2 slots, 3 retries."""
    _fwd, rev = channel_configs(spec, Faults())
    ack_bits = frame_overhead_bits(FrameKind.ACK_AT, tag_bits=tag_bits) + 16
    ack_delay = rev.latency.max_seconds + (0.0 if rev.rate_bps is None else ack_bits / rev.rate_bps)
    return Recovery.for_design(spec.design, ack_delay=ack_delay)


def raw_counter(counts: dict[str, int], check: Any) -> Any:
    """A handler of raw frames (injected by a third process): checked, counted, dropped."""

    def on_raw(msg: dict[str, Any]) -> None:
        try:
            check(msg["data"])
            counts["accepted"] = counts.get("accepted", 0) + 1
        except FrameError as exc:
            name = type(exc).__name__
            counts[name] = counts.get(name, 0) + 1

    return on_raw


#: seconds (times the speed in simulated s): a frame's round trip on this runtime is about
#: 3-7 ms real (four hops, docs/network.md), with outliers; a measurement, not a bound
RTO_REAL = 10e-3


def wall_recovery_of(spec: RunSpec, opts: NodeOptions) -> Recovery:
    """The recovery protocol on the wall clock (slot protocol; both ends derive it from the
    design and the speed): slot h = 1 ms (the sensor's grid), rto = the virtual clock's
    (Δ(p̄) + the ACK_AT's delay + 2 h) + :data:`RTO_REAL` × speed, and at least 3 retries,
    more when T_M needs them: the sensor gives up only after t_k + T_M,
    (1 + retries) rto > T_M, so that the latest slot (:func:`choose_slot`, at most
    t_k + T_M) is never past the expiry the controller refuses a frame by. (With 3
    retries at S = 1, rto = 12 ms, the expiry 48 ms was before the slot t_k + T_M of both
    examples: every frame was refused.)"""
    base = recovery_of(spec, 0 if opts.key is None else opts.key.tag_bits)
    rto = base.rto + RTO_REAL * opts.speed
    retries = max(base.retries, math.floor(spec.design.T_M / rto))
    while (retries + 1) * rto <= spec.design.T_M:  # the rounding of the floor
        retries += 1
    return Recovery(slot=SENSOR_PERIOD, rto=rto, retries=retries)
