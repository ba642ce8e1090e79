"""The loop over a network: what the plant, sensor, controller and channel processes share.

The network runtime runs the four parts of the loop as separate OS processes that exchange UDP
datagrams (:mod:`bitrate_etc.network.processes` holds the processes themselves). This
module holds what is not I/O:

* :func:`prepare` — the run's design, disturbance, bit policy, horizon and output grid,
  prepared from an experiment exactly as :func:`bitrate_etc.simulate` prepares them;
* :class:`PlantCore` — the plant without sockets: it integrates the loop exactly with
  :class:`~bitrate_etc.flow.LinearFlow` between updates and, in the virtual clock, runs
  the event detector (:func:`bitrate_etc.events.scan`) on the sensor's behalf over its
  exact flow, the "continuous observation" of the paper's sensor, or, with the
  experiment's ``simulation.sensor_period``, the sampled sensor's rule of
  :func:`bitrate_etc.simulate` (the event moves to the sample the sensor fires at);
* :func:`assemble` — the :class:`~bitrate_etc.result.SimulationResult` of a networked run
  from the reports of the plant, the sensor and the controller, judged by the loop's own
  monitors (:data:`bitrate_etc.kernel.MONITORS`);
* the plain form of the local links' messages (:func:`to_plain`, :func:`from_plain`: numpy
  arrays as ``{"array", "shape"}``; floats round-trip exactly through JSON), which
  :mod:`bitrate_etc.network.link` seals.

The plant, like the simulator, carries the augmented state z = (x, x_e, w) with
x_e = x − x̂ (u = K x̂ = K (x − x_e)). At a reception r_k the actuator's x̂ jumps to the
controller's x̂(r_k^+); the plant's x_e coordinate is then recomputed, to the simulator's
precision, by quantizing its own x_e(t_k) with the packet the controller decoded (the
scheme's exact cell arithmetic) and flowing the residual to r_k, as
:func:`bitrate_etc.loop` does, and the controller's x̂ is checked against x − x_e
(the ``controller_state`` monitor). The sensor learns x only at its events (virtual
clock) or samples (wall clock); the controller gets frame bytes only.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._linalg import FloatArray, factorization, inf_norm
from ..build import design_from_experiment
from ..channel import UnknownDelay
from ..coding.base import CodingScheme
from ..coding.endpoints import Encoder, SharedKnowledge
from ..design import Design
from ..disturbance import CallableDisturbance, Disturbance, disturbance_from_spec
from ..errors import InvalidExperiment
from ..events import Found, scan
from ..experiment import Experiment, load_experiment
from ..flow import Point
from ..kernel import Stop, checked_event_rtol, disagreement, post_point, result_of
from ..loop import Loop, SensorSampling, next_event, start_loop
from ..result import Jump, SimulationResult, Transmission
from .budget import framed_design
from .errors import NetworkUsageError
from .recovery import BaseState

__all__ = [
    "NETWORK_FAILURE",
    "EndpointState",
    "PlantCore",
    "PlantEvent",
    "RunSpec",
    "assemble",
    "from_plain",
    "prepare",
    "to_plain",
]


@dataclass(frozen=True)
class RunSpec:
    """One run, prepared from an experiment as :func:`bitrate_etc.simulate` prepares it."""

    experiment: Experiment
    design: Design
    disturbance: Disturbance
    bits: Any
    horizon: float
    grid: int
    seed: int | None
    title: str
    max_transmissions: int
    event_rtol: float
    #: sampled sensing (``simulation.sensor_period`` / ``sensor_lookahead``, validated as
    #: :func:`bitrate_etc.simulate` validates them); None: the sensor sees x continuously
    sampling: SensorSampling | None = None

    @property
    def sensor_period(self) -> float | None:
        """The experiment's sensor period h (``None``: continuous sensing)."""
        return None if self.sampling is None else self.sampling.period


