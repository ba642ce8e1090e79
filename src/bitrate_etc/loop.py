"""The event loop of every scheme: flow → find the event → encode → channel → decode,
with monitors.

:func:`next_event` and :func:`run` are the one loop; what it asks of a scheme's two ends
is the abstract side of :class:`~bitrate_etc.kernel.LoopState`, which :class:`Loop` (the
paper's triggers) and :class:`~bitrate_etc.threshold_loop.ThresholdLoop` (schemes with
their own thresholds) implement. The sensor side (trigger and
:class:`~bitrate_etc.coding.Encoder`) reads the plant state; the controller side
(:class:`~bitrate_etc.coding.Decoder`) gets the packet bytes only, and its x̂ is what
drives the plant (u = K x̂). Between receptions the loop
is propagated exactly (:mod:`bitrate_etc.flow`) and events are found by the certified
detector of :mod:`bitrate_etc.events`; the coding scheme (``design.coding``) decides the
bits and the packets. :func:`simulate` is the public entry point (``bitrate_etc.simulate``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ._linalg import FloatArray, single_threaded_blas
from .build import design_from_experiment
from .coding.base import NoAllocation
from .conditions import Condition
from .design import Design
from .disturbance import CallableDisturbance, Disturbance, ZeroDisturbance, disturbance_from_spec
from .errors import InvalidExperiment
from .events import Flow, Found, ThresholdFound, scan
from .experiment import Experiment
from .flow import LinearFlow, Point
from .kernel import (
    RANGE_RULE,
    LoopState,
    Stop,
    Track,
    bound_range_end,
    check_T_M_resolution,
    checked_event_rtol,
    disagreement,
    firing_sample,
    post_point,
    result_of,
    sample_time,
    underflow_message,
)
from .network.nodes import ControllerNode, SensorNode
from .numerical import NumericalFlow
from .policies import check_spec
from .result import Jump, SimulationResult, Transmission
from .threshold_loop import start_threshold_loop
from .triggers import conditions_for

if TYPE_CHECKING:
    from .calculator import PlantParts

__all__ = ["Loop", "SensorSampling", "next_event", "run", "simulate", "start_loop"]


def simulate(
    experiment: Experiment | Design,
    *,
    bits: Any = None,
    disturbance: Disturbance | CallableDisturbance | None = None,
    horizon: float | None = None,
    grid: int | None = None,
    seed: int | None = None,
    throw: bool = False,
    max_transmissions: int | None = None,
    event_rtol: float | None = None,
    sensor_period: float | None = None,
    sensor_lookahead: float | None = None,
    parts: PlantParts | None = None,
) -> SimulationResult:
    """Run the closed loop of the paper, exactly, with real packets.

    Parameters
    ----------
    experiment : an :class:`~bitrate_etc.experiment.Experiment` (its design, disturbance,
        bit policy, horizon, grid and every other ``[simulation]`` key are used) or a
        :class:`~bitrate_etc.design.Design`. A design built by
        :func:`~bitrate_etc.build.design_from_experiment` keeps its experiment and runs
        with that experiment's settings: ``simulate(design_from_experiment(exp))`` is
        ``simulate(exp)``. A design of :func:`~bitrate_etc.build.build_design` runs
        with the defaults below.
    bits : bit policy: ``"minimum"``, ``"max"``, a list (then minimum), or a callable
        ``f(BitContext) -> int``; overrides the experiment's.
    disturbance : overrides the experiment's (default with a design of
        :func:`~bitrate_etc.build.build_design`: zero).
    horizon, grid : the time horizon (s) and the number of uniform output intervals.
    seed : for random disturbances without their own seed; recorded in the result.
    throw : raise :class:`~bitrate_etc.errors.GuaranteeViolated` if a monitor fires.
    max_transmissions : stop (with a failed ``transmission_cap`` monitor) after this many
        transmissions; default ``simulation.max_transmissions`` (100000).
    event_rtol : the event detector's time tolerance relative to max(1, |t|): every event
        is placed before its true crossing t*, within event_rtol max(1, |t*|) of it plus
        the certificate's resolution (:mod:`bitrate_etc.events`); default
        ``simulation.event_rtol``, else :data:`bitrate_etc.events.RTOL` (1e-12). Recorded in
        the result.
    sensor_period : sampled sensing: the sensor sees x(t) only at r + j h (r its last
        reception, h this period), and fires at the first sample from which it cannot
        certify the trigger negative up to the next sample plus ``sensor_lookahead``: every
        event moves to a sample at or before its crossing, never after. Needs ν = 0 (the
        loop between samples is then predicted exactly). Default
        ``simulation.sensor_period`` (None: the sensor sees x continuously).
    sensor_lookahead : the lateness budget (s) the sampled sensor certifies beyond the next
        sample; default ``simulation.sensor_lookahead`` (0).
    parts : with an experiment, the plant-level design parts of earlier designs of its
        plant (:class:`~bitrate_etc.calculator.PlantParts`, the caller's: an ensemble or a
        sweep over the initial condition or the channel builds them once); the same design.
    """
    if isinstance(experiment, Experiment):
        with single_threaded_blas():  # the design's expm calls are tiny too
            design = design_from_experiment(experiment, parts=parts)
    elif isinstance(experiment, Design):
        design = experiment
    else:
        raise InvalidExperiment(
            f"simulate() takes an Experiment or a Design; got {type(experiment).__name__}",
            parameter="experiment",
        )
    source = design.experiment  # the experiment of design_from_experiment, else None
    if source is not None:
        sim = source.simulation
        horizon = sim.horizon if horizon is None else horizon
        grid = sim.grid if grid is None else grid
        seed = sim.seed if seed is None else seed
        if disturbance is None:
            disturbance, seed_used = disturbance_from_spec(
                source.disturbance, design.n, float(horizon) - design.t0, design.t0, seed
            )
            seed = seed_used if seed_used is not None else seed
        bits = sim.bits if bits is None else bits
        if max_transmissions is None:
            max_transmissions = sim.max_transmissions
        if event_rtol is None:
            event_rtol = sim.event_rtol
        if sensor_period is None:
            sensor_period = sim.sensor_period
        if sensor_lookahead is None:
            sensor_lookahead = sim.sensor_lookahead
        title = source.title
    else:
        horizon = 40.0 if horizon is None else horizon
        grid = 4000 if grid is None else grid
        title = design.title
        if disturbance is None:
            disturbance = ZeroDisturbance(design.n)
    if not (isinstance(horizon, int | float) and math.isfinite(horizon) and horizon > design.t0):
        raise InvalidExperiment(
            f"`simulation.horizon` = {horizon!r} must be a finite time after t0 = {design.t0}",
            parameter="simulation.horizon",
        )
    if isinstance(grid, bool) or not (isinstance(grid, int | np.integer) and grid >= 1):
        raise InvalidExperiment(
            f"`simulation.grid` (--grid) = {grid!r} must be an integer >= 1 (the number of "
            "uniform output intervals)",
            parameter="simulation.grid",
        )
    cap = 100_000 if max_transmissions is None else int(max_transmissions)
    rtol = checked_event_rtol(event_rtol)
    loop: LoopState
    with single_threaded_blas():  # the loop's matrices are tiny
        if design.coding.threshold_trigger:  # the scheme's own thresholds (contract item 9)
            if sensor_period is not None:
                raise InvalidExperiment(
                    "`simulation.sensor_period`: sampled sensing covers the paper's triggers only",
                    parameter="simulation.sensor_period",
                )
            loop = start_threshold_loop(design, disturbance, bits, float(horizon), cap, rtol, seed)
        else:
            check_T_M_resolution(design, float(horizon), rtol)
            sampling = SensorSampling.of(sensor_period, sensor_lookahead, design, disturbance)
            loop = start_loop(design, disturbance, bits, float(horizon), cap, rtol)
            loop.sampling = sampling
            loop.seed = seed
        return run(loop, disturbance, bits, int(grid), throw, title)


def run(
    loop: LoopState,
    dist: Disturbance | CallableDisturbance,
    bits: Any,
    grid: int,
    throw: bool,
    title: str,
) -> SimulationResult:
    """The one event loop of every scheme, from ``loop`` at t0: find the event
    (:func:`next_event`, which takes in the receptions and the disturbance resets on the
    way), let the sensor transmit, until the horizon or a stop; then the judged result
    (:func:`~bitrate_etc.kernel.result_of`)."""
    stop: Stop | None = None
    try:
        while (found := next_event(loop)) is not None:
            loop.transmit(found)
    except Stop as exc:
        stop = exc
    monitors = loop.close()
    return result_of(loop, stop, dist, bits, grid, loop.seed, throw, title, monitors)


@dataclass(kw_only=True)
class Loop(LoopState):
    """What the event loop of the paper's triggers carries from one event to the next:
    the kernel's :class:`~bitrate_etc.kernel.LoopState` and its two ends, trigger and
    sampling.

    :func:`start_loop` makes it at t0; :func:`next_event` moves it to the next event;
    :func:`~bitrate_etc.kernel.result_of` judges it. The network runtime's plant
    (:class:`bitrate_etc.network.runtime.PlantCore`) drives one of its own.

    Attributes
    ----------
    sensor, controller : SensorNode, ControllerNode
        The two ends: the trigger, the bit policy and the encoder (Algorithm 1); the
        decoder (Algorithm 2).
    conds : tuple of Condition
        The trigger conditions of the design ((19), (23) or (28)).
    sampling : SensorSampling or None
        Sampled sensing (``None``: the sensor sees x continuously).
    """

    sensor: SensorNode
    controller: ControllerNode
    conds: tuple[Condition, ...]
    sampling: SensorSampling | None = None
    #: the packet in flight: the event point, the packet and its reception r_k
    #: (``inf``: in flight at the horizon)
    pending: tuple[Point, bytes, float] | None = None

    @property
    def out_of_box(self) -> list[tuple[int, float]]:
        """Transmissions whose error fell outside the quantization box (never, by design)."""
        return self.sensor.encoder.out_of_box

    @property
    def received(self) -> tuple[bytes, ...]:
        """The packets the decoder received, in order."""
        return tuple(self.controller.decoder.received)

    @property
    def sensor_period(self) -> float | None:
        """The sampled sensor's period h (``None``: the sensor sees x continuously)."""
        return None if self.sampling is None else self.sampling.period

    @property
    def listening(self) -> bool:
        """The trigger is watched unless a packet flies: Theorem V.4 triggers again from
        r_k on, and with Δ_k = 0 the packet is taken in at its t_k."""
        return self.pending is None

    @property
    def arrival(self) -> float:
        return math.inf if self.pending is None else self.pending[2]

    def scan(self, t_end: float) -> tuple[Found | None, Point, int]:
        """The first certified crossing of the trigger's conditions before ``t_end``
        (:func:`bitrate_etc.events.scan`)."""
        track = self.track
        return scan(
            self.flow, self.conds, self.point, track.delta, track.t_ref, t_end,
            rtol=self.event_rtol,
        )  # fmt: skip

    def fire(self, found: Found | ThresholdFound) -> Found | ThresholdFound:
        """With sampled sensing, the sample the sensor fires at
        (:meth:`SensorSampling.fire`)."""
        assert isinstance(found, Found)
        return found if self.sampling is None else self.sampling.fire(self, found)

    def transmit(self, found: Found | ThresholdFound) -> None:
        """The sensor at the event: its measurement of x_e(t_k^-) and V, its DATA frame,
        in flight until r_k."""
        assert isinstance(found, Found)
        tx, packet = _transmit(self, found)
        self.txs.append(tx)
        self.pending = (found.point, packet, math.inf if tx.r is None else tx.r)

    def receive(self) -> None:
        assert self.pending is not None
        ev, packet, r_k = self.pending
        self.pending = None
        _receive(self, ev, packet, r_k)


