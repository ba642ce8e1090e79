"""Writing results to files: atomically, in formats a user opens where they work.

* ``result.json`` — design, transmissions (with payload hex), summary, monitors, version, seed;
* ``trajectory.csv`` — ``t, phase, x1..xn, xhat1..xhatn, V, Vd, b, de, xe_inf, N``;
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
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from .build import build_design
from .channel import ConstantDelay, Instantaneous, RateLimited
from .errors import InvalidExperiment, OutputExists
from .plant import Plant
from .plots import STANDARD
from .result import Monitor, SimulationResult, Status, Summary, Trajectory, Transmission

__all__ = [
    "FORMATS",
    "SIMULATION_FILES",
    "atomic_dir",
    "figure_owned",
    "is_figure_dir",
    "is_simulation_dir",
    "load_simulation",
    "simulation_owned",
    "write_simulation",
    "write_transmissions_csv",
]

FORMATS = ("csv", "netcdf", "mat")


#: Which files of an output folder a command owns, by their path relative to the folder.
Owned = Callable[[PurePosixPath], bool]

#: the files :func:`write_simulation` writes (any of them, depending on the formats)
SIMULATION_FILES = frozenset(
    {"result.json", "trajectory.csv", "transmissions.csv", "trajectory.nc", "result.mat"}
    | {"experiment.toml"}
)
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


@contextlib.contextmanager
def atomic_dir(
    target: str | Path,
    *,
    owned: Owned,
    replaces: Callable[[Path], bool] | None = None,
) -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; on success its files move into ``target``.

    On any exception (KeyboardInterrupt included) the temporary folder is removed and
    ``target`` is left as it was: nothing is half-written. A new ``target`` appears whole
    (one rename). Into an existing one the files are moved one by one, each atomically,
    after all of them were written: the files written now replace their previous
    versions, files that ``owned`` claims and that were not written again (the output of
    an earlier run, e.g. a format not asked for this time) are removed, and every other
    file (a user's notes, say) is kept.

    An existing non-empty ``target`` is used only if ``replaces(target)`` says it is an
    output of ours (by default: it holds a file that ``owned`` claims); anything else raises
    :class:`~bitrate_etc.errors.OutputExists` before anything is written.
    """
    target = Path(target).resolve()
    _check_replaceable(target, replaces, owned)
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=parent))
    try:
        yield tmp
        if not target.exists():
            os.replace(tmp, target)
            return
        _merge(tmp, target, owned)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(tmp, ignore_errors=True)


def _files(root: Path) -> set[PurePosixPath]:
    return {
        PurePosixPath(p.relative_to(root).as_posix())
        for p in root.rglob("*")
        if p.is_file() or p.is_symlink()
    }


def _merge(tmp: Path, target: Path, owned: Owned) -> None:
    """Move the files of ``tmp`` into ``target``; remove the stale files ``owned`` claims."""
    new = _files(tmp)
    for rel in new:  # refuse before moving anything: a folder of the user's in the way
        dest = target / rel
        if dest.is_dir() and not dest.is_symlink():
            raise OutputExists(
                f"{dest} is a folder where bitrate-etc writes a file; move it away or choose "
                "another --out",
                parameter="--out",
            )
    emptied: set[Path] = set()
    for rel in sorted(_files(target) - new):
        if owned(rel):
            (target / rel).unlink()
            emptied.add((target / rel).parent)
    for rel in sorted(new):
        dest = target / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / rel, dest)
    for folder in sorted(emptied, key=lambda p: len(p.parts), reverse=True):
        while folder != target and folder.is_dir() and next(folder.iterdir(), None) is None:
            folder.rmdir()
            folder = folder.parent


def _check_replaceable(target: Path, replaces: Callable[[Path], bool] | None, owned: Owned) -> None:
    if not target.exists() and not target.is_symlink():
        return
    if not target.is_dir() or target.is_symlink():
        raise OutputExists(
            f"output folder {target} exists and is not a folder; choose another --out",
            parameter="--out",
        )
    if next(target.iterdir(), None) is None:
        return
    ours = replaces(target) if replaces is not None else any(owned(r) for r in _files(target))
    if not ours:
        raise OutputExists(
            f"output folder {target} exists and does not look like a bitrate-etc output; "
            "refusing to write into it (choose another --out)",
            parameter="--out",
        )


