"""Writing simulation outputs: Parquet on top of :mod:`sentencing_cli.io.atomic` (JSON goes
through :mod:`sentencing_cli.io.jsonio`).

The simulation commands stage every output in a :class:`~sentencing_cli.io.atomic.StagedDir` (the
one atomic mechanism of the project: the folder is committed whole, by one writer at a time) and
refuse existing outputs unless ``force`` (:func:`~sentencing_cli.io.atomic.check_outputs`), so an
interrupted run leaves earlier outputs intact. This module only encodes; every byte goes through
:func:`~sentencing_cli.io.atomic.write_bytes`. No timestamps anywhere, so the same run gives the
same bytes.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> write_parquet(d / "t.parquet", pd.DataFrame({"k": [1, 2]}))
>>> pd.read_parquet(d / "t.parquet")["k"].tolist()
[1, 2]
"""

from __future__ import annotations

import io
from pathlib import Path

import pandas as pd

from sentencing_cli.io.atomic import write_bytes

__all__ = ["write_parquet"]


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Write a table as Parquet (no index), atomically."""
    buf = io.BytesIO()
    frame.to_parquet(buf, index=False, engine="pyarrow")
    write_bytes(path, buf.getvalue(), force=True)