def prepare(
    experiment: Experiment | str,
    *,
    seed: int | None = None,
    horizon: float | None = None,
    tag_bits: int = 0,
) -> RunSpec:
    """The run of ``experiment`` (a file or an :class:`~bitrate_etc.experiment.Experiment`):
    the same design, disturbance (its seed: ``seed``, else the file's), bit policy, horizon,
    grid, transmission cap, event tolerance and sampled sensing (``simulation.sensor_period``
    and ``sensor_lookahead``) as ``simulate(experiment)``. A rate-limited
    channel counts its frames (``tag_bits`` of tag each):
    :func:`~bitrate_etc.network.budget.framed_design`, which refuses a rate too low for them.

    Every process of a networked run calls it with the same arguments, so they share one
    design and one disturbance (Section II: the shared knowledge of both ends)."""
    exp = load_experiment(experiment) if isinstance(experiment, str) else experiment
    base = design_from_experiment(exp)
    if isinstance(base.channel, UnknownDelay):
        raise InvalidExperiment(
            f"`channel.delay` = {base.channel.pattern!r}: a delay unknown to both ends (the "
            "timing scheme's channel) is emulated by `simulate` only; the network runtime "
            "needs a delay that both ends compute from the bits sent, Delta(p) (Section II: "
            "a number of seconds as `channel.delay`, as in examples/network/), or run this "
            "experiment with `bitrate-etc simulate`",
            parameter="channel.delay",
        )
    design = framed_design(base, tag_bits=tag_bits)
    sim = exp.simulation
    h = float(sim.horizon if horizon is None else horizon)
    if not (math.isfinite(h) and h > design.t0):
        raise InvalidExperiment(
            f"`simulation.horizon` = {h!r} must be a finite time after t0 = {design.t0}",
            parameter="simulation.horizon",
        )
    seed = sim.seed if seed is None else seed
    dist, seed_used = disturbance_from_spec(
        exp.disturbance, design.n, h - design.t0, design.t0, seed
    )
    if isinstance(dist, CallableDisturbance):
        raise InvalidExperiment(
            "the network runtime needs an exosystem disturbance (zero, rotating, linear, "
            "random): the plant integrates the loop exactly",
            parameter="disturbance.signal",
        )
    if sim.sensor_period is not None and design.coding.threshold_trigger:
        raise InvalidExperiment(
            "`simulation.sensor_period`: sampled sensing covers the paper's triggers only",
            parameter="simulation.sensor_period",
        )
    sampling = SensorSampling.of(sim.sensor_period, sim.sensor_lookahead, design, dist)
    return RunSpec(
        experiment=exp,
        design=design,
        disturbance=dist,
        bits=sim.bits,
        horizon=h,
        grid=int(sim.grid),
        seed=seed_used if seed_used is not None else seed,
        title=exp.title,
        max_transmissions=100_000 if sim.max_transmissions is None else int(sim.max_transmissions),
        event_rtol=checked_event_rtol(sim.event_rtol),
        sampling=sampling,
    )


# ============================================================================ messages


