"""Fixtures of the sweep tests: small sweep files, PYTHONPATH for worker processes."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest
from sweep_support import SMALL

SRC = Path(__file__).resolve().parents[2] / "src"

# Worker processes (process pools, Dask workers) import bitrate_etc by name: they must
# find this checkout whether or not the package is installed.
_pp = os.environ.get("PYTHONPATH", "")
if str(SRC) not in _pp.split(os.pathsep):
    os.environ["PYTHONPATH"] = str(SRC) + (os.pathsep + _pp if _pp else "")


@pytest.fixture
def write_sweep(tmp_path: Path) -> Callable[..., Path]:
    def write(text: str = SMALL, name: str = "sweep.toml") -> Path:
        p = tmp_path / name
        p.write_text(text, encoding="utf-8")
        return p

    return write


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
