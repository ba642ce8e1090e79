"""The ends of a coding scheme with its own thresholds (contract item 9 of
:class:`~bitrate_etc.coding.base.CodingScheme`) over a channel of unknown delay, in the
one event loop of :mod:`bitrate_etc.loop`.

The first packet at t0; then the certified detector finds the first crossing of an armed
threshold (:func:`~bitrate_etc.events.scan_thresholds`), the sensor forms its packet,
which is sent at once if the channel is free and otherwise waits (FIFO) for the
acknowledgement of the one in flight; Δ_k is drawn when a packet is sent
(:meth:`~bitrate_etc.channel.UnknownDelay.sampler`, seeded); at its reception the decoder,
from the bytes and t_c alone, jumps x̂, and the acknowledgement gives t_c to the sensor's
replica. With a reception clock of finite resolution (``[channel] clock_tick``) t_c is the
clock's first tick at or after the arrival (:meth:`~bitrate_etc.channel.UnknownDelay.reading`).
The loop (:func:`bitrate_etc.loop.next_event`), the flow, the history, the dense output,
the monitors and the result are those of the paper's triggers (:mod:`bitrate_etc.kernel`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._linalg import inf_norm
from .channel import UnknownDelay
from .coding.base import ThresholdCoding, ThresholdDecoder, ThresholdSensor
from .design import Design
from .disturbance import CallableDisturbance, Disturbance
from .errors import InfeasibleDesign, InvalidExperiment
from .events import Found, ThresholdCurvature, ThresholdFound, scan_thresholds
from .flow import LinearFlow, Point
from .kernel import TOL_XE, LoopState, Track, Worst
from .result import Jump, Monitor, Trajectory, Transmission

__all__ = ["ThresholdLoop", "start_threshold_loop", "threshold_residual"]


@dataclass
class _Record:
    """A transmission of the threshold path while it is queued or flies."""

    k: int
    t: float  # the event (the threshold crossing; t0 for the first packet)
    packet: bytes
    bits: int
    p: int
    reason: str
    b: float
    eps: float
    de: float
    Vd: float
    sent: float = math.nan
    r: float = math.nan


@dataclass(kw_only=True)
class ThresholdLoop(LoopState):
    """The ends of a scheme with its own thresholds in the one event loop
    (:func:`bitrate_etc.loop.next_event`): the kernel's
    :class:`~bitrate_etc.kernel.LoopState`, the scheme's two ends, the channel's FIFO and
    the residual and window measures of :func:`threshold_residual`.

    :func:`start_threshold_loop` makes it at t0, with the first packet in flight.

    Attributes
    ----------
    sensor, decoder : ThresholdSensor, ThresholdDecoder
        The scheme's two ends.
    draw : callable
        Δ_k of packet k (:meth:`~bitrate_etc.channel.UnknownDelay.sampler`, seeded).
    records : list of _Record
        Every packet formed, in order.
    queue, flying : list of _Record
        The packets waiting for the channel (FIFO), and the one in flight (at most one).
    """

    flow: LinearFlow  # the exact flow: the thresholds need it
    sensor: ThresholdSensor
    decoder: ThresholdDecoder
    draw: Callable[[int], float]
    records: list[_Record] = field(default_factory=list)
    queue: list[_Record] = field(default_factory=list)
    flying: list[_Record] = field(default_factory=list)
    residual: Worst = field(default_factory=Worst)
    window: Worst = field(default_factory=Worst)
    #: the detector's second-order certificate (None: no disturbance, or not of its form)
    curvature: ThresholdCurvature | None = None

    @property
    def out_of_box(self) -> list[tuple[int, float]]:
        """None: the scheme's thresholds bound the error, not a quantization box."""
        return []

    @property
    def received(self) -> tuple[bytes, ...]:
        """The packets the decoder received, in order."""
        return tuple(self.decoder.received)

    @property
    def listening(self) -> bool:
        """Always: the thresholds are watched while a packet flies (its successor queues)."""
        return True

    @property
    def arrival(self) -> float:
        return self.flying[0].r if self.flying else math.inf

    @property
    def count(self) -> int:
        return len(self.records)

    def scan(self, t_end: float) -> tuple[ThresholdFound | None, Point, int]:
        """The first certified crossing of an armed threshold before ``t_end``
        (:func:`~bitrate_etc.events.scan_thresholds`)."""
        track, scheme = self.track, self.design.coding
        assert isinstance(scheme, ThresholdCoding)
        return scan_thresholds(
            self.flow, scheme, self.sensor.armed(), self.point, track.delta,
            track.t_ref, t_end, rtol=self.event_rtol, curvature=self.curvature,
        )  # fmt: skip

    def send(self, rec: _Record, t_s: float) -> None:
        """Sent at t_s, it arrives Δ_k later and is taken in at the reception clock's
        reading of that time (the arrival itself without a clock tick): the decoder decodes
        it, the controller applies x̂ and the acknowledgement leaves then."""
        channel = self.design.channel
        assert isinstance(channel, UnknownDelay)
        rec.sent = t_s
        rec.r = channel.reading(t_s + self.draw(rec.k - 1), self.design.t0)
        self.flying.append(rec)

    def transmit(self, found: Found | ThresholdFound) -> None:
        """The sensor's packet at the crossing, sent at once if the channel is free, else
        queued behind the one in flight."""
        assert isinstance(found, ThresholdFound)
        p, n = found.point, self.design.n
        pkt = self.sensor.crossed(found.index, p.t, p.z[n : 2 * n])
        rec = _threshold_record(self, len(self.records) + 1, p, pkt, (found.index,), "")
        self.records.append(rec)
        if self.flying:
            self.queue.append(rec)
        else:
            self.send(rec, p.t)
        self.point = p

    def receive(self) -> None:
        rec = self.flying.pop()
        _threshold_receive(self, rec)
        if self.queue:
            self.send(self.queue.pop(0), rec.r)

    def close(self) -> tuple[Callable[[Any, Trajectory], Monitor | None], ...]:
        """The transmissions of every packet formed (reception ``None`` past the horizon),
        their send times, and the :func:`threshold_residual` monitor."""
        for rec in self.records:
            r = rec.r if math.isfinite(rec.r) and rec.r <= self.horizon else None
            self.txs.append(
                Transmission(
                    k=rec.k,
                    t=rec.t,
                    r=r,
                    p=rec.p,
                    p_lower=0,
                    bits=rec.bits,
                    header_bits=0,
                    reason=rec.reason,
                    payload=rec.packet.hex(),
                    packet=rec.packet.hex(),
                    b=rec.b,
                    eps_minus=rec.eps,
                    de_minus=rec.de,
                    Vd=rec.Vd,
                )
            )
        self.sent = tuple(rec.sent for rec in self.records)
        return (threshold_residual,)


