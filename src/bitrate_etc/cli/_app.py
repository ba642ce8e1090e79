"""The Typer application and the options every command shares."""

from __future__ import annotations

from dataclasses import dataclass

import typer

from .._version import __version__


@dataclass
class _State:
    debug: bool = False
    exit_code: int = 0
    #: a command said on stderr what an interruption left behind (main then says no more)
    interrupt_reported: bool = False


state = _State()

app = typer.Typer(
    name="bitrate-etc",
    help=(
        "Event-triggered control of linear systems under bounded bit rates "
        "(Tallapragada & Cortés). Design a loop, simulate it with real packets, "
        "reproduce the paper.\n\n"
        "Example: bitrate-etc example inst-p12 > p12.toml && bitrate-etc design p12.toml"
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"bitrate-etc {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks on errors."),
) -> None:
    state.debug = debug
