"""What every event loop of the package shares: the piecewise history of the flow, the
stop of a run before its horizon, the event tolerance, the agreement of the two ends, the
dense output, the run-time monitors and the result.

:func:`bitrate_etc.loop.next_event` is the one event loop; a loop's state extends
:class:`LoopState`, whose abstract methods are what the loop asks of its ends:
:class:`bitrate_etc.loop.Loop` (the paper's triggers) and
:class:`bitrate_etc.threshold_loop.ThresholdLoop` (schemes with their own thresholds over a
channel of unknown delay). :mod:`bitrate_etc.network.runtime` drives the paper's loop over
processes.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ._linalg import FloatArray, inf_norm, quadratic_form_rounding, row_max, row_sums
from .bounds import NU_TERM_MAX
from .checks import t_m_cap_lift
from .design import Design
from .disturbance import CallableDisturbance, Disturbance
from .errors import GuaranteeViolated, InfeasibleDesign, InvalidExperiment
from .events import RTOL, Flow, Found, ThresholdFound
from .flow import LinearFlow, Point
from .policies import policy_name
from .result import Jump, Monitor, SimulationResult, Status, Summary, Trajectory, Transmission

__all__ = [
    "DOCUMENTED_STOPS",
    "MONITORS",
    "RANGE_RULE",
    "TOL_CONTROLLER",
    "TOL_SYNC",
    "TOL_V",
    "TOL_XE",
    "VD_MIN",
    "CoderState",
    "LoopState",
    "Segment",
    "Stop",
    "Track",
    "Worst",
    "bound_range_end",
    "check_T_M_resolution",
    "checked_event_rtol",
    "dense",
    "disagreement",
    "firing_sample",
    "post_point",
    "result_of",
    "sample_time",
    "summary",
    "underflow_message",
    "underflow_time",
    "with_w",
]


def sample_time(base: float, j: int, h: float) -> float:
    """t_j = base + j h: a sampled sensor's grid restarts at every reception r_k (base),
    the same expression at both ends, so a decoder's t_k is the encoder's, bit for bit."""
    return base + j * h


def firing_sample(
    base: float,
    t_event: float,
    h: float,
    lookahead: float,
    *,
    j_min: int = 0,
    since: float | None = None,
) -> int:
    """The sample a sampled sensor fires at: the least j ≥ j_min whose sample is at or
    after ``since`` (default ``base``) and from which the trigger cannot be certified
    negative until the next sample plus ``lookahead``, i.e. with
    t_j + h + lookahead ≥ t_event (t_event: the certified crossing). Decided on the
    doubles t_j = :func:`sample_time` themselves, not on the ceil's rounding."""
    since = base if since is None else since
    j_first = max(j_min, math.ceil((since - base) / h))
    while j_first > j_min and sample_time(base, j_first - 1, h) >= since:
        j_first -= 1
    while sample_time(base, j_first, h) < since:
        j_first += 1
    j = max(j_first, math.ceil((t_event - h - lookahead - base) / h))
    while sample_time(base, j, h) + h + lookahead < t_event:
        j += 1
    while j > j_first and sample_time(base, j - 1, h) + h + lookahead >= t_event:
        j -= 1
    return j


def check_T_M_resolution(design: Design, horizon: float, rtol: float) -> None:
    """The delayed trigger's T_M > 0 must exceed the run's time resolution,
    ``rtol`` max(1, |t|) at the horizon: a smaller T_M (Section VI's rule gives 1e-15 s
    where T* is that small) cannot be told from a reception at the transmission itself.

    Raises
    ------
    InfeasibleDesign
        0 < T_M ≤ rtol max(1, |t0|, |horizon|), naming ``channel.T_M``.
    """
    if design.trigger != "delayed" or not design.T_M > 0:
        return
    res = rtol * max(1.0, abs(design.t0), abs(horizon))
    if res >= design.T_M:
        raise InfeasibleDesign(
            f"`channel.T_M` = {design.T_M:.6g} s ({design.T_M_rule}) is below the run's time "
            f"resolution event_rtol max(1, |t|) = {res:.3g} s at t = {horizon:.6g}: a "
            "reception T_M after its transmission cannot be told from it; give `channel.T_M` "
            f"above {res:.3g} s if the cap min{{Gamma1(1,1), T, T*}} allows, or "
            + t_m_cap_lift(design.gamma1, design.T, design.T_star),
            parameter="channel.T_M",
            rule="Assumption (A)",
        )


