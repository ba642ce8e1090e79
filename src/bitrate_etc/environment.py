"""The numerical environment that decides a trajectory's rounding.

Quantization amplifies a one-ulp difference about 2^p-fold per transmission, so after a
few events a trajectory depends on how the machine rounds: the BLAS library and the kernel
it runs (each CPU family gets its own SIMD paths), numpy and scipy, the CPU. Every result
records :func:`numerical_environment`, so that a user who finds two machines disagreeing
can tell why (docs/numerics.md, "What is reproducible where").
"""

from __future__ import annotations

import functools
import hashlib
import json
import platform
import sys
from pathlib import Path
from typing import Any

__all__ = ["cpu_model", "environment_id", "numerical_environment"]


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, the platform's word elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Model", "cpu model"):
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def numerical_environment() -> dict[str, Any]:
    """Python, numpy and scipy versions, every BLAS library loaded with its version and
    the kernel it runs (threadpoolctl), the CPU model, the operating system: a new dict
    at each call (see :func:`_environment_json` for when it is computed)."""
    return dict(json.loads(_environment_json()))


@functools.lru_cache(maxsize=1)
def _environment_json() -> str:
    """:func:`numerical_environment` as JSON, computed once per process and kept for its
    life (the one entry of this cache): the libraries a process has loaded and the CPU it
    runs on do not change while it runs. scipy.linalg is imported first, so that its BLAS
    is loaded and listed."""
    import numpy as np
    import scipy
    import scipy.linalg
    from threadpoolctl import threadpool_info

    blas = [
        {
            "library": str(d.get("internal_api", "")),
            "version": str(d.get("version") or ""),
            "kernel": str(d.get("architecture") or ""),
            "threading_layer": str(d.get("threading_layer") or ""),
            "file": Path(str(d.get("filepath", ""))).name,
        }
        for d in threadpool_info()
        if d.get("user_api") == "blas"
    ]
    # in a fixed order: the order the libraries were loaded in differs between processes
    blas.sort(key=lambda b: (b["library"], b["file"], b["version"]))
    env = {
        "python": platform.python_version(),
        "implementation": sys.implementation.name,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "blas": blas,
        "cpu": cpu_model(),
        "machine": platform.machine(),
        "system": f"{platform.system()} {platform.release()}",
    }
    return json.dumps(env, sort_keys=True)


def environment_id(env: dict[str, Any] | None = None) -> str:
    """A short digest of an environment (default: this process's), one per distinct
    environment: the key under which sweep stores keep the environments their runs ran in."""
    env = numerical_environment() if env is None else env
    text = json.dumps(env, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]
