"""A checked assumption of the paper: :class:`Check`, the verdict a design records."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from .errors import InfeasibleDesign

__all__ = ["Check", "CheckEntry", "json_float", "run_checks", "t_m_cap_fix", "t_m_cap_lift"]


@dataclass(frozen=True)
class Check:
    """One assumption of the paper, its value and its verdict."""

    name: str
    rule: str
    value: float
    limit: float
    relation: str
    ok: bool
    detail: str = ""
    #: False for checks that inform but do not make the design infeasible
    binding: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {
            "binding": self.binding,
            "name": self.name,
            "rule": self.rule,
            "value": json_float(self.value),
            "limit": json_float(self.limit),
            "relation": self.relation,
            "ok": bool(self.ok),
            "detail": self.detail,
        }

    def failure(self, parameter: str) -> InfeasibleDesign:
        """The error a strict design raises for this failed check."""
        return InfeasibleDesign(self.detail, parameter=parameter, rule=self.rule)


def json_float(x: float) -> float | str:
    """A float for JSON: itself when finite, else ``"inf"``, ``"-inf"`` or ``"nan"``."""
    if math.isfinite(x):
        return float(x)
    return "inf" if x > 0 else ("-inf" if x < 0 else "nan")


@dataclass(frozen=True)
class CheckEntry:
    """One assumption of the registry: the check, the key it is about, the triggers it
    applies to, and whether a failure stops the design even when it is not strict
    (nothing below it can be computed)."""

    check: Callable[[Any], Check | None]
    parameter: str
    triggers: frozenset[str] = frozenset({"finite", "bounded", "delayed"})
    gate: bool = False


def run_checks(entries: Sequence[CheckEntry], q: Any, trigger: str, strict: bool) -> list[Check]:
    """Run the entries that apply to ``trigger`` in order; with ``strict`` the first failed
    binding check raises its :class:`~bitrate_etc.errors.InfeasibleDesign` (a gate's
    failure raises in any case)."""
    out: list[Check] = []
    for e in entries:
        if trigger not in e.triggers:
            continue
        check = e.check(q)
        if check is None:
            continue
        out.append(check)
        if not check.ok and (e.gate or (strict and check.binding)):
            raise check.failure(e.parameter)
    return out


def t_m_cap_fix(g1: float, T: float, t_star: float, T_M: float, rule: Any) -> str:
    """What lifts the cap min{Γ1(1,1), T, T*} of Assumption (A) above T_M: the bound that
    binds and the key that moves it (``rule``: ``channel.T_M``, a number when given)."""
    if not isinstance(rule, str):
        given = "lower `channel.T_M` below it, or "
    else:
        given = f"T_M = {T_M:.3g} s is chosen by rule (the channel's delay must fit below it): "
    return given + t_m_cap_lift(g1, T, t_star)


def t_m_cap_lift(g1: float, T: float, t_star: float) -> str:
    """The key that raises min{Γ1(1,1), T, T*} of Assumption (A): the bound that binds."""
    if t_star <= min(g1, T):
        return (
            f"raise `channel.pbar` (T* = {t_star:.3g} s, where phi(tau, 2^-pbar) reaches 1, "
            "grows with pbar)"
        )
    if g1 >= T:
        return f"raise `channel.T_fraction` or `channel.T` (T = {T:.3g} s binds)"
    return (
        f"lower `performance.beta_fraction` (Gamma1(1,1) = {g1:.3g} s binds: it grows as "
        "beta falls)"
    )
