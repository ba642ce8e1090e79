"""Shared fixtures: the paper's plant and scenarios."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

import bitrate_etc as be
from helpers import PAPER_A, PAPER_B

# The suite runs the compiled kernels where numba's cache lacks them, compiling them in
# its processes (BITRATE_ETC_JIT=1), as it did before their background compilation
# existed: which path a test takes does not depend on what a background process has done
# yet. tests/unit/test_jit_warm.py runs the default (unset) in processes of its own.
os.environ.setdefault("BITRATE_ETC_JIT", "1")

ROOT = Path(__file__).resolve().parents[1]

# The property tests draw the same examples on every machine and every run (derandomized:
# the README's test command passes or fails the same way everywhere, with no example
# database left behind). `pytest --hypothesis-profile=explore` draws new ones each run, to
# look for bugs; a failure there prints the example to add with @example.
settings.register_profile("default", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile("default")


@pytest.fixture(scope="session")
def paper_plant() -> be.Plant:
    return be.Plant(PAPER_A, PAPER_B)


@pytest.fixture(scope="session")
def ensemble_runs(_reproduction):  # type: ignore[no-untyped-def]
    """Every scenario at every member of ``bitrate_etc.paper.ensemble()``: the ensemble that
    ``bitrate-etc reproduce`` ran in :func:`reproduced` (the default member's runs whole,
    the others summarized)."""
    return _reproduction[1]


@pytest.fixture(scope="session")
def scenario_results(ensemble_runs) -> dict[str, be.SimulationResult]:  # type: ignore[no-untyped-def]
    """Each Section VI scenario at the default run (simulated once a session)."""
    return dict(ensemble_runs.default)


@pytest.fixture(scope="session")
def placement_results(scenario_results) -> dict[float, dict[str, be.SimulationResult]]:  # type: ignore[no-untyped-def]
    """Each scenario at each event placement of ``bitrate_etc.paper.PLACEMENTS`` (whole runs;
    the default placement is the default run)."""
    from bitrate_etc.paper import PLACEMENTS
    from bitrate_etc.report import run_scenarios

    out = {PLACEMENTS[0]: scenario_results}
    out.update({rtol: run_scenarios(event_rtol=rtol) for rtol in PLACEMENTS[1:]})
    return out


@pytest.fixture(scope="session")
def _reproduction(tmp_path_factory):  # type: ignore[no-untyped-def]
    """``bitrate-etc reproduce --out DIR``, run once a session through the CLI, and the
    ensemble its ``run_ensemble`` returned (seen, not replaced: the call runs as it is):
    ((rc, stdout, stderr, DIR, seconds), ensemble)."""
    import contextlib
    import io
    import time

    import bitrate_etc.report as report
    from bitrate_etc.cli import main

    seen = []
    real = report.run_ensemble

    def run_ensemble(*args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(real(*args, **kwargs))
        return seen[-1]

    out = tmp_path_factory.mktemp("repro") / "paper"
    so, se = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report, "run_ensemble", run_ensemble)
        start = time.perf_counter()
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            rc = main(["reproduce", "--out", str(out)])
        elapsed = time.perf_counter() - start
    assert len(seen) == 1, f"reproduce ran run_ensemble {len(seen)} times"
    return (rc, so.getvalue(), se.getvalue(), out, elapsed), seen[0]


@pytest.fixture(scope="session")
def reproduced(_reproduction):  # type: ignore[no-untyped-def]
    """``bitrate-etc reproduce --out DIR``, once a session: (rc, stdout, stderr, DIR, seconds)."""
    return _reproduction[0]
