"""Running a sweep: batching, executors (in-process, process pool, Dask), progress.

:func:`run_sweep` takes any :class:`concurrent.futures.Executor` (or a
``distributed.Client``); :func:`open_executor` builds the usual ones: in-process for
one worker, a local process pool with one BLAS thread per worker, a Dask
``LocalCluster``, or a client of an existing Dask scheduler.

Runs are grouped into tasks of about ``target_task_seconds`` (measured as the sweep
goes), so that scheduling does not dominate; every finished task is written as one
atomic part (:mod:`.store`), so an interrupted sweep resumes where it stopped.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..calculator import PlantParts
from ..environment import environment_id, numerical_environment
from ..errors import BitrateEtcError, InfeasibleDesign, InvalidExperiment
from ..experiment import Experiment
from ..loop import simulate
from .spec import Kind, Run, Sweep, expand_runs
from .store import SweepStore, column_value

__all__ = [
    "BatchResult",
    "ExecutorHandle",
    "SweepOutcome",
    "execute_batch",
    "limit_blas_threads",
    "open_executor",
    "run_sweep",
]

_BLAS_LIMITED = False
_CONNECT_TIMEOUT = "20s"  # to reach an existing Dask scheduler
MIN_TASK_SECONDS = 0.1  # tasks shorter than this are dominated by scheduling


def limit_blas_threads() -> None:
    """One BLAS/OpenMP thread in this process (threadpoolctl), once per process.

    Several worker processes each running a multi-threaded BLAS on small matrices
    oversubscribe the cores and run slower than one.
    """
    global _BLAS_LIMITED
    if _BLAS_LIMITED:
        return
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1)
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        pass
    _BLAS_LIMITED = True


def blas_thread_counts() -> list[int]:
    """The thread counts of the BLAS / OpenMP libraries loaded in this process."""
    from threadpoolctl import threadpool_info

    return [int(d["num_threads"]) for d in threadpool_info()]


def _worker_init() -> None:
    # Ctrl-C is the parent's to handle (it stops submitting and keeps what is stored).
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    limit_blas_threads()


# ============================================================================ one task
@dataclass
class BatchResult:
    """What a task returns: one row per run, the transmissions, the compute time."""

    rows: list[dict[str, Any]]
    tx: dict[str, list[Any]]
    seconds: float  # wall time of the task
    pid: int = 0
    simulate_seconds: float = 0.0  # of which inside simulate()
    #: the numerical environment the task ran in (each row names it by its key)
    environment: dict[str, Any] | None = None


_NAN = float("nan")


def _failed_row(status: str, message: str, reason: str) -> dict[str, Any]:
    return {
        "status": status,
        "message": message,
        "reason": reason,
        "count": None,
        "total_bits": None,
        "rate_bps": _NAN,
        "mean_inter_transmission": _NAN,
        "min_inter_transmission": _NAN,
        "max_performance_ratio": _NAN,
    }


def _rejection(exc: InfeasibleDesign) -> str:
    """What the design calculator refused: the parameter and the rule."""
    return f"{exc.parameter or '?'}: {exc.rule or '?'}"


def _one_run(
    base: Experiment,
    params: dict[str, Any],
    seed: int,
    settings: dict[str, Any],
    tx: dict[str, list[Any]],
    run_id: str,
    clock: list[float],
    parts: PlantParts,
) -> dict[str, Any]:
    try:
        exp = base.with_updates(params) if params else base
        sim_seed = None if exp.simulation.seed is not None else seed
        t0 = time.perf_counter()
        try:
            result = simulate(
                exp,
                grid=settings["output_grid"],
                horizon=settings["horizon"],
                seed=sim_seed,
                parts=parts,
            )
        finally:
            clock[0] += time.perf_counter() - t0
    except InfeasibleDesign as exc:
        return _failed_row("infeasible", str(exc), _rejection(exc))
    except InvalidExperiment as exc:
        return _failed_row("invalid", str(exc), exc.parameter or "")
    except BitrateEtcError as exc:
        return _failed_row("error", f"{type(exc).__name__}: {exc}", type(exc).__name__)
    except Exception as exc:  # a bug; a failed run is a row, never the end of the sweep
        return _failed_row("internal_error", f"{type(exc).__name__}: {exc}", type(exc).__name__)
    s = result.summary
    if settings["keep_transmissions"]:
        for t in result.transmissions:
            tx["run_id"].append(run_id)
            tx["k"].append(int(t.k))
            tx["t"].append(float(t.t))
            tx["r"].append(_NAN if t.r is None else float(t.r))
            tx["p"].append(int(t.p))
            tx["bits"].append(int(t.bits))
    return {
        "status": str(result.status),
        "message": result.message,
        "reason": ",".join(m.name for m in result.monitors if not m.ok),
        "count": int(s.count),
        "total_bits": int(s.total_bits),
        "rate_bps": float(s.rate_bps),
        "mean_inter_transmission": float(s.mean_inter_transmission),
        "min_inter_transmission": float(s.min_inter_transmission),
        "max_performance_ratio": float(s.max_performance_ratio),
    }


def execute_batch(
    base: Experiment,
    runs: Sequence[tuple[str, int, int, int, dict[str, Any]]],
    settings: dict[str, Any],
    kinds: dict[str, Kind],
) -> BatchResult:
    """Run a task: ``runs`` are ``(run_id, point, replicate, seed, params)`` tuples.

    Importable by name, so that process pools and Dask workers can run it (they need
    bitrate-etc installed, or on their ``PYTHONPATH``).
    """
    limit_blas_threads()
    t0 = time.perf_counter()
    environment = numerical_environment()
    environment_key = environment_id(environment)
    rows: list[dict[str, Any]] = []
    tx: dict[str, list[Any]] = {k: [] for k in ("run_id", "k", "t", "r", "p", "bits")}
    clock = [0.0]
    parts = PlantParts()  # the task's runs of one plant share its plant-level design part
    for run_id, point, replicate, seed, params in runs:
        row: dict[str, Any] = {"run_id": run_id, "point": point, "replicate": replicate}
        for key, kind in kinds.items():
            row[key] = column_value(kind, params[key])
        row["seed"] = seed
        row.update(_one_run(base, params, seed, settings, tx, run_id, clock, parts))
        row["environment"] = environment_key
        rows.append(row)
    return BatchResult(
        rows, tx, time.perf_counter() - t0, os.getpid(), clock[0], environment=environment
    )


# ============================================================================ executors
@dataclass
class ExecutorHandle:
    """An executor, how many tasks it runs at once, and how to restart it if broken."""

    executor: Executor | None  # None: run in this process
    slots: int
    description: str
    restart: Callable[[], Executor] | None = None
    dashboard: str | None = None
    _closers: list[Callable[[], object]] = field(default_factory=list)

    def close(self) -> None:
        for f in reversed(self._closers):
            with contextlib.suppress(Exception):
                f()
        self._closers.clear()


def _process_pool(workers: int) -> ProcessPoolExecutor:
    if sys.platform.startswith("linux"):
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["bitrate_etc.sweep.runner", "bitrate_etc.loop"])
    else:  # pragma: no cover - macOS, Windows
        ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    pool.submit(_noop)  # start the workers now, while the caller prepares the sweep
    return pool


def _noop() -> None:
    return None


def _dask_client_executor(client: Any) -> tuple[Executor, int]:
    nthreads = client.nthreads()
    slots = max(1, sum(nthreads.values())) if nthreads else 1
    return client.get_executor(pure=False), slots


@contextlib.contextmanager
def open_executor(
    workers: int | None = None, scheduler: str | None = None
) -> Iterator[ExecutorHandle]:
    """The executor of ``bitrate-etc sweep``: ``--workers`` and ``--scheduler``.

    * no scheduler, ``workers == 1``: in this process;
    * no scheduler: a process pool of ``workers`` (default: the cores) processes;
    * ``scheduler = "local"``: a Dask ``LocalCluster`` of ``workers`` processes, one
      thread each (dashboard on 127.0.0.1, address in ``handle.dashboard``);
    * ``scheduler = "tcp://host:8786"`` (any Dask address): that cluster's workers.
    """
    cores = os.cpu_count() or 1
    if scheduler is None:
        n = cores if workers is None else workers
        if n < 1:
            raise InvalidExperiment(f"`--workers` = {n} must be at least 1", parameter="workers")
        if n == 1:
            yield ExecutorHandle(None, 1, "in this process")
            return
        holder: dict[str, ProcessPoolExecutor] = {"pool": _process_pool(n)}

        def restart() -> Executor:
            holder["pool"].shutdown(wait=False, cancel_futures=True)
            holder["pool"] = _process_pool(n)
            return holder["pool"]

        handle = ExecutorHandle(
            holder["pool"], n, f"a process pool of {n} workers on this machine", restart
        )
        handle._closers.append(lambda: holder["pool"].shutdown(wait=True, cancel_futures=True))
        try:
            yield handle
        finally:
            handle.close()
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - dask is an extra
        raise InvalidExperiment(
            "`--scheduler` needs Dask: pip install 'bitrate-etc[dask]'", parameter="scheduler"
        ) from exc
    if scheduler == "local":
        n = cores if workers is None else workers
        if n < 1:
            raise InvalidExperiment(f"`--workers` = {n} must be at least 1", parameter="workers")
        try:
            import bokeh  # noqa: F401

            dash: str | None = "127.0.0.1:0"
        except ImportError:
            dash = None
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=dash if dash is not None else ":0",
        )
        client = Client(cluster)
        ex, slots = _dask_client_executor(client)
        link = client.dashboard_link if dash is not None else None
        handle = ExecutorHandle(
            ex,
            slots,
            f"a Dask LocalCluster of {n} workers ({cluster.scheduler_address})",
            dashboard=link,
        )
        handle._closers += [lambda: cluster.close(), lambda: client.close()]
    else:
        try:
            client = Client(scheduler, timeout=_CONNECT_TIMEOUT)
        except OSError as exc:
            raise InvalidExperiment(
                f"`--scheduler` = {scheduler!r}: cannot reach the Dask scheduler ({exc})",
                parameter="scheduler",
            ) from exc
        ex, slots = _dask_client_executor(client)
        handle = ExecutorHandle(
            ex,
            slots,
            f"the Dask cluster at {scheduler} ({slots} worker threads)",
            dashboard=client.dashboard_link,
        )
        handle._closers.append(client.close)
    try:
        yield handle
    finally:
        handle.close()


# ============================================================================ the sweep
@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did."""

    out: Path
    total: int  # runs in the sweep
    resumed: int  # runs found done in the folder
    ran: int  # runs computed now
    statuses: dict[str, int]  # of the runs computed now
    seconds: float  # wall time of this call
    compute_seconds: float  # time spent inside the runs' tasks (sum over tasks)
    simulate_seconds: float  # of which inside simulate() (sum over runs)
    tasks: int
    rows: int  # rows of runs.parquet
    transmissions: int  # rows of transmissions.parquet