def checked_event_rtol(value: float | None) -> float:
    """The event detector's time tolerance relative to max(1, |t|), checked.

    Parameters
    ----------
    value : float or None
        The requested tolerance; ``None`` for :data:`bitrate_etc.events.RTOL` (1e-12).

    Returns
    -------
    float
        ``value`` as a float: every event is then placed before its crossing t*, within
        ``value`` max(1, |t*|) of it plus the certificate's resolution
        (:mod:`bitrate_etc.events`).

    Raises
    ------
    InvalidExperiment
        ``value`` is not a finite number in (0, 1e-10].
    """
    if value is None:
        return RTOL
    if not (isinstance(value, int | float) and math.isfinite(value) and 0 < value <= 1e-10):
        raise InvalidExperiment(
            f"`event_rtol` = {value!r} must lie in (0, 1e-10]: events are placed within "
            "1e-10 relative of their crossings (and never after them)",
            parameter="event_rtol",
        )
    return float(value)


class CoderState(Protocol):
    """What an encoder or a decoder carries from one transmission to the next
    (Algorithms 1 and 2): x̂(r_k), the box's state δ_k and its reference time t_ref."""

    @property
    def xhat_r(self) -> FloatArray: ...

    @property
    def delta(self) -> Any: ...

    @property
    def t_ref(self) -> float: ...


def disagreement(enc: CoderState, dec: CoderState) -> float:
    """How far the encoder's and the decoder's states are apart, relative: the measure
    of the ``encoder_decoder_sync`` monitor (Lemma V.1: both ends hold the same x̂(r_k),
    δ_k and t_ref after every reception).

    Parameters
    ----------
    enc, dec : CoderState
        The encoder's and the decoder's state after the same transmission.

    Returns
    -------
    float
        The largest of ‖x̂_enc − x̂_dec‖∞ / max(1, ‖x̂_dec‖∞), ‖δ_enc − δ_dec‖∞ / ‖δ_enc‖∞
        and |t_ref,enc − t_ref,dec| / max(1, |t_ref,enc|); 0 when the two agree bit for bit
        (δ_enc = 0 included: a difference from a zero δ_enc is +inf).
    """
    xhat_dec = dec.xhat_r
    err = inf_norm(enc.xhat_r - xhat_dec) / max(1.0, inf_norm(xhat_dec))
    if isinstance(enc.delta, float) and isinstance(dec.delta, float):  # the hypercube's d_e
        d_diff, d_scale = abs(enc.delta - dec.delta), abs(enc.delta)
    else:
        d_enc = np.atleast_1d(np.asarray(enc.delta, dtype=float))
        d_dec = np.atleast_1d(np.asarray(dec.delta, dtype=float))
        d_diff, d_scale = inf_norm(d_enc - d_dec), inf_norm(d_enc)
    return max(
        err,
        (d_diff / d_scale if d_scale > 0.0 else math.inf) if d_diff else 0.0,
        abs(enc.t_ref - dec.t_ref) / max(1.0, abs(enc.t_ref)),
    )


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
class Segment:
    t0: float  # start (a reception r_k, t0, or a disturbance breakpoint)
    t1: float  # end
    z: FloatArray
    Phi: FloatArray
    delta: float
    t_ref: float


