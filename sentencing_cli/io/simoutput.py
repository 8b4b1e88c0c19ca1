"""Writing simulation outputs: Parquet on top of :mod:`sentencing_cli.io.atomic` (JSON goes
through :mod:`sentencing_cli.io.jsonio`).

The simulation commands stage every output in a :class:`~sentencing_cli.io.atomic.StagedDir` and
refuse existing outputs unless ``force``, so an interrupted run leaves earlier outputs intact. No
timestamps anywhere, so the same run gives the same bytes.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> (d / "a.json").write_text("{}")
2
>>> check_outputs([d / "a.json"], force=False)
Traceback (most recent call last):
...
sentencing_cli.errors.OutputExistsError: ... already exists (use --force to overwrite)
"""

from __future__ import annotations

import io
from collections.abc import Iterable
from pathlib import Path

import pandas as pd

from sentencing_cli.io.atomic import check_absent, write_bytes

__all__ = ["check_outputs", "write_parquet"]


def check_outputs(paths: Iterable[Path], force: bool) -> None:
    """Refuse the first existing path unless ``force`` (before any computation starts)."""
    for path in paths:
        check_absent(path, force)


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Write a table as Parquet (no index), atomically."""
    buf = io.BytesIO()
    frame.to_parquet(buf, index=False, engine="pyarrow")
    write_bytes(path, buf.getvalue(), force=True)
