"""The event loop: flow → find the event → encode → channel → decode, with monitors.

The sensor side (trigger and :class:`~bitrate_etc.coding.Encoder`) reads the plant
state; the controller side (:class:`~bitrate_etc.coding.Decoder`) gets the packet
bytes only, and its x̂ is what drives the plant (u = K x̂). Between receptions the loop
is propagated exactly (:mod:`bitrate_etc.flow`) and events are found by the certified
detector of :mod:`bitrate_etc.events`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._linalg import FloatArray, inf_norm, inf_norms, row_max, row_sums, single_threaded_blas
from .coding import Encoder, endpoints
from .coding.quantizer import P_MAX
from .coding.wire import HEADER_BITS
from .design import Design
from .disturbance import CallableDisturbance, Disturbance, ZeroDisturbance, disturbance_from_spec
from .errors import GuaranteeViolated, InvalidExperiment
from .events import RTOL, Flow, scan
from .experiment import Experiment
from .flow import LinearFlow
from .result import Monitor, SimulationResult, Summary, Trajectory, Transmission
from .triggers import (
    BitContext,
    as_policy,
    checked_bits,
    conditions_for,
    p_lower_bound,
    post_condition_of,
)

__all__ = ["simulate"]

#: Monitor tolerances (relative). Events are placed where V < V_d exactly as computed;
#: grid rows are recomputed along another path, so they get a rounding allowance.
TOL_V = 1e-12
TOL_XE = 1e-9
TOL_SYNC = 1e-9
#: The plant's x̂ = x − x_e against the decoder's x̂ (relative to max(1, ‖x‖, ‖x_e‖)): a
#: consistency check of the simulation, not a guarantee of the paper. The two are roundings
#: of one exact quantity, apart by the propagation error of x and x_e (measured up to 2e-8
#: on the random-plant campaign, docs/reliability.md); beyond 1e-6 a run is too
#: ill-conditioned for binary64 and is reported.
TOL_CONTROLLER = 1e-6


@dataclass
class _Segment:
    t0: float  # start (a reception r_k, t0, or a disturbance breakpoint)
    t1: float  # end
    z: FloatArray
    Phi: FloatArray
    delta: float
    t_ref: float


def _policy_name(spec: Any) -> str:
    if isinstance(spec, str):
        return spec
    if isinstance(spec, list | tuple):
        return "schedule " + str(list(spec))
    return getattr(spec, "__name__", type(spec).__name__)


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
) -> SimulationResult:
    """Run the closed loop of the paper, exactly, with real packets.

    Parameters
    ----------
    experiment : an :class:`~bitrate_etc.experiment.Experiment` (its design, disturbance,
        bit policy, horizon and grid are used) or a :class:`~bitrate_etc.design.Design`.
    bits : bit policy: ``"minimum"``, ``"max"``, a list (then minimum), or a callable
        ``f(BitContext) -> int``; overrides the experiment's.
    disturbance : overrides the experiment's (default with a Design: zero).
    horizon, grid : the time horizon (s) and the number of uniform output intervals.
    seed : for random disturbances without their own seed; recorded in the result.
    throw : raise :class:`~bitrate_etc.errors.GuaranteeViolated` if a monitor fires.
    max_transmissions : stop (with a failed ``transmission_cap`` monitor) after this many
        transmissions; default ``simulation.max_transmissions`` (100000).
    event_rtol : the event detector's time tolerance relative to max(1, |t|): every event
        is placed in [t* − event_rtol max(1, |t*|), t*] before its true crossing t*; default
        ``simulation.event_rtol``, else :data:`bitrate_etc.events.RTOL` (1e-12). Recorded in
        the result.
    """
    if isinstance(experiment, Experiment):
        with single_threaded_blas():  # the design's expm calls are tiny too
            design = Design.from_experiment(experiment)
        sim = experiment.simulation
        horizon = sim.horizon if horizon is None else horizon
        grid = sim.grid if grid is None else grid
        seed = sim.seed if seed is None else seed
        if disturbance is None:
            disturbance, seed_used = disturbance_from_spec(
                experiment.disturbance, design.n, float(horizon) - design.t0, design.t0, seed
            )
            seed = seed_used if seed_used is not None else seed
        bits = sim.bits if bits is None else bits
        if max_transmissions is None:
            max_transmissions = sim.max_transmissions
        if event_rtol is None:
            event_rtol = sim.event_rtol
        title = experiment.title
    elif isinstance(experiment, Design):
        design = experiment
        horizon = 40.0 if horizon is None else horizon
        grid = 4000 if grid is None else grid
        title = design.title
        if disturbance is None:
            disturbance = ZeroDisturbance(design.n)
    else:
        raise InvalidExperiment(
            f"simulate() takes an Experiment or a Design; got {type(experiment).__name__}",
            parameter="experiment",
        )
    if not (isinstance(horizon, int | float) and math.isfinite(horizon) and horizon > design.t0):
        raise InvalidExperiment(
            f"`simulation.horizon` = {horizon!r} must be a finite time after t0 = {design.t0}",
            parameter="simulation.horizon",
        )
    with single_threaded_blas():
        return _run(
            design,
            disturbance,
            bits,
            float(horizon),
            int(grid),
            seed,
            throw,
            title,
            100_000 if max_transmissions is None else int(max_transmissions),
            _event_rtol(event_rtol),
        )


def _event_rtol(value: float | None) -> float:
    if value is None:
        return RTOL
    if not (isinstance(value, int | float) and math.isfinite(value) and 0 < value <= 1e-10):
        raise InvalidExperiment(
            f"`event_rtol` = {value!r} must lie in (0, 1e-10]: events are placed within "
            "1e-10 relative of their crossings (and never after them)",
            parameter="event_rtol",
        )
    return float(value)


class _Track:
    """The piecewise-linear history: segments cut at receptions and disturbance resets."""

    def __init__(
        self,
        flow: Flow,
        breaks: list[tuple[float, FloatArray]],
        t: float,
        z: FloatArray,
        Phi: FloatArray,
        delta: float,
        t_ref: float,
    ) -> None:
        self.flow, self.breaks, self.bi = flow, breaks, 0
        self.segments: list[_Segment] = []
        self.t, self.z, self.Phi, self.delta, self.t_ref = t, z, Phi, delta, t_ref

    @property
    def next_break(self) -> float:
        return self.breaks[self.bi][0] if self.bi < len(self.breaks) else math.inf

    def _close(self, t_end: float) -> None:
        self.segments.append(_Segment(self.t, t_end, self.z, self.Phi, self.delta, self.t_ref))

    def restart(self, t: float, z: FloatArray, Phi: FloatArray, delta: float, t_ref: float) -> None:
        """Close the running segment at t and start a new one from (z, Phi)."""
        self._close(t)
        self.t, self.z, self.Phi, self.delta, self.t_ref = t, z, Phi, delta, t_ref

    def reset_disturbance(self, z: FloatArray, Phi: FloatArray) -> None:
        """At the next breakpoint (where the loop is (z, Phi)), w jumps."""
        tb, wb = self.breaks[self.bi]
        self.bi += 1
        n = self.flow.n
        z = z.copy()
        z[2 * n :] = wb
        self.restart(tb, z, Phi, self.delta, self.t_ref)

    def coast(
        self, t_from: float, z: FloatArray, Phi: FloatArray, t_to: float
    ) -> tuple[FloatArray, FloatArray]:
        """Propagate from (t_from, z, Phi) to t_to without triggering, across resets."""
        while self.next_break <= t_to:
            tb = self.next_break
            z, Phi = _flow_between(self.flow, z, Phi, t_from, tb)
            self.reset_disturbance(z, Phi)
            t_from, z, Phi = tb, self.z, self.Phi
        return _flow_between(self.flow, z, Phi, t_from, t_to)

    def flow_only(self, t_from: float, z: FloatArray, t_to: float) -> FloatArray:
        """z propagated from t_from to t_to across the disturbance resets, recording nothing
        (call before :meth:`coast` over the same interval)."""
        n = self.flow.n
        Phi = np.eye(n)
        for tb, wb in self.breaks[self.bi :]:
            if tb > t_to:
                break
            z, Phi = _flow_between(self.flow, z, Phi, t_from, tb)
            z = z.copy()
            z[2 * n :] = wb
            t_from = tb
        return _flow_between(self.flow, z, Phi, t_from, t_to)[0]

    def finish(self, horizon: float) -> list[_Segment]:
        self._close(horizon)
        return self.segments


def _run(
    design: Design,
    dist: Disturbance | CallableDisturbance,
    bits: Any,
    horizon: float,
    grid: int,
    seed: int | None,
    throw: bool,
    title: str,
    max_transmissions: int = 100_000,
    event_rtol: float = RTOL,
) -> SimulationResult:
    n = design.n
    policy = as_policy(bits)
    conds = conditions_for(design)
    flow: Flow
    modal = design.coding is not None
    if modal and isinstance(dist, CallableDisturbance):
        raise InvalidExperiment(
            "the modal quantizer needs an exosystem disturbance (zero, rotating, linear, "
            'random); callable disturbances run with `quantizer.kind = "hypercube"` only',
            parameter="quantizer.kind",
        )
    if modal and bits not in (None, "minimum", "max"):
        raise InvalidExperiment(
            f"the modal quantizer allocates its own bits; `simulation.bits` = {bits!r} is not "
            'supported (use "minimum" or "max")',
            parameter="simulation.bits",
        )
    if isinstance(dist, CallableDisturbance):
        from .numerical import NumericalFlow

        flow = NumericalFlow(design, dist)
        breaks: list[tuple[float, FloatArray]] = []
        w0 = np.zeros(0)
    else:
        flow = LinearFlow(design, dist)
        breaks = [(tb, wb) for tb, wb in dist.breakpoints if design.t0 < tb < horizon]
        w0 = dist.w0
    encoder: Any
    decoder: Any
    encoder, decoder = endpoints(design)
    bounded = design.trigger in ("bounded", "delayed")
    pbar = design.pbar if bounded else None
    track = _Track(
        flow,
        breaks,
        design.t0,
        np.concatenate([design.x0, design.x0 - design.xhat0, w0]),  # (x, x_e, w): flow
        np.eye(n),
        encoder.delta,
        encoder.t_ref,
    )
    txs: list[Transmission] = []
    history: list[int] = []
    sync_err, sync_where = 0.0, None
    plant_gap, plant_gap_at = 0.0, None  # |x̂ of the plant − x̂ of the decoder| at receptions
    jumps: list[tuple[float, FloatArray, FloatArray, float, float]] = []  # r, z-, z+, de-, de+
    steps_total = 0
    run_to = min(horizon, _underflow_time(design))
    # why, when and at which certified (z, Φ) a run stopped before its horizon
    stop: tuple[_Fatal, float, tuple[FloatArray, FloatArray]] | None = None

    point = flow.point(track.t, track.z, track.Phi, track.delta, track.t_ref)
    while True:
        t_end = min(track.next_break, run_to)
        found, last, steps = scan(
            flow, conds, point, track.delta, track.t_ref, t_end, rtol=event_rtol
        )
        steps_total += steps
        if found is None:
            if t_end >= run_to:
                if run_to < horizon:  # V_d would leave binary64's range
                    why = _Fatal("binary64_range", _RANGE_RULE, _underflow_message(design, run_to))
                    stop = (why, run_to, (last.z, last.Phi))
                break
            track.reset_disturbance(last.z, last.Phi)
            point = flow.point(track.t, track.z, track.Phi, track.delta, track.t_ref)
            continue
        if len(txs) >= max_transmissions:
            why = _Fatal(
                "transmission_cap",
                "the run reaches its horizon",
                f"the run stopped at simulation.max_transmissions = {max_transmissions} "
                f"transmissions, at t = {found.point.t:.9g} before the horizon {horizon}; "
                "raise it to run on",
            )
            stop = (why, found.point.t, (found.point.z, found.point.Phi))
            break
        ev = found.point
        t_k, xe_k, Vd_k = ev.t, ev.z[n : 2 * n], ev.Vd  # the flow carries x_e = x − x̂ itself
        de_minus = encoder.de(t_k)
        eps_minus = de_minus / (design.c * math.sqrt(Vd_k))
        if not (math.isfinite(eps_minus) and eps_minus > 0.0):
            why = _Fatal(
                "binary64_range",
                _RANGE_RULE,
                f"transmission {len(txs) + 1} at t = {t_k:.9g}: eps(t_k^-) = d_e / (c sqrt(V_d)) "
                f"= {de_minus!r} / (c sqrt({Vd_k!r})) is outside binary64's range (the bound "
                "(12a) grew unchecked, or V_d underflowed); the run stops here",
            )
            stop = (why, t_k, (ev.z, ev.Phi))
            break
        b_k = ev.V / Vd_k
        k = len(txs) + 1
        tx = (
            _modal_transmission(design, encoder, bits, k, t_k, xe_k, b_k, eps_minus, Vd_k)
            if modal
            else _hypercube_transmission(
                design, encoder, policy, pbar, found, history, k, t_k, xe_k, b_k, eps_minus
            )
        )
        if isinstance(tx, _Fatal):
            stop = (tx, t_k, (ev.z, ev.Phi))
            break
        packet, r_k = tx.packet, tx.r
        history.append(tx.p)
        received = r_k <= horizon
        txs.append(
            Transmission(
                k,
                t_k,
                r_k if received else None,
                tx.p,
                tx.p_lower,
                tx.bits,
                8 * tx.header_bytes,
                found.reason,
                packet[tx.header_bytes :].hex(),
                packet.hex(),
                b_k,
                eps_minus,
                de_minus,
                Vd_k,
            )
        )
        if not received:  # in flight at the horizon
            break
        # x_e just after r_k: the error left at t_k flowed to r_k, x_e(r_k^+) = x_e(r_k^-) −
        # e^{A Δ_k} (z_D,k − z_k) (Algorithms 1, 2), each term to its own precision
        z_res = ev.z.copy()
        z_res[n : 2 * n] = encoder.residual
        xe_post = track.flow_only(t_k, z_res, r_k)[n : 2 * n]
        # Theorem V.4 triggers again only from r_k on: coast to r_k
        z_r, _Phi_r = track.coast(t_k, ev.z, ev.Phi, r_k)
        de_pre = encoder.de(r_k)
        xhat_dec = decoder.receive(packet, r_k)  # bytes only
        encoder.deliver(r_k)
        err = inf_norm(encoder.xhat_r - xhat_dec) / max(1.0, inf_norm(xhat_dec))
        d_enc = np.atleast_1d(np.asarray(encoder.delta, dtype=float))
        d_dec = np.atleast_1d(np.asarray(decoder.delta, dtype=float))
        err = max(
            err,
            inf_norm(d_enc - d_dec) / inf_norm(d_enc),
            abs(encoder.t_ref - decoder.t_ref) / max(1.0, abs(encoder.t_ref)),
        )
        if err > sync_err:
            sync_err, sync_where = err, r_k
        # the plant's x stays; its controller state x̂ = x − x_e is the decoder's, to rounding
        z_post = z_r.copy()
        z_post[n : 2 * n] = xe_post
        x_r = z_r[:n]
        gap = inf_norm(x_r - xe_post - xhat_dec) / max(1.0, inf_norm(x_r), inf_norm(xe_post))
        if gap > plant_gap:
            plant_gap, plant_gap_at = gap, r_k
        Phi_post = flow.eA(r_k - t_k) if r_k > t_k else np.eye(n)
        track.restart(r_k, z_post, Phi_post, encoder.delta, encoder.t_ref)
        jumps.append((r_k, z_r, z_post, de_pre, encoder.de(r_k)))
        point = flow.point(r_k, z_post, Phi_post, track.delta, track.t_ref)
    # a run that stops early is judged up to its stop, where its record ends
    end = horizon if stop is None else stop[1]
    segments = track.finish(end)
    traj = _dense(design, flow, segments, jumps, end, grid, None if stop is None else stop[2])
    monitors = _monitors(design, traj, txs, sync_err, sync_where, encoder, bounded)
    monitors.insert(
        -1,
        Monitor(
            "controller_state",
            "u = K xhat with the decoder's xhat (Section II)",
            plant_gap <= TOL_CONTROLLER,
            plant_gap,
            0.0,
            TOL_CONTROLLER,
            plant_gap_at,
            f"the plant's xhat = x - x_e and the decoder's xhat differ by {plant_gap:.3g} "
            "(relative to max(1, |x|, |x_e|))",
        ),
    )
    if stop is not None:
        why = stop[0]
        where = traj.t[-1] if traj.t.size else None
        monitors.append(
            Monitor(why.name, why.rule, False, math.nan, math.nan, 0.0, where, why.message)
        )
    bad = [m for m in monitors if not m.ok]
    held = ", ".join(m.name for m in monitors if m.ok)
    status: Any = "violation" if bad else "success"
    if bad and all(m.name in _DOCUMENTED_STOPS for m in bad):
        status = "stopped"
        message = (
            f"STOPPED at t = {end:.9g}: {bad[0].message}; until then every guarantee held: {held}"
        )
    elif bad:
        message = "GUARANTEE VIOLATED: " + "; ".join(m.message for m in bad)
    else:
        message = "all guarantees held: " + held
    summary = _summary(design, txs, traj, end, status, steps_total)
    result = SimulationResult(
        design=design,
        transmissions=tuple(txs),
        trajectory=traj,
        monitors=tuple(monitors),
        summary=summary,
        status=status,
        message=message,
        horizon=horizon,
        seed=seed,
        disturbance=dist.describe(),
        flow="exact" if flow.exact else "numerical",
        policy=_policy_name(bits or "minimum"),
        title=title,
        received_packets=tuple(decoder.received),
        event_rtol=event_rtol,
    )
    if bad and throw:
        raise GuaranteeViolated(message)
    return result


#: stops with a documented reason (status "stopped"): a limit of this tool, not of a theorem
_DOCUMENTED_STOPS = ("transmission_cap", "wire_format", "binary64_range")
_RANGE_RULE = "the loop's quantities stay within binary64's range"
_MODAL_BITS_RULE = "p_k of (24)/(29) exists (Theorems IV.7(i), V.4(i))"
#: The least V_d the run follows: below 2^-900 the state (√V ~ 2^-450) and its box approach
#: the subnormals, where doubles lose relative precision.
VD_MIN = 2.0**-900


def _underflow_time(design: Design) -> float:
    """When V_d of (7) falls to VD_MIN (``inf``: never, V0 >= VD_MIN)."""
    if design.V0 >= VD_MIN or design.Vd0 <= VD_MIN:
        return math.inf if design.V0 >= VD_MIN else design.t0
    return design.t0 + math.log((design.Vd0 - design.V0) / (VD_MIN - design.V0)) / design.beta


def _underflow_message(design: Design, t: float) -> str:
    return (
        f"V_d(t) of (7) falls to 2^-900 at t = {t:.9g} (beta = {design.beta:.6g}, V0 = "
        f"{design.V0:.3g}): below it the state and its quantization box approach binary64's "
        "subnormals and lose their precision; the run stops here (a shorter horizon, a "
        "smaller beta or V0 > 0 keeps it in range)"
    )


@dataclass(frozen=True)
class _Fatal:
    """Why a run stops before its horizon: the monitor's name, its rule, the message."""

    name: str
    rule: str
    message: str


