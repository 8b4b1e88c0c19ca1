"""Writing simulation outputs: refuse to overwrite without ``force``, write atomically.

Every file is first written to a temporary file in the same folder and then moved into place with
:func:`os.replace`, so an interrupted run never leaves a half-written output. JSON keeps the
dict's own (deterministic) order, with a two-space indent and non-finite floats as ``null``; no
timestamps anywhere, so the same run gives the same bytes.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> write_json(d / "a.json", {"x": float("nan"), "y": 1.5})
>>> (d / "a.json").read_text()
'{\\n  "x": null,\\n  "y": 1.5\\n}\\n'
>>> check_outputs([d / "a.json"], force=False)
Traceback (most recent call last):
...
sentencing_cli.errors.OutputExistsError: ... already exists; use --force to overwrite it
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sentencing_cli.errors import ConfigError, OutputExistsError

__all__ = [
    "atomic_write_bytes",
    "check_outputs",
    "jsonable",
    "prepare_dir",
    "write_json",
    "write_parquet",
    "write_text",
]


def prepare_dir(out: Path) -> Path:
    """Create the output folder (and parents); a path that is a file is a :class:`ConfigError`."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def check_outputs(paths: Iterable[Path], force: bool) -> None:
    """Raise :class:`OutputExistsError` for the first existing path unless ``force``."""
    if force:
        return
    for path in paths:
        if Path(path).exists():
            raise OutputExistsError(f"{path} already exists; use --force to overwrite it")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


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
    atomic_write_bytes(path, text.encode("utf-8"))


def write_text(path: Path, text: str) -> None:
    """Write UTF-8 text atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Write a table as Parquet (no index), atomically."""
    buf = io.BytesIO()
    frame.to_parquet(buf, index=False, engine="pyarrow")
    atomic_write_bytes(path, buf.getvalue())