class Track:
    """The piecewise-linear history: segments cut at receptions and disturbance resets."""

    def __init__(
        self,
        flow: Flow,
        breaks: list[tuple[float, FloatArray]],
        t: float,
        z: FloatArray,
        Phi: FloatArray,
        delta: Any,
        t_ref: float,
    ) -> None:
        self.flow, self.breaks, self.bi = flow, breaks, 0
        self.segments: list[Segment] = []
        self.t, self.z, self.Phi, self.delta, self.t_ref = t, z, Phi, delta, t_ref

    @property
    def next_break(self) -> float:
        return self.breaks[self.bi][0] if self.bi < len(self.breaks) else math.inf

    def _close(self, t_end: float) -> None:
        self.segments.append(Segment(self.t, t_end, self.z, self.Phi, self.delta, self.t_ref))

    def restart(self, t: float, z: FloatArray, Phi: FloatArray, delta: Any, t_ref: float) -> None:
        """Close the running segment at t and start a new one from (z, Phi)."""
        self._close(t)
        self.t, self.z, self.Phi, self.delta, self.t_ref = t, z, Phi, delta, t_ref

    def reset_disturbance(self, z: FloatArray, Phi: FloatArray) -> None:
        """At the next breakpoint (where the loop is (z, Phi)), w jumps."""
        tb, wb = self.breaks[self.bi]
        self.bi += 1
        self.restart(tb, with_w(z, wb, self.flow.n), Phi, self.delta, self.t_ref)

    def across(
        self, t_from: float, z: FloatArray, Phi: FloatArray, t_to: float, *, record: bool
    ) -> tuple[FloatArray, FloatArray]:
        """Propagate (z, Φ) from t_from to t_to without triggering, across the disturbance
        resets in between; with ``record`` the resets cut segments (the loop's own path),
        without it nothing is recorded (a second quantity carried over the same interval)."""
        bi = self.bi
        while bi < len(self.breaks) and self.breaks[bi][0] <= t_to:
            tb, wb = self.breaks[bi]
            z, Phi = self.flow.propagate(t_from, z, Phi, tb - t_from)
            if record:
                self.reset_disturbance(z, Phi)
                z, Phi = self.z, self.Phi
                bi = self.bi
            else:
                z = with_w(z, wb, self.flow.n)
                bi += 1
            t_from = tb
        return self.flow.propagate(t_from, z, Phi, t_to - t_from)

    def finish(self, horizon: float) -> list[Segment]:
        self._close(horizon)
        return self.segments


def post_point(
    flow: Flow, ev: Point, r: float, z: FloatArray, Phi: FloatArray, delta: Any, t_ref: float
) -> Point:
    """The loop's point just after x̂ jumps at r, from the event point ``ev``: where the
    plant's x has not moved (r = t_k), V and its rounding bound are the event point's own.
    x̂ jumps, x does not; a second evaluation of xᵀPx sums in another order (the detector's
    batches and its single points do), and on a state where xᵀPx cancels that rounding is
    as large as the certificate's margin: the event, certified below V_d by that margin,
    could then never be left (the finite trigger fired at one instant for ever)."""
    p = flow.point(r, z, Phi, delta, t_ref)
    n = flow.n
    if r == ev.t and z[:n].tolist() == ev.z[:n].tolist():
        p.V, p.Vr = ev.V, ev.Vr
    return p


def with_w(z: FloatArray, w: FloatArray, n: int) -> FloatArray:
    """z with its exosystem state replaced by w (a disturbance breakpoint)."""
    z = z.copy()
    z[2 * n :] = w
    return z


class Stop(Exception):
    """The run ends before its horizon: the monitor's name, its rule, the message, the
    time and the certified (z, Φ) there."""

    def __init__(
        self, name: str, rule: str, message: str, t: float, last: tuple[FloatArray, FloatArray]
    ) -> None:
        super().__init__(message)
        self.name, self.rule, self.message, self.t, self.last = name, rule, message, t, last


@dataclass
class Worst:
    """The largest value of a consistency measure so far, and where; with a ``limit``,
    also where it first exceeded it (a monitor's ``first``)."""

    value: float = 0.0
    where: float | None = None
    limit: float = math.inf
    first: float | None = None

    def see(self, value: float, where: float) -> None:
        if value > self.value:
            self.value, self.where = value, where
        if self.first is None and value > self.limit:
            self.first = where


