"""``bitrate-etc key new FILE`` and ``bitrate-etc key session``: a networked run's secrets."""

from __future__ import annotations

import typer

from ._app import app

key_app = typer.Typer(
    help="The pre-shared key of a networked run, and its session id.", no_args_is_help=True
)
app.add_typer(key_app, name="key")


@key_app.command("new")
def key_new(file: str = typer.Argument(..., help="Where to write the key (mode 0600).")) -> None:
    """Write a fresh random 256-bit key (64 hexadecimal digits) to FILE, mode 0600.

    Give the same file to every process of the run (--key-file FILE); an existing FILE is
    never overwritten.

    Example: bitrate-etc key new run.key
    """
    from ..network.keys import new_key

    path = new_key(file)
    typer.echo(f"wrote a 256-bit key to {path} (mode 0600)")


@key_app.command("session")
def key_session() -> None:
    """Print a fresh session id (32 hexadecimal digits) for one run of `bitrate-etc node`.

    Every process of the run takes the same one (--session HEX); `bitrate-etc network`
    draws its own.

    Example: S=$(bitrate-etc key session)
    """
    from ..network.keys import new_session

    typer.echo(new_session().hex())