def start_loop(
    design: Design,
    dist: Disturbance | CallableDisturbance,
    bits: Any,
    horizon: float,
    max_transmissions: int,
    event_rtol: float,
) -> Loop:
    """The loop at t0: the flow of the disturbance, the endpoints, the history.

    Parameters
    ----------
    design : Design
        The loop's design.
    dist : Disturbance or CallableDisturbance
        The disturbance: an exosystem (the exact flow, its resets cut the history) or a
        callable (the numerical flow; the hypercube scheme only).
    bits : Any
        The bit policy of the sensor (:func:`bitrate_etc.simulate`'s ``bits``).
    horizon : float
        The end of the run.
    max_transmissions : int
        The transmission cap.
    event_rtol : float
        The event detector's time tolerance, checked
        (:func:`~bitrate_etc.kernel.checked_event_rtol`).

    Returns
    -------
    Loop
        The loop at t0, with x̂(t0) = design.xhat0 at both ends and no transmission.

    Raises
    ------
    InvalidExperiment
        A callable disturbance with a scheme that needs the exact flow, or a bit policy
        the scheme does not support.
    InvalidPolicy
        A bit policy that is none of those :func:`bitrate_etc.simulate` takes.
    """
    scheme = design.coding
    check_spec(bits, None if design.trigger == "finite" else design.pbar)
    sensor = SensorNode(design, bits=bits)  # refuses a policy the scheme does not support
    controller = ControllerNode(design)
    flow: Flow
    if isinstance(dist, CallableDisturbance):
        if scheme.needs_exact_flow:
            raise InvalidExperiment(
                f"the {scheme.name} quantizer needs an exosystem disturbance (zero, rotating, "
                'linear, random); callable disturbances run with `quantizer.kind = "hypercube"` '
                "only",
                parameter="quantizer.kind",
            )
        flow = NumericalFlow(design, dist)
        breaks: list[tuple[float, FloatArray]] = []
        w0 = np.zeros(0)
    else:
        flow = LinearFlow(design, dist)
        breaks = [(tb, wb) for tb, wb in dist.breakpoints if design.t0 < tb < horizon]
        w0 = dist.w0
    enc = sensor.encoder
    z0 = np.concatenate([design.x0, design.x0 - design.xhat0, w0])  # (x, x_e, w): flow
    track = Track(flow, breaks, design.t0, z0, np.eye(design.n), enc.delta, enc.t_ref)
    return Loop(
        design=design,
        flow=flow,
        track=track,
        sensor=sensor,
        controller=controller,
        conds=conditions_for(design),
        point=flow.point(track.t, track.z, track.Phi, track.delta, track.t_ref),
        horizon=horizon,
        max_transmissions=max_transmissions,
        event_rtol=event_rtol,
    )