def _no_bits(rule: str, message: str) -> _Fatal:
    """The theorem's p_k does not exist at this transmission (a guarantee already broke)."""
    return _Fatal("bits_exist", rule, message + "; the run stops here")


def _wire_stop(k: int, t_k: float, p: int) -> _Fatal:
    return _Fatal(
        "wire_format",
        f"p_k <= {P_MAX} bits per coordinate (the packet header's byte)",
        f"transmission {k} at t = {t_k:.9g} needs p_k = {p} bits per coordinate, more than "
        f"the {P_MAX} a packet's header carries: d_e(t_k^-) has grown to 2^{p} times "
        "c sqrt(V_d(t_k)) of (20) (with the finite trigger nothing bounds it; the "
        "bounded trigger of Theorem IV.7 keeps p_k <= pbar); the run stops here",
    )


@dataclass
class _Tx:
    """What a transmission sent: the packet (header, then payload) and its bit counts."""

    packet: bytes
    r: float
    p: int  # bits per coordinate (modal: the largest of a block)
    p_lower: int  # the least allowed (modal: the fewest bits meeting the post condition)
    bits: int  # payload bits, n·p (modal: Σ m_g p_g)
    header_bytes: int


def _modal_transmission(
    design: Design,
    encoder: Any,
    bits: Any,
    k: int,
    t_k: float,
    xe_k: FloatArray,
    b_k: float,
    eps_minus: float,
    Vd_k: float,
) -> _Tx | _Fatal:
    """The modal scheme's transmission: the fewest bits (greedy, per block) that meet the
    trigger's post-transmission condition (docs/theory/modal-quantizer.md, §5):

    * finite (20): ε(t_k) ≤ 1;  bounded (24): ε(t_k) ≤ ρ_T(b(t_k));
    * delayed (29): e^{βT_M/2} ε_w(t_k) + α(T_M) ≤ ρ_T(b̃(T_M, b(t_k), ε(t_k^-))), with
      ε_w weighted by e^{μ_g⁺ T_M}.

    ``bits = "max"`` spends the whole n·p̄ budget on the best allocation instead.
    """
    sch = design.coding
    d = encoder.bounds(t_k)
    cond = post_condition_of(design)
    room = cond.room(b_k, eps_minus)
    if not room > 0.0:
        return _no_bits(
            _MODAL_BITS_RULE,
            f"transmission {k} at t = {t_k:.9g}: no allocation meets the post-transmission "
            f"condition of the {design.trigger} trigger (its right side is {room:.6g} <= 0)",
        )
    target = design.c * math.sqrt(Vd_k) * room / cond.weight  # in units of the numerator N
    budget: int | None = None if design.trigger == "finite" else design.n * design.pbar
    weights = sch.delayed_weights(design.T_M) if design.trigger == "delayed" else None
    alloc, _reached = sch.allocate(d, target, budget, weights)
    if alloc is None:
        if budget is None:  # the finite trigger: only the header's P_MAX per block limits
            return _wire_stop(k, t_k, P_MAX + 1)
        return _no_bits(
            _MODAL_BITS_RULE,
            f"transmission {k} at t = {t_k:.9g}: no allocation of n*pbar = {budget} bits meets "
            "the post-transmission condition (the channel trigger should have fired earlier)",
        )
    min_bits = sum(p * m for p, m in zip(alloc, sch.sizes, strict=True))
    if bits == "max" and budget is not None:  # other policies are refused by _run
        alloc, _ = sch.allocate(d, target, budget, weights, fill=True)
    total = sum(p * m for p, m in zip(alloc, sch.sizes, strict=True))
    packet = encoder.encode(xe_k, t_k, alloc)
    r_k = t_k + design.channel.delay(total / design.n)
    return _Tx(packet, r_k, max(alloc), min_bits, total, sch.G)