@dataclass(kw_only=True)
class LoopState(ABC):
    """What every event loop carries from one event to the next, and what
    :func:`result_of` and the monitors read of it. A loop's own state extends it
    (:class:`bitrate_etc.loop.Loop`, the threshold loop's).

    Attributes
    ----------
    design : Design
        The loop's design.
    flow : Flow
        The flow of z = (x, x_e, w) between receptions.
    track : Track
        The piecewise history, cut at the receptions and the disturbance resets.
    horizon : float
        The end of the run.
    max_transmissions : int
        The transmission cap; the run stops (``transmission_cap``) at an event beyond it.
    event_rtol : float
        The event detector's time tolerance (:func:`checked_event_rtol`).
    point : Point
        Where the loop is: the last event, reception or disturbance reset.
    txs : list of Transmission
        The transmissions so far.
    jumps : list of Jump
        The jumps of x̂ at the receptions so far (the ``pre``/``post`` rows).
    steps : int
        The event detector's steps so far.
    sync : Worst
        The largest disagreement of the encoder's and the decoder's states at a reception
        (the ``encoder_decoder_sync`` monitor, Lemma V.1).
    plant_gaps : list of (float, float, float)
        At each reception: its time, ‖x − x_e − x̂‖∞ of the plant's x − x_e against the
        decoder's x̂, and max(1, ‖x‖∞, ‖x_e‖∞) there (:meth:`see_plant_gap`; the
        ``controller_state`` monitor).
    sent : tuple of float
        The send time of every transmission, for loops whose packets can wait for the
        channel (the threshold loop: a packet formed while another is in flight is sent at
        that one's reception); empty: every packet is sent at its t_k.
    seed : int or None
        The seed of the run's random draws (the disturbance's, the channel's delays),
        recorded in the result.

    Notes
    -----
    The abstract members are what :func:`bitrate_etc.loop.next_event`, the one event loop,
    asks of a scheme's ends: whether the trigger is watched (:attr:`listening`), when the
    next packet in flight arrives (:attr:`arrival`), the certified detector to a time
    (:meth:`scan`), the sensor at an event (:meth:`transmit`) and the controller at a
    reception (:meth:`receive`).
    """

    design: Design
    flow: Flow
    track: Track
    horizon: float
    max_transmissions: int
    event_rtol: float
    point: Point
    txs: list[Transmission] = field(default_factory=list)
    jumps: list[Jump] = field(default_factory=list)
    steps: int = 0
    sync: Worst = field(default_factory=lambda: Worst(limit=TOL_SYNC))
    plant_gaps: list[tuple[float, float, float]] = field(default_factory=list)
    sent: tuple[float, ...] = ()
    seed: int | None = None

    def see_plant_gap(self, x: FloatArray, xe: FloatArray, xhat: FloatArray, t: float) -> None:
        """At a reception t: the plant's controller state x − x_e against the decoder's x̂,
        two roundings of one quantity along two paths (the augmented flow, the decoder's
        e^{Ā τ}), recorded with the state's size there (``plant_gaps``)."""
        scale = max(1.0, inf_norm(x), inf_norm(xe))
        self.plant_gaps.append((t, inf_norm(x - xe - xhat), scale))

    @property
    def plant_gap(self) -> Worst:
        """The gaps relative to the largest state at the receptions so far (what the loop
        knows before its dense output; the monitor's scale, :func:`_controller_state`, also
        counts the trajectory between the receptions)."""
        return _gap_worst(self.plant_gaps, [s for _, _, s in self.plant_gaps])

    @property
    @abstractmethod
    def out_of_box(self) -> list[tuple[int, float]]:
        """The transmissions k whose error fell outside the quantization box, with how far
        (never, by design: the ``encoding_error`` monitor, (12))."""

    @property
    @abstractmethod
    def received(self) -> tuple[bytes, ...]:
        """The packets the decoder received, in order."""

    @property
    def sensor_period(self) -> float | None:
        """The sampled sensor's period h (``None``: the sensor sees x continuously)."""
        return None

    @property
    def run_to(self) -> float:
        """The end of the detection: the horizon, or earlier where V_d of (7) leaves
        binary64's range (:func:`underflow_time`)."""
        return min(self.horizon, underflow_time(self.design))

    # the ends' side of the one event loop (bitrate_etc.loop.next_event) -----------------
    @property
    @abstractmethod
    def listening(self) -> bool:
        """The trigger is watched now (Theorem V.4's is not while its packet flies)."""

    @property
    @abstractmethod
    def arrival(self) -> float:
        """The reception time of the next packet in flight (``inf``: none)."""

    @abstractmethod
    def scan(self, t_end: float) -> tuple[Found | ThresholdFound | None, Point, int]:
        """The certified detector from :attr:`point` to ``t_end``: (the first event or
        ``None``, the last certified point, the steps taken)."""

    def fire(self, found: Found | ThresholdFound) -> Found | ThresholdFound:
        """The event the sensor acts on, given the detector's (the same one, unless the
        sensor sees x at samples only)."""
        return found

    @abstractmethod
    def transmit(self, found: Found | ThresholdFound) -> None:
        """The sensor at the event: its packet, sent or queued; the loop moves to it."""

    @abstractmethod
    def receive(self) -> None:
        """The packet in flight reaches the controller at :attr:`arrival` (bytes only):
        x̂ jumps, the sensor learns of it, the loop moves to the jump."""

    @property
    def count(self) -> int:
        """The transmissions so far (the transmission cap counts them)."""
        return len(self.txs)

    def close(self) -> tuple[Callable[[Any, Trajectory], Monitor | None], ...]:
        """At the end of the run: complete :attr:`txs` and :attr:`sent`; the loop's own
        monitors, judged after :data:`MONITORS`."""
        return ()


