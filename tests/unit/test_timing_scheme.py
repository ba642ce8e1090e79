"""The timing scheme in the loop (issue 14): the channel of unknown delay, the certified
threshold detector, the decoder replay, the queue, and what is refused."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from scipy.optimize import brentq

import bitrate_etc as be
from bitrate_etc.channel import UnknownDelay, clock_reading
from bitrate_etc.coding.timing import TimingScheme, timing_scheme_design
from bitrate_etc.disturbance import ZeroDisturbance
from bitrate_etc.events import scan_thresholds
from bitrate_etc.flow import LinearFlow

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "timing" / "paper-uniform-1ms.toml"
#: the Section VI plant with a small initial uncertainty (timing-scheme.md §11), so that
#: longer delays are admissible and packets queue
SMALL_BOX = {"initial.xhat0": [6.00007, -3.99993], "initial.de0": 1e-4, "initial.de0_factor": None}


def _exp(**upd: object) -> be.Experiment:
    return be.load_experiment(EXAMPLE).with_updates({"simulation.horizon": 40.0, **upd})


def scalar_timing(V0: float | Literal["auto"] = "auto", gamma: float = 1e-3) -> be.Design:
    """ẋ = x + u, K = −2, Q = 1 (θ = 1.8), x̂(t0) = x(t0) + 7e-5, with the timing scheme."""
    d = be.build_design(
        be.Plant(np.array([[1.0]]), np.array([[1.0]])),
        [[-2.0]],
        [[1.0]],
        x0=[1.0],
        beta_fraction=0.8,
        V0=V0,
        Vd0_factor=1.1,
        xhat0=[1.0 + 7e-5],
        de0=1e-4,
        trigger="finite",
    )
    return timing_scheme_design(dataclasses.replace(d, channel=UnknownDelay(gamma)))


# ----------------------------------------------------------------------------- the detector
@pytest.mark.parametrize("V0", ["auto", 0.05])
@pytest.mark.parametrize("r0", [0.9, 0.3, 1e-3, 1e-9])
@pytest.mark.parametrize("t_start", [0.0, 2.0, 37.5])
def test_threshold_detector_is_never_late(
    V0: float | Literal["auto"], r0: float, t_start: float
) -> None:
    """Scalar mode: the error is x_e(t) = x_e(t_a) e^{t − t_a}, the threshold
    J(t) = j √V_d(t); the crossing is the root of ln|x_e(t)| = ln J(t) (closed form
    t* = t_a + ln(1/r0)/θ when V0 = 0; a bracketed root otherwise). The event lies at or
    before t*, within the detector's tolerance."""
    d = scalar_timing(V0)
    sch = d.coding
    assert isinstance(sch, TimingScheme)
    flow = LinearFlow(d, ZeroDisturbance(1))
    J = float(sch.thresholds(t_start)[0])
    xe = r0 * J / abs(float(sch.Tinv[0, 0]))
    z = np.array([1.0, xe])
    delta = sch.received_bound(t_start)
    start = flow.point(t_start, z, np.eye(1), delta, t_start)
    found, _last, steps = scan_thresholds(
        flow, sch, np.ones(1), start, delta, t_start, t_start + 1e3
    )
    assert found is not None and found.index == 0

    def gap(t: float) -> float:
        return math.log(r0 * J) + (t - t_start) - math.log(float(sch.thresholds(t)[0]))

    if V0 == "auto":
        t_star = t_start + math.log(1.0 / r0) / sch.td.modes[0].theta
        assert gap(t_star) == pytest.approx(0.0, abs=1e-12)
    else:
        t_star = brentq(gap, t_start, t_start + 100.0, xtol=1e-15, rtol=1e-15)
    t = found.point.t
    assert t <= t_star
    assert t_star - t <= 1e-11 * max(1.0, t_star)
    assert float(sch.ratios(t, found.point.z[1:2])[0]) < 1.0
    assert steps < 60


