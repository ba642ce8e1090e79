"""The results folder of a sweep: atomic Parquet parts, resume, consolidated files.

Layout of ``DIR``::

    sweep.json              the manifest: the sweep spec, the base experiment, a fingerprint
    parts/tx-<part>.parquet transmissions of a finished task (written first)
    parts/runs-<part>.parquet rows of a finished task (written last: it commits the part)
    runs.parquet            one row per run, sorted by run_id   (when the sweep is complete)
    transmissions.parquet   one row per transmission, sorted by (run_id, k)

Every file is written to a temporary name in the same folder, flushed to disk and
renamed (``os.replace``), so a reader (or a killed writer) never sees half a file. A run
is done when its row is in a committed ``runs`` part or in ``runs.parquet``; a ``tx``
part without its ``runs`` part is the trace of a kill and is removed on resume. The
consolidated files are the union of ``runs.parquet`` and the parts, deduplicated by
``run_id``, so a kill during consolidation is harmless too.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

from .._version import __version__
from ..environment import environment_id
from ..errors import InvalidExperiment
from .spec import Kind, Sweep, canonical_json, column_kinds

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "ENVIRONMENTS",
    "SUMMARY_COLUMNS",
    "SweepStore",
    "load_results",
    "read_environments",
    "runs_schema",
    "transmissions_schema",
]

SUMMARY_COLUMNS: dict[str, pa.DataType] = {
    "count": pa.int64(),
    "total_bits": pa.int64(),
    "rate_bps": pa.float64(),
    "mean_inter_transmission": pa.float64(),
    "min_inter_transmission": pa.float64(),
    "max_performance_ratio": pa.float64(),
}

_ARROW: dict[Kind, pa.DataType] = {
    "bool": pa.bool_(),
    "int": pa.int64(),
    "float": pa.float64(),
    "str": pa.string(),
    "floats": pa.list_(pa.float64()),
    "json": pa.string(),
}

MANIFEST = "sweep.json"
#: the numerical environments the runs were computed in (Python, numpy, scipy, the BLAS and
#: its kernel, the CPU), by the key in each run's ``environment`` column
ENVIRONMENTS = "environments.json"
LOCK = ".lock"  # exists while a sweep writes to the folder
RUNS = "runs.parquet"
TRANSMISSIONS = "transmissions.parquet"


def runs_schema(kinds: dict[str, Kind]) -> pa.Schema:
    fields = [
        pa.field("run_id", pa.string(), nullable=False),
        pa.field("point", pa.int64()),
        pa.field("replicate", pa.int64()),
    ]
    fields += [pa.field(k, _ARROW[kind]) for k, kind in kinds.items()]
    fields += [
        pa.field("seed", pa.int64()),
        pa.field("status", pa.string()),
        pa.field("message", pa.string()),
        # infeasible: "parameter: rule"; a run: the monitors that failed (comma-separated)
        pa.field("reason", pa.string()),
        # the numerical environment the run was computed in: its key in ENVIRONMENTS
        pa.field("environment", pa.string()),
    ]
    fields += [pa.field(k, t) for k, t in SUMMARY_COLUMNS.items()]
    return pa.schema(fields)


def transmissions_schema() -> pa.Schema:
    return pa.schema(
        [
            pa.field("run_id", pa.string(), nullable=False),
            pa.field("k", pa.int64()),
            pa.field("t", pa.float64()),
            pa.field("r", pa.float64()),
            pa.field("p", pa.int64()),
            pa.field("bits", pa.int64()),
        ]
    )


def column_value(kind: Kind, value: Any) -> Any:
    """A parameter value as stored in its column."""
    if kind == "float":
        return float(value)
    if kind == "floats":
        return [float(v) for v in value]
    if kind == "json":
        return canonical_json(value)
    return value


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write_table(table: pa.Table, path: Path, *, fsync: bool = True) -> None:
    """Write ``table`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        pq.write_table(table, tmp, compression="zstd")
        if fsync:
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def atomic_write_text(text: str, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _read_tables(paths: list[Path], schema: pa.Schema) -> pa.Table:
    tables = [pq.read_table(p, schema=schema) for p in paths]
    if not tables:
        return schema.empty_table()
    return pa.concat_tables(tables)


@dataclass
class SweepStore:
    """A sweep's results folder, opened for writing (one writer at a time: a lock file)."""

    root: Path
    sweep: Sweep
    kinds: dict[str, Kind] = field(default_factory=dict)
    fsync: bool = True
    _lock: Any = None
    _parts_written: int = 0

    @classmethod
    def open(cls, root: str | Path, sweep: Sweep, *, fsync: bool = True) -> SweepStore:
        """Create or reopen ``root``; refuse a folder that holds a different sweep."""
        r = Path(root)
        r.mkdir(parents=True, exist_ok=True)
        store = cls(root=r, sweep=sweep, kinds=column_kinds(sweep), fsync=fsync)
        store._acquire_lock()
        try:
            store._check_manifest()
            store._clean()
        except BaseException:
            store.close()
            raise
        return store

    # ------------------------------------------------------------------ setup
    def _acquire_lock(self) -> None:
        path = self.root / LOCK
        for _ in range(100):
            fh = open(path, "a+")  # noqa: SIM115 - held until close()
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                fh.close()
                raise InvalidExperiment(
                    f"{self.root}: another sweep is writing to this folder (locked)",
                    parameter="out",
                ) from exc
            # close() removes the lock file: a lock taken on a file that was removed (or
            # replaced) meanwhile locks nothing another writer would see, so take it again
            try:
                same = os.stat(path).st_ino == os.fstat(fh.fileno()).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._lock = fh
                return
            fh.close()
        raise InvalidExperiment(f"{self.root}: cannot take the lock {path}", parameter="out")

    def close(self) -> None:
        """Release the lock and remove the lock file (while still holding the lock)."""
        if self._lock is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.root / LOCK)
            with contextlib.suppress(OSError):
                fcntl.flock(self._lock.fileno(), fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def manifest(self) -> dict[str, Any]:
        s = self.sweep
        return {
            "tool": "bitrate-etc",
            "version": __version__,
            "kind": "sweep",
            "fingerprint": s.fingerprint(),
            "source": s.source,
            "base_path": s.base_path,
            "n_runs": s.n_runs,
            "columns": self.kinds,
            "spec": s.spec.model_dump(mode="json"),
            "base": s.base.model_dump(mode="json", exclude_none=True),
        }

    def _check_manifest(self) -> None:
        path = self.root / MANIFEST
        if path.exists():
            try:
                old = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise InvalidExperiment(
                    f"{path}: not a readable sweep manifest ({exc})", parameter="out"
                ) from exc
            if old.get("fingerprint") != self.sweep.fingerprint():
                raise InvalidExperiment(
                    f"{self.root} holds the results of a different sweep (its sweep.json "
                    "differs in the sweep file or the base experiment); give another --out "
                    "or remove the folder",
                    parameter="out",
                )
            return
        atomic_write_text(json.dumps(self.manifest(), indent=1) + "\n", path)

    def _clean(self) -> None:
        """Remove temporary files and transmissions parts whose rows were never committed."""
        parts = self.root / "parts"
        for p in [*parts.glob(".*.tmp"), *self.root.glob(".*.tmp")]:
            with contextlib.suppress(OSError):
                p.unlink()
        committed = {p.name[len("runs-") :] for p in parts.glob("runs-*.parquet")}
        for p in parts.glob("tx-*.parquet"):
            if p.name[len("tx-") :] not in committed:
                with contextlib.suppress(OSError):
                    p.unlink()

    # ------------------------------------------------------------------ state
    def _run_parts(self) -> list[Path]:
        return sorted((self.root / "parts").glob("runs-*.parquet"))

    def done_ids(self) -> set[str]:
        """The run ids already stored (consolidated file and committed parts)."""
        done: set[str] = set()
        paths = self._run_parts()
        final = self.root / RUNS
        if final.exists():
            paths.append(final)
        for p in paths:
            done.update(pq.read_table(p, columns=["run_id"]).column("run_id").to_pylist())
        return done

    # ------------------------------------------------------------------ writing
    def write_part(
        self,
        rows: list[dict[str, Any]],
        tx: dict[str, list[Any]],
        environment: dict[str, Any] | None = None,
    ) -> str:
        """Store one finished task: the environment it ran in (kept in
        :data:`ENVIRONMENTS` under its key), its transmissions, then its rows (the commit)."""
        if environment is not None:
            self._keep_environment(environment)
        name = f"{os.getpid()}-{self._parts_written:06d}-{uuid.uuid4().hex[:8]}.parquet"
        self._parts_written += 1
        parts = self.root / "parts"
        parts.mkdir(exist_ok=True)
        if self.sweep.spec.run.keep_transmissions:
            tx_table = pa.table(tx, schema=transmissions_schema())
            atomic_write_table(tx_table, parts / f"tx-{name}", fsync=self.fsync)
        schema = runs_schema(self.kinds)
        columns: dict[str, list[Any]] = {f.name: [] for f in schema}
        for row in rows:
            for k in columns:
                columns[k].append(row.get(k))
        atomic_write_table(
            pa.table(columns, schema=schema), parts / f"runs-{name}", fsync=self.fsync
        )
        return name

    def _keep_environment(self, environment: dict[str, Any]) -> None:
        path = self.root / ENVIRONMENTS
        known = read_environments(self.root)
        key = environment_id(environment)
        if known.get(key) != environment:
            known[key] = environment
            atomic_write_text(json.dumps(known, indent=1, sort_keys=True) + "\n", path)

    def consolidate(self) -> tuple[int, int]:
        """Write ``runs.parquet`` and ``transmissions.parquet`` from everything stored.

        Returns the numbers of rows written. The parts are removed afterwards.
        """
        runs, tx = _load_tables(self.root, self.kinds, self.sweep.spec.run.keep_transmissions)
        if self.sweep.spec.run.keep_transmissions:
            atomic_write_table(tx, self.root / TRANSMISSIONS, fsync=self.fsync)
        atomic_write_table(runs, self.root / RUNS, fsync=self.fsync)
        _fsync_dir(self.root)
        for p in sorted((self.root / "parts").glob("*.parquet")):
            with contextlib.suppress(OSError):
                p.unlink()
        with contextlib.suppress(OSError):  # kept if anything else is in it
            (self.root / "parts").rmdir()
        return runs.num_rows, tx.num_rows


def _dedupe_sorted(table: pa.Table, keys: list[str]) -> pa.Table:
    """Sort by ``keys`` and keep the first row of each distinct key."""
    if table.num_rows == 0:
        return table
    table = table.sort_by([(k, "ascending") for k in keys])
    if table.group_by(keys).aggregate([]).num_rows == table.num_rows:
        return table  # the usual case, without a pass in Python
    cols = [table.column(k).to_pylist() for k in keys]
    keep = [0]
    for i in range(1, table.num_rows):
        if any(c[i] != c[i - 1] for c in cols):
            keep.append(i)
    if len(keep) == table.num_rows:
        return table
    return table.take(pa.array(keep, type=pa.int64()))


def _load_tables(
    root: Path, kinds: dict[str, Kind], keep_tx: bool = True
) -> tuple[pa.Table, pa.Table]:
    parts = root / "parts"
    run_parts = sorted(parts.glob("runs-*.parquet")) if parts.exists() else []
    schema = runs_schema(kinds)
    paths = list(run_parts)
    if (root / RUNS).exists():
        paths.insert(0, root / RUNS)
    runs = _dedupe_sorted(_read_tables(paths, schema), ["run_id"])
    tx_schema = transmissions_schema()
    if not keep_tx:
        return runs, tx_schema.empty_table()
    committed = {p.name[len("runs-") :] for p in run_parts}
    tx_paths = [
        parts / f"tx-{name}" for name in sorted(committed) if (parts / f"tx-{name}").exists()
    ]
    if (root / TRANSMISSIONS).exists():
        tx_paths.insert(0, root / TRANSMISSIONS)
    tx = _dedupe_sorted(_read_tables(tx_paths, tx_schema), ["run_id", "k"])
    return runs, tx


def read_environments(root: str | Path) -> dict[str, dict[str, Any]]:
    """The numerical environments a sweep folder's runs ran in, by key (empty if none)."""
    path = Path(root) / ENVIRONMENTS
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InvalidExperiment(
            f"{path}: not a readable list of environments ({exc})", parameter="out"
        ) from exc
    return dict(data)


def load_results(root: str | Path) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, Any]]:
    """The rows, the transmissions and the manifest of a sweep folder (complete or not).

    Reads the consolidated files and any committed parts (a sweep still running or
    interrupted), deduplicated by ``run_id``. The manifest's ``"environments"`` are the
    numerical environments of the runs, by the key of their ``environment`` column.
    """
    r = Path(root)
    path = r / MANIFEST
    if not path.exists():
        raise InvalidExperiment(f"{r}: not a sweep folder (no {MANIFEST})", parameter="dir")
    manifest = json.loads(path.read_text(encoding="utf-8"))
    kinds: dict[str, Kind] = manifest["columns"]
    keep_tx = bool(manifest["spec"].get("run", {}).get("keep_transmissions", True))
    runs, tx = _load_tables(r, kinds, keep_tx)
    manifest["environments"] = read_environments(r)
    return runs.to_pandas(), tx.to_pandas(), manifest