def result_of(
    loop: LoopState,
    stop: Stop | None,
    dist: Disturbance | CallableDisturbance,
    bits: Any,
    grid: int,
    seed: int | None,
    throw: bool,
    title: str,
    monitors: tuple[Callable[[Any, Trajectory], Monitor | None], ...] = (),
) -> SimulationResult:
    """The record up to the horizon (or the stop), judged by the monitors: :data:`MONITORS`
    and a loop's own ``monitors`` after them."""
    design, horizon = loop.design, loop.horizon
    # a run that stops early is judged up to its stop, where its record ends
    end = horizon if stop is None else stop.t
    segments = loop.track.finish(end)
    traj = dense(
        design, loop.flow, segments, loop.jumps, end, grid, None if stop is None else stop.last
    )
    checks = (*MONITORS, *monitors)
    verdicts = [m for m in (check(loop, traj) for check in checks) if m is not None]
    if stop is not None:
        where = traj.t[-1] if traj.t.size else None
        verdicts.append(
            Monitor(
                stop.name, stop.rule, False, math.nan, math.nan, 0.0, where, stop.message, where
            )
        )
    bad = [m for m in verdicts if not m.ok]
    held = ", ".join(m.name for m in verdicts if m.ok)
    status = Status.VIOLATION if bad else Status.SUCCESS
    if bad and all(m.name in DOCUMENTED_STOPS for m in bad):
        status = Status.STOPPED
        message = (
            f"STOPPED at t = {end:.9g}: {bad[0].message}; until then every guarantee held: {held}"
        )
    elif bad:
        message = "GUARANTEE VIOLATED: " + "; ".join(m.message for m in bad)
    else:
        message = "all guarantees held: " + held
    result = SimulationResult(
        design=design,
        transmissions=tuple(loop.txs),
        trajectory=traj,
        monitors=tuple(verdicts),
        summary=summary(design, loop.txs, traj, end, status, loop.steps),
        status=status,
        message=message,
        horizon=horizon,
        seed=seed,
        disturbance=dist.describe(),
        flow="exact" if loop.flow.exact else "numerical",
        policy=policy_name(bits or "minimum"),
        title=title,
        received_packets=loop.received,
        event_rtol=loop.event_rtol,
        sensor_period=loop.sensor_period,
        sent=loop.sent,
    )
    if bad and throw:
        raise GuaranteeViolated(message)
    return result


#: stops with a documented reason (status "stopped"): a limit of this tool, not of a theorem
DOCUMENTED_STOPS = ("transmission_cap", "wire_format", "binary64_range", "sensor_period")
RANGE_RULE = "the loop's quantities stay within binary64's range"
#: The least V_d the run follows: below 2^-900 the state (√V ~ 2^-450) and its box approach
#: the subnormals, where doubles lose relative precision.
VD_MIN = 2.0**-900


def underflow_time(design: Design) -> float:
    """When V_d of (7) falls to VD_MIN (``inf``: never, V0 >= VD_MIN)."""
    if design.V0 >= VD_MIN or design.Vd0 <= VD_MIN:
        return math.inf if design.V0 >= VD_MIN else design.t0
    return design.t0 + math.log((design.Vd0 - design.V0) / (VD_MIN - design.V0)) / design.beta


def underflow_message(design: Design, t: float) -> str:
    return (
        f"V_d(t) of (7) falls to 2^-900 at t = {t:.9g} (beta = {design.beta:.6g}, V0 = "
        f"{design.V0:.3g}): below it the state and its quantization box approach binary64's "
        "subnormals and lose their precision; the run stops here (a shorter horizon, a "
        "smaller beta or V0 > 0 keeps it in range)"
    )