def test_threshold_detector_ignores_disarmed_thresholds() -> None:
    d = scalar_timing()
    sch = d.coding
    assert isinstance(sch, TimingScheme)
    flow = LinearFlow(d, ZeroDisturbance(1))
    delta = sch.received_bound(0.0)
    start = flow.point(0.0, np.array([1.0, 1e-6]), np.eye(1), delta, 0.0)
    found, last, _ = scan_thresholds(flow, sch, np.zeros(1), start, delta, 0.0, 5.0)
    assert found is None and last.t == 5.0


# ----------------------------------------------------------------------------- the channel
def test_uniform_delays_are_seeded_recorded_and_within_the_bound() -> None:
    a = be.simulate(_exp(**{"simulation.seed": 5}))
    b = be.simulate(_exp(**{"simulation.seed": 5}))
    c = be.simulate(_exp(**{"simulation.seed": 6}))
    delays = [t.r - s for t, s in zip(a.transmissions, a.sent, strict=True) if t.r is not None]
    assert a.seed == 5 and c.seed == 6
    assert all(0.0 <= dl <= 0.001 for dl in delays) and len(set(delays)) == len(delays)
    assert [t.packet for t in a.transmissions] == [t.packet for t in b.transmissions]
    assert [t.r for t in a.transmissions] == [t.r for t in b.transmissions]
    assert [t.r for t in a.transmissions] != [t.r for t in c.transmissions]
    unseeded = be.simulate(_exp(**{"simulation.seed": None}))
    assert unseeded.seed is not None  # drawn, and recorded
    assert unseeded.to_dict()["seed"] == unseeded.seed


def test_queued_packets_wait_for_the_ack_one_in_flight() -> None:
    """γ = 0.1 s (θ_max γ = 0.315, §11): some packets cross while another flies; each is
    sent at the reception of the one ahead (FIFO), never two in flight, and every
    monitor (the residual bound with the longer windows of queued packets) holds."""
    r = be.simulate(_exp(**SMALL_BOX, **{"channel.delay_bound": 0.1, "simulation.horizon": 100.0}))
    assert r.status == "success", r.message
    tx = r.transmissions
    queued = [k for k, (t, s) in enumerate(zip(tx, r.sent, strict=True)) if s > t.t]
    assert queued
    for k in range(1, len(tx)):
        prev = tx[k - 1].r
        assert prev is None or r.sent[k] >= prev  # one packet in flight
        if k in queued:
            assert r.sent[k] == prev  # sent at the ack of the one ahead
    assert sorted(r.sent) == list(r.sent)  # FIFO


# ----------------------------------------------------------------------------- the decoder
@pytest.mark.parametrize(
    "upd", [{}, {"channel.delay": "worst"}, {**SMALL_BOX, "channel.delay_bound": 0.1}]
)
def test_decoder_replay_from_bytes_and_reception_times(upd: dict[str, object]) -> None:
    """A fresh decoder, given only the packets' bytes and their reception times, rebuilds
    the run's x̂: at every reception (the trajectory's post rows, x̂ = x − x_e as the
    flow carried it) and on the grid rows between receptions, to rounding."""
    r = be.simulate(_exp(**upd))
    assert r.status == "success", r.message
    sch = r.design.coding
    assert isinstance(sch, TimingScheme)
    times = [t.r for t in r.transmissions if t.r is not None]
    assert len(times) == len(r.received_packets)
    dec = sch.threshold_decoder()
    tr = r.trajectory
    post = [i for i, ph in enumerate(tr.phase) if ph == "post"]
    assert len(post) == len(times)
    worst = 0.0
    for k, (pkt, t_c) in enumerate(zip(r.received_packets, times, strict=True)):
        xh = dec.receive(pkt, t_c)
        i = post[k]
        assert tr.t[i] == t_c
        worst = max(
            worst, float(np.max(np.abs(xh - tr.xhat[i]))) / max(1.0, float(np.max(np.abs(xh))))
        )
        t_next = times[k + 1] if k + 1 < len(times) else math.inf
        rows = [j for j, ph in enumerate(tr.phase) if ph == "flow" and t_c < tr.t[j] < t_next]
        for j in rows[:: max(1, len(rows) // 5)]:
            xj = dec.xhat(float(tr.t[j]))
            worst = max(
                worst, float(np.max(np.abs(xj - tr.xhat[j]))) / max(1.0, float(np.max(np.abs(xj))))
            )
    assert worst <= 1e-9


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(a))))


