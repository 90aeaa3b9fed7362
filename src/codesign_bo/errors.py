"""One small error hierarchy.

Every mistake a user can make (a bad parameter value, a malformed cost, an unknown design)
raises :class:`InvalidInputError`, which also subclasses :class:`ValueError`, and names the
field at fault in ``field``.
"""

from __future__ import annotations


class CodesignError(Exception):
    """Base class of every error this package raises on purpose."""


class InvalidInputError(CodesignError, ValueError):
    """A user-supplied value is wrong; ``field`` names it, the message says why.

    >>> err = InvalidInputError("x1", "must be finite, got nan")
    >>> str(err)
    'x1: must be finite, got nan'
    >>> isinstance(err, ValueError)
    True
    """

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


class ParameterError(InvalidInputError):
    """A named parameter of a :class:`~codesign_bo.space.Space` is missing, unknown or out of range."""


class StateError(CodesignError, RuntimeError):
    """An operation is not valid in the current state (for example ``best`` before any result)."""
