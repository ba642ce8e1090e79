"""``bitrate-etc example NAME``: print one of the paper's experiment files."""

from __future__ import annotations

import typer

from ._app import app


@app.command("example")
def example_command(
    name: str = typer.Argument(None, help="Scenario name; omit to list them."),
) -> None:
    """Print a commented experiment file (one of the paper's Section VI scenarios).

    Without NAME, list the scenarios. Start your own experiment from one of them.

    Example: bitrate-etc example delayed-disturbed > mine.toml && bitrate-etc design mine.toml
    """
    from ..paper import SCENARIOS, scenario_text

    if name is None:
        width = max(len(s.name) for s in SCENARIOS)
        for s in SCENARIOS:
            typer.echo(f"{s.name:<{width}}  {s.label} ({', '.join(s.figures)})")
        return
    typer.echo(scenario_text(name), nl=False)