def test_malformed_packets_are_refused() -> None:
    sch = be.design_from_experiment(_exp()).coding
    assert isinstance(sch, TimingScheme)
    with pytest.raises(ValueError):
        sch.parse_event(b"\x5f")  # non-zero padding after a 2-bit packet
    with pytest.raises(ValueError):
        sch.zoom_centres(b"\x00")  # a 25-bit zoom packet has 4 bytes


# ----------------------------------------------------------------------------- refusals
def test_what_the_timing_scheme_refuses_and_needs() -> None:
    exp = _exp()
    with pytest.raises(be.InvalidExperiment, match="no thresholds of its own"):
        be.design_from_experiment(exp.with_updates({"quantizer.kind": "hypercube"}))
    with pytest.raises(be.InvalidExperiment, match='trigger = "threshold"'):
        be.design_from_experiment(exp.with_updates({"simulation.trigger": "bounded"}))
    with pytest.raises(be.InvalidExperiment, match="unknown bounded delay"):
        be.design_from_experiment(
            exp.with_updates({"channel.delay": 0.0, "channel.delay_bound": None})
        )
    with pytest.raises(be.InvalidExperiment):
        exp.with_updates({"channel.delay_bound": None})  # "uniform" needs its bound
    with pytest.raises(be.InfeasibleDesign) as info:  # beyond Gamma1(b(t0), eps(t0)) = 1.53 ms
        be.design_from_experiment(exp.with_updates({"channel.delay_bound": 0.002}))
    assert info.value.parameter == "channel.delay_bound"
    with pytest.raises(be.InvalidExperiment, match="design constants"):
        be.simulate(exp, bits="max")


def test_design_records_the_timing_checks() -> None:
    d = be.design_from_experiment(_exp())
    names = [c.name for c in d.checks]
    assert d.trigger == "threshold" and d.quantizer == "timing"
    assert "instantaneous" not in names
    for name in (
        "timing_zoom_flight",
        "timing_envelope",
        "timing_residual_0",
        "timing_rate_vs_prop_III2",
    ):
        assert name in names
    assert all(c.ok for c in d.checks if c.binding)
    assert d.to_dict()["channel"]["delay_bound"] == 0.001


# ----------------------------------------------------------------------------- campaign
def test_small_timing_campaign_keeps_the_guarantee() -> None:
    """Random plants of the reliability campaign (seed 7), the timing scheme only, with
    γ a seeded fraction of each design's admissible delay bound: no accepted design
    aborts or violates a monitor (docs/reliability.md has the large campaign)."""
    from bitrate_etc.experiment import parse_experiment
    from bitrate_etc.sweep.campaign import CampaignSpec, campaign_runs

    spec = CampaignSpec(seed=7, plants=4, horizon=5.0, triggers=(), quantizers=(), timing=True)
    runs = campaign_runs(spec)
    assert len(runs) == 4
    accepted = 0
    for data in runs:
        exp = parse_experiment({"title": "t", **data})
        try:
            r = be.simulate(exp)
        except be.InfeasibleDesign:
            continue
        accepted += 1
        assert r.status == "success", r.message
    assert accepted >= 3


