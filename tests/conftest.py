"""Shared fixtures: the paper's plant and scenarios."""

from __future__ import annotations

from pathlib import Path

import pytest

import bitrate_etc as be
from helpers import PAPER_A, PAPER_B

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def paper_plant() -> be.Plant:
    return be.Plant(PAPER_A, PAPER_B)


@pytest.fixture(scope="session")
def scenario_results(placement_results) -> dict[str, be.SimulationResult]:  # type: ignore[no-untyped-def]
    """Each Section VI scenario at the default event placement (simulated once a session)."""
    from bitrate_etc.paper import PLACEMENTS

    return placement_results[PLACEMENTS[0]]


@pytest.fixture(scope="session")
def placement_results() -> dict[float, dict[str, be.SimulationResult]]:
    """Each scenario at each event placement of ``bitrate_etc.paper.PLACEMENTS``."""
    from bitrate_etc.report import run_placements

    return run_placements()
