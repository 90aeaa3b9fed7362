"""The ``codesign-bo`` command line (typer).

Each command lives in its own module of this package and registers itself on :data:`app`;
heavy imports (torch, casadi) happen inside the commands so ``--help`` stays fast.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading

import typer

from .. import __version__

app = typer.Typer(
    name="codesign-bo",
    help="Combined plant and controller design (co-design) by batch Bayesian optimization.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"codesign-bo {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False,
        "--version",
        callback=_version_callback,
        is_eager=True,
        help="Print the version and exit.",
    ),
) -> None:
    """Combined plant and controller design (co-design) by batch Bayesian optimization."""


# Command modules register themselves on `app` when imported.
from . import benchmark as _benchmark  # noqa: E402,F401
from . import campaign as _campaign  # noqa: E402,F401
from . import cost as _cost  # noqa: E402,F401
from . import demo as _demo  # noqa: E402,F401
from . import reproduce as _reproduce  # noqa: E402,F401
from . import simulate as _simulate  # noqa: E402,F401


def main() -> None:
    """Entry point of the ``codesign-bo`` console script.

    The command runs as typer runs it.  When it has ended (its stores closed, its files
    written and closed), the process exits without the interpreter's teardown, which with
    torch loaded takes some 0.3 s: a seventh of a ``campaign suggest``.  The exit handlers
    still run (pools, temporary folders, logging) and the output is flushed first.  Should a
    thread other than daemons still run, or the command raise, Python's own exit is used.
    """
    try:
        app()
    except SystemExit as exc:
        code = exc.code
        if code is not None and not isinstance(code, int):
            raise  # a message for sys.exit to print
        _exit_now(code or 0)
    _exit_now(0)


def _exit_now(code: int) -> None:
    others = [t for t in threading.enumerate() if t is not threading.main_thread()]
    if any(t.is_alive() and not t.daemon for t in others):
        raise SystemExit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: nothing more can be said
            pass
    os._exit(code)