def test_a_complex_pair_sends_phase_bits_and_keeps_the_guarantee() -> None:
    """An unstable complex pair (σ ± iω = 2 ± 3i): one block of size 2, whose packets carry
    quantized phase bits; every monitor holds (V ≤ V_d, ε ≤ ε̄, the residual bound after each
    jump) and a fresh decoder rebuilds x̂ from the bytes and the reception times alone."""
    from bitrate_etc.plant import design_gain

    A = np.array([[2.0, 3.0], [-3.0, 2.0]])
    B = np.array([[0.0], [1.0]])
    plant = be.Plant(A, B)
    d = be.build_design(
        plant,
        design_gain(plant, poles=[-2.0, -3.0]),
        np.eye(2),
        x0=[1.0, 0.5],
        beta_fraction=0.8,
        Vd0_factor=1.1,
        xhat0=[1.0 + 7e-5, 0.5 - 7e-5],
        de0=1e-4,
        trigger="finite",
    )
    td = timing_scheme_design(dataclasses.replace(d, channel=UnknownDelay(1e-3)))
    sch = td.coding
    assert isinstance(sch, TimingScheme)
    assert sch.form.kinds == ("complex",)
    r = be.simulate(td, horizon=20.0, seed=3)
    assert r.status == "success", r.message
    assert all(m.ok for m in r.monitors)
    events = r.transmissions[1:]  # after the zoom packet
    assert len(events) >= 5
    # a packet of a complex block: its phase bits, not a sign (more than one bit)
    assert all(tx.bits > 1 for tx in events)
    dec = sch.threshold_decoder()
    post = [i for i, ph in enumerate(r.trajectory.phase) if ph == "post"]
    times = [t.r for t in r.transmissions if t.r is not None]
    for pkt, t_c, i in zip(r.received_packets, times, post, strict=True):
        assert _rel(dec.receive(pkt, t_c), r.trajectory.xhat[i]) <= 1e-9
    # the rate the design predicts is below Proposition III.2 for this plant
    assert r.summary.rate_bps < td.necessary_rate_bps


# ----------------------------------------------------------------------------- the clock
@pytest.mark.parametrize("t0", [0.0, 3.7])
@pytest.mark.parametrize("tick", [1e-4, 3e-7, 0.1])
def test_clock_reading_is_the_first_tick_at_or_after_and_its_own_reading(
    t0: float, tick: float
) -> None:
    rng = np.random.default_rng(3)
    times = [t0, t0 + tick, t0 + 7 * tick, *(t0 + rng.random(300) * 250.0)]
    times += [math.nextafter(t, math.inf) for t in times[:3]]
    for t in times:
        r = clock_reading(t, t0=t0, tick=tick)
        k = round((r - t0) / tick)
        assert r == t0 + k * tick  # a multiple of the tick from t0, as binary64 forms it
        assert t <= r and (k == 0 or t0 + (k - 1) * tick < t)  # the first one at or after t
        assert clock_reading(r, t0=t0, tick=tick) == r  # a reading reads as itself


def _tick_exp(tick: float, pattern: str, horizon: float = 40.0) -> be.Experiment:
    return _exp(
        **{"channel.clock_tick": tick, "channel.delay": pattern, "simulation.horizon": horizon}
    )


@pytest.mark.parametrize("pattern", ["uniform", "worst", "zero"])
def test_a_reception_clock_keeps_the_guarantee_and_both_ends_identical(pattern: str) -> None:
    """Tick 0.5 ms on γ = 1 ms (the design for γ + tick = 1.5 ms, below Γ1 = 1.53 ms):
    every reception time is a reading of the clock, the delays both ends live with reach
    past γ (up to γ + tick), every monitor holds (the residual, the window, ε ≤ ε̄, V ≤ V_d,
    encoder = decoder), and a fresh decoder given the bytes and the *arrival* times
    anywhere in the tick before each reading rebuilds x̂ exactly: it reads the tick only."""
    tick, gamma = 5e-4, 1e-3
    r = be.simulate(_tick_exp(tick, pattern))
    assert r.status == "success", r.message
    assert all(m.ok for m in r.monitors), [m for m in r.monitors if not m.ok]
    sch = r.design.coding
    assert isinstance(sch, TimingScheme)
    assert sch.gamma == gamma + tick and sch.tick == tick
    times = [t.r for t in r.transmissions if t.r is not None]
    assert all(clock_reading(t, t0=0.0, tick=tick) == t for t in times)
    delays = [t.r - s for t, s in zip(r.transmissions, r.sent, strict=True) if t.r is not None]
    assert min(delays) >= 0.0 and max(delays) <= gamma + tick
    if pattern == "worst":
        assert min(delays) >= gamma and max(delays) > gamma
    sync = next(m for m in r.monitors if m.name == "encoder_decoder_sync")
    assert sync.worst == 0.0
    tr = r.trajectory
    post = [i for i, ph in enumerate(tr.phase) if ph == "post"]
    rng = np.random.default_rng(0)
    dec = sch.threshold_decoder()
    for k, (pkt, t_c) in enumerate(zip(r.received_packets, times, strict=True)):
        arrival = t_c - float(rng.random()) * tick * (1 - 1e-9)  # in (t_c − tick, t_c]
        xh = dec.receive(pkt, arrival)
        assert _rel(xh, tr.xhat[post[k]]) <= 1e-9
        assert dec.receptions[-1] == t_c


