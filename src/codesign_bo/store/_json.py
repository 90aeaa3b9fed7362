"""JSON encoding for the store: floats round-trip exactly, non-finite values are explicit.

Python writes a float with ``repr``, the shortest text that reads back as the same double,
so designs and costs survive a round trip bit for bit.  NumPy scalars and arrays are
converted to Python numbers and lists, a :class:`~codesign_bo.space.Space` to its JSON form,
tuples become lists.

>>> text = dumps({"x": 0.1 + 0.2, "n": 5e-324}, field="design")
>>> text
'{"x": 0.30000000000000004, "n": 5e-324}'
>>> loads(text) == {"x": 0.1 + 0.2, "n": 5e-324}
True
>>> dumps({"x": float("nan")}, field="design")
Traceback (most recent call last):
...
codesign_bo.errors.InvalidInputError: design: values must be finite numbers (JSON has no NaN or infinity): {'x': nan}
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from ..errors import InvalidInputError

__all__ = ["dumps", "loads"]


def _default(obj: Any) -> Any:
    from ..space import Space

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, Space):
        return json.loads(obj.to_json())
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def dumps(value: Any, *, field: str, allow_nan: bool = False) -> str:
    """Encode ``value``; a bad value raises :class:`InvalidInputError` naming ``field``.

    With ``allow_nan`` (results and diagnostics, where a failed run may hold NaN states),
    NaN and infinity are written as Python's ``NaN``/``Infinity`` tokens and read back.
    """
    try:
        return json.dumps(value, default=_default, allow_nan=allow_nan)
    except ValueError:
        raise InvalidInputError(
            field,
            f"values must be finite numbers (JSON has no NaN or infinity): {value!r}",
        ) from None
    except TypeError as exc:
        raise InvalidInputError(field, f"cannot be stored as JSON: {exc}") from None


def loads(text: str | None, field: str = "store") -> Any:
    """Decode a stored value (``None`` stays ``None``); a value that is not JSON (a damaged
    or hand-edited store) is an :class:`InvalidInputError`, not a traceback.

    >>> loads('{"a": 1}'), loads(None)
    ({'a': 1}, None)
    >>> loads("{not json")
    Traceback (most recent call last):
    ...
    codesign_bo.errors.InvalidInputError: store: a stored value is not JSON ('{not json': Expecting property name enclosed in double quotes); the store is damaged
    """
    if text is None:
        return None
    try:
        return json.loads(text)
    except (TypeError, ValueError) as exc:
        shown = repr(text) if len(str(text)) <= 40 else repr(str(text)[:37] + "...")
        problem = getattr(exc, "msg", str(exc))
        raise InvalidInputError(
            field, f"a stored value is not JSON ({shown}: {problem}); the store is damaged"
        ) from None
