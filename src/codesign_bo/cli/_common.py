"""Helpers shared by the CLI commands: user errors become a one-line message and exit code 2."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import typer

from ..errors import InvalidInputError


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn an :class:`InvalidInputError` into ``error: <field>: <problem>`` on stderr, exit 2."""
    try:
        yield
    except InvalidInputError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from None
