"""The process framework of the network runtime, shared by every role (:mod:`.roles`).

A process of a networked loop is a :class:`Node`: one UDP endpoint (``--listen``), its peers'
addresses (``--peer ROLE=HOST:PORT``, :data:`PEERS`), the ping/pong start and the message
loop; :class:`NodeOptions` are its command line. The constants and helpers here are those
the roles' mains share: the wall clock's sensor period, lateness budget and margins
(:data:`SENSOR_PERIOD`, :func:`lookahead_of`, :func:`slot_protocol`), the emulated channels
of a design (:func:`channel_configs`) and the recovery protocol both ends derive from it
(:func:`recovery_of`, :func:`wall_recovery_of`).

**Start and end.** On the wall clock with a launcher peer, a process says ``ready`` to the
launcher and waits for its ``start`` (the epoch of t0: the readiness handshake). A process
answers ``ping`` with ``pong`` (``ready`` once its own peers other than the sensor
answered); the sensor starts when the plant and the channel are ready and ends the run with
``finish``, which the channel passes to the controller. Each process then writes its
report (``--report``) and exits.

**What it hears.** Only its peers: the endpoint drops datagrams from other addresses, the
:class:`~bitrate_etc.network.link.Link` opens every message (tag, session, sender,
receiver, sequence number), refusals are counted, and every wait has a timeout
(:data:`IDLE_TIMEOUT`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import socket
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .budget import FramedRateLimited
from .clock import Clock, VirtualClock, WallClock
from .emulator import ChannelConfig, ConstantLatency, Faults
from .errors import FrameError, MessageRefused, NetworkUsageError, PeerSilent
from .frame import FrameKey, FrameKind, frame_overhead_bits
from .link import Link
from .recovery import SLOT_POLICIES, Recovery
from .runtime import RunSpec, from_plain, to_plain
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
    "START_TIMEOUT",
    "Node",
    "NodeOptions",
    "channel_configs",
    "check_sampled_recovery",
    "lookahead_of",
    "parse_address",
    "raw_counter",
    "recovery_of",
    "resolve",
    "sensor_period_of",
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
#: real seconds a process waits for a peer's message before it gives up (a peer died, or
#: its link is flooded): every wait of a process has this bound unless it has its own
IDLE_TIMEOUT = 30.0
#: real seconds a process says ``ready`` to the launcher before it gives up on ``start``
START_TIMEOUT = 60.0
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


def resolve(addr: Address) -> Address:
    """The (IP, port) a peer's datagrams come from: a host name resolved once."""
    host, port = addr
    try:
        info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except OSError as exc:
        raise NetworkUsageError(
            f"the peer address {host}:{port} does not resolve: {exc}", parameter="--peer"
        ) from None
    return str(info[0][4][0]), int(port)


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
    key : the pre-shared key (every process: the frames' tags and the messages'), or None.
    session : the run's random id, the same in every process (:mod:`.keys`); every tag
        covers it.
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
    halt_after : a controller that stops itself (SIGSTOP) once it has journalled this many
        decoded frames, so that the launcher's SIGKILL (``kill_controller_after``) finds it
        at exactly that count however fast the run goes (None: it does not).
    """

    role: str
    experiment: str
    listen: Address
    peers: dict[str, Address]
    clock: str = "virtual"
    speed: float = 1.0
    epoch: float | None = None
    key: FrameKey | None = None
    session: bytes = b""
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
    halt_after: int | None = None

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
        if self.halt_after is not None and not (
            self.role == "controller" and self.halt_after >= 1 and not self.rejoin
        ):
            raise NetworkUsageError(
                f"`--halt-after` = {self.halt_after!r} is a first controller's count of "
                f"decoded frames (>= 1); role = {self.role!r}, rejoin = {self.rejoin!r}",
                parameter="--halt-after",
            )
        if self.standby and not (self.rejoin and self.role == "controller"):
            raise NetworkUsageError(
                f"`--standby` is a controller's that rejoins (--rejoin); role = {self.role!r}, "
                f"rejoin = {self.rejoin!r}",
                parameter="--standby",
            )
        if self.key is not None and self.role != "injector":
            if len(self.session) < 8:
                raise NetworkUsageError(
                    "an authenticated process needs the run's session id: `--session HEX`, "
                    "the same for every process of the run (draw one per run with "
                    "`bitrate-etc key session`)",
                    parameter="--session",
                )
            object.__setattr__(self, "key", self.key.with_session(self.session))
        if self.clock not in CLOCKS:
            raise NetworkUsageError(
                f"`--clock` = {self.clock!r} must be {' or '.join(CLOCKS)}", parameter="--clock"
            )


class Node:
    """A process's endpoint, its peers, its sealed message links (:class:`Link`), the
    ping/pong and start handshakes, and the message loop.

    Only the configured peers are heard: the endpoint drops datagrams from any other
    address before they are queued (counted), every message is opened by the
    :class:`Link` (tag, session, sender, receiver, replay; refusals counted by reason) and
    every wait has a timeout (:meth:`get`). :meth:`link_report` gives the counts."""

    def __init__(self, opts: NodeOptions, spec: RunSpec, ep: UdpEndpoint) -> None:
        self.opts, self.spec, self.ep = opts, spec, ep
        self.role = opts.role
        self.peers = {role: resolve(addr) for role, addr in opts.peers.items()}
        self.link = Link(self.role, self.peers, opts.session, opts.key)
        ep.allow = set(self.peers.values())
        self.ready_peers: set[str] = set()
        self.peer_ready: dict[str, bool] = {}
        self.inbox: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
        self.done = False
        self.on_raw: Any = None
        #: messages refused by the link, by reason; messages of an op nobody waited for
        self.refused: Counter[str] = Counter()
        self.unexpected: Counter[str] = Counter()
        self.started = asyncio.Event()
        #: the run's clock: virtual (advanced by the times the messages carry, by the role
        #: that keeps the frame path's time: :meth:`VirtualClock.observe`), or the wall
        #: clock once its epoch is known
        self.clock: Clock | None = VirtualClock(spec.design.t0) if opts.clock == "virtual" else None
        if opts.clock == "wall" and not self.handshake:
            epoch = time.time() if opts.epoch is None else opts.epoch
            self._set_epoch(epoch)

    @property
    def handshake(self) -> bool:
        """The wall clock's epoch comes from the launcher's ``start`` (after every process
        said ``ready``), not from ``--epoch``."""
        return (
            self.opts.clock == "wall"
            and self.opts.epoch is None
            and "launcher" in self.peers
            and self.role != "injector"  # a third party: no clock, no key
        )

    def _set_epoch(self, epoch: float) -> None:
        self.clock = WallClock(
            self.opts.speed, t0=self.spec.design.t0, epoch=epoch, time_fn=time.time
        )
        self.started.set()

    @property
    def wall(self) -> bool:
        """The wall clock runs (its epoch is known)."""
        return isinstance(self.clock, WallClock)

    def now(self) -> float:
        """Simulated time: the clock's (``nan`` on the wall clock before its epoch)."""
        return self.clock.now() if self.clock is not None else math.nan

    def send_raw(self, role: str, data: bytes) -> None:
        self.ep.send(data, self.peers[role])

    def send(self, role: str, op: str, **fields: Any) -> None:
        self.ep.send(self.link.seal(role, op, to_plain(fields)), self.peers[role])

    @property
    def ready(self) -> bool:
        return all(p in self.ready_peers for p in PEERS[self.role] if p != "sensor")

    async def pump(self) -> None:
        """Receive datagrams; answer pings and take the start here, queue everything else.
        A message the link refuses is counted (:attr:`refused`) and dropped."""
        while not self.done:
            try:
                dg = await self.ep.recv()
            except NetworkUsageError:  # the endpoint was closed
                return
            if dg.data[:1] != b"{":  # a frame (version byte 1), not a message
                await self.inbox.put(
                    {"op": "raw", "data": dg.data, "at": self.now(), "from": dg.addr}
                )
                continue
            try:
                msg = self.link.open(dg.data, dg.addr)
                msg = from_plain(msg)
            except MessageRefused as exc:
                self.refused[exc.reason] += 1
                continue
            except (ValueError, TypeError):  # a malformed array
                self.refused["malformed"] += 1
                continue
            sender = str(msg["sender"])
            if msg["op"] == "ping":
                self.send(sender, "pong", ready=self.ready)
                continue
            if msg["op"] == "pong":
                self.ready_peers.add(sender)
                self.peer_ready[sender] = bool(msg.get("ready"))
                continue
            if msg["op"] == "start" and sender == "launcher" and self.handshake:
                epoch = msg.get("epoch")
                if not self.started.is_set() and isinstance(epoch, float) and math.isfinite(epoch):
                    self._set_epoch(epoch)
                continue
            msg["_at"] = self.now()  # when it arrived (simulated; nan on the virtual clock)
            await self.inbox.put(msg)

    async def wait_start(self) -> None:
        """The readiness handshake (:attr:`handshake`): ``ready`` to the launcher until its
        ``start`` names the epoch of t0 (at most :data:`START_TIMEOUT` real s)."""
        if not self.handshake:
            return
        deadline = time.monotonic() + START_TIMEOUT
        while not self.started.is_set():
            if time.monotonic() > deadline:
                raise PeerSilent(
                    f"the {self.role} said `ready` for {START_TIMEOUT} s and the launcher "
                    f"never sent `start` ({self.link_summary()})",
                    parameter="--peer",
                )
            self.send("launcher", "ready")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.started.wait(), PING_EVERY)

    async def ping_peers(self, need_ready: tuple[str, ...] = ()) -> None:
        """Ping every peer until it answered (and, for ``need_ready``, is ready), for at most
        :data:`IDLE_TIMEOUT` real s."""
        deadline = time.monotonic() + IDLE_TIMEOUT
        while True:
            waiting = [
                p
                for p in PEERS[self.role]
                if p not in self.ready_peers or (p in need_ready and not self.peer_ready.get(p))
            ]
            if not waiting:
                return
            if time.monotonic() > deadline:
                raise PeerSilent(
                    f"the {self.role} pinged {', '.join(waiting)} for {IDLE_TIMEOUT} s without "
                    f"an answer ({self.link_summary()})",
                    parameter="--peer",
                )
            for p in waiting:
                self.send(p, "ping")
            await asyncio.sleep(PING_EVERY)

    async def get(self, *ops: str, timeout: float | None = None) -> dict[str, Any]:
        """The next message (``ops``: one of these; a message of another op is counted in
        :attr:`unexpected` and dropped). A raw frame that is not asked for goes to
        :attr:`on_raw` (a frame injected by a third process). With ``timeout`` (real s),
        ``{"op": "silence"}`` when nothing came; without, :class:`PeerSilent` after
        :data:`IDLE_TIMEOUT` real s."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + (IDLE_TIMEOUT if timeout is None else timeout)
        while True:
            try:
                msg = await asyncio.wait_for(self.inbox.get(), max(0.0, deadline - loop.time()))
            except TimeoutError:
                if timeout is not None:
                    return {"op": "silence"}
                raise PeerSilent(
                    f"the {self.role} waited {IDLE_TIMEOUT} s for {'/'.join(ops) or 'a message'}"
                    f" from its peers ({', '.join(PEERS[self.role])}) and heard none: a peer is "
                    f"gone or its link is flooded ({self.link_summary()})",
                    parameter="--peer",
                ) from None
            if msg["op"] == "raw" and "raw" not in ops and self.on_raw is not None:
                self.on_raw(msg)
                continue
            if ops and msg["op"] not in ops:
                self.unexpected[str(msg["op"])[:40]] += 1
                continue
            return msg

    def link_report(self) -> dict[str, Any]:
        """What the endpoint and the link refused or lost: messages refused by reason,
        datagrams from addresses that are not peers, datagrams dropped because the receive
        queue was full, socket errors, messages of an unexpected op."""
        ep = self.ep
        return {
            "authenticated": self.link.authenticated,
            "refused_messages": dict(self.refused),
            "unexpected_messages": dict(self.unexpected),
            "refused_sources": dict(ep.refused_sources),
            "refused_from_other_sources": ep.refused_other,
            "refused_datagrams": sum(self.refused.values())
            + sum(ep.refused_sources.values())
            + ep.refused_other,
            "dropped_queue_full": ep.dropped,
            "socket_errors": ep.errors,
            "socket_error_samples": list(ep.error_samples),
        }

    def link_summary(self) -> str:
        r = self.link_report()
        return (
            f"{r['refused_datagrams']} datagrams refused, {r['dropped_queue_full']} dropped "
            f"with the receive queue full, {sum(r['unexpected_messages'].values())} "
            "unexpected messages"
        )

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


def check_sampled_recovery(spec: RunSpec, clock: str, recovery: bool) -> None:
    """Sampled sensing (``simulation.sensor_period``) runs on the lossless virtual clock
    (the plant moves each event to the sensor's sample, as :func:`bitrate_etc.simulate`)
    and on the wall clock (its sensor samples every h, its RESYNCs on that grid); the
    virtual clock's recovery protocol samples x at its deadlines, off the grid: refused."""
    if spec.sampling is not None and recovery and clock == "virtual":
        raise NetworkUsageError(
            f"`simulation.sensor_period` = {spec.sampling.period!r} s: the virtual clock's "
            "recovery protocol samples x at its retransmission deadlines (a RESYNC), not on "
            "the sensor's grid; run sampled sensing on the lossless virtual clock (no "
            "faults) or on the wall clock, or remove `simulation.sensor_period`",
            parameter="simulation.sensor_period",
        )


def sensor_period_of(spec: RunSpec) -> float:
    """The wall clock's sampled sensor's period h (simulated s): the experiment's
    ``simulation.sensor_period``, else :data:`SENSOR_PERIOD`. The controller's slots and
    the recovery protocol's slot are on the same grid."""
    return SENSOR_PERIOD if spec.sensor_period is None else spec.sensor_period


def lookahead_of(opts: NodeOptions, spec: RunSpec, *, slot: bool = False) -> float:
    """The lateness budget L (simulated s) the sampled sensor certifies beyond the next
    sample: ``--lookahead``, else the larger of the experiment's
    ``simulation.sensor_lookahead`` and :data:`LATENESS_REAL_BOUND` × speed (at least h);
    under the slot protocol (``slot``) the experiment's (0 by default): the delayed trigger
    anticipates T_M already, and the sensor fires at the last sample before the certified
    crossing."""
    if opts.lookahead is not None:
        return opts.lookahead
    own = 0.0 if spec.sampling is None else spec.sampling.lookahead
    if slot:
        return own
    return max(own, sensor_period_of(spec), LATENESS_REAL_BOUND * opts.speed)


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
    design and the speed): slot h (the sensor's grid, :func:`sensor_period_of`), rto = the
    virtual clock's (Δ(p̄) + the ACK_AT's delay + 2 h) + :data:`RTO_REAL` × speed, and at
    least 3 retries, more when T_M needs them: the sensor gives up only after t_k + T_M,
    (1 + retries) rto > T_M, so that the latest slot (:func:`choose_slot`, at most
    t_k + T_M) is never past the expiry the controller refuses a frame by. (With 3
    retries at S = 1, rto = 12 ms, the expiry 48 ms was before the slot t_k + T_M of both
    examples: every frame was refused.)"""
    base = recovery_of(spec, 0 if opts.key is None else opts.key.tag_bits)
    rto = base.rto + RTO_REAL * opts.speed
    retries = max(base.retries, math.floor(spec.design.T_M / rto))
    while (retries + 1) * rto <= spec.design.T_M:  # the rounding of the floor
        retries += 1
    return Recovery(slot=sensor_period_of(spec), rto=rto, retries=retries)