@dataclass(frozen=True)
class SensorSampling:
    """Sampled sensing: x is seen at r + j·period only (r the last reception).

    ``simulation.sensor_period`` and ``sensor_lookahead``, validated by :meth:`of`; used by
    :func:`simulate` and by the network runtime's plant on the virtual clock
    (:class:`bitrate_etc.network.runtime.PlantCore`), so that both fire at the same sample.

    Attributes
    ----------
    period : float
        h (s), > 0.
    lookahead : float
        The lateness budget L (s), ≥ 0: the sensor certifies the trigger negative up to the
        next sample plus L.
    """

    period: float
    lookahead: float

    @classmethod
    def of(
        cls,
        period: float | None,
        lookahead: float | None,
        design: Design,
        dist: Disturbance | CallableDisturbance,
    ) -> SensorSampling | None:
        """The sampling of ``period`` and ``lookahead`` (None: continuous sensing).

        Raises
        ------
        InvalidExperiment
            A period that is not a positive time, a negative lookahead, or ν ≠ 0 (between
            samples the sensor predicts the loop, which a disturbance makes unknown); the
            error names ``simulation.sensor_period`` or ``simulation.sensor_lookahead``.
        """
        if period is None:
            return None
        if not (isinstance(period, int | float) and math.isfinite(period) and period > 0):
            raise InvalidExperiment(
                f"`simulation.sensor_period` = {period!r} must be a positive time (s)",
                parameter="simulation.sensor_period",
            )
        la = 0.0 if lookahead is None else float(lookahead)
        if not (math.isfinite(la) and la >= 0):
            raise InvalidExperiment(
                f"`simulation.sensor_lookahead` = {lookahead!r} must be a time >= 0 (s)",
                parameter="simulation.sensor_lookahead",
            )
        if design.nu != 0 or float(getattr(dist, "nu", 0.0)) != 0:
            raise InvalidExperiment(
                f"`simulation.sensor_period` = {period!r} needs nu = 0: between samples the "
                "sensor certifies the trigger negative by predicting the loop, which a "
                f"disturbance (nu = {design.nu!r}) makes unknown",
                parameter="simulation.sensor_period",
            )
        return cls(float(period), la)

    def fire(self, loop: Loop, found: Found) -> Found:
        """The sample the sensor fires at: the first r + j h (j ≥ 0) from which the
        trigger cannot be certified negative up to r + (j + 1) h + lookahead, i.e. the
        smallest with r + (j + 1) h + lookahead ≥ t_event; it is at or before the event
        (the detector's certified point before the crossing)."""
        track, p, h = loop.track, found.point, self.period
        r = track.t  # the last reception (ν = 0: no disturbance breakpoints)
        t_s = sample_time(r, firing_sample(r, p.t, h, self.lookahead), h)
        # the sensor's grid restarts at the last packet's reception r_k = t_k + Δ_k: a
        # crossing within one period (+ lookahead) of it makes the sensor fire at r_k. With
        # Δ_k = 0 that is the instant it sent; with Δ_k > 0 it is progress unless the last
        # packet carried no bits (the modal scheme's allocation for an early sample): then
        # nothing the trigger sees has changed, and it fires every Δ_k for ever
        last = loop.txs[-1] if loop.txs else None
        if last is not None and min(t_s, p.t) <= r and (r <= last.t or last.bits == 0):
            when = (
                f"the transmission at t = {last.t:.9g}"
                if r <= last.t
                else f"the reception at r = {r:.9g} of the packet sent at t = {last.t:.9g}, "
                "which carried 0 bits"
            )
            raise Stop(
                "sensor_period",
                "the sensor samples x often enough to fire before each crossing",
                f"the trigger crosses again at t = {p.t:.9g}, within `simulation.sensor_period` "
                f"+ `sensor_lookahead` = {h + self.lookahead:.6g} s of {when}: the sampled "
                "sensor would fire again at that instant, and no later sample is certified; "
                "lower `simulation.sensor_period` below the loop's inter-transmission times",
                r,
                (track.z, track.Phi),
            )
        if t_s >= p.t:
            return found
        z, Phi = loop.flow.propagate(r, track.z, track.Phi, t_s - r)
        point = loop.flow.point(t_s, z, Phi, track.delta, track.t_ref)
        return Found(point=point, reason=found.reason, steps=found.steps)