def test_a_tick_the_design_does_not_count_breaks_the_per_packet_bounds() -> None:
    """The same clock (tick 0.1 ms, 10 % of γ) under a design made for γ alone: with
    Δ_k = γ an event leaves its decoder window, which the design for γ + tick covers."""
    design = be.design_from_experiment(_exp())
    late = dataclasses.replace(design, channel=UnknownDelay(1e-3, "worst", 1e-4))
    r = be.simulate(late, horizon=40.0)
    assert not next(m for m in r.monitors if m.name == "threshold_residual").ok
    counted = be.simulate(_tick_exp(1e-4, "worst"))
    assert all(m.ok for m in counted.monitors)


def test_a_tick_too_coarse_for_the_design_is_refused_with_the_numbers() -> None:
    with pytest.raises(be.InfeasibleDesign) as info:  # 1 ms + 0.6 ms > Γ1 = 1.53 ms
        be.design_from_experiment(_tick_exp(6e-4, "uniform"))
    err = info.value
    assert err.parameter == "channel.clock_tick"
    for words in ("0.0006 s", "0.0016 s", "Gamma1(b(t0), eps(t0)) = 0.00152881 s", "0.000529"):
        assert words in str(err)
    with pytest.raises(be.InfeasibleDesign) as info:  # γ alone fails: γ is named, not the tick
        be.design_from_experiment(
            _exp(**{"channel.delay_bound": 0.002, "channel.clock_tick": 1e-6})
        )
    assert info.value.parameter == "channel.delay_bound"


@pytest.mark.parametrize(
    ("upd", "words"),
    [
        ({"channel.clock_tick": 0.0}, ["clock_tick", "greater than 0"]),
        ({"channel.clock_tick": -1e-4}, ["clock_tick", "greater than 0"]),
        ({"channel.clock_tick": "1e-4"}, ["clock_tick"]),
        ({"channel.delay": 0.0, "channel.delay_bound": None, "channel.clock_tick": 1e-4},
         ["clock_tick", "uniform"]),
    ],
)  # fmt: skip
def test_the_clock_tick_is_validated(upd: dict[str, object], words: list[str]) -> None:
    with pytest.raises(be.InvalidExperiment) as info:
        _exp(**upd)
    for w in words:
        assert w in str(info.value)


def test_the_clock_tick_round_trips_and_is_recorded() -> None:
    from bitrate_etc.experiment import dump_experiment, loads_experiment

    tick = 1e-4 / 3.0  # not a short decimal
    exp = _exp(**{"channel.clock_tick": tick})
    again = loads_experiment(dump_experiment(exp))
    assert again == exp and again.channel.clock_tick == tick
    r = be.simulate(exp.with_updates({"simulation.horizon": 5.0}))
    assert r.to_dict()["design"]["channel"]["clock_tick"] == tick


