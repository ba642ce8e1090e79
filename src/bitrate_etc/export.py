"""Writing results to files: atomically, in formats a user opens where they work.

* ``result.json`` — design, transmissions (with payload hex), summary, monitors, version, seed;
* ``trajectory.csv`` — ``t, phase, x1..xn, xhat1..xhatn, V, Vd, b, de, xe_inf``;
* ``transmissions.csv`` — one row per transmission;
* ``trajectory.nc`` (``netcdf``, xarray + h5netcdf) and ``result.mat`` (``mat``, scipy.io).

Floats are written in their shortest round-trip form (``repr``), so files reproduce
the computed numbers exactly. :func:`atomic_dir` makes a folder appear whole or not at all.
"""

from __future__ import annotations

import contextlib
import csv
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .result import SimulationResult, Transmission

__all__ = ["FORMATS", "atomic_dir", "write_simulation", "write_transmissions_csv"]

FORMATS = ("csv", "netcdf", "mat")


@contextlib.contextmanager
def atomic_dir(target: str | Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; on success it replaces ``target``.

    On any exception (KeyboardInterrupt included) the temporary folder is removed and
    ``target`` is left as it was: results appear whole or not at all.
    """
    target = Path(target)
    parent = target.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old: Path | None = None
    if target.exists():
        old = parent / f".{target.name}.old-{os.getpid()}"
        if old.exists():
            shutil.rmtree(old)
        os.replace(target, old)
    os.replace(tmp, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float | np.floating):
        return repr(float(v))
    return str(v)


def write_transmissions_csv(txs: Iterable[Transmission], path: str | Path) -> None:
    fields = list(Transmission.__dataclass_fields__)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(fields)
        for tx in txs:
            d = tx.to_dict()
            w.writerow([_fmt(d[f]) for f in fields])


def write_netcdf(result: SimulationResult, path: str | Path) -> None:
    import xarray as xr

    tr = result.trajectory
    n = tr.x.shape[1]
    txs = result.transmissions
    ds = xr.Dataset(
        {
            "x": (("row", "state"), tr.x),
            "xhat": (("row", "state"), tr.xhat),
            "V": ("row", tr.V),
            "Vd": ("row", tr.Vd),
            "b": ("row", tr.b),
            "de": ("row", tr.de),
            "xe_inf": ("row", tr.xe_inf),
            "phase": ("row", np.array(tr.phase, dtype="U4")),
            "tx_t": ("k", np.array([t.t for t in txs], dtype=float)),
            "tx_r": ("k", np.array([np.nan if t.r is None else t.r for t in txs], dtype=float)),
            "tx_p": ("k", np.array([t.p for t in txs], dtype=np.int64)),
            "tx_bits": ("k", np.array([t.bits for t in txs], dtype=np.int64)),
            "tx_reason": ("k", np.array([t.reason for t in txs], dtype="U11")),
        },
        coords={"t": ("row", tr.t), "state": np.arange(1, n + 1), "k": [t.k for t in txs]},
        attrs={
            "title": result.title,
            "status": result.status,
            "tool": "bitrate-etc",
            "seed": -1 if result.seed is None else int(result.seed),
        },
    )
    ds.to_netcdf(path, engine="h5netcdf")


def write_mat(result: SimulationResult, path: str | Path) -> None:
    from scipy.io import savemat

    tr = result.trajectory
    txs = result.transmissions
    savemat(
        str(path),
        {
            "t": tr.t,
            "phase": np.array(tr.phase, dtype=object),
            "x": tr.x,
            "xhat": tr.xhat,
            "V": tr.V,
            "Vd": tr.Vd,
            "b": tr.b,
            "de": tr.de,
            "xe_inf": tr.xe_inf,
            "tx_k": np.array([t.k for t in txs], dtype=float),
            "tx_t": np.array([t.t for t in txs], dtype=float),
            "tx_r": np.array([np.nan if t.r is None else t.r for t in txs], dtype=float),
            "tx_p": np.array([t.p for t in txs], dtype=float),
            "tx_bits": np.array([t.bits for t in txs], dtype=float),
            "P": result.design.P,
            "K": result.design.K,
        },
        do_compression=True,
    )


def write_simulation(
    result: SimulationResult,
    out: str | Path,
    formats: Iterable[str] = ("csv",),
    *,
    experiment_text: str | None = None,
) -> Path:
    """Write ``result.json``, ``trajectory.csv``, ``transmissions.csv`` (and the extra
    ``formats``) into ``out``, atomically. Returns the folder."""
    formats = tuple(formats)
    for f in formats:
        if f not in FORMATS:
            raise ValueError(f"unknown format {f!r}; choose from {FORMATS}")
    with atomic_dir(out) as tmp:
        result.to_json(tmp / "result.json")
        result.trajectory.to_csv(tmp / "trajectory.csv")
        write_transmissions_csv(result.transmissions, tmp / "transmissions.csv")
        if "netcdf" in formats:
            write_netcdf(result, tmp / "trajectory.nc")
        if "mat" in formats:
            write_mat(result, tmp / "result.mat")
        if experiment_text is not None:
            (tmp / "experiment.toml").write_text(experiment_text, encoding="utf-8")
    return Path(out)
