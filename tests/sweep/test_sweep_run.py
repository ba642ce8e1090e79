"""Running sweeps: executors give the same rows; failures are rows; resume; the store."""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from sweep_support import SMALL, assert_same_rows, rows

from bitrate_etc.errors import InvalidExperiment
from bitrate_etc.sweep import load_results, load_sweep, open_executor, run_sweep
from bitrate_etc.sweep.store import SweepStore

# the module (the package attribute `simulate` is the function)
sim_module = importlib.import_module("bitrate_etc.loop")

SUMMARY = [
    "count",
    "total_bits",
    "rate_bps",
    "mean_inter_transmission",
    "min_inter_transmission",
    "max_performance_ratio",
]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small sweep, in this process (``--workers 1``)."""
    d = tmp_path_factory.mktemp("ref")
    (d / "sweep.toml").write_text(SMALL, encoding="utf-8")
    out = d / "out"
    o = run_sweep(load_sweep(d / "sweep.toml"), out)
    assert o.ran == o.total == o.rows == 18 and o.resumed == 0
    return out


def test_columns_and_statuses(reference: Path):
    runs, tx = rows(reference)
    expected = ["run_id", "point", "replicate", "channel.pbar", "performance.beta_fraction"]
    expected += ["initial.x0", "seed", "status", "message", "reason", "environment", *SUMMARY]
    assert list(runs.columns) == expected
    assert list(tx.columns) == ["run_id", "k", "t", "r", "p", "bits"]
    # pbar = 2 is infeasible (Theorem IV.7): a row with its status and message, no numbers.
    bad = runs[runs["channel.pbar"] == 2]
    assert len(bad) == 6 and set(bad["status"]) == {"infeasible"}
    assert bad["message"].str.contains("`pbar` = 2 is too small").all()
    assert bad["rate_bps"].isna().all() and bad["count"].isna().all()
    good = runs[runs["channel.pbar"] != 2]
    assert set(good["status"]) == {"success"} and (good["count"] > 0).all()
    # transmissions agree with the summaries
    per_run = tx.groupby("run_id").agg(n=("k", "size"), bits=("bits", "sum"))
    merged = good.set_index("run_id").join(per_run)
    assert (merged["count"] == merged["n"]).all()
    assert (merged["total_bits"] == merged["bits"]).all()
    assert len(runs["initial.x0"].iloc[0]) == 2


def test_a_run_equals_simulate(reference: Path):
    """A row is what simulate() gives for the row's parameters and seed."""
    runs, _ = rows(reference)
    sw = load_sweep(reference.parent / "sweep.toml")
    row = runs[runs["status"] == "success"].iloc[0]
    exp = sw.base.with_updates(
        {
            "channel.pbar": int(row["channel.pbar"]),
            "performance.beta_fraction": float(row["performance.beta_fraction"]),
            "initial.x0": [float(v) for v in row["initial.x0"]],
        }
    )
    s = sim_module.simulate(exp, grid=50, horizon=10.0, seed=int(row["seed"])).summary
    for col in SUMMARY:
        assert getattr(s, col) == row[col], col


def test_process_pool_gives_the_same_rows(reference: Path, write_sweep):
    from bitrate_etc.sweep.runner import blas_thread_counts

    out = write_sweep().parent / "pool"
    with open_executor(2) as h:
        assert h.slots == 2 and h.executor is not None
        o = run_sweep(load_sweep(write_sweep()), out, executor=h)
        # each worker process runs one BLAS thread (threadpoolctl)
        counts = h.executor.submit(blas_thread_counts).result()
    assert counts and set(counts) == {1}
    assert o.ran == 18
    assert_same_rows(reference, out)


def test_dask_local_cluster_gives_the_same_rows(reference: Path, write_sweep, dask_client):
    out = write_sweep().parent / "dask"
    o = run_sweep(load_sweep(write_sweep()), out, executor=dask_client, batch_size=2)
    assert o.ran == 18 and o.tasks == 9
    assert_same_rows(reference, out)


def test_failed_and_invalid_runs_are_rows(write_sweep, monkeypatch):
    text = SMALL.replace("[2, 12, 20]", "[0, 12, 20]").replace("runs = 3", "runs = 2")
    real = sim_module.simulate

    def flaky(exp, **kw):
        if exp.channel.pbar == 20 and exp.performance.beta_fraction == 0.8:
            raise RuntimeError("boom")
        return real(exp, **kw)

    monkeypatch.setattr(importlib.import_module("bitrate_etc.sweep.runner"), "simulate", flaky)
    out = write_sweep(text).parent / "fail"
    o = run_sweep(load_sweep(write_sweep(text)), out)
    # an exception that is not a BitrateEtcError is a bug: its own status
    assert o.statuses == {"internal_error": 2, "invalid": 4, "success": 6}
    runs, _ = rows(out)
    invalid = runs[runs["status"] == "invalid"]
    assert (invalid["channel.pbar"] == 0).all()
    assert invalid["message"].str.contains("channel.pbar").all()
    err = runs[runs["status"] == "internal_error"]
    assert err["message"].eq("RuntimeError: boom").all()
    assert err["reason"].eq("RuntimeError").all()
    assert err["rate_bps"].isna().all()


