"""The bit policies: how many bits per coordinate a hypercube transmission spends.

A policy is a callable ``f(BitContext) -> int``; :func:`checked_bits` refuses an answer
outside [max(1, p̲_k), p̄] (the theorems' range) or beyond the packet header's
:data:`~bitrate_etc.coding.quantizer.P_MAX`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from .errors import BitrateEtcError, InvalidExperiment, InvalidPolicy

__all__ = [
    "BitContext",
    "BitPolicy",
    "MaxBits",
    "MinimumBits",
    "Schedule",
    "as_policy",
    "check_spec",
    "checked_bits",
    "policy_name",
]

Reason = Literal["performance", "channel"]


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
            raise _unbounded("max")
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


def _unbounded(spec: Any, error: type[BitrateEtcError] = InvalidPolicy) -> BitrateEtcError:
    return error(
        f"bits = {spec!r} (p_k = pbar) needs a trigger that bounds p_k by `channel.pbar`: the "
        'finite trigger (Theorem IV.3) bounds none; use `simulation.trigger = "bounded"` or '
        '`"delayed"`, or `bits = "minimum"`',
        parameter="simulation.bits",
    )


def check_spec(spec: Any, pbar: int | None) -> None:
    """Refuse, before a run, ``"max"`` where no p̄ bounds p_k (``pbar`` None: the finite
    trigger); a schedule or a callable is judged at each transmission (:func:`checked_bits`)."""
    if isinstance(spec, str) and spec == "max" and pbar is None:
        raise _unbounded(spec, InvalidExperiment)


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


def checked_bits(policy: BitPolicy, ctx: BitContext, p_max: int) -> int:
    """Ask the policy and refuse an answer outside [max(1, p̲_k), p̄] or above ``p_max``
    (the most bits per coordinate the packet header carries)."""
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
    if p > p_max:
        raise InvalidPolicy(
            f"p_{ctx.k} = {p} bits per coordinate at t = {ctx.t:.6g} exceed the {p_max} that "
            "a packet's header can carry (wire format); the initial uncertainty box is "
            f"2^{p} times larger than (20) allows: start with a smaller `initial.de0`",
            parameter="simulation.bits",
        )
    return p


def policy_name(spec: Any) -> str:
    """The name a result records for a bit policy spec."""
    if spec is None:
        return "minimum"
    if isinstance(spec, str):
        return spec
    if isinstance(spec, list | tuple):
        return "schedule " + str(list(spec))
    return getattr(spec, "__name__", type(spec).__name__)