def next_event(loop: LoopState) -> Found | ThresholdFound | None:
    """Move the loop to its next event: the first certified crossing of the trigger
    (the ends' :meth:`~bitrate_etc.kernel.LoopState.scan`, never a late one), taking in on
    the way every reception (:meth:`~bitrate_etc.kernel.LoopState.receive`) and every
    disturbance reset; with sampled sensing, the sample the sensor fires at. This is the
    event loop of every scheme (:func:`run`), and the plant's detector in the network
    runtime.

    Parameters
    ----------
    loop : LoopState
        The loop at its last event, reception or t0; its ``point``, ``track`` and
        ``steps`` move on.

    Returns
    -------
    Found or ThresholdFound or None
        The event (its point and the trigger's reason or the threshold); ``None`` at the
        horizon, or with a packet in flight at the horizon.

    Raises
    ------
    Stop
        ``binary64_range`` where V_d of (7) leaves binary64's range before the horizon, or
        the common bound's ν-term before the next event
        (:func:`~bitrate_etc.kernel.bound_range_end`);
        ``transmission_cap`` at an event beyond ``loop.max_transmissions``.
    """
    track = loop.track
    run_to = loop.run_to
    while True:
        t_c = loop.arrival
        if not loop.listening:  # coast to the reception
            if not t_c <= loop.horizon:  # in flight at the horizon
                return None
            loop.receive()
            continue
        t_range, range_message = bound_range_end(loop.design, track.t_ref)
        t_end = min(t_c, track.next_break, run_to, t_range)
        found, last, steps = loop.scan(t_end)
        loop.steps += steps
        if found is not None:
            break
        loop.point = last
        if t_end == t_c:
            loop.receive()
            continue
        if t_end >= t_range:  # the common bound would leave binary64's range
            raise Stop("binary64_range", RANGE_RULE, range_message, last.t, (last.z, last.Phi))
        if t_end >= run_to:
            if run_to < loop.horizon:  # V_d would leave binary64's range
                raise Stop(
                    "binary64_range",
                    RANGE_RULE,
                    underflow_message(loop.design, run_to),
                    run_to,
                    (last.z, last.Phi),
                )
            return None
        track.reset_disturbance(last.z, last.Phi)
        loop.point = loop.flow.point(track.t, track.z, track.Phi, track.delta, track.t_ref)
    found = loop.fire(found)
    ev = found.point
    if loop.count >= loop.max_transmissions:
        raise Stop(
            "transmission_cap",
            "the run reaches its horizon",
            f"the run stopped at simulation.max_transmissions = {loop.max_transmissions} "
            f"transmissions, at t = {ev.t:.9g} before the horizon {loop.horizon}; "
            "raise it to run on",
            ev.t,
            (ev.z, ev.Phi),
        )
    return found


