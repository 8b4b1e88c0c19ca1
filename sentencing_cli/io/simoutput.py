"""Writing simulation outputs: JSON and Parquet on top of :mod:`sentencing_cli.io.atomic`.

The simulation commands stage every output in a :class:`~sentencing_cli.io.atomic.StagedDir` (the
one atomic mechanism of the project: the folder is committed whole, by one writer at a time) and
refuse existing outputs unless ``force``, so an interrupted run leaves earlier outputs intact. This
module only encodes; every byte goes through :func:`~sentencing_cli.io.atomic.write_bytes`.
JSON keeps the dict's own (deterministic) order, with a two-space indent and non-finite floats as
``null``; no timestamps anywhere, so the same run gives the same bytes.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> write_json(d / "a.json", {"x": float("nan"), "y": 1.5})
>>> (d / "a.json").read_text()
'{\\n  "x": null,\\n  "y": 1.5\\n}\\n'
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sentencing_cli.io.atomic import write_bytes, write_text

__all__ = ["jsonable", "write_json", "write_parquet"]


def jsonable(value: Any) -> Any:
    """Numpy scalars and arrays to Python, non-finite floats to ``None``, recursively.

    >>> jsonable({"a": np.float64(2.0), "b": [np.inf, np.int64(3)]})
    {'a': 2.0, 'b': [None, 3]}
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON (see the module docstring), atomically."""
    text = json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n"
    write_text(path, text, force=True)


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Write a table as Parquet (no index), atomically."""
    buf = io.BytesIO()
    frame.to_parquet(buf, index=False, engine="pyarrow")
    write_bytes(path, buf.getvalue(), force=True)