ProgressCallback = Callable[[int], None]


def _payload(run: Run) -> tuple[str, int, int, int, dict[str, Any]]:
    return (run.run_id, run.point, run.replicate, run.seed, run.params)


def _settings(sweep: Sweep) -> dict[str, Any]:
    r = sweep.spec.run
    return {
        "output_grid": r.output_grid,
        "horizon": r.horizon,
        "keep_transmissions": r.keep_transmissions,
    }


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    executor: Executor | Any | None = None,
    slots: int | None = None,
    batch_size: int | None = None,
    target_task_seconds: float = 1.0,
    progress: ProgressCallback | None = None,
    on_start: Callable[[int, int], None] | None = None,
    fsync: bool = True,
) -> SweepOutcome:
    """Run every run of ``sweep`` not yet in ``out``, and consolidate the results.

    Parameters
    ----------
    executor : any :class:`concurrent.futures.Executor` (a ``ProcessPoolExecutor``, a
        ``distributed.Client``'s ``get_executor()``, or a ``distributed.Client`` itself),
        or the :class:`ExecutorHandle` of :func:`open_executor` (then a broken process
        pool is restarted); ``None`` runs in this process.
    slots : tasks the executor runs at once (default: guessed from it); twice as many are
        kept in flight.
    batch_size : runs per task; default: enough runs for ``target_task_seconds``, from
        the measured time per run, and at least four tasks per slot when the sweep allows.
    progress : called with the number of runs just finished.
    on_start : called once with ``(total, already_done)`` before running.
    """
    t_start = time.perf_counter()
    restart: Callable[[], Executor] | None = None
    if isinstance(executor, ExecutorHandle):
        handle = executor
        executor, slots, restart = handle.executor, slots or handle.slots, handle.restart
    if (
        executor is not None
        and hasattr(executor, "get_executor")
        and not isinstance(executor, Executor)
    ):
        ex, guessed = _dask_client_executor(executor)
        executor, slots = ex, slots or guessed
    if slots is None:
        slots = int(getattr(executor, "_max_workers", 0) or (os.cpu_count() or 1))
        if executor is None:
            slots = 1
    runs = expand_runs(sweep)
    settings = _settings(sweep)
    statuses: dict[str, int] = {}
    compute = 0.0
    in_simulate = 0.0
    tasks = 0
    with SweepStore.open(out, sweep, fsync=fsync) as store:
        kinds = store.kinds
        done = store.done_ids()
        pending = deque(r for r in runs if r.run_id not in done)
        resumed = len(runs) - len(pending)
        if on_start is not None:
            on_start(len(runs), resumed)
        ran = 0
        per_run = [0.0, 0]  # seconds, runs measured

        def store_batch(res: BatchResult) -> None:
            nonlocal compute, in_simulate, tasks, ran
            store.write_part(res.rows, res.tx, res.environment)
            compute += res.seconds
            in_simulate += res.simulate_seconds
            tasks += 1
            ran += len(res.rows)
            per_run[0] += res.seconds
            per_run[1] += len(res.rows)
            for row in res.rows:
                statuses[row["status"]] = statuses.get(row["status"], 0) + 1
            if progress is not None:
                progress(len(res.rows))

        def next_size() -> int:
            if batch_size is not None:
                return max(1, batch_size)
            est = max(per_run[0] / per_run[1] if per_run[1] else 0.05, 1e-4)
            size = math.ceil(target_task_seconds / est)
            # at least four tasks per slot when the sweep allows, but never tasks shorter
            # than MIN_TASK_SECONDS, where scheduling would dominate
            balance = math.ceil(len(pending) / (4 * slots)) if slots > 1 else size
            floor = math.ceil(MIN_TASK_SECONDS / est)
            return max(1, min(max(min(size, balance), floor), 10_000))

        if executor is None:
            while pending:
                batch = [pending.popleft() for _ in range(min(next_size(), len(pending)))]
                store_batch(
                    execute_batch(sweep.base, [_payload(r) for r in batch], settings, kinds)
                )
        else:
            if batch_size is None and pending:  # measure one run here to size the tasks
                first = pending.popleft()
                store_batch(execute_batch(sweep.base, [_payload(first)], settings, kinds))
            _drive(
                executor, slots, pending, next_size, sweep, settings, kinds, store_batch, restart
            )
        rows, n_tx = store.consolidate()
    return SweepOutcome(
        out=Path(out),
        total=len(runs),
        resumed=resumed,
        ran=ran,
        statuses=dict(sorted(statuses.items())),
        seconds=time.perf_counter() - t_start,
        compute_seconds=compute,
        simulate_seconds=in_simulate,
        tasks=tasks,
        rows=rows,
        transmissions=n_tx,
    )


