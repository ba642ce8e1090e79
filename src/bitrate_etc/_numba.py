"""Whether the package's compiled kernels may run, and whether they run now.

The kernels (:mod:`bitrate_etc._jit_kernels`, :mod:`bitrate_etc.coding._modal_kernels`)
compute what their numpy references compute, bit for bit, so that whether a run uses them
changes its speed only. numba compiles them at their first use after an installation (8
to 11 s) and keeps them on disk; a later process loads them in about 0.2 s. The
environment variable ``BITRATE_ETC_JIT`` (read at each call, so a test or a user can
switch them for the runs that follow) says when they run:

* ``0``: never (the reference alone);
* ``1``: always (compiled in this process at their first use if numba's cache lacks them);
* unset, or any other value: as soon as numba's cache on disk holds them for this machine
  and these sources (:func:`ready`). Until then the reference runs, and one background
  process (:func:`start_warming`, ``python -m bitrate_etc.warm_kernels``, niced) compiles
  them into numba's cache: the first command after an installation does not wait for the
  compiler, and the processes that follow (or the later runs of the same one) find them.
  A process that has spent :data:`JOIN_AFTER` s of CPU on the reference meanwhile (a long
  job) compiles them itself.

Each caller adds its own conditions (:func:`bitrate_etc.jit.enabled`: numba's BLAS
products equal numpy's)."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["available", "cached", "mode", "ready", "start_warming", "warm_lock"]

#: a background compilation not finished after this long (s) is taken for dead
WARM_STALE = 1800.0
#: how long (s) a negative :func:`ready` is kept before the cache is read again
RECHECK = 2.0
#: the CPU time (s) a process spends on the reference, from its first look at a cache
#: without the kernels, after which it compiles them itself rather than wait on: about
#: twice their compilation, so that a long job waits at most that long for them and a
#: short one never pays the compiler (the ski-rental rule)
JOIN_AFTER = 20.0

#: the owner of :func:`ready`'s answers in this process, by kernel module: a positive
#: answer is kept for the process's life (the kernels are then loaded at their first call),
#: a negative one (the time it was given) for :data:`RECHECK` seconds, and the process's
#: CPU time at the first negative one for the process's life
_READY: set[str] = set()
_MISSED: dict[str, float] = {}
_FIRST_MISS: dict[str, float] = {}


def mode() -> str:
    """``"0"``, ``"1"`` or ``"auto"``: ``BITRATE_ETC_JIT`` as the module docstring reads it."""
    value = os.environ.get("BITRATE_ETC_JIT", "auto")
    return value if value in ("0", "1") else "auto"


def available() -> bool:
    """numba imports and ``BITRATE_ETC_JIT`` is not ``0``."""
    if mode() == "0":
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def ready(kernels: ModuleType) -> bool:
    """Whether the kernel module ``kernels`` (its dispatchers called from Python,
    ``kernels.ENTRY_POINTS``) runs now: always with ``BITRATE_ETC_JIT=1``; otherwise once numba's
    disk cache holds each of them for this machine and these sources. When it does not,
    the background compilation is started (:func:`start_warming`) and ``False`` returned;
    ``True`` where no background compilation can be had, or once this process has spent
    :data:`JOIN_AFTER` s of CPU since it first found them missing (then the kernels compile
    here at their first use, as with ``1``)."""
    module = kernels.__name__
    if mode() == "1" or module in _READY:
        return True
    now = time.monotonic()
    if now - _MISSED.get(module, -math.inf) < RECHECK:
        return False
    first = _FIRST_MISS.setdefault(module, time.process_time())
    if (
        all(cached(d) for d in kernels.ENTRY_POINTS)
        or not start_warming()
        or time.process_time() - first > JOIN_AFTER
    ):
        _READY.add(module)
        _MISSED.pop(module, None)
        return True
    _MISSED[module] = now
    return False


def cached(dispatcher: Any) -> bool:
    """numba's disk cache holds a compilation of ``dispatcher`` that this machine and the
    function's present source can load (or it is loaded in this process already). Read
    through numba's cache objects (``numba.core.caching``, not a public interface): where
    they are not as expected, ``True`` (the kernels then compile at their first use)."""
    try:
        if dispatcher.signatures:
            return True
        cache = dispatcher._cache
        index = cache._cache_file._load_index()  # {} where stale (source changed) or absent
        codegen = dispatcher.targetctx.codegen()
        return any(cache._index_key(key[0], codegen) == key for key in index)
    except Exception:  # another numba's internals: behave as before
        return True


def warm_lock() -> Path:
    """The file that marks the background compilation of this installation's kernels (in
    the temporary folder, named after the package's folder, numba's and Python's versions):
    present while it runs; left with ``failed`` in it where it could not fill the cache."""
    import numba

    here = str(Path(__file__).resolve().parent)
    user = os.getuid() if hasattr(os, "getuid") else ""
    key = f"{here}|{numba.__version__}|{sys.version_info[:2]}|{user}"
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / f"bitrate_etc-kernels-{digest}.lock"


def start_warming() -> bool:
    """Make sure one background process compiles the kernels into numba's cache: start it
    (``python -m bitrate_etc.warm_kernels LOCK``) unless one is running (its lock file,
    :func:`warm_lock`, younger than :data:`WARM_STALE` and naming a process that exists).
    Returns whether the kernels can be waited for: ``False`` where a background process
    cannot be had (not POSIX, the lock cannot be written, the process does not start) or an
    earlier one failed."""
    if os.name != "posix":
        return False
    lock = warm_lock()
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    except FileExistsError:
        try:
            text = lock.read_text(encoding="utf-8")
            age = time.time() - lock.stat().st_mtime
        except FileNotFoundError:  # removed meanwhile: it finished
            return True
        except OSError:  # not ours to read
            return False
        if text.startswith("failed"):
            return False
        if age < WARM_STALE and _alive(text):
            return True  # running
        try:
            lock.unlink()  # a dead one's: start again
        except FileNotFoundError:
            pass
        except OSError:  # not ours to remove
            return False
        return start_warming()
    except OSError:
        return False
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(f"starting since {time.time():.0f}\n")
    # this package, whatever put it on this process's path
    paths = (str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", ""))
    path = os.pathsep.join(p for p in paths if p)
    env = dict(os.environ, BITRATE_ETC_JIT="1", PYTHONPATH=path)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "bitrate_etc.warm_kernels", str(lock)],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            # its own process group, so that a Ctrl-C at the terminal leaves it running; the
            # same session, so that its nice value ranks it below this process's work
            # (with the scheduler's autogroups, each session shares the CPU as one)
            process_group=0,
            close_fds=True,
        )
    except OSError:
        lock.write_text("failed: the process did not start\n", encoding="utf-8")
        return False
    lock.write_text(f"running pid {proc.pid} since {time.time():.0f}\n", encoding="utf-8")
    return True


def _alive(text: str) -> bool:
    """The process a lock's ``running pid P ...`` names still exists (a lock without a
    pid, just made, counts as alive)."""
    words = text.split()
    if len(words) < 3 or words[:2] != ["running", "pid"] or not words[2].isdigit():
        return True
    try:
        os.kill(int(words[2]), 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's: it exists
        return True
    return True
