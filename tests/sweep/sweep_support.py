"""Data and helpers of the sweep tests (importable as ``sweep_support``)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

#: 4 grid points x 3 replicates, 10 s horizon: about 0.3 s of runs, with infeasible rows.
SMALL = """
title = "test sweep"
base = "paper:inst-p12"
mode = "product"
[grid]
"channel.pbar" = [2, 12, 20]
"performance.beta_fraction" = [0.5, 0.8]
[monte_carlo]
runs = 3
seed = 2026
[monte_carlo.sample]
"initial.x0" = { box = [[-6.0, 6.0], [-6.0, 6.0]] }
[run]
horizon = 10.0
output_grid = 50
"""


def rows(out: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The consolidated files, sorted (runs by run_id, transmissions by run_id and k)."""
    runs = pd.read_parquet(out / "runs.parquet").sort_values("run_id").reset_index(drop=True)
    tx = pd.read_parquet(out / "transmissions.parquet")
    tx = tx.sort_values(["run_id", "k"]).reset_index(drop=True)
    return runs, tx


def assert_same_rows(a: Path, b: Path) -> None:
    ra, ta = rows(a)
    rb, tb = rows(b)
    assert ra["run_id"].is_unique and rb["run_id"].is_unique
    pd.testing.assert_frame_equal(ra, rb, check_exact=True)
    pd.testing.assert_frame_equal(ta, tb, check_exact=True)