def bound_range_end(design: Design, t_ref: float) -> tuple[float, str]:
    """Where the common bound of the transmission at ``t_ref`` (or t0) leaves the range a
    run follows (its ν-term reaches :data:`~bitrate_etc.bounds.NU_TERM_MAX`), and the
    message of the ``binary64_range`` stop there (``inf``: never)."""
    tau, what = design.coding.range_end()
    t = t_ref + tau
    if not math.isfinite(t):
        return math.inf, ""
    # p_k of (20) at least: 2^p >= eps = d_e / (c sqrt(V_d)), d_e at least the nu-term
    bits = math.log2(NU_TERM_MAX) - math.log2(design.c) - 0.5 * math.log2(design.Vd(t))
    return t, (
        f"{what} reaches 2^500 at t = {t:.9g}, {tau:.6g} s after the last transmission "
        f"or t0 (t = {t_ref:.9g}), and the trigger has not fired: past 2^500 the bound "
        "times sqrt(V_d) in the trigger, and its square in the modal ||d||_2, can leave "
        f"binary64's range, and a packet would need about {bits:.0f} bits per coordinate "
        "(eps = d_e / (c sqrt(V_d))); the run stops here (a smaller `disturbance.nu`, "
        '`simulation.trigger = "bounded"`, whose channel condition fires on that bound, '
        "or a shorter horizon keeps it in range)"
    )


_PHASE_ORDER = {"pre": 0, "post": 1, "flow": 2}
_PHASE_NAMES = np.array(["pre", "post", "flow"], dtype=object)


def dense(
    design: Design,
    flow: Flow,
    segments: list[Segment],
    jumps: list[Jump],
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
    hg = (horizon - t0) / grid
    spans: list[tuple[Segment, int, int]] = []
    # a segment's rows are the grid's in [t0, t1), the last segment's in [t0, t1]
    los = np.searchsorted(ts, [seg.t0 for seg in segments], side="left").tolist()
    his = np.searchsorted(ts, [seg.t1 for seg in segments], side="left").tolist()
    if segments:
        his[-1] = int(np.searchsorted(ts, segments[-1].t1, side="right"))
    for seg, lo, hi in zip(segments, los, his, strict=True):
        if hi > lo:
            spans.append((seg, lo, hi))
    T_parts: list[FloatArray] = [ts[lo:hi] for _, lo, hi in spans]
    counts = [hi - lo for _, lo, hi in spans]
    if isinstance(flow, LinearFlow):  # the exact flow's batched output grid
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
    # the scheme's ε-numerator N(t) on every row, and its bound on ‖x_e‖∞ (the d_e column)
    coding = design.coding
    deltas = [seg.delta for seg, _, _ in spans]
    N_flow, E_flow = coding.rows_columns(Phf, deltas, counts, tau)
    D_parts = [N_flow]
    E_parts = [E_flow]
    nflow = sum(len(p) for p in T_parts)
    rank = np.full(nflow + 2 * len(jumps), _PHASE_ORDER["flow"])
    if jumps:
        T_parts.append(np.array([j.r for j in jumps for _ in (0, 1)]))
        Z_parts.append(np.array([z for j in jumps for z in (j.z_pre, j.z_post)]))
        N_jumps = np.array([d for j in jumps for d in (j.de_pre, j.de_post)])
        D_parts.append(N_jumps)
        E_parts.append(coding.inf_bound_rows(N_jumps, *_jump_boxes(design, flow, segments, jumps)))
        rank[nflow::2] = _PHASE_ORDER["pre"]
        rank[nflow + 1 :: 2] = _PHASE_ORDER["post"]
    t_all = np.concatenate(T_parts)
    order = np.lexsort((rank, t_all))  # by time, then pre < post < flow
    t_arr = t_all[order]
    Z = np.take(np.concatenate(Z_parts), order, axis=0)  # rows: take, not advanced indexing
    x = Z[:, :n]
    xe = Z[:, n : 2 * n]
    xhat = x - xe
    V = row_sums((x @ design.P) * x)
    Vd = (design.Vd0 - design.V0) * np.exp(-design.beta * (t_arr - t0)) + design.V0
    N = np.concatenate(D_parts)[order]
    de = np.concatenate(E_parts)[order]
    for arr in (t_arr, xe, x, xhat, V, Vd, de, N):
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
        N=N,
        xe=xe,
    )