def test_resume_of_a_complete_sweep_runs_nothing(reference: Path, write_sweep, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(reference, out)
    before = rows(out)
    o = run_sweep(load_sweep(write_sweep()), out)
    assert (o.ran, o.resumed, o.rows) == (0, 18, 18)
    after = rows(out)
    pd.testing.assert_frame_equal(before[0], after[0])
    pd.testing.assert_frame_equal(before[1], after[1])


def test_a_folder_of_another_sweep_is_refused(reference: Path, write_sweep, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(reference, out)
    other = load_sweep(write_sweep(SMALL.replace("seed = 2026", "seed = 2027"), "other.toml"))
    with pytest.raises(InvalidExperiment, match="different sweep"):
        run_sweep(other, out)


def test_one_writer_at_a_time(write_sweep, tmp_path):
    sw = load_sweep(write_sweep())
    with SweepStore.open(tmp_path / "locked", sw), pytest.raises(InvalidExperiment, match="locked"):
        SweepStore.open(tmp_path / "locked", sw)


def test_partial_results_orphans_and_duplicates(write_sweep, tmp_path):
    """Parts are read before consolidation; orphan tx parts go; duplicates collapse."""
    sw = load_sweep(write_sweep())
    out = tmp_path / "partial"
    from bitrate_etc.sweep import expand_runs
    from bitrate_etc.sweep.runner import _payload, _settings, execute_batch

    runs = expand_runs(sw)
    with SweepStore.open(out, sw) as store:
        res = execute_batch(sw.base, [_payload(r) for r in runs[6:10]], _settings(sw), store.kinds)
        store.write_part(res.rows, res.tx)
        store.write_part(res.rows, res.tx)  # as if a part were left behind twice
    (out / "parts" / "tx-orphan.parquet").write_bytes(
        (next((out / "parts").glob("tx-*.parquet"))).read_bytes()
    )
    r, t, manifest = load_results(out)
    assert len(r) == 4 and r["run_id"].is_unique and manifest["n_runs"] == 18
    assert not t.duplicated(["run_id", "k"]).any()
    with SweepStore.open(out, sw):
        pass
    assert not (out / "parts" / "tx-orphan.parquet").exists()
    o = run_sweep(sw, out)
    assert (o.resumed, o.ran, o.rows) == (4, 14, 18)
    # no leftovers: the lock file and the emptied parts/ are removed
    assert sorted(p.name for p in out.iterdir()) == [
        "environments.json",
        "runs.parquet",
        "sweep.json",
        "transmissions.parquet",
    ]
    assert pq.read_table(out / "runs.parquet").num_rows == 18


def test_nan_and_types(reference: Path):
    runs, _ = rows(reference)
    assert runs["seed"].dtype == "int64"
    assert runs["channel.pbar"].dtype == "int64"
    assert all(math.isfinite(v) for v in runs["initial.x0"].explode())


class _PoisonPool:
    """An executor whose task dies (BrokenProcessPool) when it holds the poisoned run."""

    def __init__(self, poison: str) -> None:
        self.poison = poison
        self.broken = False  # once broken, every task fails, as in a real pool

    def submit(self, fn, base, payloads, settings, kinds):
        from concurrent.futures import Future
        from concurrent.futures.process import BrokenProcessPool

        fut: Future = Future()
        self.broken = self.broken or any(p[0] == self.poison for p in payloads)
        if self.broken:
            fut.set_exception(BrokenProcessPool("a worker died"))
        else:
            fut.set_result(fn(base, payloads, settings, kinds))
        return fut


@pytest.mark.parametrize("index", [1, 9])
def test_a_run_that_kills_its_worker_is_an_error_row(reference: Path, write_sweep, index):
    """Its task is split, the pool restarted, the run retried alone, then stored as an error."""
    from bitrate_etc.sweep import expand_runs
    from bitrate_etc.sweep.runner import ExecutorHandle

    sw = load_sweep(write_sweep())
    poison = expand_runs(sw)[index].run_id
    pools = [_PoisonPool(poison)]

    def restart():
        pools.append(_PoisonPool(poison))
        return pools[-1]

    handle = ExecutorHandle(pools[0], 2, "poisoned", restart)  # type: ignore[arg-type]
    out = write_sweep().parent / f"poison{index}"
    o = run_sweep(sw, out, executor=handle, batch_size=4)
    assert o.rows == 18 and len(pools) >= 2
    runs, _ = rows(out)
    bad = runs[runs["run_id"] == poison].iloc[0]
    assert bad["status"] == "error"
    assert bad["message"].startswith("the run could not be executed: BrokenProcessPool")
    ref, _ = rows(reference)
    keep = runs["run_id"] != poison
    pd.testing.assert_frame_equal(
        runs[keep].reset_index(drop=True), ref[keep.to_numpy()].reset_index(drop=True)
    )


def test_workers_that_cannot_start_stop_the_sweep_without_blaming_runs(write_sweep):
    from bitrate_etc.sweep.runner import ExecutorHandle

    class Dead(_PoisonPool):
        def __init__(self) -> None:
            super().__init__("")
            self.broken = True

    sw = load_sweep(write_sweep())
    handle = ExecutorHandle(Dead(), 2, "dead", Dead)  # type: ignore[arg-type]
    out = write_sweep().parent / "dead"
    with pytest.raises(RuntimeError, match="keep dying"):
        run_sweep(sw, out, executor=handle, batch_size=4)
    r, _, _ = load_results(out)
    assert len(r) == 0  # no run was stored as an error