def test_the_ratio_bound_covers_the_exact_ratios_over_a_step() -> None:
    """With a disturbance (‖z_g(t)‖ ≤ e^{μ⁺ h} ‖z_g(t_a)‖ + ν_g E(μ⁺, h), J_g(t) ≥
    J_g(t_b)), ratio_sup is above every ratio of the exact flow of the 6-state example
    sampled inside random steps (the exosystem's state on its orbit: ‖v‖ = ν)."""
    from bitrate_etc.build import design_from_experiment
    from bitrate_etc.disturbance import disturbance_from_spec

    exp = be.load_experiment(EXAMPLE.parents[1] / "reliability" / "timing-6state.toml")
    d = design_from_experiment(exp)
    sch = d.coding
    assert isinstance(sch, TimingScheme) and sch.nu > 0.0
    dist, _ = disturbance_from_spec(exp.disturbance, d.n, 30.0, d.t0, 1)
    flow = LinearFlow(d, dist)
    n = d.n
    rng = np.random.default_rng(11)
    tight = 0
    for _ in range(300):
        t_a = float(rng.uniform(0.0, 25.0))
        h = float(10.0 ** rng.uniform(-4.0, 0.0))
        z = rng.normal(size=flow.N)
        z[n : 2 * n] *= float(sch.thresholds(t_a)[0]) * 10.0 ** rng.uniform(-2.0, 0.0)
        phase = float(rng.uniform(0.0, 2.0 * math.pi))  # the exosystem's state: ‖v‖ = ν
        rot = np.array([[math.cos(phase), math.sin(phase)], [-math.sin(phase), math.cos(phase)]])
        z[2 * n :] = rot @ dist.w0
        ts = np.linspace(t_a, t_a + h, 41)
        zs = [flow.propagate(t_a, z, np.eye(n), float(t - t_a))[0] for t in ts]
        rs = np.array([sch.ratios(float(t), zt[n : 2 * n]) for t, zt in zip(ts, zs, strict=True)])
        sup = sch.ratio_sup(t_a, rs[0], float(ts[-1]), rs[-1])
        assert np.all(rs.max(axis=0) <= sup * (1.0 + 1e-12))
        tight += int(np.any(sup < 1.5 * rs.max(axis=0)))
    assert tight > 100  # the bound is not vacuous


@pytest.mark.parametrize("target", [1.0, 1.0 - 2e-12])
def test_the_disturbed_step_predictor_stays_within_the_ratio_bound(target: float) -> None:
    """ratio_step with a disturbance proposes, per threshold, a step whose ratio_sup (its
    ν-branch reads the start only) is at most ``target`` (to rounding), and not far below
    it: the step to the bound's own crossing of ``target`` is at most 1.6 times longer (it
    is the root of an upper model of that bound); 0 where the ratio is at the target, and a
    positive step below it, however close."""
    from bitrate_etc.build import design_from_experiment

    exp = be.load_experiment(EXAMPLE.parents[1] / "reliability" / "timing-6state.toml")
    sch = design_from_experiment(exp).coding
    assert isinstance(sch, TimingScheme) and sch.nu > 0.0
    rng = np.random.default_rng(5)
    for _ in range(200):
        t = float(rng.uniform(0.0, 25.0))
        gap = 10.0 ** rng.uniform(-11.0, 0.0)
        r = np.full(sch.G, target) - gap * rng.uniform(0.0, 1.0, size=sch.G)
        steps = sch.ratio_step(t, r, target)
        assert np.all(steps > 0.0)
        for g in range(sch.G):
            h = float(steps[g])

            def sup(s: float, g: int = g, t: float = t, r: np.ndarray = r) -> float:
                return float(sch.ratio_sup(t, r, t + s, r)[g]) - target

            # to rounding (V_d at both ends, a few ulps of t): far below the 1e-12 the walk
            # aims below its acceptance level
            assert sup(h) <= 1e-14
            if sup(h) < 0.0 < sup(4.0 * h):
                assert brentq(sup, h, 4.0 * h, xtol=1e-15 * h) <= 1.6 * h
    at = sch.ratio_step(1.0, np.full(sch.G, target), target)
    assert np.all(at == 0.0)


