"""Writing a canonical case table back out as CSV, Parquet or JSON Lines (by extension).

Used for round trips and format conversions (the generator writes through its own fixed Parquet
options, :mod:`sentencing_cli.data.generator`).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from sentencing_cli.data.coerce import ROW_COLUMN
from sentencing_cli.data.sniff import detect_format

__all__ = ["write_table"]


def write_table(table: pa.Table, path: str | Path) -> None:
    """Write a canonical table as CSV, Parquet or JSON Lines by extension (``row`` dropped).

    CSV cells: integers without decimals, other numbers with ``repr``, booleans ``true|false``,
    dates ISO, nulls empty.

    >>> import tempfile, datetime
    >>> t = pa.table({"a": [1.0, 2.5], "d": [datetime.date(2020, 1, 2), None], "row": [1, 2]})
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     write_table(t, Path(tmp) / "t.csv")
    ...     print((Path(tmp) / "t.csv").read_text(), end="")
    a,d
    1,2020-01-02
    2.5,
    """
    p = Path(path)
    fmt = detect_format(p)
    if ROW_COLUMN in table.column_names:
        table = table.drop([ROW_COLUMN])
    if fmt == "parquet":
        pq.write_table(table, p, compression="zstd", store_schema=True)
        return
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(table.column_names)
        for rec in table.to_pylist():
            w.writerow([_csv_cell(v) for v in rec.values()])
        p.write_text(buf.getvalue(), encoding="utf-8")
        return
    with p.open("w", encoding="utf-8") as fh:
        for rec in table.to_pylist():
            fh.write(json.dumps({k: _jsonable(v) for k, v in rec.items()}, ensure_ascii=False))
            fh.write("\n")


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return str(int(v)) if v.is_integer() else repr(v)
    return str(v)


def _jsonable(v: Any) -> Any:
    if hasattr(v, "isoformat"):
        return v.isoformat()
    return v