def _jump_boxes(
    design: Design, flow: Flow, segments: list[Segment], jumps: list[Jump]
) -> tuple[FloatArray, list[Any], list[int], FloatArray]:
    """The boxes just before and just after every reception r (the ``pre`` and ``post``
    rows), for :meth:`~bitrate_etc.coding.base.CodingScheme.inf_bound_rows`: δ and
    τ = r − t_ref of the segment that ends at r and of the one in force from r on, and
    their Φ when the scheme declares ``inf_needs_boxes`` (else zeros)."""
    m = 2 * len(jumps)
    n = design.n
    boxes = design.coding.inf_needs_boxes
    starts = [s.t0 for s in segments]
    Phis, deltas, taus = [], [], []
    for j in jumps:
        before = segments[max(bisect.bisect_left(starts, j.r) - 1, 0)]
        after = segments[max(bisect.bisect_right(starts, j.r) - 1, 0)]
        for seg in (before, after):
            if boxes:
                Phis.append(flow.eA(j.r - seg.t0) @ seg.Phi if j.r > seg.t0 else seg.Phi)
            deltas.append(seg.delta)
            taus.append(j.r - seg.t_ref)
    Phi_rows = np.array(Phis) if boxes else np.zeros((m, n, n))
    return Phi_rows, deltas, [1] * m, np.array(taus)


def _first_time(t: FloatArray, over: np.ndarray, *others: float) -> float | None:
    """The earliest of the first row time where ``over`` holds and the times ``others``."""
    rows = np.flatnonzero(over)
    times = [*others, *([float(t[rows[0]])] if rows.size else [])]
    return min(times) if times else None


def _performance(loop: LoopState, traj: Trajectory) -> Monitor:
    i = int(np.argmax(traj.b))
    worst_rows = float(traj.b[i])
    ev_b = max((tx.b for tx in loop.txs), default=0.0)
    worst = max(worst_rows, ev_b)
    # a row's V = row_sums((x P) * x) is within its rounding bound (2n roundings per
    # term) of the exact x'Px: the detector keeps that exact value below V_d
    P = loop.design.P
    Vr = quadratic_form_rounding(traj.x, np.abs(P), 2 * P.shape[0])
    over = traj.b > 1.0 + TOL_V + Vr / traj.Vd
    ok = not bool(over.any()) and ev_b <= 1.0
    first = None
    if not ok:
        events = [tx.t for tx in loop.txs if tx.b > 1.0]
        first = _first_time(traj.t, over, *events)
    return Monitor(
        "performance",
        "V(x(t)) <= V_d(t) (Theorems IV.3, IV.7, V.4)",
        ok,
        worst,
        1.0,
        TOL_V,
        float(traj.t[i]),
        f"V/V_d reached {worst:.17g} at t = {float(traj.t[i]):.9g} "
        f"(limit 1, tolerance {TOL_V:g} plus the rounding bound of x'Px on grid rows, "
        "0 at events)",
        first,
    )


def _encoding_error(loop: LoopState, traj: Trajectory) -> Monitor:
    measured, bound = traj.xe_inf, traj.de
    how = loop.design.coding.inf_bound_text
    claim = "||x_e||_inf / d_e" + (f" (d_e = {how})" if how else "")
    ratio = np.where(bound > 0, measured / np.where(bound > 0, bound, 1.0), 0.0)
    j = int(np.argmax(ratio))
    out = loop.out_of_box
    msg = f"{claim} reached {float(ratio[j]):.17g} at t = {float(traj.t[j]):.9g}" + (
        f"; x outside the quantization box at transmissions {out}" if out else ""
    )
    ok = float(ratio[j]) <= 1.0 + TOL_XE and not out
    at = {tx.k: tx.t for tx in loop.txs}  # out: (k, excess) of the transmissions out of the box
    first = (
        None
        if ok
        else _first_time(traj.t, ratio > 1.0 + TOL_XE, *(at[k] for k, _ in out if k in at))
    )
    return Monitor(
        "encoding_error",
        "||x_e(t)||_inf <= d_e(t) ((12), Lemma V.1)",
        ok,
        float(ratio[j]),
        1.0,
        TOL_XE,
        float(traj.t[j]),
        msg,
        first,
    )


