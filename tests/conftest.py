"""Shared fixtures: the paper's plant and scenarios."""

from __future__ import annotations

from pathlib import Path

import pytest

import bitrate_etc as be
from bitrate_etc.paper import scenario_path
from helpers import PAPER_A, PAPER_B

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def paper_plant() -> be.Plant:
    return be.Plant(PAPER_A, PAPER_B)


@pytest.fixture(scope="session")
def scenario_results() -> dict[str, be.SimulationResult]:
    """Each Section VI scenario simulated once per test session."""
    out = {}
    for name in ("inst-p12", "inst-p20", "delayed-disturbed", "delayed-sim1", "delayed-sim2"):
        out[name] = be.simulate(be.load_experiment(scenario_path(name)))
    return out


@pytest.fixture(scope="session")
def placement_results() -> dict[float, dict[str, be.SimulationResult]]:
    """Each scenario at each event placement of ``bitrate_etc.paper.PLACEMENTS``."""
    from bitrate_etc.report import run_placements

    return run_placements()