def _hypercube_transmission(
    design: Design,
    encoder: Encoder,
    policy: Any,
    pbar: int | None,
    found: Any,
    history: list[int],
    k: int,
    t_k: float,
    xe_k: FloatArray,
    b_k: float,
    eps_minus: float,
) -> _Tx | _Fatal:
    """The paper's transmission: p_k from the bit policy within [max(1, p̲_k), p̄]."""
    p_low = p_lower_bound(design, b_k, eps_minus)
    if p_low is None:
        return _no_bits(
            "p_k of (29) exists (Theorem V.4(i))",
            f"transmission {k} at t = {t_k:.9g}: no number of bits satisfies (29) "
            "(rho_T(btilde(T_M, b, eps)) <= alpha(T_M))",
        )
    if p_low > P_MAX:
        return _wire_stop(k, t_k, p_low)
    ctx = BitContext(
        k=k,
        t=t_k,
        reason=found.reason,
        p_lower=p_low,
        pbar=pbar,
        b=b_k,
        eps=eps_minus,
        history=tuple(history),
    )
    p = checked_bits(policy, ctx)
    packet = encoder.encode(xe_k, t_k, p)
    r_k = t_k + design.channel.delay(p)
    return _Tx(packet, r_k, p, p_low, design.n * p, HEADER_BITS // 8)


def _flow_between(
    flow: Flow, z: FloatArray, Phi: FloatArray, t_from: float, t_to: float
) -> tuple[FloatArray, FloatArray]:
    return flow.propagate(t_from, z, Phi, t_to - t_from)


_PHASE_ORDER = {"pre": 0, "post": 1, "flow": 2}
_PHASE_NAMES = np.array(["pre", "post", "flow"], dtype=object)


def _dense(
    design: Design,
    flow: Flow,
    segments: list[_Segment],
    jumps: list[tuple[float, FloatArray, FloatArray, float, float]],
    horizon: float,
    grid: int,
    last: tuple[FloatArray, FloatArray] | None = None,
) -> Trajectory:
    """Rows on the uniform grid (``flow``) plus ``pre``/``post`` rows at every r_k.

    ``last``: (z, Φ) at ``horizon`` as the event detector certified it (a run that stopped
    at an event ends there: its last row is that point, not a recomputation of it).
    """
    n = design.n
    t0 = design.t0
    ts = t0 + (horizon - t0) * (np.arange(grid + 1) / grid)
    ts[-1] = horizon
    nu, normA = design.nu, design.normA
    sch = design.coding
    hg = (horizon - t0) / grid
    spans: list[tuple[_Segment, int, int]] = []
    for si, seg in enumerate(segments):
        lastseg = si == len(segments) - 1
        lo = int(np.searchsorted(ts, seg.t0, side="left"))
        hi = int(np.searchsorted(ts, seg.t1, side="right" if lastseg else "left"))
        if hi > lo:
            spans.append((seg, lo, hi))
    T_parts: list[FloatArray] = [ts[lo:hi] for _, lo, hi in spans]
    counts = [hi - lo for _, lo, hi in spans]
    if isinstance(flow, LinearFlow):
        # from each segment's start to its first grid row: below one grid step
        offsets = [float(ts[lo] - seg.t0) for seg, lo, _ in spans]
        Zf, Phf = flow.rows([(seg.z, seg.Phi) for seg, _, _ in spans], offsets, counts, hg)
    else:
        zs, ps = [], []
        for seg, lo, hi in spans:
            z, Phi = flow.propagate(seg.t0, seg.z, seg.Phi, float(ts[lo] - seg.t0))
            zs.append(z)
            ps.append(Phi)
            for i in range(lo + 1, hi):
                z, Phi = flow.propagate(float(ts[i - 1]), z, Phi, hg)
                zs.append(z)
                ps.append(Phi)
        dim = len(segments[0].z)
        Zf = np.array(zs).reshape(-1, dim)
        Phf = np.array(ps).reshape(-1, n, n)
    if last is not None and spans and Zf.shape[0]:
        Zf = Zf.copy()
        Phf = np.array(Phf)
        Zf[-1], Phf[-1] = last
    Z_parts: list[FloatArray] = [Zf]
    tau = np.concatenate([ts[lo:hi] - seg.t_ref for seg, lo, hi in spans]) if spans else ts[:0]
    if sch is not None:  # the modal numerator N(t) on every row (per-block deltas)
        rows, i = [], 0
        for (seg, _, _), m in zip(spans, counts, strict=True):
            for P, ta in zip(Phf[i : i + m], tau[i : i + m], strict=True):
                rows.append(
                    sch.numerator(sch.bounds(sch.form.block_norms(P), seg.delta, float(ta)))
                )
            i += m
        D_parts = [np.array(rows, dtype=float)]
    else:  # d_e of (26a) on every row
        deltas = np.repeat([float(seg.delta) for seg, _, _ in spans], counts)
        de_rows = inf_norms(Phf) * deltas
        if nu:
            de_rows = de_rows + nu * (np.expm1(normA * tau) / normA)
        D_parts = [de_rows]
    nflow = sum(len(p) for p in T_parts)
    rank = np.full(nflow + 2 * len(jumps), _PHASE_ORDER["flow"])
    if jumps:
        T_parts.append(np.array([r for r, *_ in jumps for _ in (0, 1)]))
        Z_parts.append(np.array([z for _, zm, zp, _, _ in jumps for z in (zm, zp)]))
        D_parts.append(np.array([d for *_, dm, dp in jumps for d in (dm, dp)]))
        rank[nflow::2] = _PHASE_ORDER["pre"]
        rank[nflow + 1 :: 2] = _PHASE_ORDER["post"]
    t_all = np.concatenate(T_parts)
    order = np.lexsort((rank, t_all))  # by time, then pre < post < flow
    t_arr = t_all[order]
    Z = np.concatenate(Z_parts)[order]
    x = Z[:, :n]
    xe = Z[:, n : 2 * n]
    xhat = x - xe
    V = row_sums((x @ design.P) * x)
    Vd = (design.Vd0 - design.V0) * np.exp(-design.beta * (t_arr - t0)) + design.V0
    de = np.concatenate(D_parts)[order]
    for arr in (t_arr, xe, x, xhat, V, Vd, de):
        arr.setflags(write=False)
    b = V / Vd
    xe_inf = row_max(np.abs(xe))
    b.setflags(write=False)
    xe_inf.setflags(write=False)
    return Trajectory(
        t=t_arr,
        phase=tuple(_PHASE_NAMES[rank[order]].tolist()),
        x=x,
        xhat=xhat,
        V=V,
        Vd=Vd,
        b=b,
        de=de,
        xe_inf=xe_inf,
        xe=xe,
    )


def _monitors(
    design: Design,
    traj: Trajectory,
    txs: list[Transmission],
    sync_err: float,
    sync_where: float | None,
    encoder: Encoder,
    bounded: bool,
) -> list[Monitor]:
    out: list[Monitor] = []
    i = int(np.argmax(traj.b))
    worst_rows = float(traj.b[i])
    ev_b = max((tx.b for tx in txs), default=0.0)
    ok = worst_rows <= 1.0 + TOL_V and ev_b <= 1.0
    out.append(
        Monitor(
            "performance",
            "V(x(t)) <= V_d(t) (Theorems IV.3, IV.7, V.4)",
            ok,
            max(worst_rows, ev_b),
            1.0,
            TOL_V,
            float(traj.t[i]),
            f"V/V_d reached {max(worst_rows, ev_b):.17g} at t = {float(traj.t[i]):.9g} "
            f"(limit 1, tolerance {TOL_V:g} on grid rows, 0 at events)",
        )
    )
    if design.coding is None:
        xe, bound, claim = traj.xe_inf, traj.de, "||x_e||_inf / d_e"
    else:  # modal: ||x_e||_2 <= ||T||_2 ||d||_2 = sqrt(n) N(t)
        xe = np.linalg.norm(traj.x - traj.xhat if traj.xe is None else traj.xe, axis=1)
        bound, claim = math.sqrt(design.n) * traj.de, "||x_e||_2 / (||T||_2 ||d||_2)"
    ratio = np.where(bound > 0, xe / np.where(bound > 0, bound, 1.0), 0.0)
    j = int(np.argmax(ratio))
    ok = float(ratio[j]) <= 1.0 + TOL_XE and not encoder.out_of_box
    msg = f"{claim} reached {float(ratio[j]):.17g} at t = {float(traj.t[j]):.9g}" + (
        f"; x outside the quantization box at transmissions {encoder.out_of_box}"
        if encoder.out_of_box
        else ""
    )
    out.append(
        Monitor(
            "encoding_error",
            "||x_e(t)||_inf <= d_e(t) ((12), Lemma V.1)",
            ok,
            float(ratio[j]),
            1.0,
            TOL_XE,
            float(traj.t[j]),
            msg,
        )
    )
    if bounded:
        worst = max((tx.bits for tx in txs), default=0)
        limit = design.n * design.pbar
        out.append(
            Monitor(
                "bits",
                "n p_k <= n pbar (Theorems IV.7, V.4)",
                worst <= limit,
                float(worst),
                float(limit),
                0.0,
                next((tx.t for tx in txs if tx.bits == worst), None),
                f"a transmission carried {worst} bits; the channel allows {limit}",
            )
        )
    out.append(
        Monitor(
            "encoder_decoder_sync",
            "Lemma V.1 (Algorithms 1 and 2 agree)",
            sync_err <= TOL_SYNC,
            sync_err,
            0.0,
            TOL_SYNC,
            sync_where,
            f"encoder and decoder states differ by {sync_err:.3g} (relative)",
        )
    )
    gaps = np.diff([tx.t for tx in txs]) if len(txs) > 1 else np.array([math.inf])
    g = float(np.min(gaps))
    out.append(
        Monitor(
            "inter_transmission",
            "uniform positive lower bound (Theorems)",
            g > 0,
            g,
            0.0,
            0.0,
            None,
            f"minimum inter-transmission time {g:.6g} s",
        )
    )
    return out


def _summary(
    design: Design,
    txs: list[Transmission],
    traj: Trajectory,
    horizon: float,
    status: Any,
    steps: int,
) -> Summary:
    times = np.array([tx.t for tx in txs])
    gaps = np.diff(times) if times.size > 1 else np.array([])
    recs = np.array([tx.r for tx in txs if tx.r is not None])
    rgaps = np.diff(recs) if recs.size > 1 else np.array([])
    total = int(sum(tx.bits for tx in txs))
    span = horizon - design.t0
    return Summary(
        count=len(txs),
        mean_inter_transmission=float(gaps.mean()) if gaps.size else math.nan,
        min_inter_transmission=float(gaps.min()) if gaps.size else math.nan,
        max_inter_transmission=float(gaps.max()) if gaps.size else math.nan,
        horizon_over_count=span / len(txs) if txs else math.inf,
        first_transmission=float(times[0]) if times.size else None,
        total_bits=total,
        header_bits=int(sum(tx.header_bits for tx in txs)),
        max_bits=int(max((tx.bits for tx in txs), default=0)),
        rate_bps=total / span,
        max_performance_ratio=float(
            max(float(np.max(traj.b)), max((tx.b for tx in txs), default=0.0))
        ),
        min_inter_reception=float(rgaps.min()) if rgaps.size else math.nan,
        status=status,
        steps=steps,
    )
