"""The registry of coding schemes: the names ``[quantizer] kind`` accepts.

Each entry turns the paper's design (built by :func:`bitrate_etc.build.build_design`
with the hypercube quantizer (13)) into the design of its scheme: its coding object, its
constants and its own checks. A new scheme is one module implementing
:class:`~bitrate_etc.coding.base.CodingScheme` and a design function, plus one
:func:`register` call here (docs/architecture.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .coding.modal import modal_design
from .coding.timing import timing_scheme_design
from .errors import InvalidExperiment

if TYPE_CHECKING:
    from .design import Design

__all__ = ["SCHEMES", "SchemeEntry", "adapt", "entry", "register", "scheme_names"]


@dataclass(frozen=True)
class SchemeEntry:
    """A registered coding scheme: its name, the design function and one line for the docs."""

    name: str
    design: Callable[..., Design]
    summary: str
    #: the scheme triggers on its own thresholds over a channel of unknown delay
    #: (``simulation.trigger = "threshold"``; the ``threshold_trigger`` capability)
    threshold: bool = False


#: name -> entry, in registration order
SCHEMES: dict[str, SchemeEntry] = {}


def register(
    name: str, design: Callable[..., Design], summary: str, *, threshold: bool = False
) -> None:
    """Register a coding scheme under ``name``: ``design(paper_design, strict=...)`` returns
    the design adapted to the scheme (or raises
    :class:`~bitrate_etc.errors.InfeasibleDesign`). ``threshold``: the scheme has the
    ``threshold_trigger`` capability (its paper design is built with the finite trigger's
    checks and the unknown-delay channel)."""
    if name in SCHEMES:
        raise ValueError(f"a coding scheme named {name!r} is registered already")
    SCHEMES[name] = SchemeEntry(name, design, summary, threshold)


def scheme_names() -> tuple[str, ...]:
    return tuple(SCHEMES)


def entry(name: str) -> SchemeEntry:
    """The registered scheme ``name``.

    Raises
    ------
    InvalidExperiment
        No scheme is registered under ``name`` (naming ``quantizer.kind``).
    """
    found = SCHEMES.get(name)
    if found is None:
        raise InvalidExperiment(
            f"`quantizer.kind` = {name!r} is not a coding scheme; use one of "
            + ", ".join(repr(s) for s in SCHEMES),
            parameter="quantizer.kind",
        )
    return found


def adapt(name: str, design: Design, *, strict: bool = True) -> Design:
    """The design of scheme ``name`` from the paper's ``design``."""
    return entry(name).design(design, strict=strict)


def _paper(design: Design, *, strict: bool = True) -> Design:
    return design


register("hypercube", _paper, "the paper's hypercube quantizer (13), p_k bits per coordinate")
register("modal", modal_design, "per-block bounds in the real modal form of A (docs/theory)")
register(
    "timing",
    timing_scheme_design,
    "event times carry information: per-block thresholds over a channel of unknown "
    "delay (docs/theory/timing-scheme.md)",
    threshold=True,
)
