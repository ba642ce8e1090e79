"""Helpers the commands share."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..experiment import Experiment


def load_checked(path: str) -> Experiment:
    """Load an experiment file (``-`` for stdin) and check what the schema leaves open.

    The schema accepts any finite ``simulation.horizon``; every command needs it after
    ``initial.t0`` (a negative horizon is an input error, also for ``design``).
    """
    from ..errors import InvalidExperiment
    from ..experiment import load_experiment

    exp = load_experiment(path)
    h, t0 = exp.simulation.horizon, exp.initial.t0
    if not h > t0:
        raise InvalidExperiment(
            f"`simulation.horizon` = {h!r} must be a time after `initial.t0` = {t0!r} "
            "(the run covers [t0, horizon])",
            parameter="simulation.horizon",
        )
    return exp
