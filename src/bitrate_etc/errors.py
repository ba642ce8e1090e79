"""The exceptions of bitrate-etc.

Every error raised on purpose derives from :class:`BitrateEtcError`. Subclasses also
inherit the built-in exception a caller would naturally catch (``ValueError`` for bad
input, ``RuntimeError`` for a guarantee that failed at run time), so that
``except ValueError`` keeps working for users who do not know this package.

Messages name the parameter, the rule (with the paper's equation or assumption) and the
numbers, e.g. ``pbar = 3 is too small: h_ch(t0) = 356.9 exceeds 2**pbar = 8
(Theorem IV.7 requires h_ch(t0) <= 2**pbar)``.
"""

from __future__ import annotations

__all__ = [
    "BitrateEtcError",
    "GuaranteeViolated",
    "InfeasibleDesign",
    "InvalidExperiment",
    "InvalidPolicy",
    "OutputExists",
]


class BitrateEtcError(Exception):
    """Base class of every error raised on purpose by bitrate-etc."""

    #: The parameter (dotted experiment-file key where there is one) the error is about.
    parameter: str | None = None

    def __init__(self, message: str, *, parameter: str | None = None) -> None:
        super().__init__(message)
        self.parameter = parameter


class InvalidExperiment(BitrateEtcError, ValueError):
    """The input is malformed: unknown key, wrong shape, non-finite number, not TOML ..."""


class InfeasibleDesign(BitrateEtcError, ValueError):
    """The input is well formed but violates an assumption of the paper.

    ``rule`` names the equation or assumption that fails (e.g. ``"(15a)"``).
    """

    rule: str | None = None

    def __init__(
        self, message: str, *, parameter: str | None = None, rule: str | None = None
    ) -> None:
        super().__init__(message, parameter=parameter)
        self.rule = rule


class InvalidPolicy(BitrateEtcError, ValueError):
    """A bit policy asked for a number of bits outside ``[lower bound, pbar]``."""


class GuaranteeViolated(BitrateEtcError, RuntimeError):
    """A run-time monitor found a violated guarantee (raised only with ``throw=True``)."""


class OutputExists(BitrateEtcError, FileExistsError):
    """An output folder exists and is not ours to replace (``--out`` never deletes user data)."""
