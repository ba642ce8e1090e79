"""The event loop of a coding scheme with its own thresholds (contract item 9 of
:class:`~bitrate_etc.coding.base.CodingScheme`) over a channel of unknown delay.

The first packet at t0; then the certified detector finds the first crossing of an armed
threshold (:func:`~bitrate_etc.events.scan_thresholds`), the sensor forms its packet,
which is sent at once if the channel is free and otherwise waits (FIFO) for the
acknowledgement of the one in flight; Δ_k is drawn when a packet is sent
(:meth:`~bitrate_etc.channel.UnknownDelay.sampler`, seeded); at its reception the decoder,
from the bytes and t_c alone, jumps x̂, and the acknowledgement gives t_c to the sensor's
replica. With a reception clock of finite resolution (``[channel] clock_tick``) t_c is the
clock's first tick at or after the arrival (:meth:`~bitrate_etc.channel.UnknownDelay.reading`).
The flow, the history, the dense output, the monitors and the result are the kernel's
(:mod:`bitrate_etc.kernel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._linalg import inf_norm
from .channel import UnknownDelay
from .coding.base import ThresholdCoding, ThresholdDecoder, ThresholdSensor
from .design import Design
from .disturbance import CallableDisturbance, Disturbance
from .errors import InfeasibleDesign, InvalidExperiment
from .events import scan_thresholds
from .flow import LinearFlow, Point
from .kernel import TOL_XE, LoopState, Stop, Track, Worst, result_of
from .result import Jump, Monitor, SimulationResult, Trajectory, Transmission

__all__ = ["run_threshold"]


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
class _ThresholdLoop(LoopState):
    """What the threshold path carries: the kernel's
    :class:`~bitrate_etc.kernel.LoopState`, the scheme's two ends and the residual and
    window measures of :func:`threshold_residual`."""

    sensor: ThresholdSensor
    decoder: ThresholdDecoder
    residual: Worst = field(default_factory=Worst)
    window: Worst = field(default_factory=Worst)

    @property
    def out_of_box(self) -> list[tuple[int, float]]:
        """None: the scheme's thresholds bound the error, not a quantization box."""
        return []

    @property
    def received(self) -> tuple[bytes, ...]:
        """The packets the decoder received, in order."""
        return tuple(self.decoder.received)


def run_threshold(
    design: Design,
    dist: Disturbance | CallableDisturbance,
    bits: Any,
    horizon: float,
    grid: int,
    seed: int | None,
    throw: bool,
    title: str,
    max_transmissions: int,
    event_rtol: float,
) -> SimulationResult:
    """The loop of a scheme with its own thresholds (contract item 9) over a channel of
    unknown delay: the first packet at t0; then the certified detector finds the first
    crossing of an armed threshold (:func:`~bitrate_etc.events.scan_thresholds`), the
    sensor forms its packet, which is sent at once if the channel is free and otherwise
    waits (FIFO) for the acknowledgement of the one in flight; Δ_k is drawn when a packet
    is sent (:meth:`~bitrate_etc.channel.UnknownDelay.sampler`, seeded), and at its
    reception the decoder, from the bytes and t_c alone, jumps x̂; the acknowledgement
    gives t_c to the sensor's replica."""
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
    draw = design.channel.sampler(seed)
    flow = LinearFlow(design, dist)
    breaks = [(tb, wb) for tb, wb in dist.breakpoints if design.t0 < tb < horizon]
    n, t0 = design.n, design.t0
    z0 = np.concatenate([design.x0, design.x0 - design.xhat0, dist.w0])
    delta0 = scheme.initial(design.de0)
    eye = np.eye(n)
    track = Track(flow, breaks, t0, z0, eye, delta0, t0)
    loop = _ThresholdLoop(
        design=design,
        flow=flow,
        track=track,
        sensor=scheme.threshold_sensor(),
        decoder=scheme.threshold_decoder(),
        horizon=horizon,
        max_transmissions=max_transmissions,
        event_rtol=event_rtol,
        point=flow.point(t0, z0, eye, delta0, t0),
    )
    records: list[_Record] = []
    queue: list[_Record] = []
    flying: list[_Record] = []  # at most one

    channel = design.channel

    def send(rec: _Record, t_s: float) -> None:
        """Sent at t_s, it arrives Δ_k later and is taken in at the reception clock's
        reading of that time (the arrival itself without a clock tick): the decoder decodes
        it, the controller applies x̂ and the acknowledgement leaves then."""
        rec.sent = t_s
        rec.r = channel.reading(t_s + draw(rec.k - 1), t0)
        flying.append(rec)

    zoom = loop.sensor.start(t0, z0[n : 2 * n])
    records.append(_threshold_record(loop, 1, loop.point, zoom, (), "zoom"))
    send(records[0], t0)
    stop: Stop | None = None
    try:
        while True:
            t_c = flying[0].r if flying else math.inf
            t_end = min(t_c, horizon, track.next_break)
            found, last, steps = scan_thresholds(
                flow, scheme, loop.sensor.armed(), loop.point, track.delta, track.t_ref, t_end,
                rtol=event_rtol,
            )  # fmt: skip
            loop.steps += steps
            if found is not None:
                p = found.point
                if len(records) >= max_transmissions:
                    raise Stop(
                        "transmission_cap",
                        "the run reaches its horizon",
                        f"the run stopped at simulation.max_transmissions = "
                        f"{max_transmissions} transmissions, at t = {p.t:.9g} before the "
                        f"horizon {horizon}; raise it to run on",
                        p.t,
                        (p.z, p.Phi),
                    )
                pkt = loop.sensor.crossed(found.index, p.t, p.z[n : 2 * n])
                rec = _threshold_record(loop, len(records) + 1, p, pkt, (found.index,), "")
                records.append(rec)
                if flying:
                    queue.append(rec)
                else:
                    send(rec, p.t)
                loop.point = p
                continue
            loop.point = last
            if flying and t_end == t_c:
                rec = flying.pop()
                _threshold_receive(loop, rec)
                if queue:
                    send(queue.pop(0), t_c)
                continue
            if t_end >= horizon:
                break
            track.reset_disturbance(last.z, last.Phi)
            loop.point = flow.point(track.t, track.z, track.Phi, track.delta, track.t_ref)
    except Stop as exc:
        stop = exc
    for rec in records:
        r = rec.r if math.isfinite(rec.r) and rec.r <= horizon else None
        loop.txs.append(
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
    loop.sent = tuple(rec.sent for rec in records)
    return result_of(loop, stop, dist, bits, grid, seed, throw, title, (threshold_residual,))


def _threshold_record(
    loop: _ThresholdLoop, k: int, p: Point, packet: bytes, alloc: tuple[int, ...], reason: str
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


def _threshold_receive(loop: _ThresholdLoop, rec: _Record) -> None:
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


def threshold_residual(loop: _ThresholdLoop, traj: Trajectory) -> Monitor:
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
