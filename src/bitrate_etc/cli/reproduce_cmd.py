"""``bitrate-etc reproduce --out DIR``: the paper's Section VI from nothing."""

from __future__ import annotations

import json
import sys

import typer

from ._app import app, state


@app.command("reproduce")
def reproduce_command(
    out: str = typer.Option(
        "reproduction", "--out", "-o", help="Folder for report.md, figures/, runs/."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the comparison as JSON."),
    no_runs: bool = typer.Option(False, "--no-runs", help="Do not write each run's files."),
    workers: int | None = typer.Option(
        None,
        "--workers",
        "-w",
        help="Processes for the ensemble (default: the cores; 1: in this process).",
    ),
) -> None:
    """Reproduce the paper's Section VI: its runs, its figures and every published number.

    Writes DIR/report.md (the paper's numbers beside ours: design constants within their
    tolerance; counts, inter-transmission times and the paper's statements at the default
    run and over an ensemble of runs fixed in advance, with the paper's value placed in
    it), report.json, figures/fig1..fig5 (PNG, PDF), experiments/ and runs/. Exits 0 if
    every guarantee held on every run and every design constant matches; otherwise lists
    what failed and exits 1.

    Example: bitrate-etc reproduce --out paper && less paper/report.md
    """
    from ..report import reproduce

    progress_cb = None
    bar = None
    if sys.stderr.isatty() and not as_json:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        bar = Progress(
            TextColumn("{task.description:<28}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total}"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            transient=True,
        )
        task = bar.add_task("reproducing Section VI", total=1)

        def progress_cb(done: int, total: int, what: str) -> None:
            bar.update(task, completed=done, total=total, description=what)

        bar.start()
    try:
        rep = reproduce(out, progress=progress_cb, write_runs=not no_runs, workers=workers)
    finally:
        if bar is not None:
            bar.stop()
    if as_json:
        typer.echo(json.dumps(rep.to_dict(), indent=1, allow_nan=False))
    else:
        typer.echo(
            f"Section VI {'reproduced' if rep.success else 'NOT reproduced'}: {rep.headline()}; "
            f"{rep.elapsed_s:.1f} s; report: {out}/report.md"
        )
        for line in rep.not_reproduced():
            typer.echo(f"  not reproduced (reported, not gated): {line}")
    if not rep.success:
        for line in rep.failures():
            print(f"bitrate-etc: {line}", file=sys.stderr)
        state.exit_code = 1
