"""The ``bitrate-etc`` command line: thin commands over the library.

Exit codes: 0 success; 1 an internal error (a bug: please report it) or a run whose
guarantees failed; 2 invalid or infeasible input (one line on stderr naming the key,
the rule and the numbers; ``--debug`` shows the traceback).

Each command lives in its own module and registers itself on :data:`app`.
"""

from __future__ import annotations

import sys
import traceback

import click
import typer

from .._version import __version__
from ..errors import BitrateEtcError
from ._app import app, state

__all__ = ["app", "main"]

# Register the commands (each module adds itself to ``app``).
from . import (  # noqa: F401
    compare_cmd,
    design_cmd,
    simulate_cmd,
)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bitrate-etc`` command."""
    args = list(sys.argv[1:] if argv is None else argv)
    state.debug = "--debug" in args
    try:
        app(args=args, prog_name="bitrate-etc", standalone_mode=False)
    except BitrateEtcError as exc:
        if state.debug:
            traceback.print_exc()
        print(f"bitrate-etc: error: {exc}", file=sys.stderr)
        return 2
    except click.exceptions.UsageError as exc:
        exc.show(file=sys.stderr)
        return 2
    except click.exceptions.Abort:
        print("bitrate-etc: interrupted", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("bitrate-etc: interrupted", file=sys.stderr)
        return 130
    except click.exceptions.Exit as exc:
        return int(exc.exit_code or 0)
    except typer.Exit as exc:  # pragma: no cover - typer re-exports click's Exit
        return int(exc.exit_code or 0)
    except SystemExit as exc:
        return int(exc.code or 0) if isinstance(exc.code, int) else 1
    except Exception as exc:  # an internal error: say so, exit 1
        if state.debug:
            traceback.print_exc()
        print(
            f"bitrate-etc: internal error: {type(exc).__name__}: {exc} "
            f"(bitrate-etc {__version__}; rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return 1
    return state.exit_code


def _entry() -> None:  # pragma: no cover - console-script shim
    sys.exit(main())