@pytest.mark.parametrize("example", ["timing-6state", "campaign-1state"])
def test_the_curvature_certificate_covers_the_exact_ratios_over_a_step(example: str) -> None:
    """Where ThresholdCurvature certifies a step for threshold g, every ratio r_g of the
    exact flow sampled inside it is below 1 − 2 THRESHOLD_SAFETY: on random steps of the
    6-state example and of a scalar plant whose error the disturbance drives (a wide
    campaign's, seed 91, plant 36), from states near the threshold and far below it; and
    the certificate is not vacuous there (it certifies most near-threshold steps of the
    length its predictor proposes)."""
    from bitrate_etc.build import design_from_experiment
    from bitrate_etc.disturbance import disturbance_from_spec
    from bitrate_etc.events import THRESHOLD_SAFETY, ThresholdCurvature

    if example == "timing-6state":
        exp = be.load_experiment(EXAMPLE.parents[1] / "reliability" / "timing-6state.toml")
    else:
        from bitrate_etc.experiment import parse_experiment
        from bitrate_etc.sweep.campaign import CampaignSpec, campaign_runs

        spec = CampaignSpec(seed=91, plants=40, horizon=10.0, families="wide", timing=True, n_max=8)
        exp = parse_experiment({"title": "plant 36", **campaign_runs(spec)[251]})
        assert exp.plant.A == [[1.492281531234813]]
    d = design_from_experiment(exp)
    sch = d.coding
    assert isinstance(sch, TimingScheme) and sch.nu > 0.0
    dist, _ = disturbance_from_spec(exp.disturbance, d.n, 30.0, d.t0, 1)
    flow = LinearFlow(d, dist)
    curv = ThresholdCurvature.of(sch, flow)
    assert curv is not None
    n = d.n
    rho = 1.0 - 2.0 * THRESHOLD_SAFETY
    rng = np.random.default_rng(23)
    certified = proposed = 0
    for trial in range(300):
        t_a = float(rng.uniform(0.0, 25.0))
        z = rng.normal(size=flow.N)
        g = int(rng.integers(sch.G))
        lo, hi = sch.slices[g]
        # x_e with block g at a ratio near or well below 1, the others below it
        near = trial % 2 == 0
        target = 1.0 - 10.0 ** rng.uniform(-9.0, -2.0) if near else float(rng.uniform(0.1, 0.9))
        zeta = rng.normal(size=n) * 0.1
        zeta[lo:hi] = rng.normal(size=hi - lo)
        zeta[lo:hi] *= target / np.linalg.norm(zeta[lo:hi])
        xe = sch.T @ (zeta * float(sch.thresholds(t_a)[g]) / 1.0)
        z[n : 2 * n] = xe
        phase = float(rng.uniform(0.0, 2.0 * math.pi))
        rot = np.array([[math.cos(phase), math.sin(phase)], [-math.sin(phase), math.cos(phase)]])
        z[2 * n :] = rot @ dist.w0
        ra = sch.ratios(t_a, z[n : 2 * n])
        ca = curv.at(t_a, z, ra)
        h_pred = float(curv.step(ca)[g])
        h = h_pred if near and math.isfinite(h_pred) else float(10.0 ** rng.uniform(-5.0, -1.0))
        ts = np.linspace(t_a, t_a + h, 41)
        zs = [flow.propagate(t_a, z, np.eye(n), float(t - t_a))[0] for t in ts]
        rs = np.array([sch.ratios(float(t), zt[n : 2 * n]) for t, zt in zip(ts, zs, strict=True)])
        cb = curv.at(float(ts[-1]), zs[-1], rs[-1])
        ok = curv.certified(ca, cb, float(ts[-1]) - t_a)
        for k in range(sch.G):
            if ok[k]:
                assert float(rs[:, k].max()) < rho
        if near and math.isfinite(h_pred):
            proposed += 1
            certified += int(ok[g])
    assert proposed > 50 and certified >= 0.8 * proposed
