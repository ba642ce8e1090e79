"""The event-triggering rules of Theorems IV.3, IV.7 and V.4, and the bit policies.

Every trigger of the paper is, at each instant, an *affine* condition on the pair
(b(t), ε(t)) — because b̃(τ, b0, ε0) of (16) is affine in (b0, ε0) for fixed τ and
ρ_T of (18) is affine in b. A trigger is therefore a tuple of :class:`Condition`
``α b + γ ε + κ ≥ 0`` (α, γ ≥ 0), each with the reason it stands for:

* ``"finite"`` (Theorem IV.3, (19)): b ≥ 1 (the first such time has ḃ ≥ 0);
* ``"bounded"`` (Theorem IV.7, (23)): b ≥ 1, or h_ch / 2^p̄ ≥ 1, i.e.
  ε − 2^p̄ ρ_T(b) ≥ 0 (valid while ρ_T(b) > 0, which b ≤ 1 ensures);
* ``"delayed"`` (Theorem V.4, (28)): b̃(T_M, b, ε) ≥ 1, or
  h̄_ch(T_M, b, ε, ε/2^p̄) ≥ 1, i.e. ‖e^{AT_M}‖∞ e^{βT_M/2} ε/2^p̄ + α(T_M)
  − ρ_T(b̃(T_M, b, ε)) ≥ 0 (valid while ρ_T(b̃) > 0; where it is not, b̃ > 1 and
  the first condition has fired already: notes for implementers, item 2).

Ties: when both conditions fire at the same instant the reason is ``"performance"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from . import bounds as bd
from .coding.quantizer import GUARD
from .design import Design
from .errors import InvalidPolicy

__all__ = [
    "BitContext",
    "BitPolicy",
    "Condition",
    "MaxBits",
    "MinimumBits",
    "Schedule",
    "as_policy",
    "conditions_for",
    "p_lower_bound",
]

Reason = Literal["performance", "channel"]


@dataclass(frozen=True)
class Condition:
    """Fires when ``alpha * b + gamma * eps + kappa >= 0``."""

    reason: Reason
    alpha: float
    gamma: float
    kappa: float
    #: modal scheme only: the coefficient of ε_best, the ε of the best allocation of n·p̄
    #: bits (for the hypercube ε_best = ε / 2^p̄ and the paper's form needs no extra term)
    gamma_best: float = 0.0

    def value(self, b: float, eps: float, eps_best: float = 0.0) -> float:
        return self.alpha * b + self.gamma * eps + self.kappa + self.gamma_best * eps_best


def _normalized(reason: Reason, alpha: float, gamma: float, kappa: float) -> Condition:
    s = max(abs(alpha), abs(gamma), abs(kappa))
    return Condition(reason, alpha / s, gamma / s, kappa / s)


def conditions_for(design: Design) -> tuple[Condition, ...]:
    """The trigger of ``design.trigger`` as affine conditions on (b, ε)."""
    k = design.constants
    perf = _normalized("performance", 1.0, 0.0, -1.0)
    if design.trigger == "finite":
        return (perf,)  # (19)
    if design.coding is not None:
        return _modal_conditions(design)
    two_p = math.ldexp(1.0, design.pbar)
    c3 = k.c3
    g = 1.0 + GUARD  # the post-transmission ε is (1 + GUARD) ε(t_k^-) / 2^p (coding.quantizer)
    if design.trigger == "bounded":  # (23): fires when (1 + GUARD) ε / 2^pbar >= ρ_T(b)
        return (perf, _normalized("channel", two_p * c3, g, -two_p * (c3 + 1.0)))
    # delayed, (28)
    T_M = design.T_M
    a_b, a_e, a_0 = bd.btilde_coefficients(k, T_M)
    growth = bd.expA_inf(k, T_M) * math.exp(k.beta * T_M / 2.0)
    return (
        _normalized("performance", a_b, a_e, a_0 - 1.0),
        _normalized(
            "channel",
            c3 * a_b,
            g * growth / two_p + c3 * a_e,
            bd.alpha(k, T_M) - c3 - 1.0 + c3 * a_0,
        ),
    )


def _modal_conditions(design: Design) -> tuple[Condition, ...]:
    """(23) and (28) for the modal scheme (docs/theory/modal-quantizer.md, §6).

    The channel condition reads "the best allocation of n·p̄ bits can no longer bring
    h_ch (resp. h̄_ch(T_M, …)) to 1": ε_best − ρ_T(b) ≥ 0 (bounded), and
    e^{βT_M/2} ε_best + α(T_M) − ρ_T(b̃(T_M, b, ε)) ≥ 0 (delayed), with ε_best the ε of
    the best allocation (block weights e^{μ_g⁺ T_M} for the delayed trigger).
    """
    k = design.constants
    c3 = k.c3

    def norm(reason: Reason, al: float, ga: float, ka: float, gb: float) -> Condition:
        s = max(abs(al), abs(ga), abs(ka), abs(gb))
        return Condition(reason, al / s, ga / s, ka / s, gb / s)

    if design.trigger == "bounded":
        return (
            _normalized("performance", 1.0, 0.0, -1.0),
            norm("channel", c3, 0.0, -(c3 + 1.0), 1.0),
        )
    T_M = design.T_M
    a_b, a_e, a_0 = bd.btilde_coefficients(k, T_M)
    return (
        _normalized("performance", a_b, a_e, a_0 - 1.0),
        norm(
            "channel",
            c3 * a_b,
            c3 * a_e,
            bd.alpha(k, T_M) - c3 - 1.0 + c3 * a_0,
            math.exp(k.beta * T_M / 2.0),
        ),
    )


def p_lower_bound(design: Design, b: float, eps_minus: float) -> int | None:
    """p̲_k of (20), (24) or (29) for the design's trigger; ``None`` if none exists."""
    k = design.constants
    eps_minus = eps_minus * (1.0 + GUARD)  # δ_k is guarded (coding.quantizer.GUARD)
    if design.trigger == "finite":
        return bd.pk_lower_finite(k, eps_minus)
    if design.trigger == "bounded":
        return bd.pk_lower_bounded(k, eps_minus, b)
    return bd.pk_lower_delayed(k, design.T_M, eps_minus, b)


