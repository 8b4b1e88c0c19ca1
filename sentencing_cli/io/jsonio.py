"""JSON in and out, one way for every file the tool writes or reads (except the engine's own
state, which :mod:`sentencing_cli.engine.state` serialises itself so that the engine stands alone).

* :func:`jsonable`: numpy scalars and arrays to Python, non-finite floats to ``None`` (JSON has no
  NaN), optionally rounded to ``digits`` significant digits so that files are byte-stable;
* :func:`dumps` / :func:`write_json`: indented, NaN refused, one trailing newline; written
  atomically;
* :func:`loads`: parse, with an error naming ``source:line:column``; also for inputs that
  exhaust the parser (deep nesting) or exceed Python's integer-string limit.

>>> import numpy as np
>>> jsonable({"a": np.float64(0.1) + 0.2, "b": [np.inf, np.int64(3)]}, digits=12)
{'a': 0.3, 'b': [None, 3]}
>>> dumps({"b": 1, "a": [1.5]}, sort_keys=True)
'{\\n  "a": [\\n    1.5\\n  ],\\n  "b": 1\\n}\\n'
>>> loads('{"a": }', "m.json")
Traceback (most recent call last):
...
sentencing_cli.errors.DataError: m.json:1:7: not valid JSON (Expecting value)
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sentencing_cli.errors import DataError
from sentencing_cli.io.atomic import write_text

__all__ = ["clean_float", "dumps", "jsonable", "loads", "write_json"]


def clean_float(x: float | None, digits: int = 12) -> float | None:
    """A float fit for byte-stable JSON: ``digits`` significant digits, ``None`` for NaN/inf.

    >>> clean_float(0.1 + 0.2), clean_float(float("nan")), clean_float(1234.5678901234567)
    (0.3, None, 1234.56789012)
    """
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{digits}g}")


def jsonable(value: Any, digits: int | None = None) -> Any:
    """``value`` with numpy types made Python, dict keys made strings and non-finite floats made
    ``None``, recursively; floats rounded to ``digits`` significant digits when given."""
    if isinstance(value, dict):
        return {str(k): jsonable(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v, digits) for v in value]
    if isinstance(value, np.ndarray):
        return [jsonable(v, digits) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        if digits is not None:
            return clean_float(f, digits)
        return f if math.isfinite(f) else None
    return value


def dumps(data: Any, *, sort_keys: bool = False, ensure_ascii: bool = True) -> str:
    """Indented JSON text with a trailing newline; NaN and infinity are refused."""
    return (
        json.dumps(data, indent=2, sort_keys=sort_keys, ensure_ascii=ensure_ascii, allow_nan=False)
        + "\n"
    )


def write_json(
    path: str | Path, data: Any, *, sort_keys: bool = False, ensure_ascii: bool = True
) -> None:
    """Write :func:`dumps` of ``data`` to ``path`` atomically (an existing file is replaced)."""
    write_text(path, dumps(data, sort_keys=sort_keys, ensure_ascii=ensure_ascii), force=True)


#: The deepest nesting :func:`loads` accepts (the tool's files need about 6 levels); deeper
#: values would only wait for a ``RecursionError`` in whatever code walks them next.
MAX_DEPTH = 64


def loads(text: str, source: str, error: type[DataError] = DataError) -> Any:
    """Parse JSON text; any failure is one ``error`` naming ``source`` (and line:column).

    Also refused: values nested deeper than :data:`MAX_DEPTH`, integers of more digits than
    Python converts.

    >>> loads("[" * 100 + "]" * 100, "m.json")
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.DataError: m.json: not usable JSON (values nested deeper than 64 levels)
    """
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{source}:{exc.lineno}:{exc.colno}: not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise error(f"{source}: not usable JSON (values nested too deeply)") from None
    except ValueError:  # an integer beyond Python's digit limit (sys.get_int_max_str_digits)
        raise error(f"{source}: not usable JSON (a number with too many digits)") from None
    if _depth(data) > MAX_DEPTH:
        raise error(f"{source}: not usable JSON (values nested deeper than {MAX_DEPTH} levels)")
    return data


def _depth(value: Any) -> int:
    """Nesting depth of a parsed JSON value, iteratively (no recursion limit to hit)."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict):
            v = list(v.values())
        if isinstance(v, list):
            deepest = max(deepest, d)
            if d > MAX_DEPTH:
                return d
            stack.extend((x, d + 1) for x in v)
    return deepest
