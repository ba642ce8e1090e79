"""``bitrate-etc sweep`` and ``bitrate-etc sweep-report``."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from sweep_support import SMALL

from bitrate_etc.cli import main
from bitrate_etc.sweep.store import load_results


def test_sweep_then_report(write_sweep, tmp_path: Path, capsys):
    sweep = write_sweep()
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "18 runs (18 run now: 6 infeasible, 12 success; 0 resumed)" in captured.out
    assert "in this process" in captured.err
    assert main(["sweep", str(sweep), "--out", str(out), "-w", "1", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "resuming: 18 of 18" in captured.err and "0 run now" in captured.out

    assert main(["sweep-report", str(out)]) == 0
    captured = capsys.readouterr()
    rep = out / "report"
    for name in ("rate.png", "inter_transmission.png", "margin.png", "summary.csv", "summary.md"):
        assert (rep / name).stat().st_size > 0, name
    table = pd.read_csv(rep / "summary.csv")
    assert len(table) == 6 and table["runs"].sum() == 18
    assert list(table["failed"]) == [3, 3, 0, 0, 0, 0]
    assert (table["max V/Vd"].dropna() <= 1.0 + 1e-9).all()
    # necessary rate (Prop. III.2) depends on A and beta only: finite even where infeasible
    assert table["necessary rate"].notna().all()
    assert (table.loc[2:, "rate mean"] > table.loc[2:, "necessary rate"]).all()
    assert "necessary rate" in captured.out
    # no leftovers of the sweep itself; a rerun of the report keeps a user's file
    assert sorted(p.name for p in out.iterdir()) == [
        "environments.json",
        "report",
        "runs.parquet",
        "sweep.json",
        "transmissions.parquet",
    ]
    # every run names the numerical environment it ran in, kept in environments.json
    runs, _, manifest = load_results(out)
    (key,) = set(runs.loc[runs["status"] == "success", "environment"])
    blas = manifest["environments"][key]["blas"]
    assert blas and all(b["kernel"] and b["version"] for b in blas)
    (rep / "notes.txt").write_text("mine")
    assert main(["sweep-report", str(out), "-f", "svg"]) == 0
    assert (rep / "notes.txt").read_text() == "mine"
    assert (rep / "rate.svg").is_file()


def test_invalid_sweep_file_exits_2(write_sweep, tmp_path: Path, capsys):
    bad = write_sweep(SMALL.replace('"channel.pbar"', '"channel.nope"'))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "`channel.nope` is not a key" in capsys.readouterr().err


def test_report_of_a_non_sweep_folder_exits_2(tmp_path: Path, capsys):
    assert main(["sweep-report", str(tmp_path)]) == 2
    assert "not a sweep folder" in capsys.readouterr().err


def test_scheduler_local(write_sweep, tmp_path: Path, capsys):
    sweep = write_sweep(SMALL.replace("runs = 3", "runs = 1"))
    out = tmp_path / "o"
    args = ["sweep", str(sweep), "--out", str(out), "--scheduler", "local", "-w", "2"]
    assert main([*args, "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "Dask LocalCluster of 2 workers" in err
    try:
        import bokeh  # noqa: F401
    except ImportError:
        pass
    else:
        assert "Dask dashboard at http://127.0.0.1:" in err
    assert len(pd.read_parquet(out / "runs.parquet")) == 6


def test_scheduler_address(write_sweep, tmp_path: Path, capsys, dask_cluster):
    sweep = write_sweep(SMALL.replace("runs = 3", "runs = 1"))
    out = tmp_path / "o"
    addr = dask_cluster.scheduler_address
    assert addr.startswith("tcp://127.0.0.1:")
    assert main(["sweep", str(sweep), "--out", str(out), "--scheduler", addr, "--no-progress"]) == 0
    assert f"the Dask cluster at {addr} (2 worker threads)" in capsys.readouterr().err
    assert len(pd.read_parquet(out / "runs.parquet")) == 6


def test_unreachable_scheduler_exits_2(write_sweep, tmp_path: Path, capsys, monkeypatch):
    import socket

    import bitrate_etc.sweep.runner as runner

    monkeypatch.setattr(runner, "_CONNECT_TIMEOUT", "1s")

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = ["sweep", str(write_sweep()), "--out", str(tmp_path / "o"), "--no-progress"]
    assert main([*args, "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err


def test_ctrl_c_is_reported_once(write_sweep, tmp_path: Path, capsys, monkeypatch):
    import bitrate_etc.sweep as sweep_pkg

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_pkg, "run_sweep", interrupted)
    out = tmp_path / "out"
    rc = main(["sweep", str(write_sweep()), "--out", str(out), "-w", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 130
    assert err.count("interrupted") == 1, err
    assert "rerun the same command to resume" in err
