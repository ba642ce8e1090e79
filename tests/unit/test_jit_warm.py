"""The compiled kernels' default (``BITRATE_ETC_JIT`` unset): where numba's disk cache lacks
them, a run takes the reference while one background process compiles them
(bitrate_etc._numba.ready, bitrate_etc.warm_kernels); the processes that follow use them,
with the same results. Each case runs in processes of its own, with an empty numba cache
and temporary folder (where the background process's lock file lives)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

from bitrate_etc import _numba

#: prints whether the kernels ran, whether numba compiled any in this process, the lock,
#: and the run's packets
PROBE = """
import json, sys
import bitrate_etc as be
from bitrate_etc import _numba, jit, _jit_kernels as K
from bitrate_etc.paper import scenario_path
r = be.simulate(be.load_experiment(scenario_path("inst-p12")), horizon=6.0)
lock = _numba.warm_lock()
print(json.dumps({
    "enabled": jit.enabled(),
    "compiled_here": sum(sum(d.stats.cache_misses.values()) for d in K.ENTRY_POINTS),
    "loaded": sum(sum(d.stats.cache_hits.values()) for d in K.ENTRY_POINTS),
    "lock": lock.read_text() if lock.exists() else None,
    "packets": [t.packet for t in r.transmissions],
}))
"""


def _env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "BITRATE_ETC_JIT"}
    env.update(NUMBA_CACHE_DIR=str(tmp_path / "numba"), TMPDIR=str(tmp_path / "tmp"), **extra)
    (tmp_path / "tmp").mkdir(exist_ok=True)
    return env


def _probe(env: dict[str, str]) -> dict[str, object]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True,
        timeout=300,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def _lock(tmp_path: Path) -> Path:
    locks = list((tmp_path / "tmp").glob("bitrate_etc-kernels-*.lock"))
    assert len(locks) <= 1
    return locks[0] if locks else tmp_path / "tmp" / "none"


@pytest.mark.skipif(os.name != "posix", reason="the background compilation is POSIX only")
def test_a_cold_cache_runs_the_reference_while_the_kernels_compile_in_the_background(
    tmp_path: Path,
) -> None:
    env = _env(tmp_path)
    first = _probe(env)
    assert first["enabled"] is False and first["compiled_here"] == 0 and first["loaded"] == 0
    assert str(first["lock"]).startswith("running")  # the background process was started
    lock = _lock(tmp_path)
    deadline = time.monotonic() + 600
    while lock.exists() and not lock.read_text().startswith("failed"):
        assert time.monotonic() < deadline, "the background compilation did not finish"
        time.sleep(0.5)
    assert not lock.exists(), lock.read_text()  # it removes its lock when the cache is full
    second = _probe(env)
    assert second["enabled"] is True and second["lock"] is None
    assert second["compiled_here"] == 0 and second["loaded"] > 0  # from the disk, no compiler
    assert second["packets"] == first["packets"]  # the same run, either way


@pytest.mark.skipif(os.name != "posix", reason="the background compilation is POSIX only")
def test_one_background_compilation_at_a_time(tmp_path: Path) -> None:
    """A lock of a running compilation: the process waits for it (the reference) and
    starts no other."""
    env = _env(tmp_path)
    code = "from bitrate_etc import _numba; print(_numba.warm_lock())"
    path = Path(
        subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        ).stdout.strip()
    )
    path.write_text("running since 0\n")
    probe = _probe(env)
    assert probe["enabled"] is False and probe["lock"] == "running since 0\n"


@pytest.mark.skipif(os.name != "posix", reason="the background compilation is POSIX only")
def test_the_lock_of_a_dead_compilation_is_taken_over(tmp_path: Path) -> None:
    """A lock naming a process that no longer exists (killed) does not hold the kernels
    back: the next process starts a compilation of its own, which SIGTERM stops (it then
    removes its lock, so that the process after it starts again)."""
    env = _env(tmp_path)
    gone = subprocess.Popen(["true"])
    gone.wait()
    code = (
        "import sys; from bitrate_etc import _numba, _jit_kernels as K; "
        "lock = _numba.warm_lock(); lock.write_text(f'running pid {sys.argv[1]} since 0'); "
        "print(_numba.ready(K)); print(lock.read_text())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(gone.pid)], env=env, capture_output=True, text=True,
        check=True,
    ).stdout.splitlines()  # fmt: skip
    assert out[0] == "False"  # a compilation runs: the reference meanwhile
    words = out[1].split()
    assert words[:2] == ["running", "pid"] and int(words[2]) != gone.pid
    pid = int(words[2])
    os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + 120
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        assert time.monotonic() < deadline, "the background compilation did not stop"
        time.sleep(0.2)


@pytest.mark.skipif(os.name != "posix", reason="the background compilation is POSIX only")
def test_a_failed_background_compilation_falls_back_to_compiling_in_the_process(
    tmp_path: Path,
) -> None:
    """Where an earlier background compilation could not fill the cache (its lock says
    ``failed``), the kernels run, compiled in the process at their first use (as with
    ``BITRATE_ETC_JIT=1``), and no other background process is started."""
    env = _env(tmp_path)
    code = (
        "from bitrate_etc import _numba, _jit_kernels as K; lock = _numba.warm_lock(); "
        "lock.write_text('failed: a test'); "
        "print(_numba.ready(K), lock.read_text())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[0] == "True" and " ".join(out[1:]) == "failed: a test"


def test_the_switch_reads_0_1_and_the_default(monkeypatch: pytest.MonkeyPatch) -> None:
    for value, expected in (("0", "0"), ("1", "1"), ("auto", "auto"), ("yes", "auto")):
        monkeypatch.setenv("BITRATE_ETC_JIT", value)
        assert _numba.mode() == expected
    monkeypatch.delenv("BITRATE_ETC_JIT")
    assert _numba.mode() == "auto"
    monkeypatch.setenv("BITRATE_ETC_JIT", "1")
    assert _numba.ready(types.ModuleType("anything"))  # 1: always, without asking the cache
    monkeypatch.setenv("BITRATE_ETC_JIT", "0")
    assert not _numba.available()


@pytest.mark.skipif(os.name != "posix", reason="the background compilation is POSIX only")
def test_a_long_job_compiles_the_kernels_itself_after_join_after(tmp_path: Path) -> None:
    """While a background compilation runs, a process takes the reference; once it has
    spent JOIN_AFTER s of CPU on it (a long job), it compiles the kernels itself."""
    env = _env(tmp_path)
    (tmp_path / "kern.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x + 1.0\n\n"
        "ENTRY_POINTS = (f,)\n"
    )
    code = (
        "import sys, time; sys.path.insert(0, sys.argv[1]); import kern\n"
        "from bitrate_etc import _numba\n"
        "_numba.warm_lock().write_text('running since 0')\n"
        "_numba.RECHECK, _numba.JOIN_AFTER = 0.0, 0.05\n"
        "first = _numba.ready(kern)\n"
        "t = time.process_time()\n"
        "while time.process_time() - t < 0.1: pass\n"
        "print(first, _numba.ready(kern), _numba.warm_lock().read_text())\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)], env=env, capture_output=True, text=True,
        check=True,
    ).stdout.split()  # fmt: skip
    assert out[:2] == ["False", "True"] and " ".join(out[2:]) == "running since 0"
