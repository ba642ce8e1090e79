"""Building a :class:`~bitrate_etc.design.Design`: validate, compute, check.

:func:`build_design` (from matrices) and :func:`design_from_experiment` (from an experiment
file) return a frozen :class:`~bitrate_etc.design.Design` or raise
:class:`~bitrate_etc.errors.InfeasibleDesign` naming the parameter, the rule (equation or
assumption of the paper) and the numbers. They validate the inputs, derive the quantities
and run the assumptions of :mod:`bitrate_etc.calculator`; ``T_M = "auto"`` is chosen here
(:func:`choose_T_M`); the coding scheme of ``[quantizer] kind`` (:mod:`bitrate_etc.schemes`)
then adapts the design to itself. The record itself (:mod:`bitrate_etc.design`) knows
nothing of how it is built.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import numpy as np

from . import bounds as bd
from . import calculator as calc
from ._linalg import as_matrix
from .channel import (
    UNKNOWN_DELAYS,
    Channel,
    ConstantDelay,
    Instantaneous,
    RateLimited,
    UnknownDelay,
)
from .checks import run_checks
from .coding.hypercube import HypercubeScheme
from .coding.quantizer import GUARD
from .design import Design, TMRule, TriggerKind
from .errors import InvalidExperiment
from .experiment import Experiment
from .plant import Plant, design_gain
from .schemes import SCHEMES, adapt
from .schemes import entry as scheme_entry

__all__ = ["build_design", "choose_T_M", "design_from_experiment", "paper_design"]

#: Section VI: T_M = 0.8 min{Γ1(1,1), T, T*} (:func:`choose_T_M`)
SIM_TM_FACTOR = 0.8


def build_design(
    plant: Plant | Any,
    K: Any,
    Q: Any,
    *,
    x0: Any,
    beta: float | None = None,
    beta_fraction: float | None = None,
    a: float = 1.2,
    sigma: float = 0.9,
    V0: float | Literal["auto"] = "auto",
    nu: float = 0.0,
    Vd0: float | None = None,
    Vd0_factor: float | None = None,
    xhat0: Any = None,
    de0: float | None = None,
    de0_factor: float | None = None,
    t0: float = 0.0,
    pbar: int = 12,
    T: float | None = None,
    T_fraction: float | None = None,
    T_M: float | TMRule = "auto",
    channel: Channel | None = None,
    trigger: TriggerKind = "bounded",
    title: str = "",
    strict: bool = True,
    parts: calc.PlantParts | None = None,
) -> Design:
    """Compute every constant of the paper for one scenario and check every assumption.

    Parameters mirror the experiment file (``docs/experiment-file.md``). ``channel``
    defaults to :class:`~bitrate_etc.channel.Instantaneous`; for ``trigger="delayed"``
    pass e.g. ``ConstantDelay(1.1e-3)``. With ``strict`` (the default) the first failed
    assumption raises :class:`~bitrate_etc.errors.InfeasibleDesign`; otherwise the
    failures are only recorded in ``Design.checks``. ``parts``: the plant-level quantities
    and checks of earlier designs of the same plant, gain and performance parameters
    (:class:`~bitrate_etc.calculator.PlantParts`; the caller's, which this design's join):
    the same design, computed once per plant.
    """
    if trigger not in ("finite", "bounded", "delayed"):
        raise InvalidExperiment(
            f'`simulation.trigger` must be "finite", "bounded" or "delayed"; got {trigger!r}',
            parameter="simulation.trigger",
        )
    inp = calc.validate(
        plant, K, Q, x0, xhat0, beta=beta, beta_fraction=beta_fraction, a=a, sigma=sigma,
        V0=V0, nu=nu, Vd0=Vd0, Vd0_factor=Vd0_factor, de0=de0, de0_factor=de0_factor, t0=t0,
        pbar=pbar, T=T, T_fraction=T_fraction, T_M=T_M, channel=channel, trigger=trigger,
    )  # fmt: skip
    q = calc.Quantities(inp, choose_T_M)
    kept = None if parts is None else parts.seed(q, trigger, strict)
    plant_checks = run_checks(calc.PLANT_CHECKS, q, trigger, strict) if kept is None else kept
    checks = [*plant_checks, *run_checks(calc.INITIAL_CHECKS, q, trigger, strict)]
    T_M_val, T_M_rule = q.T_M
    design = Design(
        title=title,
        plant=inp.plant,
        K=inp.K,
        Q=q.Q,
        P=q.P,
        trigger=trigger,
        a=inp.a,
        sigma=inp.sigma,
        nu=inp.nu,
        T_M=T_M_val,
        channel=inp.channel,
        x0=inp.x0,
        xhat0=inp.xhat0,
        de0=q.de0,
        Vd0=q.Vd0,
        t0=inp.t0,
        checks=tuple(checks),
        constants=q.k,
        coding=HypercubeScheme(inp.plant.A, inp.nu),
        T_M_rule=T_M_rule,
    )
    if parts is not None and kept is None:
        parts.keep(q, trigger, strict, plant_checks)
    return design


def choose_T_M(
    k: bd.LemmaConstants,
    rule: float | TMRule,
    *,
    b0: float,
    eps0: float,
    t_star: float,
    delay_max: float,
) -> tuple[float, str]:
    """T_M for the delayed trigger (Theorem V.4), and a sentence saying how it was chosen.

    The conditions on T_M are Assumption (A), Δ(t, p̄) ≤ T_M < min{Γ1(1,1), T, T*}, and
    the two the design checks at t0: b̃(T_M, b(t0), ε(t0)) ≤ 1 (notes, item 1), which
    holds exactly for T_M ≤ Γ1(b(t0), ε(t0)), and h̄_ch(T_M, b(t0), ε(t0), ε(t0)/2^p̄) ≤ 1,
    which holds for T_M below Γ̃2(b(t0), ε(t0), ε(t0)/2^p̄) of (27). The feasible set is
    therefore [Δ(t, p̄), T_max) with T_max the least of those four bounds.

    * a number: that value (``"given"``), checked by the caller;
    * ``"paper"``: Section VI's 0.8 min{Γ1(1,1), T, T*}, feasible or not;
    * ``"auto"``: the paper's value when it meets every condition; else 0.8 T_max, raised
      to Δ(t, p̄) when the channel's delay exceeds that (the caller's checks then say
      whether anything is feasible at all).
    """
    g11 = bd.gamma1(k, 1.0, 1.0)
    cap = min(g11, k.T, t_star)
    paper = SIM_TM_FACTOR * cap
    if not isinstance(rule, str):
        return float(rule), "given (channel.T_M)"
    if rule == "paper":
        return paper, "paper: 0.8 min{Gamma1(1,1), T, T*}"
    if rule != "auto":
        raise InvalidExperiment(
            f'`channel.T_M` must be a number, "auto" or "paper"; got {rule!r}',
            parameter="channel.T_M",
        )
    psi0 = math.ldexp(eps0 * (1.0 + GUARD), -k.pbar)  # ε(t0) after p̄ bits, guarded as checked
    broken = []
    if delay_max > paper * (1 + 1e-12):
        broken.append(f"Delta(t, pbar) = {delay_max:.6g} s > T_M")
    if bd.btilde(k, paper, b0, eps0) > 1.0:
        broken.append("btilde(T_M, b(t0), eps(t0)) > 1")
    need = bd.pk_lower(bd.post_condition(k, "delayed", paper), b0, eps0, GUARD)
    if need is None or need > k.pbar:  # the design's own hbar_ch_t0 check
        broken.append("hbar_ch(T_M, b(t0), eps(t0), eps(t0)/2**pbar) > 1")
    if not broken:
        return paper, "auto: the paper's 0.8 min{Gamma1(1,1), T, T*} (meets every condition)"
    t_max = min(cap, bd.gamma1(k, min(b0, 1.0), eps0), bd.gamma2_tilde(k, b0, eps0, psi0))
    value = SIM_TM_FACTOR * t_max
    why = f"the paper's 0.8 min{{Gamma1(1,1), T, T*}} = {paper:.6g} s breaks " + " and ".join(
        broken
    )
    if delay_max > value:
        return delay_max, (
            f"auto: Delta(t, pbar) = {delay_max:.6g} s, the least T_M the channel allows "
            f"(0.8 x the largest feasible T_M {t_max:.6g} s is below it; {why})"
        )
    return value, f"auto: 0.8 x the largest feasible T_M {t_max:.6g} s ({why})"


def design_from_experiment(
    exp: Experiment, *, strict: bool = True, parts: calc.PlantParts | None = None
) -> Design:
    """Build the design an experiment file describes (``[quantizer] kind`` included).

    The design keeps ``exp`` (:attr:`~bitrate_etc.design.Design.experiment`):
    ``simulate(design)`` is then ``simulate(exp)``, the same disturbance, horizon, grid,
    seed and bit policy. ``parts``: :func:`build_design`'s (a caller building designs of
    one plant at many initial conditions keeps its plant-level part once).

    Raises
    ------
    InvalidExperiment
        ``quantizer.kind`` names no registered scheme (:func:`bitrate_etc.schemes.entry`).
    InfeasibleDesign
        An assumption or condition of the paper fails, naming the parameter, the rule and
        the numbers.
    """
    kind = exp.quantizer.kind
    scheme_entry(kind)  # an unknown scheme is refused before any computation
    if exp.channel.delay in UNKNOWN_DELAYS or exp.simulation.trigger == "threshold":
        design = _threshold_design(exp, strict, parts)
    elif kind == "hypercube":
        design = paper_design(exp, strict=strict, parts=parts)
    elif exp.simulation.trigger == "delayed" and exp.channel.T_M == "auto":
        design = _scheme_auto_T_M(exp, strict, parts)
    else:
        design = adapt(kind, paper_design(exp, strict=strict, parts=parts), strict=strict)
    return dataclasses.replace(design, experiment=exp)


def paper_design(
    exp: Experiment, *, strict: bool = True, parts: calc.PlantParts | None = None
) -> Design:
    """The paper's design (the hypercube quantizer, no scheme's adaptation) of an
    :class:`~bitrate_etc.experiment.Experiment` (``parts``: :func:`build_design`'s)."""
    plant = Plant(np.asarray(exp.plant.A, dtype=float), np.asarray(exp.plant.B, dtype=float))
    ctl = exp.controller
    if ctl.K is not None:
        K = as_matrix(ctl.K, "controller.K", (plant.m, plant.n))
    elif ctl.poles is not None:
        poles: list[complex] = [
            complex(p[0], p[1]) if isinstance(p, list) else complex(p) for p in ctl.poles
        ]
        K = design_gain(plant, poles=poles)
    else:
        lq = ctl.lqr
        if lq is None:  # the schema guarantees one of the three
            raise InvalidExperiment("`controller` needs K, poles or lqr", parameter="controller")
        K = design_gain(
            plant,
            lqr=(
                as_matrix(lq.Q, "controller.lqr.Q", (plant.n, plant.n)),
                as_matrix(lq.R, "controller.lqr.R", (plant.m, plant.m)),
            ),
        )
    perf, ch, dist, init, sim = (
        exp.performance,
        exp.channel,
        exp.disturbance,
        exp.initial,
        exp.simulation,
    )
    channel: Channel
    if ch.rate_bps is not None:
        channel = RateLimited(
            rate_bps=ch.rate_bps, n=plant.n, latency=ch.latency, overhead_bits=ch.overhead_bits
        )
    elif ch.delay == "T_M":
        channel = Instantaneous()  # replaced below once T_M is known
    elif float(ch.delay) > 0:
        channel = ConstantDelay(float(ch.delay))
    else:
        channel = Instantaneous()
    kwargs: dict[str, Any] = dict(
        x0=init.x0,
        xhat0=init.xhat0,
        de0=init.de0,
        de0_factor=init.de0_factor,
        t0=init.t0,
        beta=perf.beta,
        beta_fraction=perf.beta_fraction,
        a=perf.a,
        sigma=perf.sigma,
        V0=perf.V0,
        nu=dist.nu,
        Vd0=perf.Vd0,
        Vd0_factor=perf.Vd0_factor,
        pbar=ch.pbar,
        T=ch.T,
        T_fraction=ch.T_fraction,
        T_M=ch.T_M,
        trigger=sim.trigger,
        title=exp.title,
        parts=parts,
    )
    if ch.delay == "T_M":
        if sim.trigger != "delayed":
            raise InvalidExperiment(
                '`channel.delay = "T_M"` needs `simulation.trigger = "delayed"` (Theorem V.4)',
                parameter="channel.delay",
            )
        # T_M may be "auto": build once to learn it, then with the delay it implies
        probe = build_design(plant, K, perf.Q, channel=Instantaneous(), strict=strict, **kwargs)
        return build_design(
            plant, K, perf.Q, channel=ConstantDelay(probe.T_M), strict=strict, **kwargs
        )
    return build_design(plant, K, perf.Q, channel=channel, strict=strict, **kwargs)


def _threshold_design(exp: Experiment, strict: bool, parts: calc.PlantParts | None) -> Design:
    """A scheme with its own thresholds over a channel of unknown delay (the timing
    scheme): the three go together. The paper's constants are those of Lemma IV.1, so the
    paper's design is built with the finite trigger's checks and an instantaneous channel
    (no Delta(p) exists), then given the unknown-delay channel and adapted."""
    kind, ch, trig = exp.quantizer.kind, exp.channel, exp.simulation.trigger
    if not scheme_entry(kind).threshold:
        which = [n for n, e in SCHEMES.items() if e.threshold]
        raise InvalidExperiment(
            f'`quantizer.kind` = "{kind}" has no thresholds of its own: `simulation.trigger '
            f'= "threshold"` and `channel.delay = "uniform" | "worst" | "zero"` need '
            + " or ".join(f'"{w}"' for w in which),
            parameter="quantizer.kind",
        )
    if trig != "threshold":
        raise InvalidExperiment(
            f'`quantizer.kind` = "{kind}" triggers on its own thresholds: set '
            f'`simulation.trigger = "threshold"` (got "{trig}")',
            parameter="simulation.trigger",
        )
    if ch.delay not in UNKNOWN_DELAYS or ch.delay_bound is None:
        raise InvalidExperiment(
            f'`quantizer.kind` = "{kind}" needs a channel of unknown bounded delay: '
            '`channel.delay = "uniform"`, `"worst"` or `"zero"` with `delay_bound` (s)',
            parameter="channel.delay",
        )
    base = exp.with_updates(
        {
            "simulation.trigger": "finite",
            "channel.delay": 0.0,
            "channel.delay_bound": None,
            "channel.clock_tick": None,
        }
    )
    paper = paper_design(base, strict=strict, parts=parts)
    tick = None if ch.clock_tick is None else float(ch.clock_tick)
    unknown = UnknownDelay(float(ch.delay_bound), str(ch.delay), tick)
    return adapt(kind, dataclasses.replace(paper, channel=unknown), strict=strict)


def _scheme_auto_T_M(exp: Experiment, strict: bool, parts: calc.PlantParts | None) -> Design:
    """``T_M = "auto"`` for a coding scheme with its own constants: :func:`choose_T_M` with
    the scheme's constants and its ε(t0) (the modal bound of the initial box is larger than
    the hypercube's by up to κ(T)), so that the scheme's own checks on T_M hold; then the
    design with that T_M (and Δ_k = T_M where the channel says so). The probe at T_M = 0
    is built with ``strict``, so that a refusal that no T_M can lift (W ≤ 0, κ(P), p̄ at
    t0) is the one reported."""
    kind = exp.quantizer.kind
    at_zero = exp.with_updates({"channel.T_M": 0.0, "channel.delay": 0.0})
    # the checks that do not depend on T_M speak first (a strict probe refuses with them);
    # at T_M = 0 the conditions on T_M are the easiest to meet, and "auto" chooses 0
    # itself where they fail there (Gamma2~ = 0)
    probe = adapt(kind, paper_design(at_zero, strict=strict, parts=parts), strict=strict)
    k = probe.constants
    eps0 = probe.coding.numerator(probe.coding.initial(probe.de0)) / (
        probe.c * math.sqrt(probe.Vd0)
    )
    delay_max = 0.0 if exp.channel.delay == "T_M" else probe.channel.delay(probe.pbar)
    if exp.channel.rate_bps is None and exp.channel.delay != "T_M":
        delay_max = float(exp.channel.delay)
    T_M, why = choose_T_M(
        k, "auto", b0=probe.b0, eps0=eps0, t_star=bd.T_star(k), delay_max=delay_max
    )
    d = adapt(
        kind,
        paper_design(exp.with_updates({"channel.T_M": T_M}), strict=strict, parts=parts),
        strict=strict,
    )
    return dataclasses.replace(d, T_M_rule=why.replace("auto:", f"auto ({kind} constants):", 1))