def start_threshold_loop(
    design: Design,
    dist: Disturbance | CallableDisturbance,
    bits: Any,
    horizon: float,
    max_transmissions: int,
    event_rtol: float,
    seed: int | None,
) -> ThresholdLoop:
    """The loop of a scheme with its own thresholds (contract item 9) over a channel of
    unknown delay at t0, with its first packet (the scheme's zoom) sent: then the certified
    detector finds the first crossing of an armed threshold, the sensor forms its packet,
    which is sent at once if the channel is free and otherwise waits (FIFO) for the
    acknowledgement of the one in flight; Δ_k is drawn when a packet is sent, and at its
    reception the decoder, from the bytes and t_c alone, jumps x̂; the acknowledgement
    gives t_c to the sensor's replica.

    ``seed`` seeds the delays (drawn and recorded when ``None`` with uniform delays).

    Raises
    ------
    InvalidExperiment
        A channel of known delay, or a callable disturbance.
    InfeasibleDesign
        More packets than ``max_transmissions`` may be sent before the horizon.
    """
    scheme = design.coding
    if not isinstance(scheme, ThresholdCoding) or not isinstance(design.channel, UnknownDelay):
        raise InvalidExperiment(
            f"the {scheme.name} scheme's thresholds need a channel of unknown delay",
            parameter="channel.delay",
        )
    scheme.check_policy(bits)
    most = scheme.max_transmissions(horizon - design.t0)
    if most is not None and most > max_transmissions:
        raise InfeasibleDesign(
            f"the {scheme.name} scheme may send up to {most:.6g} packets over the "
            f"{horizon - design.t0:.6g} s of the run (its inter-event lower bounds allow "
            f"{(most - 1) / (horizon - design.t0):.4g} per second), above "
            f"`simulation.max_transmissions` = {max_transmissions}: raise it, shorten "
            "`simulation.horizon`, or lower `channel.delay_bound`",
            parameter="simulation.max_transmissions",
            rule="the run reaches its horizon",
        )
    if isinstance(dist, CallableDisturbance):
        raise InvalidExperiment(
            f"the {scheme.name} quantizer needs an exosystem disturbance (zero, rotating, "
            "linear, random)",
            parameter="quantizer.kind",
        )
    if seed is None and design.channel.pattern == "uniform":
        seed = int(np.random.default_rng().integers(2**32))  # recorded in the result
    flow = LinearFlow(design, dist)
    breaks = [(tb, wb) for tb, wb in dist.breakpoints if design.t0 < tb < horizon]
    n, t0 = design.n, design.t0
    z0 = np.concatenate([design.x0, design.x0 - design.xhat0, dist.w0])
    delta0 = scheme.initial(design.de0)
    eye = np.eye(n)
    loop = ThresholdLoop(
        design=design,
        flow=flow,
        track=Track(flow, breaks, t0, z0, eye, delta0, t0),
        sensor=scheme.threshold_sensor(),
        decoder=scheme.threshold_decoder(),
        draw=design.channel.sampler(seed),
        horizon=horizon,
        max_transmissions=max_transmissions,
        event_rtol=event_rtol,
        point=flow.point(t0, z0, eye, delta0, t0),
        seed=seed,
        curvature=ThresholdCurvature.of(scheme, flow),
    )
    zoom = loop.sensor.start(t0, z0[n : 2 * n])
    loop.records.append(_threshold_record(loop, 1, loop.point, zoom, (), "zoom"))
    loop.send(loop.records[0], t0)
    return loop