def simulation_owned(rel: PurePosixPath) -> bool:
    """The files of a ``simulate --out`` folder: :data:`SIMULATION_FILES` and the standard
    figures in ``figures/`` (``--plot``, or ``bitrate-etc plot``)."""
    if len(rel.parts) == 1:
        return rel.name in SIMULATION_FILES
    return len(rel.parts) == 2 and rel.parts[0] == "figures" and figure_owned(rel.name)


def figure_owned(name: str) -> bool:
    """A standard figure of :func:`bitrate_etc.plots.save_standard_figures` (``V.png`` ...)."""
    stem, dot, suffix = name.rpartition(".")
    return bool(dot) and stem in STANDARD and f".{suffix}" in FIGURE_SUFFIXES


def is_simulation_dir(folder: Path) -> bool:
    """A folder :func:`write_simulation` wrote (it holds ``result.json``)."""
    return (folder / "result.json").is_file()


def is_figure_dir(folder: Path) -> bool:
    """A folder that holds a standard figure (``V.png``, ``overview.pdf`` ...)."""
    return any(p.is_file() and figure_owned(p.name) for p in folder.iterdir())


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
            **({} if tr.N is None else {"N": ("row", tr.N)}),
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
            "status": str(result.status),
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
            **({} if tr.N is None else {"N": tr.N}),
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
    extra: Callable[[Path], object] | None = None,
) -> Path:
    """Write ``result.json``, ``trajectory.csv``, ``transmissions.csv`` (and the extra
    ``formats``) into ``out``, atomically. Returns the folder.

    ``extra(tmp)`` is called on the temporary folder before it is renamed to ``out``
    (e.g. to draw figures into it), so that its files, too, appear whole or not at all.
    """
    formats = tuple(formats)
    for f in formats:
        if f not in FORMATS:
            raise ValueError(f"unknown format {f!r}; choose from {FORMATS}")
    with atomic_dir(out, owned=simulation_owned, replaces=is_simulation_dir) as tmp:
        result.to_json(tmp / "result.json")
        result.trajectory.to_csv(tmp / "trajectory.csv")
        write_transmissions_csv(result.transmissions, tmp / "transmissions.csv")
        if "netcdf" in formats:
            write_netcdf(result, tmp / "trajectory.nc")
        if "mat" in formats:
            write_mat(result, tmp / "result.mat")
        if experiment_text is not None:
            (tmp / "experiment.toml").write_text(experiment_text, encoding="utf-8")
        if extra is not None:
            extra(tmp)
    return Path(out)


# ============================================================================ reading


def _unjson(v: Any) -> Any:
    """Undo :func:`bitrate_etc.result._jsonable` for floats written as strings."""
    if v == "inf":
        return float("inf")
    if v == "-inf":
        return float("-inf")
    return v


def _float(v: Any) -> float:
    v = _unjson(v)
    return float("nan") if v is None else float(v)


def _design_from_dict(d: dict[str, Any], source: str) -> Any:
    """Rebuild the :class:`~bitrate_etc.design.Design` that ``design.to_dict()`` wrote."""
    ch = d["channel"]
    kind = ch.get("kind")
    channel: Any
    if kind == "instantaneous":
        channel = Instantaneous()
    elif kind == "constant":
        channel = ConstantDelay(float(ch["delay"]))
    elif kind == "rate":
        channel = RateLimited(
            rate_bps=float(ch["rate_bps"]),
            n=int(ch["n"]),
            latency=float(ch["latency"]),
            overhead_bits=int(ch.get("overhead_bits", 0)),
        )
    else:
        raise InvalidExperiment(f"{source}: unknown channel kind {kind!r}", parameter="channel")
    return build_design(
        Plant(np.asarray(d["A"], dtype=float), np.asarray(d["B"], dtype=float)),
        d["K"],
        d["Q"],
        x0=d["x0"],
        xhat0=d["xhat0"],
        de0=float(d["de0"]),
        Vd0=float(d["Vd0"]),
        t0=float(d["t0"]),
        beta=float(d["beta"]),
        a=float(d["a"]),
        sigma=float(d["sigma"]),
        V0=float(d["V0"]),
        nu=float(d["nu"]),
        pbar=int(d["pbar"]),
        T=float(d["T"]),
        T_M=float(d["T_M"]),
        channel=channel,
        trigger=d["trigger"],
        title=d.get("title", ""),
        strict=False,
    )


