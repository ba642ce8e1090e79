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
from .coding.quantizer import GUARD, P_MAX
from .design import Design
from .errors import InvalidPolicy

__all__ = [
    "CHANNEL_MARGIN",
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

#: The channel triggers (23) and (28) fire while n·p̄ bits still meet the post-transmission
#: condition with this margin, relative to the size of the condition's terms: the detector
#: evaluates d_e from its own propagation of Φ and b in the form α V + κ V_d, the encoder
#: d_e from e^{A(t − t_k)} of the common knowledge and b = V / V_d; they agree to rounding
#: of those terms only (ρ_T(b) = c3 (1 − b) + 1 cancels terms of size c3, up to 1e7 and
#: more). With the margin the encoder's p̲_k is still ≤ p̄ at every event.
CHANNEL_MARGIN = 2.0**-30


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


def _normalized(
    reason: Reason, alpha: float, gamma: float, kappa: float, gamma_best: float = 0.0
) -> Condition:
    s = max(abs(alpha), abs(gamma), abs(kappa), abs(gamma_best))
    return Condition(reason, alpha / s, gamma / s, kappa / s, gamma_best / s)


def _with_margin(k: Condition) -> Condition:
    """The condition moved to fire earlier by CHANNEL_MARGIN of the size of its terms:
    each coefficient c becomes c + CHANNEL_MARGIN |c| (b, ε, ψ ≥ 0), so the value grows by
    CHANNEL_MARGIN (|α| b + |γ| ε + |κ| + |γ_best| ψ)."""
    m = CHANNEL_MARGIN
    return Condition(
        k.reason,
        k.alpha + m * abs(k.alpha),
        k.gamma + m * abs(k.gamma),
        k.kappa + m * abs(k.kappa),
        k.gamma_best + m * abs(k.gamma_best),
    )


def post_condition_of(design: Design) -> bd.PostCondition:
    """The design's post-transmission condition (:func:`bitrate_etc.bounds.post_condition`).

    The modal scheme folds its growth over T_M into its weighted ψ (block weights
    e^{μ_g⁺ T_M}), so its delayed weight is e^{β T_M/2} alone.
    """
    growth = 1.0 if design.coding is not None else None
    return bd.post_condition(design.constants, design.trigger, design.T_M, growth)


def conditions_for(design: Design) -> tuple[Condition, ...]:
    """The trigger of ``design.trigger`` as affine conditions on (b, ε).

    The channel condition is "n·p̄ bits no longer meet the post-transmission condition":
    ``weight ψ_best − room(b, ε) ≥ 0`` (moved earlier by :data:`CHANNEL_MARGIN` of the
    size of its terms) with ψ_best the ψ of the best use of n·p̄ bits,
    (1 + GUARD) ε / 2^p̄ for the hypercube (an affine term in ε), the scheme's ε_best
    otherwise.
    """
    perf = _normalized("performance", 1.0, 0.0, -1.0)
    if design.trigger == "finite":
        return (perf,)  # (19)
    cond = post_condition_of(design)
    if design.trigger == "delayed":  # (28): b̃(T_M, b, ε) ≥ 1
        a_b, a_e, a_0 = bd.btilde_coefficients(design.constants, design.T_M)
        perf = _normalized("performance", a_b, a_e, a_0 - 1.0)
    if design.coding is not None:  # the scheme's ε_best rides in its own term
        channel = _with_margin(
            _normalized("channel", -cond.room_b, -cond.room_eps, -cond.room_0, cond.weight)
        )
    else:  # (23), (28): weight (1 + GUARD) ε / 2^p̄ − room(b, ε) ≥ 0
        psi_per_eps = math.ldexp(1.0 + GUARD, -design.pbar)
        channel = _with_margin(
            _normalized(
                "channel", -cond.room_b, cond.weight * psi_per_eps - cond.room_eps, -cond.room_0
            )
        )
    return (perf, channel)


def p_lower_bound(design: Design, b: float, eps_minus: float) -> int | None:
    """p̲_k of (20), (24) or (29) for the design's trigger (δ_k guarded by
    :data:`~bitrate_etc.coding.quantizer.GUARD`); ``None`` if no number of bits would do."""
    return bd.pk_lower(post_condition_of(design), b, eps_minus, GUARD)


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
    if p > P_MAX:
        raise InvalidPolicy(
            f"p_{ctx.k} = {p} bits per coordinate at t = {ctx.t:.6g} exceed the {P_MAX} that "
            "a packet's header can carry (wire format); the initial uncertainty box is "
            f"2^{p} times larger than (20) allows: start with a smaller `initial.de0`",
            parameter="simulation.bits",
        )
    return p