def _transmit(loop: Loop, found: Found) -> tuple[Transmission, bytes]:
    """The sensor at the event: its measurement of x_e(t_k^-) and V, its DATA frame."""
    ev, n = found.point, loop.design.n
    try:  # the flow carries x_e = x − x̂ itself
        _k, packet = loop.sensor.transmit_packet(ev.t, ev.z[n : 2 * n], ev.V, ev.Vd, found.reason)
    except NoAllocation as exc:
        raise Stop(exc.name, exc.rule, exc.message, ev.t, (ev.z, ev.Phi)) from None
    tx = loop.sensor.transmissions[-1]
    if tx.r is not None and tx.r > loop.horizon:  # in flight at the horizon
        tx = dataclasses.replace(tx, r=None)
    return tx, packet


def _receive(loop: Loop, ev: Point, packet: bytes, r_k: float) -> None:
    """The packet reaches the controller at r_k (bytes only, over the simulator's lossless
    link: no frame), x̂ jumps, the sensor learns of it, the loop goes on."""
    d, flow, track = loop.design, loop.flow, loop.track
    enc, dec = loop.sensor.encoder, loop.controller.decoder
    n, t_k = d.n, ev.t
    # x_e just after r_k: the error left at t_k flowed to r_k, x_e(r_k^+) = x_e(r_k^-) −
    # e^{A Δ_k} (z_D,k − z_k) (Algorithms 1, 2), each term to its own precision
    z_res = ev.z.copy()
    z_res[n : 2 * n] = enc.residual
    xe_post = track.across(t_k, z_res, np.eye(n), r_k, record=False)[0][n : 2 * n]
    # Theorem V.4 triggers again only from r_k on: coast to r_k
    z_r, _Phi_r = track.across(t_k, ev.z, ev.Phi, r_k, record=True)
    de_pre = enc.de(r_k)
    xhat_dec = loop.controller.receive_packet(packet, r_k)  # bytes only
    loop.sensor.acknowledged(len(loop.txs))
    loop.sync.see(disagreement(enc, dec), r_k)
    # the plant's x stays; its controller state x̂ = x − x_e is the decoder's, to rounding
    z_post = z_r.copy()
    z_post[n : 2 * n] = xe_post
    loop.see_plant_gap(z_r[:n], xe_post, xhat_dec, r_k)
    Phi_post = flow.eA(r_k - t_k) if r_k > t_k else np.eye(n)
    track.restart(r_k, z_post, Phi_post, enc.delta, enc.t_ref)
    loop.jumps.append(Jump(r_k, z_r, z_post, de_pre, enc.de(r_k)))
    loop.point = post_point(flow, ev, r_k, z_post, Phi_post, track.delta, track.t_ref)