def _drive(
    executor: Executor,
    slots: int,
    pending: deque[Run],
    next_size: Callable[[], int],
    sweep: Sweep,
    settings: dict[str, Any],
    kinds: dict[str, Kind],
    store_batch: Callable[[BatchResult], None],
    restart: Callable[[], Executor] | None,
) -> None:
    """Keep ``2 * slots`` tasks in flight; store each as it finishes.

    A task that fails as a whole (its worker died, the pool broke, Dask gave up on it)
    makes its runs *suspects*, and so does every task in flight when a process pool
    breaks (the pool is restarted). Suspects run alone, one at a time: a suspect that
    still fails alone is stored as an ``error`` row, the others as usual. Before any task
    has succeeded in a worker, failures are not blamed on runs: after three breakages
    the sweep stops (the workers cannot start) and stores nothing for them.
    """
    inflight: dict[Future[BatchResult], tuple[list[Run], bool]] = {}
    suspects: deque[Run] = deque()
    breaks = 0  # pool breakages since the last task that succeeded
    worker_ok = False  # a task has succeeded in a worker

    def submit(batch: list[Run], alone: bool) -> None:
        fut = executor.submit(
            execute_batch, sweep.base, [_payload(r) for r in batch], settings, kinds
        )
        inflight[fut] = (batch, alone)

    def store_error(run: Run, exc: BaseException) -> None:
        row: dict[str, Any] = {"run_id": run.run_id, "point": run.point, "replicate": run.replicate}
        for key, kind in kinds.items():
            row[key] = column_value(kind, run.params[key])
        row["seed"] = run.seed
        row.update(
            _failed_row(
                "error",
                f"the run could not be executed: {type(exc).__name__}: {exc}",
                type(exc).__name__,
            )
        )
        store_batch(BatchResult([row], {k: [] for k in _TX_KEYS}, 0.0))

    try:
        while pending or suspects or inflight:
            if suspects:
                if not inflight:
                    submit([suspects.popleft()], True)
            else:
                while pending and len(inflight) < 2 * slots:
                    batch = [pending.popleft() for _ in range(min(next_size(), len(pending)))]
                    submit(batch, False)
            finished, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            broken = False
            for fut in finished:
                batch, alone = inflight.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:
                    is_break = isinstance(exc, BrokenProcessPool)
                    broken = broken or is_break
                    if alone and (worker_ok or not is_break):
                        store_error(batch[0], exc)
                    else:
                        suspects.extend(batch)  # innocents first: they show the pool works
                    continue
                breaks, worker_ok = 0, True
                store_batch(res)
            if broken:
                breaks += 1
                if restart is None:
                    raise RuntimeError(
                        "the process pool broke (a worker process died); the finished runs "
                        "are stored: start the sweep again to resume"
                    )
                if breaks >= 3 and not worker_ok:
                    raise RuntimeError(
                        "the worker processes keep dying before finishing a task (is the "
                        "sweep started from a script without `if __name__ == '__main__':`?)"
                    )
                for fut, (batch, _alone) in list(inflight.items()):
                    fut.cancel()
                    suspects.extend(batch)
                inflight.clear()
                executor = restart()
    except BaseException:
        for fut in inflight:
            fut.cancel()
        raise


_TX_KEYS = ("run_id", "k", "t", "r", "p", "bits")