def _threshold_record(
    loop: ThresholdLoop, k: int, p: Point, packet: bytes, alloc: tuple[int, ...], reason: str
) -> _Record:
    d = loop.design
    scheme = d.coding
    xe = p.z[d.n : 2 * d.n]
    bits = scheme.payload_bits(alloc)
    return _Record(
        k=k,
        t=p.t,
        packet=packet,
        bits=bits,
        p=scheme.bits_per_coordinate(alloc) if isinstance(scheme, ThresholdCoding) else 0,
        reason=reason or f"threshold {alloc[0]}",
        b=p.V / p.Vd,
        eps=float(np.linalg.norm(xe)) / (math.sqrt(d.n) * d.c * math.sqrt(p.Vd)),
        de=p.de,
        Vd=p.Vd,
    )


def _threshold_receive(loop: ThresholdLoop, rec: _Record) -> None:
    """The packet reaches the controller at t_c = rec.r (bytes only), x̂ jumps, the
    acknowledgement gives t_c to the sensor, the loop goes on from the jump."""
    d, flow, track, pt = loop.design, loop.flow, loop.track, loop.point
    scheme = d.coding
    assert isinstance(scheme, ThresholdCoding)
    n, t_c = d.n, rec.r
    xhat_dec = loop.decoder.receive(rec.packet, t_c)  # bytes and t_c only
    loop.sensor.acknowledged(rec.packet, t_c)
    rep = loop.sensor.xhat(t_c)
    loop.sync.see(inf_norm(rep - xhat_dec) / max(1.0, inf_norm(xhat_dec)), t_c)
    # the plant's x stays; x_e jumps by the decoder's jump of x̂, to its own precision
    xe_post = pt.z[n : 2 * n] - loop.decoder.last_jump
    z_post = pt.z.copy()
    z_post[n : 2 * n] = xe_post
    loop.see_plant_gap(pt.z[:n], xe_post, xhat_dec, t_c)
    g = loop.decoder.last_threshold
    win = loop.decoder.last_window
    if g is not None and win is not None:
        r_post = float(scheme.ratios(t_c, xe_post)[g])
        loop.residual.see(r_post / scheme.residual_bound(g), t_c)
        a, lo, hi = win
        miss = max(a - rec.t, lo - rec.t, rec.t - hi, rec.t - t_c, 0.0)
        loop.window.see(miss / scheme.gamma, t_c)
    delta = scheme.received_bound(t_c)
    eye = np.eye(n)
    track.restart(t_c, z_post, eye, delta, t_c)
    post = flow.point(t_c, z_post, eye, delta, t_c)
    loop.jumps.append(Jump(t_c, pt.z, z_post, pt.de, post.de))
    loop.point = post


def threshold_residual(loop: ThresholdLoop, traj: Trajectory) -> Monitor:
    """After every reception, r_g(t_c^+) is at most the scheme's residual bound, and the
    event lies in the decoder's window."""
    res, win = loop.residual, loop.window
    return Monitor(
        "threshold_residual",
        "||z_g(t_c+)|| <= rho_max J_g(t_c) and t_k in the decoder's window "
        "(timing-scheme.md §3-§4)",
        res.value <= 1.0 + TOL_XE and win.value == 0.0,
        res.value,
        1.0,
        TOL_XE,
        res.where,
        f"the residual after a reception reached {res.value:.6g} of its bound"
        + (f"; an event left its decoder window by {win.value:.3g} gamma" if win.value else ""),
    )
