"""A sweep killed with SIGKILL part-way and started again ends with the same rows.

The sweep runs in a subprocess through the CLI (``main()`` via ``python -c``) in its own
process group, so that SIGKILL reaches the parent and its worker processes at once.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
from sweep_support import assert_same_rows

from bitrate_etc.sweep import load_sweep, run_sweep

KILL = """
title = "kill test"
base = "paper:inst-p12"
[grid]
"channel.pbar" = [12, 20]
"performance.beta_fraction" = [0.5, 0.8]
[monte_carlo]
runs = 12
seed = 11
[monte_carlo.sample]
"initial.x0" = { sphere = 7.2 }
[run]
horizon = 20.0
output_grid = 50
"""

CMD = "import sys; from bitrate_etc.cli import main; sys.exit(main(sys.argv[1:]))"


def _start(sweep: Path, out: Path, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [
            sys.executable,
            "-c",
            CMD,
            "sweep",
            str(sweep),
            "--out",
            str(out),
            "--no-progress",
            "--batch-size",
            "2",
            *extra,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
        env=os.environ.copy(),
    )


def _kill(proc: subprocess.Popen[bytes]) -> None:
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, at once
    proc.wait(timeout=30)


def _parts(out: Path) -> int:
    return len(list((out / "parts").glob("runs-*.parquet"))) if (out / "parts").exists() else 0


def test_sigkill_and_resume(tmp_path: Path):
    sweep = tmp_path / "kill.toml"
    sweep.write_text(KILL, encoding="utf-8")
    ref = tmp_path / "ref"
    run_sweep(load_sweep(sweep), ref)  # uninterrupted, in this process
    out = tmp_path / "out"

    # 1. killed once three parts are committed (process pool of 2 workers)
    proc = _start(sweep, out, "--workers", "2")
    deadline = time.monotonic() + 60
    while _parts(out) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, "the sweep ended before it could be killed"
    _kill(proc)
    assert not (out / "runs.parquet").exists()
    stored = sum(pq.read_table(p).num_rows for p in (out / "parts").glob("runs-*.parquet"))
    assert 0 < stored < 48

    # 2. restarted and killed again at once, at whatever moment it has reached
    proc = _start(sweep, out, "--workers", "1")
    time.sleep(0.8)
    if proc.poll() is None:
        _kill(proc)

    # 3. restarted and left to finish
    proc = _start(sweep, out, "--workers", "2")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()
    assert b"resuming" in err
    assert_same_rows(ref, out)
    assert pq.read_table(out / "runs.parquet").num_rows == 48