# ------------------------------------------------------------------------- bit policies


@dataclass(frozen=True)
class BitContext:
    """What a bit policy may look at when the k-th transmission fires."""

    k: int
    t: float
    reason: Reason
    p_lower: int
    pbar: int | None
    b: float
    eps: float
    history: tuple[int, ...]


BitPolicy = Callable[[BitContext], int]


class MinimumBits:
    """p_k = max(1, p̲_k): the paper's default in Section VI."""

    name = "minimum"

    def __call__(self, ctx: BitContext) -> int:
        return max(1, ctx.p_lower)


class MaxBits:
    """p_k = p̄."""

    name = "max"

    def __call__(self, ctx: BitContext) -> int:
        if ctx.pbar is None:
            raise InvalidPolicy('bits = "max" needs `channel.pbar`', parameter="simulation.bits")
        return ctx.pbar


class Schedule:
    """p_k from a list for the first transmissions, then minimal (the paper's Sim2)."""

    name = "schedule"

    def __init__(self, values: Sequence[int]) -> None:
        self.values = tuple(int(v) for v in values)

    def __call__(self, ctx: BitContext) -> int:
        if ctx.k <= len(self.values):
            return self.values[ctx.k - 1]
        return max(1, ctx.p_lower)


def as_policy(spec: Any) -> BitPolicy:
    """``"minimum"``, ``"max"``, a list (schedule) or a callable ``f(BitContext) -> int``."""
    if spec is None or spec == "minimum":
        return MinimumBits()
    if spec == "max":
        return MaxBits()
    if isinstance(spec, list | tuple):
        return Schedule(spec)
    if callable(spec):
        return spec
    raise InvalidPolicy(
        f'unknown bit policy {spec!r}: use "minimum", "max", a list of integers or a callable',
        parameter="simulation.bits",
    )


def checked_bits(policy: BitPolicy, ctx: BitContext) -> int:
    """Ask the policy and refuse an answer outside [max(1, p̲_k), p̄]."""
    p = policy(ctx)
    if isinstance(p, bool) or not isinstance(p, int):
        try:
            if float(p) != int(p):
                raise ValueError
            p = int(p)
        except (TypeError, ValueError) as exc:
            raise InvalidPolicy(
                f"the bit policy returned {p!r} at transmission {ctx.k}; it must return an integer",
                parameter="simulation.bits",
            ) from exc
    lo = max(1, ctx.p_lower)
    if p < lo:
        raise InvalidPolicy(
            f"the bit policy asked for p_{ctx.k} = {p} bits per coordinate at t = {ctx.t:.6g}, "
            f"below the lower bound max(1, p_lower) = {lo} (the theorem needs p_k >= p_lower)",
            parameter="simulation.bits",
        )
    if ctx.pbar is not None and p > ctx.pbar:
        raise InvalidPolicy(
            f"the bit policy asked for p_{ctx.k} = {p} bits per coordinate at t = {ctx.t:.6g}, "
            f"above pbar = {ctx.pbar} (the channel carries at most n*pbar bits)",
            parameter="simulation.bits",
        )
    if p > 52:
        raise InvalidPolicy(
            f"p_{ctx.k} = {p} exceeds 52 bits per coordinate, the resolution of a double",
            parameter="simulation.bits",
        )
    return p
