"""Fixtures of the sweep tests: small sweep files, PYTHONPATH for worker processes."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest

SRC = Path(__file__).resolve().parents[2] / "src"

# Worker processes (process pools, Dask workers) import bitrate_etc by name: they must
# find this checkout whether or not the package is installed.
_pp = os.environ.get("PYTHONPATH", "")
if str(SRC) not in _pp.split(os.pathsep):
    os.environ["PYTHONPATH"] = str(SRC) + (os.pathsep + _pp if _pp else "")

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


@pytest.fixture
def write_sweep(tmp_path: Path) -> Callable[..., Path]:
    def write(text: str = SMALL, name: str = "sweep.toml") -> Path:
        p = tmp_path / name
        p.write_text(text, encoding="utf-8")
        return p

    return write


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


@pytest.fixture(scope="session")
def dask_cluster():
    """A Dask LocalCluster: 2 worker processes, 1 thread each, no dashboard."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    )
    try:
        yield cluster
    finally:
        cluster.close()


@pytest.fixture
def dask_client(dask_cluster):
    distributed = pytest.importorskip("distributed")
    client = distributed.Client(dask_cluster)
    try:
        yield client
    finally:
        client.close()