def _bits(loop: LoopState, traj: Trajectory) -> Monitor | None:
    d = loop.design
    if d.trigger not in ("bounded", "delayed"):
        return None
    worst = max((tx.bits for tx in loop.txs), default=0)
    limit = d.n * d.pbar
    return Monitor(
        "bits",
        "n p_k <= n pbar (Theorems IV.7, V.4)",
        worst <= limit,
        float(worst),
        float(limit),
        0.0,
        next((tx.t for tx in loop.txs if tx.bits == worst), None),
        f"a transmission carried {worst} bits; the channel allows {limit}",
        next((tx.t for tx in loop.txs if tx.bits > limit), None),
    )


def _sync(loop: LoopState, traj: Trajectory) -> Monitor:
    s = loop.sync
    return Monitor(
        "encoder_decoder_sync",
        "Lemma V.1 (Algorithms 1 and 2 agree)",
        s.value <= TOL_SYNC,
        s.value,
        0.0,
        TOL_SYNC,
        s.where,
        f"encoder and decoder states differ by {s.value:.3g} (relative)",
        s.first,
    )


def _gap_worst(gaps: list[tuple[float, float, float]], scales: list[float]) -> Worst:
    """The controller-state gaps, each relative to the largest of ``scales`` up to it."""
    worst, top = Worst(limit=TOL_CONTROLLER), 1.0
    for (t, gap, _), scale in zip(gaps, scales, strict=True):
        top = max(top, scale)
        worst.see(gap / top, t)
    return worst


def _controller_state(loop: LoopState, traj: Trajectory) -> Monitor:
    # an error made when the state was large decays with the modes of Ā, not with the
    # state: after a transient (a non-normal Ā took ‖x‖∞ from 2.6 to 2.7e3 and back to 1.4;
    # an unstable A took it to 1438 between two receptions 12.8 s apart, 3.6 at both) the
    # state at the reception is no scale for it, the largest the trajectory carried is
    xe = traj.x - traj.xhat if traj.xe is None else traj.xe
    carried = np.maximum.accumulate(np.maximum(row_max(np.abs(traj.x)), row_max(np.abs(xe))))
    rows = np.searchsorted(traj.t, [t for t, _, _ in loop.plant_gaps], side="right") - 1
    scales = [
        max(s, float(carried[min(max(int(i), 0), carried.size - 1)])) if carried.size else s
        for (_, _, s), i in zip(loop.plant_gaps, rows, strict=True)
    ]
    g = _gap_worst(loop.plant_gaps, scales)
    return Monitor(
        "controller_state",
        "u = K xhat with the decoder's xhat (Section II)",
        g.value <= TOL_CONTROLLER,
        g.value,
        0.0,
        TOL_CONTROLLER,
        g.where,
        f"the plant's xhat = x - x_e and the decoder's xhat differ by {g.value:.3g} "
        "(relative to max(1, the largest |x|, |x_e| of the trajectory up to then))",
        g.first,
    )


def _inter_transmission(loop: LoopState, traj: Trajectory) -> Monitor:
    txs = loop.txs
    gaps = np.diff([tx.t for tx in txs]) if len(txs) > 1 else np.array([math.inf])
    g = float(np.min(gaps))
    return Monitor(
        "inter_transmission",
        "uniform positive lower bound (Theorems)",
        g > 0,
        g,
        0.0,
        0.0,
        None,
        f"minimum inter-transmission time {g:.6g} s",
    )


#: The run-time monitors, in the order results list them; each returns its verdict (or
#: ``None`` where it does not apply).
MONITORS: tuple[Callable[[LoopState, Trajectory], Monitor | None], ...] = (
    _performance,
    _encoding_error,
    _bits,
    _sync,
    _controller_state,
    _inter_transmission,
)


def summary(
    design: Design,
    txs: list[Transmission],
    traj: Trajectory,
    horizon: float,
    status: Status,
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
        rate_bps=total / span if span > 0 else math.nan,  # a stop at t0: no rate
        max_performance_ratio=float(
            max(float(np.max(traj.b)), max((tx.b for tx in txs), default=0.0))
        ),
        min_inter_reception=float(rgaps.min()) if rgaps.size else math.nan,
        status=status,
        steps=steps,
    )