def _read_trajectory(path: Path) -> Trajectory:
    with open(path, encoding="utf-8", newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise InvalidExperiment(f"{path}: empty file", parameter="trajectory.csv")
    head, body = rows[0], rows[1:]
    col = {name: i for i, name in enumerate(head)}
    needed = ["t", "phase", "V", "Vd", "b", "de", "xe_inf"]
    missing = [c for c in needed if c not in col]
    if missing:
        raise InvalidExperiment(
            f"{path}: missing column(s) {', '.join(missing)}", parameter="trajectory.csv"
        )
    n = sum(1 for c in head if c.startswith("x") and c[1:].isdigit())

    def column(name: str) -> np.ndarray:
        i = col[name]
        return np.array([float(r[i]) for r in body], dtype=float)

    def block(prefix: str) -> np.ndarray:
        if n == 0:
            return np.zeros((len(body), 0))
        return np.column_stack([column(f"{prefix}{j + 1}") for j in range(n)])

    return Trajectory(
        t=column("t"),
        phase=tuple(r[col["phase"]] for r in body),
        x=block("x"),
        xhat=block("xhat"),
        V=column("V"),
        Vd=column("Vd"),
        b=column("b"),
        de=column("de"),
        xe_inf=column("xe_inf"),
        N=column("N") if "N" in col else None,
    )


def load_simulation(folder: str | Path) -> SimulationResult:
    """Read back what :func:`write_simulation` wrote (``result.json`` + ``trajectory.csv``).

    The design is rebuilt from its constants in ``result.json`` (no checks enforced);
    received packet bytes are not restored. Raises
    :class:`~bitrate_etc.errors.InvalidExperiment` for a folder that is not a result.
    """
    import json

    folder = Path(folder)
    rj, tc = folder / "result.json", folder / "trajectory.csv"
    for p in (rj, tc):
        if not p.is_file():
            raise InvalidExperiment(
                f"{folder}: not a simulation output folder ({p.name} is missing; "
                "write one with `bitrate-etc simulate EXPERIMENT --out DIR`)",
                parameter="DIR",
            )
    try:
        data = json.loads(rj.read_text(encoding="utf-8"))
        design = _design_from_dict(data["design"], str(rj))
        fields = Transmission.__dataclass_fields__
        txs = tuple(
            Transmission(**{k: _unjson(v) for k, v in tx.items() if k in fields})
            for tx in data["transmissions"]
        )
        monitors = tuple(
            Monitor(
                **{
                    **m,
                    "worst": _float(m["worst"]),
                    "limit": _float(m["limit"]),
                    "tolerance": _float(m["tolerance"]),
                }
            )
            for m in data["monitors"]
        )
        sfields = Summary.__dataclass_fields__
        sdata: dict[str, Any] = {
            k: (_float(v) if sfields[k].type == "float" else _unjson(v))
            for k, v in data["summary"].items()
            if k in sfields
        }
        summary = Summary(**sdata)
        trajectory = _read_trajectory(tc)
        return SimulationResult(
            design=design,
            transmissions=txs,
            trajectory=trajectory,
            monitors=monitors,
            summary=summary,
            status=Status(data["status"]),
            message=data["message"],
            horizon=float(data["horizon"]),
            seed=data.get("seed"),
            disturbance=data.get("disturbance", {}),
            flow=data.get("flow", "exact"),
            policy=data.get("policy", ""),
            title=data.get("title", ""),
            event_rtol=float(data.get("event_rtol", 1e-12)),
            sensor_period=data.get("sensor_period"),
            environment=data.get("environment", {}),  # the machine that ran it
        )
    except InvalidExperiment:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise InvalidExperiment(
            f"{folder}: cannot read the simulation output: {type(exc).__name__}: {exc}",
            parameter="DIR",
        ) from exc
