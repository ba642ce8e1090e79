"""``bitrate-etc sweep SWEEP.toml --out DIR`` and ``bitrate-etc sweep-report DIR``."""

from __future__ import annotations

import sys
from typing import Any

import typer

from ._app import app, state


class _Progress:
    """A rich progress bar on stderr: runs done / total, runs per second, ETA."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._progress: Any = None
        self._task: Any = None

    def start(self, total: int, done: int) -> None:
        if not self.enabled:
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._progress = Progress(
            TextColumn("sweep"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=Console(file=sys.stderr),
            transient=False,
        )
        self._progress.start()
        self._task = self._progress.add_task("runs", total=total, completed=done, rate="")

    def advance(self, n: int) -> None:
        if self._progress is None:
            return
        task = self._progress.tasks[0]
        self._progress.advance(self._task, n)
        speed = task.speed
        self._progress.update(self._task, rate=f"{speed:.1f} runs/s" if speed else "")

    def stop(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


@app.command("sweep")
def sweep_command(
    sweep_file: str = typer.Argument(..., help="Sweep file (TOML); see docs/sweeps.md."),
    out: str = typer.Option(..., "--out", "-o", help="Results folder (created, or resumed)."),
    workers: int = typer.Option(
        None, "--workers", "-w", help="Worker processes (default: the cores; 1: in-process)."
    ),
    scheduler: str = typer.Option(
        None,
        "--scheduler",
        help="Dask: 'local' (a LocalCluster here) or a scheduler address (tcp://host:8786).",
    ),
    batch_size: int = typer.Option(
        None, "--batch-size", help="Runs per task (default: about 1 s of work per task)."
    ),
    progress: bool = typer.Option(
        True, "--progress/--no-progress", help="Show a progress bar on stderr."
    ),
) -> None:
    """Run a sweep or Monte Carlo campaign; rerun the same command to resume it.

    Writes OUT/runs.parquet (one row per run) and OUT/transmissions.parquet. A run
    that is infeasible or fails is a row with its status and message.

    Example: bitrate-etc sweep examples/sweeps/pbar-beta.toml --out runs/pbar-beta -w 2
    """
    from ..sweep import load_sweep, open_executor, run_sweep

    sweep = load_sweep(sweep_file)
    if workers is not None and scheduler not in (None, "local"):
        print(
            "bitrate-etc: --workers is ignored with a scheduler address: the cluster's workers run",
            file=sys.stderr,
        )
    bar = _Progress(progress)
    with open_executor(workers, scheduler) as handle:
        if handle.dashboard:
            print(f"bitrate-etc: Dask dashboard at {handle.dashboard}", file=sys.stderr)
        print(
            f"bitrate-etc: {sweep.n_runs} runs on {handle.description}; results in {out}",
            file=sys.stderr,
        )

        def on_start(total: int, done: int) -> None:
            if done:
                print(
                    f"bitrate-etc: resuming: {done} of {total} runs already in {out}",
                    file=sys.stderr,
                )
            bar.start(total, done)

        try:
            outcome = run_sweep(
                sweep,
                out,
                executor=handle,
                batch_size=batch_size,
                progress=bar.advance,
                on_start=on_start,
            )
        except KeyboardInterrupt:
            bar.stop()
            print(
                f"bitrate-etc: interrupted; the finished runs are kept in {out}: "
                "rerun the same command to resume",
                file=sys.stderr,
            )
            state.interrupt_reported = True
            raise
        finally:
            bar.stop()
    counts = ", ".join(f"{n} {s}" for s, n in outcome.statuses.items()) or "none new"
    typer.echo(
        f"{outcome.total} runs ({outcome.ran} run now: {counts}; {outcome.resumed} resumed) "
        f"in {outcome.seconds:.3g} s; {outcome.rows} rows in {out}/runs.parquet, "
        f"{outcome.transmissions} in {out}/transmissions.parquet"
    )


@app.command("sweep-report")
def sweep_report_command(
    directory: str = typer.Argument(..., help="A sweep's results folder (--out of sweep)."),
    out: str = typer.Option(
        None, "--out", "-o", help="Folder for the figures and tables (default: DIR/report)."
    ),
    fmt: str = typer.Option("png", "--format", "-f", help="Figure format: png, pdf or svg."),
) -> None:
    """Draw the first figures of a sweep and print its summary table.

    rate_bps against the swept parameters beside the necessary rate; the distributions of
    the inter-transmission times; the worst margin V/V_d per grid point. Also writes
    summary.csv and summary.md.

    Example: bitrate-etc sweep-report runs/pbar-beta
    """
    from ..sweep.report import write_report

    if fmt not in ("png", "pdf", "svg"):
        raise typer.BadParameter(
            f"unknown format {fmt!r}; choose png, pdf or svg", param_hint="--format"
        )
    rep = write_report(directory, out, fmt=fmt)
    from rich.console import Console
    from rich.table import Table

    con = Console(highlight=False, width=None if sys.stdout.isatty() else 200)
    t = Table(show_header=True, header_style="bold", title=rep.title or None)
    cols = rep.shown
    for col in cols:
        t.add_column(col.rsplit(".", 1)[-1], justify="right")
    for _, row in rep.table.iterrows():
        t.add_row(*[rep.format_cell(row[c], c) for c in cols])
    con.print(t)
    typer.echo("written: " + ", ".join(str(p) for p in rep.files))
