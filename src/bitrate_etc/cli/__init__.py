"""The ``bitrate-etc`` command line: thin commands over the library.

Exit codes: 0 success; 1 an internal error (a bug: please report it) or a run whose
guarantees failed; 2 invalid or infeasible input (one line on stderr naming the key,
the rule and the numbers; ``--debug`` shows the traceback).

Each command lives in its own module and registers itself on :data:`app`.
"""

from __future__ import annotations

import importlib
import sys
import traceback
import warnings

import typer

from .._version import __version__
from ..errors import BitrateEtcError
from ._app import app, state

__all__ = ["app", "main"]

# Register the commands (each module adds itself to ``app``).
from . import (  # noqa: F401
    campaign_cmd,
    compare_cmd,
    design_cmd,
    example_cmd,
    key_cmd,
    network_cmd,
    node_cmd,
    plot_cmd,
    reproduce_cmd,
    simulate_cmd,
    sweep_cmd,
)


def _click_classes(name: str) -> tuple[type[BaseException], ...]:
    """``name`` from click and from the copy of click that typer (>= 0.20) vendors."""
    found: list[type[BaseException]] = []
    for module in ("click.exceptions", "typer._click.exceptions"):
        try:
            mod = importlib.import_module(module)
        except ImportError:  # pragma: no cover - depends on the typer version
            continue
        cls = getattr(mod, name, None)
        if isinstance(cls, type) and cls not in found:
            found.append(cls)
    return tuple(found)


_NO_ARGS = _click_classes("NoArgsIsHelpError")
_USAGE = _click_classes("UsageError")
_CLICK = _click_classes("ClickException")
_INTERRUPT: tuple[type[BaseException], ...] = (
    *_click_classes("Abort"),
    typer.Abort,
    KeyboardInterrupt,
)
_EXIT: tuple[type[BaseException], ...] = (*_click_classes("Exit"), typer.Exit)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bitrate-etc`` command."""
    args = list(sys.argv[1:] if argv is None else argv)
    with warnings.catch_warnings():
        if "--debug" not in args:
            # numpy's floating-point RuntimeWarnings (an overflow inside a check) would
            # precede the one line that refuses the input; the library checks the results
            # it uses, and --debug shows them
            warnings.simplefilter("ignore", RuntimeWarning)
        return _main(args)


def _main(args: list[str]) -> int:
    state.debug = "--debug" in args
    state.exit_code = 0
    state.interrupt_reported = False
    try:
        rv = app(args=args, prog_name="bitrate-etc", standalone_mode=False)
        # Without standalone mode typer returns the code of an Exit, and turns
        # KeyboardInterrupt into Exit(130), instead of raising.
        if isinstance(rv, int) and not isinstance(rv, bool) and rv != 0:
            if rv == 130 and not state.interrupt_reported:
                print("bitrate-etc: interrupted", file=sys.stderr)
            return rv
    except BitrateEtcError as exc:
        if state.debug:
            traceback.print_exc()
        print(f"bitrate-etc: error: {exc}", file=sys.stderr)
        return 2
    except _NO_ARGS as exc:  # `bitrate-etc` alone: the help, on stdout
        ctx = getattr(exc, "ctx", None)
        print(ctx.get_help() if ctx is not None else str(exc))
        return 0
    except _USAGE as exc:  # bad option, missing argument, unknown command: exit 2
        exc.show(file=sys.stderr)  # type: ignore[attr-defined]
        return 2
    except _CLICK as exc:
        exc.show(file=sys.stderr)  # type: ignore[attr-defined]
        return 2
    except _INTERRUPT:
        if not state.interrupt_reported:
            print("bitrate-etc: interrupted", file=sys.stderr)
        return 130
    except _EXIT as exc:
        return int(getattr(exc, "exit_code", 0) or 0)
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
