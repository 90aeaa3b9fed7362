"""The ``codesign-bo`` command line (typer).

Each command lives in its own module of this package and registers itself on :data:`app`;
heavy imports (torch, casadi) happen inside the commands so ``--help`` stays fast.
"""

from __future__ import annotations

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
    """Entry point of the ``codesign-bo`` console script."""
    app()
