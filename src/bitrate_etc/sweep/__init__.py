"""Sweeps and Monte Carlo campaigns over experiment files (``bitrate-etc sweep``).

* :mod:`.spec`: the sweep-file schema and its expansion into runs with stable ids;
* :mod:`.runner`: executors (in-process, process pool, Dask), batching, progress;
* :mod:`.store`: atomic Parquet parts, resume, the consolidated results;
* :mod:`.report`: the figures and the table of ``bitrate-etc sweep-report``.

Example::

    from bitrate_etc.sweep import load_sweep, run_sweep, load_results
    outcome = run_sweep(load_sweep("pbar-beta.toml"), "runs/pbar-beta")
    runs, transmissions, manifest = load_results("runs/pbar-beta")
"""

from .runner import SweepOutcome as SweepOutcome
from .runner import execute_batch as execute_batch
from .runner import open_executor as open_executor
from .runner import run_sweep as run_sweep
from .spec import Run as Run
from .spec import Sweep as Sweep
from .spec import SweepSpec as SweepSpec
from .spec import expand_runs as expand_runs
from .spec import load_sweep as load_sweep
from .spec import loads_sweep as loads_sweep
from .spec import parse_sweep as parse_sweep
from .spec import sample_values as sample_values
from .store import load_results as load_results

__all__ = [
    "Run",
    "Sweep",
    "SweepOutcome",
    "SweepSpec",
    "execute_batch",
    "expand_runs",
    "load_results",
    "load_sweep",
    "loads_sweep",
    "open_executor",
    "parse_sweep",
    "run_sweep",
    "sample_values",
]
