"""``bitrate-etc plot DIR``: the standard figures of a ``simulate`` output folder."""

from __future__ import annotations

from pathlib import Path

import typer

from ._app import app


@app.command("plot")
def plot_command(
    folder: str = typer.Argument(..., help="A folder written by `simulate --out`."),
    out: str = typer.Option(
        None, "--out", "-o", help="Folder for the figures (default: DIR/figures)."
    ),
    kinds: list[str] = typer.Option(
        [], "--kind", "-k", help="V, b, de, bits, cumulative, inter, overview (repeatable)."
    ),
    fmt: list[str] = typer.Option([], "--format", "-f", help="png, pdf, svg (default png+pdf)."),
) -> None:
    """Draw the standard figures of a simulation from its files alone.

    Reads result.json and trajectory.csv; writes V, b, de, bits, cumulative, inter and
    overview as PNG and PDF into DIR/figures (its earlier figures are replaced, other files
    there are kept; nothing is half-written).

    Example: bitrate-etc simulate examples/paper/inst-p20.toml -o p20 && bitrate-etc plot p20
    """
    from ..export import atomic_dir, figure_owned, is_figure_dir, load_simulation
    from ..plots import STANDARD, save_standard_figures

    for k in kinds:
        if k not in STANDARD:
            raise typer.BadParameter(
                f"unknown figure kind {k!r}; choose from {', '.join(STANDARD)}",
                param_hint="--kind",
            )
    formats = fmt or ["png", "pdf"]
    for f in formats:
        if f not in ("png", "pdf", "svg"):
            raise typer.BadParameter(
                f"unknown format {f!r}; choose png, pdf or svg", param_hint="--format"
            )
    result = load_simulation(folder)
    target = Path(out) if out is not None else Path(folder) / "figures"
    with atomic_dir(
        target,
        owned=lambda rel: len(rel.parts) == 1 and figure_owned(rel.name),
        # DIR/figures belongs to the simulation folder DIR; another --out must hold figures
        replaces=(lambda p: True) if out is None else is_figure_dir,
    ) as tmp:
        written = save_standard_figures(
            result, tmp, formats=formats, kinds=kinds or STANDARD, subdir=None
        )
    typer.echo(f"{len(written)} figure files written to {target}")