def to_plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return {"array": value.tolist(), "shape": list(value.shape)}
    if isinstance(value, np.floating | np.integer):
        return value.item()
    if isinstance(value, tuple | list):
        return [to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    return value


def from_plain(value: Any) -> Any:
    if isinstance(value, dict):
        if set(value) == {"array", "shape"}:
            return np.array(value["array"], dtype=float).reshape(value["shape"])
        return {k: from_plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_plain(v) for v in value]
    return value


# ============================================================================ the plant


class _Bound(Encoder):
    """The quantization box of a given (δ, t_ref): the encoder's own box computation, fed
    the bound state the sensor reports (the plant never encodes)."""

    def set_state(
        self, delta: Any, t_ref: float, xhat_r: FloatArray | None = None, r: float | None = None
    ) -> None:
        self.delta, self.t_ref = delta, float(t_ref)
        if xhat_r is not None and r is not None:
            self.xhat_r, self.r = np.asarray(xhat_r, dtype=float), float(r)


#: the name of the stop at which a failed networked run's record ends (:meth:`PlantCore.abort`)
NETWORK_FAILURE = "network_failure"


@dataclass(frozen=True)
class PlantEvent:
    """What the plant tells the sensor at an event found on its exact flow: the time, the
    state, the encoding error x − x̂ (the plant's x_e coordinate), V and V_d, the reason."""

    t: float
    x: FloatArray
    xe: FloatArray
    V: float
    Vd: float
    reason: str


@dataclass(frozen=True)
class _EventMark:
    """What the plant's loop keeps of an event in place of the sensor's transmission: its
    time t_k (the transmission cap counts them; sampled sensing reads the last one's)."""

    t: float


class PlantCore:
    """The plant of a networked run, without sockets.

    It reuses the simulator's track (:mod:`bitrate_etc.loop`): the exact flow, the
    disturbance resets, the event detector and the jump at each reception, so that with
    the same inputs it produces the same events, bit for bit.
    """

    def __init__(self, spec: RunSpec) -> None:
        self.spec = spec
        d = spec.design
        self.loop: Loop = start_loop(
            d, spec.disturbance, spec.bits, spec.horizon, spec.max_transmissions, spec.event_rtol
        )
        # the plant holds no encoder or decoder of its own: the simulator's are dropped
        self.loop.sensor = None  # type: ignore[assignment]
        self.loop.controller = None  # type: ignore[assignment]
        # sampled sensing (virtual clock): the detector's event moves to the sensor's
        # sample at or before it, as in simulate (:meth:`bitrate_etc.loop.SensorSampling.fire`);
        # the wall clock's sampled sensor fires on its own (:meth:`predict`, :meth:`sample`)
        self.loop.sampling = spec.sampling
        self.bound = _Bound(SharedKnowledge.from_design(d))
        self.scheme: CodingScheme = d.coding
        self.found: Found | None = None
        self.events = 0
        self.updates = 0
        #: at each RESYNC's slot: how far x − x̂_dec is from the encoder's model (relative)
        self.resync_gaps: list[tuple[float, float]] = []
        #: the stop of the run (name, rule, message, t, (z, Φ))
        self.stop: tuple[str, str, str, float, tuple[FloatArray, FloatArray]] | None = None
        #: each late jump (wall clock): r_k, its arrival a, a − r_k, ‖ε(a)‖∞, the box's
        #: d_e(a) after the jump and their ratio (see :meth:`update`)
        self.late_jumps: list[dict[str, float]] = []
        #: every x̂ update (wall clock): its r_k, when it reached the plant (None: not given)
        #: and when the jump was applied (r_k, or the arrival when later)
        self.applied: list[dict[str, float | None]] = []
        #: an update received whose jump waits for the sensor's new bound state
        self._jump: tuple[Point, float, FloatArray, FloatArray, float] | None = None
        #: (δ, t_ref) of the encoder when the pending event was found
        self._state_at_event: tuple[Any, float] | None = None

    def advance(self, delta: Any, t_ref: float) -> PlantEvent | None:
        """Run the detector from the loop's point with the encoder's bound state (δ, t_ref)
        to the next event (``None``: the horizon, or a stop, :attr:`stop`)."""
        loop, track = self.loop, self.loop.track
        if self._jump is not None:
            self._finish_jump(delta, t_ref)
        elif self.events == 0:
            track.delta, track.t_ref = delta, float(t_ref)
            loop.point = loop.flow.point(track.t, track.z, track.Phi, track.delta, track.t_ref)
        try:
            found = next_event(loop)
        except Stop as exc:
            self.stop = (exc.name, exc.rule, exc.message, exc.t, exc.last)
            return None
        if found is None:
            return None
        assert isinstance(found, Found)  # the paper's triggers
        self.found = found
        self._state_at_event = (delta, float(t_ref))
        self.events += 1
        # counted by the transmission cap; the sampled sensor reads the last one's time
        loop.txs.append(_EventMark(found.point.t))  # type: ignore[arg-type]
        ev, n = found.point, loop.design.n
        return PlantEvent(ev.t, ev.z[:n].copy(), ev.z[n : 2 * n].copy(), ev.V, ev.Vd, found.reason)

    def predict(self, delta: Any, t_ref: float) -> tuple[float, str] | None:
        """The sampled sensor's certificate (wall clock): the first certified crossing t*
        of the trigger from the loop's point with the bound state (δ, t_ref), and its
        reason, found by the same detector without moving the loop (``None``: no crossing
        before the horizon). With ν = 0 the loop is deterministic between updates, so the
        trigger is negative on [r_k, t*) exactly."""
        loop = self.loop
        if self._jump is not None:
            self._finish_jump(delta, t_ref)
        elif self.events == 0:
            track = loop.track
            track.delta, track.t_ref = delta, float(t_ref)
            loop.point = loop.flow.point(track.t, track.z, track.Phi, track.delta, track.t_ref)
        if loop.track.next_break < loop.run_to:
            raise NetworkUsageError(
                "the sampled sensor predicts over one disturbance segment; this disturbance "
                f"resets at t = {loop.track.next_break!r} (use the virtual clock)",
                parameter="disturbance",
            )
        found, _last, steps = scan(
            loop.flow,
            loop.conds,
            loop.point,
            delta,
            float(t_ref),
            loop.run_to,
            rtol=loop.event_rtol,
        )
        loop.steps += steps
        if found is None:
            return None
        return found.point.t, found.reason

    def sample(
        self, t: float, reason: str, delta: Any = None, t_ref: float | None = None
    ) -> PlantEvent:
        """The sensor's sample at t (wall clock; a RESYNC), where it fires: the state there,
        and the loop's event at t for the update that follows. An update applied since the
        last event (a frame the sensor gave up on, decoded all the same) jumps first, with
        the encoder's bound state (δ, t_ref) when given."""
        loop, n = self.loop, self.loop.design.n
        if self._jump is not None:
            assert t_ref is not None, "a pending jump needs the encoder's bound state"
            self._finish_jump(delta, t_ref)
        p0, track = loop.point, loop.track
        z, Phi = loop.flow.propagate(p0.t, p0.z, p0.Phi, t - p0.t) if t > p0.t else (p0.z, p0.Phi)
        ev = loop.flow.point(t, z, Phi, track.delta, track.t_ref)
        self.found = Found(ev, reason, 0)  # type: ignore[arg-type]
        self._state_at_event = (track.delta, track.t_ref)
        self.events += 1
        loop.txs.append(_EventMark(t))  # type: ignore[arg-type]
        return PlantEvent(ev.t, ev.z[:n].copy(), ev.z[n : 2 * n].copy(), ev.V, ev.Vd, reason)

    def withdraw_sample(self) -> None:
        """The sensor replaced its last sample (:meth:`sample`) by another before the reading
        was served (wall clock: a RESYNC answering a controller's request comes first): the
        sample is not counted as an event, and the loop's point is where it was."""
        if self.found is None or self.events == 0:
            raise NetworkUsageError("no sample to withdraw", parameter="sample")
        self.found = None
        self._state_at_event = None
        self.events -= 1
        self.loop.txs.pop()

    def abort(self, message: str) -> None:
        """The run failed (a process died, a timeout): the record ends at the loop's last
        point (its last event, sample or jump), a stop named :data:`NETWORK_FAILURE`, so
        that nothing after it is made up (the loop is not flowed on to the horizon). A stop
        already recorded stays."""
        if self.stop is not None:
            return
        track, point = self.loop.track, self.loop.point
        # the loop's point (its last event, sample or jump) is on the running segment
        if point is not None and point.t >= track.t:
            t, last = float(point.t), (point.z.copy(), point.Phi.copy())
        else:
            t, last = float(track.t), (track.z.copy(), track.Phi.copy())
        # a run that failed before anything happened ends one ulp after t0 (the record's
        # rates divide by its length): the state there is x(t0)
        t = max(t, math.nextafter(self.spec.design.t0, math.inf))
        self.stop = (
            NETWORK_FAILURE,
            "the networked run's record ends where it failed",
            f"NETWORK FAILURE at t = {t:.9g}: {message}",
            t,
            last,
        )

    def stop_at_event(self, name: str, rule: str, message: str) -> None:
        """The sensor could not transmit at the event (no allocation): the run stops there."""
        assert self.found is not None
        ev = self.found.point
        self.stop = (name, rule, message, ev.t, (ev.z, ev.Phi))

    def update(
        self,
        r_k: float,
        xhat_dec: FloatArray,
        packet: bytes,
        base: BaseState | None = None,
        *,
        arrival: float | None = None,
    ) -> None:
        """The controller's x̂(r_k^+) after the packet of the pending event: the loop coasts
        to r_k and x̂ jumps, as at a reception of the simulator (:mod:`bitrate_etc.loop`).
        A RESYNC's packet quantized
        x(t_k) − x̂_base(t_k) in the base state's box (``base``, the encoder's state after
        its last acknowledged transmission), not the plant's own x_e coordinate.

        ``arrival`` = a > r_k (the wall clock: when the update really reached the plant):
        the actuator holds its old x̂ on [r_k, a] and applies the controller's x̂(a) =
        e^{Ā (a − r_k)} x̂(r_k^+) at a; the loop coasts to a with the old x̂. Since
        x_e' = A x_e + v whatever u is, x_e(a^+) = x_e(a^-) − e^{Ā s} e^{A Δ_k} q_k
        (s = a − r_k, Δ_k = r_k − t_k, q_k = z_D,k − z_k the decoded increment), which is
        the model's x_e(a) (the residual flowed from t_k) plus
        ε(a) = (e^{A s} − e^{Ā s}) e^{A Δ_k} q_k: the decoder's x̂ assumed the jump at r_k,
        so a late jump leaves x_e off the encoder's box by ε (recorded in
        :attr:`late_jumps`). None or a ≤ r_k: the jump at r_k."""
        if self.found is None or self._state_at_event is None:
            raise NetworkUsageError(
                f"an x̂ update at r = {r_k!r} without an event in flight", parameter="update"
            )
        loop, d, track = self.loop, self.loop.design, self.loop.track
        ev, n = self.found.point, d.n
        t_k = ev.t
        delta, t_ref = self._state_at_event
        if base is None:
            self.bound.set_state(delta, t_ref)
            error = ev.z[n : 2 * n]
        else:
            self.bound.set_state(base.delta, base.t_ref, base.xhat_r, base.r)
            error = ev.z[:n] - self.bound.xhat(t_k)
        alloc, _indices = self.scheme.unpack(bytes(packet))
        residual = self.scheme.encode(error, self.bound.box(t_k), alloc).residual
        # an update arriving after the horizon is applied at the horizon, where the record
        # ends (late_jumps keeps its real arrival)
        a_real = r_k if arrival is None or not arrival > r_k else float(arrival)
        a = min(a_real, max(r_k, self.spec.horizon))
        z_res = ev.z.copy()
        z_res[n : 2 * n] = residual
        xe_post = track.across(t_k, z_res, np.eye(n), a, record=False)[0][n : 2 * n]
        z_r, _Phi_r = track.across(t_k, ev.z, ev.Phi, a, record=True)
        de_pre = self.bound.de(a)
        x_r = z_r[:n]
        if a > r_k:  # the late jump: see the docstring
            q = np.asarray(error, dtype=float) - residual
            xe_post, xhat_dec = self._late_jump(t_k, r_k, a, a_real, q, alloc, xe_post, xhat_dec)
        if base is not None:
            # the actuator applied its own x̂ on [t_k, r_k], which is the base's only when the
            # decoder had not applied a frame the sensor gave up on: from r_k on it applies
            # x̂_dec, so the error is x − x̂_dec; its distance to the encoder's model
            # (the residual flowed) is recorded, not hidden in the plant's coordinate
            scale = max(1.0, inf_norm(x_r), inf_norm(xe_post))
            self.resync_gaps.append((r_k, inf_norm(x_r - xe_post - xhat_dec) / scale))
            xe_post = x_r - np.asarray(xhat_dec, dtype=float)
        loop.see_plant_gap(x_r, xe_post, xhat_dec, a)
        self._jump = (ev, a, z_r, xe_post, de_pre)
        self.found = None
        self.updates += 1
        self.applied.append({"k": self.updates, "t_k": t_k, "r": r_k, "arrival": arrival, "a": a})

    def _late_jump(
        self,
        t_k: float,
        r_k: float,
        a: float,
        a_real: float,
        q: FloatArray,
        alloc: Any,
        xe_post: FloatArray,
        xhat_dec: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """The jump at a > r_k (:meth:`update`'s docstring): x_e(a^+) off the model's by
        ε(a), recorded in :attr:`late_jumps` with the box it leaves x_e off; the actuator's
        x̂(a) = e^{Ā (a − r_k)} x̂(r_k^+). Returns (x_e(a^+), x̂(a))."""
        d = self.loop.design
        s_late, dk = a - r_k, r_k - t_k
        eA, eAbar = factorization(d.A).expm, factorization(d.Abar).expm
        eps = (eA(s_late) - eAbar(s_late)) @ (eA(dk) @ q)
        box = self.scheme.numerator(
            self.scheme.box(eA(a - t_k), self.scheme.post(self.bound.box(t_k), alloc), a - t_k)
        )
        self.late_jumps.append(
            {
                "r": r_k,
                "a": a_real,
                "lateness": a_real - r_k,
                "eps": inf_norm(eps),
                "de_post": box,
                "eps_over_de": inf_norm(eps) / box if box > 0 else math.inf,
            }
        )
        return xe_post + eps, eAbar(s_late) @ np.asarray(xhat_dec, dtype=float)

    def _finish_jump(self, delta: Any, t_ref: float) -> None:
        loop, d, track, flow = self.loop, self.loop.design, self.loop.track, self.loop.flow
        assert self._jump is not None
        ev, r_k, z_r, xe_post, de_pre = self._jump
        t_k = ev.t
        n = d.n
        self.bound.set_state(delta, t_ref)
        z_post = z_r.copy()
        z_post[n : 2 * n] = xe_post
        Phi_post = flow.eA(r_k - t_k) if r_k > t_k else np.eye(n)
        track.restart(r_k, z_post, Phi_post, delta, float(t_ref))
        loop.jumps.append(Jump(r_k, z_r, z_post, de_pre, self.bound.de(r_k)))
        loop.point = post_point(flow, ev, r_k, z_post, Phi_post, track.delta, track.t_ref)
        self._jump = None

    def report(self) -> bytes:
        """The plant's record for :func:`assemble` (pickled locally; never sent on a link)."""
        track = self.loop.track
        flow, track.flow = track.flow, None  # type: ignore[assignment]  # not pickled
        try:
            return pickle.dumps(
                {
                    "track": track,
                    "jumps": self.loop.jumps,
                    "steps": self.loop.steps,
                    "plant_gaps": self.loop.plant_gaps,
                    "stop": self.stop,
                    "events": self.events,
                    "seed": self.spec.seed,
                    "resync_gaps": self.resync_gaps,
                    "late_jumps": self.late_jumps,
                    "applied": self.applied,
                }
            )
        finally:
            track.flow = flow


# ============================================================================ the result


@dataclass(frozen=True)
class EndpointState:
    """An endpoint's state after transmission k: x̂(r_k), δ_k, t_ref (= t_k), r_k (a
    :class:`~bitrate_etc.kernel.CoderState`; its message names x̂(r_k) ``xhat``)."""

    k: int
    r: float
    xhat_r: FloatArray
    delta: Any
    t_ref: float

    def to_message(self) -> dict[str, Any]:
        return {
            "k": self.k,
            "r": self.r,
            "xhat": self.xhat_r,
            "delta": self.delta,
            "t_ref": self.t_ref,
        }

    @classmethod
    def from_message(cls, m: dict[str, Any]) -> EndpointState:
        m = from_plain(m)
        return cls(
            int(m["k"]),
            float(m["r"]),
            np.asarray(m["xhat"], dtype=float),
            m["delta"],
            float(m["t_ref"]),
        )


def _transmission(m: dict[str, Any]) -> Transmission:
    fields = {f.name for f in dataclasses.fields(Transmission)}
    return Transmission(**{k: v for k, v in m.items() if k in fields})


def assemble(
    spec: RunSpec,
    plant_report: bytes,
    sensor_report: dict[str, Any],
    controller_report: dict[str, Any],
) -> SimulationResult:
    """The run's :class:`~bitrate_etc.result.SimulationResult`, judged by the simulator's
    monitors (:data:`bitrate_etc.kernel.MONITORS`) on the plant's trajectory.

    ``encoder_decoder_sync`` compares, at every acknowledged transmission k, the sensor's
    encoder state after the ACK with the controller's decoder state after decoding k
    (:func:`bitrate_etc.kernel.disagreement`), at the decoder's r_k."""
    rec = pickle.loads(plant_report)
    loop = start_loop(
        spec.design,
        spec.disturbance,
        spec.bits,
        spec.horizon,
        spec.max_transmissions,
        spec.event_rtol,
    )
    loop.sampling = spec.sampling  # recorded in the result, as simulate records it
    track = rec["track"]
    track.flow = loop.flow
    loop.track = track
    loop.jumps = list(rec["jumps"])
    loop.steps = int(rec["steps"])
    loop.plant_gaps = list(rec["plant_gaps"])
    txs = [_transmission(t) for t in sensor_report["transmissions"]]
    txs = [
        dataclasses.replace(tx, r=None) if tx.r is not None and tx.r > spec.horizon else tx
        for tx in txs
    ]
    loop.txs = txs
    enc_states = {s.k: s for s in map(EndpointState.from_message, sensor_report["states"])}
    dec_states = {s.k: s for s in map(EndpointState.from_message, controller_report["states"])}
    for k in sorted(enc_states):
        dec = dec_states.get(k)
        enc = enc_states[k]
        if dec is None:  # acknowledged but not decoded: a disagreement the monitor shows
            loop.sync.see(math.inf, enc.r)
            continue
        loop.sync.see(disagreement(enc, dec), dec.r)
    loop.sensor = _Stub(encoder=_Stub(out_of_box=[tuple(o) for o in sensor_report["out_of_box"]]))  # type: ignore[assignment]
    loop.controller = _Stub(  # type: ignore[assignment]
        decoder=_Stub(received=[bytes.fromhex(p) for p in controller_report["received"]])
    )
    stop = None
    if rec["stop"] is not None:
        name, rule, message, t, last = rec["stop"]
        stop = Stop(name, rule, message, t, last)
    return result_of(
        loop, stop, spec.disturbance, spec.bits, spec.grid, spec.seed, False, spec.title
    )


class _Stub:
    def __init__(self, **kw: Any) -> None:
        self.__dict__.update(kw)
