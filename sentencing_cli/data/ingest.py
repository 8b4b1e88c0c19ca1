"""Reading case tables: CSV, Parquet and JSON Lines, in record batches, into canonical columns.

Pipeline (each stage is a function here, :func:`read_cases` wires them together):

1. :func:`detect_format` from the extension, then a check of the content (Parquet magic bytes,
   NUL bytes in text, UTF-8 decodability) while hashing the file (:func:`scan_bytes`);
2. :func:`raw_batches` yields the source table in record batches (CSV and JSON Lines cells as
   strings, Parquet in its own types) with the 1-based data-row number of every record;
3. :func:`resolve_columns` applies the feature spec's ``[columns]`` mapping (for example Chinese
   headers) and finds missing required columns;
4. :func:`coerce_batch` turns every canonical column into its canonical type, fills defaults and
   reports each bad cell as a :class:`Problem`.

:func:`read_cases` first validates the whole file (see :mod:`sentencing_cli.data.validate`), raising
:class:`~sentencing_cli.errors.DataError` on the first error before yielding anything, then yields
``pyarrow.Table`` batches in **replay order**: ``judgment_date`` ascending, ties by ``case_id``
(Unicode code-point order). Row numbers: row 1 is the first data record (the line after the header
in a CSV file; the first line of a JSON Lines file has row 1 too, since it has no header; blank
JSON lines keep their line numbers); row 0 means the header or the file as a whole.

Memory: an input already in replay order (as ``sentencing sample`` writes it) is streamed twice
(validate, then yield) with memory bounded by the batch size, plus 8 bytes per row for the
duplicate-``case_id`` check. An input not in replay order is read whole into one canonical Arrow
table, sorted with a stable sort, and yielded in slices: memory grows with the file then.
"""

from __future__ import annotations

import codecs
import csv
import hashlib
import io
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.data.schema import Field, Schema, load_schema
from sentencing_cli.errors import DataError

if TYPE_CHECKING:
    from sentencing_cli.data.features import FeatureSpec

FORMATS: dict[str, str] = {
    ".csv": "csv",
    ".parquet": "parquet",
    ".pq": "parquet",
    ".jsonl": "jsonl",
    ".ndjson": "jsonl",
}
ROW_COLUMN = "row"
_CHUNK = 1 << 20
_ISO_DATE = r"^\d{4}-\d{2}-\d{2}$"


@dataclass(frozen=True)
class Problem:
    """One problem in a case table, printed as ``file:row:column: message``.

    ``row`` 0 stands for the header or the whole file (printed ``header``), ``column`` None for
    no particular column (printed ``-``).

    >>> str(Problem("cases.csv", 17, "judgment_date", "impossible date '2023-02-30'"))
    "cases.csv:17:judgment_date: impossible date '2023-02-30'"
    >>> str(Problem("c.csv", 3, "sentence_months", "above the bound", "warning"))
    'c.csv:3:sentence_months: warning: above the bound'
    """

    file: str
    row: int
    column: str | None
    message: str
    severity: str = "error"

    def __str__(self) -> str:
        row = "header" if self.row == 0 else str(self.row)
        tag = "warning: " if self.severity == "warning" else ""
        return f"{self.file}:{row}:{self.column or '-'}: {tag}{self.message}"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``row`` 0 for header or file)."""
        return {
            "row": self.row,
            "column": self.column,
            "severity": self.severity,
            "message": self.message,
        }


class ProblemError(DataError):
    """A :class:`DataError` that stops reading a file, carrying its :class:`Problem`."""

    def __init__(self, problem: Problem) -> None:
        super().__init__(str(problem))
        self.problem = problem


def _fatal(path: Path, message: str, row: int = 0, column: str | None = None) -> ProblemError:
    return ProblemError(Problem(path.name, row, column, message))


def detect_format(path: str | Path) -> str:
    """``csv``, ``parquet`` or ``jsonl`` from the file extension.

    >>> detect_format("x/cases.CSV"), detect_format("a.parquet"), detect_format("b.jsonl")
    ('csv', 'parquet', 'jsonl')
    """
    p = Path(path)
    fmt = FORMATS.get(p.suffix.lower())
    if fmt is None:
        known = ", ".join(sorted(FORMATS))
        raise _fatal(p, f"unknown file type {p.suffix or '(none)'!r}; expected one of {known}")
    return fmt


def scan_bytes(path: str | Path) -> str:
    """SHA-256 of the file, checking on the way that its content matches its extension.

    Raises :class:`DataError` for a missing file, a ``.parquet`` without the ``PAR1`` magic bytes,
    a text file holding binary data (NUL bytes, or a Parquet file) or bytes that are not UTF-8.
    """
    p = Path(path)
    fmt = detect_format(p)
    if not p.is_file():
        raise _fatal(p, "no such file")
    digest = hashlib.sha256()
    decoder = codecs.getincrementaldecoder("utf-8")()
    lines = 0
    offset = 0
    with p.open("rb") as fh:
        head = fh.read(4)
        fh.seek(0)
        if fmt == "parquet":
            size = p.stat().st_size
            fh.seek(max(size - 4, 0))
            tail = fh.read(4)
            fh.seek(0)
            if head != b"PAR1" or tail != b"PAR1" or size < 12:
                raise _fatal(p, "not a Parquet file (the PAR1 magic bytes are missing)")
        elif head == b"PAR1":
            raise _fatal(p, f"this is a Parquet file, not {fmt.upper()}; rename it to .parquet")
        while chunk := fh.read(_CHUNK):
            digest.update(chunk)
            if fmt == "parquet":
                continue
            nul = chunk.find(b"\0")
            if nul >= 0:
                row = _row_of_line(fmt, lines + chunk.count(b"\n", 0, nul) + 1)
                raise _fatal(p, f"binary data (NUL byte at offset {offset + nul}), not {fmt}", row)
            try:
                decoder.decode(chunk)
            except UnicodeDecodeError as exc:
                row = _row_of_line(fmt, lines + chunk.count(b"\n", 0, exc.start) + 1)
                raise _fatal(
                    p, f"undecodable bytes: not UTF-8 at byte offset {offset + exc.start}", row
                ) from None
            lines += chunk.count(b"\n")
            offset += len(chunk)
        if fmt != "parquet":
            try:
                decoder.decode(b"", final=True)
            except UnicodeDecodeError:
                raise _fatal(
                    p, "undecodable bytes: truncated UTF-8 at the end of the file"
                ) from None
    return digest.hexdigest()


def _row_of_line(fmt: str, line: int) -> int:
    """Data-row number of a 1-based physical line (CSV has a header line)."""
    return max(line - 1, 0) if fmt == "csv" else line


def _csv_header(path: Path) -> list[str]:
    with path.open(encoding="utf-8-sig", newline="") as fh:
        try:
            header = next(csv.reader(fh))
        except StopIteration:
            raise _fatal(path, "empty file: no header and no data rows") from None
        except csv.Error as exc:
            raise _fatal(path, f"cannot parse the header: {exc}") from None
    return [h.strip() for h in header]


def source_columns(path: str | Path) -> list[str]:
    """The column names of the file as written (before any mapping)."""
    p = Path(path)
    fmt = detect_format(p)
    if fmt == "csv":
        return _csv_header(p)
    if fmt == "parquet":
        try:
            return list(pq.ParquetFile(p).schema_arrow.names)
        except (pa.ArrowException, OSError) as exc:
            raise _fatal(p, f"cannot read the Parquet file: {_one_line(exc)}") from None
    with p.open(encoding="utf-8-sig") as fh:
        for line_no, line in enumerate(fh, start=1):
            if line.strip():
                record = _json_record(p, line, line_no)
                return list(record)
    raise _fatal(p, "empty file: no records")


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _json_record(path: Path, line: str, line_no: int) -> dict[str, Any]:
    try:
        record = json.loads(line)
    except json.JSONDecodeError as exc:
        raise _fatal(path, f"not valid JSON: {exc.msg} (column {exc.colno})", line_no) from None
    if not isinstance(record, dict):
        raise _fatal(path, "a JSON Lines record must be an object {...}", line_no)
    return record


def _json_cell(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float | str):
        return str(value)
    return json.dumps(value, ensure_ascii=False)


def raw_batches(
    path: str | Path, batch_size: int = DEFAULT_BATCH_SIZE, columns: list[str] | None = None
) -> Iterator[tuple[pa.Table, np.ndarray, list[Problem]]]:
    """The source table in batches of at most ``batch_size`` rows, with source column names.

    Yields ``(table, rows, problems)``: ``rows`` the 1-based data-row numbers (int64) of the
    records, ``problems`` records that could not be parsed at all (a CSV row with the wrong number
    of fields, skipped). ``columns`` restricts the source columns read. Raises :class:`DataError`
    when the file cannot be parsed.
    """
    p = Path(path)
    fmt = detect_format(p)
    try:
        if fmt == "csv":
            yield from _csv_batches(p, batch_size, columns)
        elif fmt == "parquet":
            yield from _parquet_batches(p, batch_size, columns)
        else:
            yield from _jsonl_batches(p, batch_size, columns)
    except pa.ArrowException as exc:
        raise _fatal(p, f"cannot parse the {fmt} file: {_one_line(exc)}") from None


def _csv_batches(
    path: Path, batch_size: int, columns: list[str] | None
) -> Iterator[tuple[pa.Table, np.ndarray, list[Problem]]]:
    header = _csv_header(path)
    seen: set[str] = set()
    for h in header:
        if h in seen:
            raise _fatal(path, f"duplicate column {h!r} in the header", 0, h)
        seen.add(h)
    bad: list[Problem] = []

    def on_invalid(row: Any) -> str:
        line = row.number if row.number is not None else 0
        msg = f"expected {row.expected_columns} fields, got {row.actual_columns}; row skipped"
        bad.append(Problem(path.name, max(line - 1, 0), None, msg))
        return "skip"

    reader = pacsv.open_csv(
        path,
        read_options=pacsv.ReadOptions(
            use_threads=False,
            block_size=1 << 22,
            skip_rows=1,
            column_names=header,
            encoding="utf8",
        ),
        parse_options=pacsv.ParseOptions(invalid_row_handler=on_invalid),
        convert_options=pacsv.ConvertOptions(
            column_types={h: pa.string() for h in header},
            strings_can_be_null=False,
            quoted_strings_can_be_null=False,
            include_columns=columns,
        ),
    )
    tables = (pa.Table.from_batches([b]) for b in reader)
    yield from _rebatch(tables, batch_size, bad, columns if columns is not None else header)


def _parquet_batches(
    path: Path, batch_size: int, columns: list[str] | None
) -> Iterator[tuple[pa.Table, np.ndarray, list[Problem]]]:
    try:
        pf = pq.ParquetFile(path)
    except (pa.ArrowException, OSError) as exc:
        raise _fatal(path, f"cannot read the Parquet file: {_one_line(exc)}") from None
    start = 1
    for batch in pf.iter_batches(batch_size=batch_size, columns=columns):
        n = batch.num_rows
        yield pa.Table.from_batches([batch]), np.arange(start, start + n, dtype=np.int64), []
        start += n


def _jsonl_batches(
    path: Path, batch_size: int, columns: list[str] | None
) -> Iterator[tuple[pa.Table, np.ndarray, list[Problem]]]:
    names: list[str] | None = None
    buf: list[dict[str, Any]] = []
    rows: list[int] = []

    def flush() -> tuple[pa.Table, np.ndarray, list[Problem]]:
        assert names is not None
        wanted = names if columns is None else [c for c in names if c in columns]
        data = {c: pa.array([_json_cell(r.get(c)) for r in buf], pa.string()) for c in wanted}
        out = (pa.table(data), np.asarray(rows, dtype=np.int64), [])
        buf.clear()
        rows.clear()
        return out

    with path.open(encoding="utf-8-sig") as fh:
        for line_no, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            record = _json_record(path, line, line_no)
            if names is None:
                names = list(record)
            buf.append(record)
            rows.append(line_no)
            if len(buf) >= batch_size:
                yield flush()
    if buf:
        yield flush()


def _rebatch(
    tables: Iterator[pa.Table], size: int, problems: list[Problem], names: list[str]
) -> Iterator[tuple[pa.Table, np.ndarray, list[Problem]]]:
    """Re-cut a stream of tables into tables of exactly ``size`` rows (the last may be shorter).

    ``problems`` fills up with the records the parser skipped; their data-row numbers are left
    out of the numbering, so the rows after a malformed record keep their true numbers.
    """
    pending: list[pa.Table] = []
    n_pending = 0
    start = 1
    skipped: list[int] = []

    def emit(table: pa.Table) -> tuple[pa.Table, np.ndarray, list[Problem]]:
        nonlocal start
        found = list(problems)
        problems.clear()
        skipped.extend(p.row for p in found)
        n = table.num_rows
        rows = np.arange(start, start + n + len(skipped), dtype=np.int64)
        rows = rows[~np.isin(rows, skipped)][:n]
        if n:
            start = int(rows[-1]) + 1
        return table, rows, found

    for t in tables:
        pending.append(t)
        n_pending += t.num_rows
        while n_pending >= size:
            whole = pa.concat_tables(pending)
            yield emit(whole.slice(0, size))
            rest = whole.slice(size)
            pending, n_pending = [rest], rest.num_rows
    if n_pending:
        yield emit(pa.concat_tables(pending))
    if problems:
        yield emit(pa.table({c: pa.array([], pa.string()) for c in names}))


def resolve_columns(
    headers: list[str],
    spec: FeatureSpec | None,
    file: str,
    schema: Schema | None = None,
    required: tuple[str, ...] | None = None,
) -> tuple[dict[str, str], list[Problem]]:
    """Map canonical names to source headers through ``spec.columns``.

    Returns ``(mapping canonical -> source, problems)``: errors for a missing required column or
    two source columns landing on one canonical name; warnings for source columns not in the schema
    (ignored). A header equal to a canonical name maps to itself unless the spec renames it.
    ``required`` replaces the schema's required columns (``sentencing predict`` needs no outcome).

    >>> m, probs = resolve_columns(["案号", "判决日期", "刑期", "x"], None, "c.csv")
    >>> [str(p) for p in probs if p.severity == "error"][:1]
    ['c.csv:header:case_id: missing required column']
    >>> from sentencing_cli.data.features import load_feature_spec
    >>> resolve_columns(["案号", "判决日期", "刑期"], load_feature_spec(None), "c.csv")
    ({'case_id': '案号', 'judgment_date': '判决日期', 'sentence_months': '刑期'}, [])
    """
    schema = schema or load_schema()
    renames = spec.columns if spec is not None else {}
    mapping: dict[str, str] = {}
    problems: list[Problem] = []
    for h in headers:
        canon = renames.get(h, h)
        if canon not in schema:
            problems.append(Problem(file, 0, h, "column is not in the schema; ignored", "warning"))
            continue
        if canon in mapping:
            problems.append(
                Problem(file, 0, canon, f"columns {mapping[canon]!r} and {h!r} both give {canon}")
            )
            continue
        mapping[canon] = h
    for name in schema.required_columns if required is None else required:
        if name not in mapping:
            problems.append(Problem(file, 0, name, "missing required column"))
    return mapping, problems


# ---------------------------------------------------------------------------------------------
# Coercion: one function per schema type, each returning (Arrow array, [(index, message)]).

_ARROW_TYPES: dict[str, pa.DataType] = {
    "string": pa.string(),
    "date": pa.date32(),
    "number": pa.float64(),
    "integer": pa.int64(),
    "boolean": pa.bool_(),
}


def canonical_arrow_schema(schema: Schema | None = None) -> pa.Schema:
    """The Arrow schema of every table :func:`read_cases` yields (schema columns, then ``row``)."""
    schema = schema or load_schema()
    fields = [pa.field(f.name, _ARROW_TYPES[f.type]) for f in schema.fields]
    return pa.schema([*fields, pa.field(ROW_COLUMN, pa.int64())])


def _strings(arr: pa.Array) -> pa.Array:
    """Trimmed strings with empty cells as null."""
    if not (pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type)):
        arr = pc.cast(arr, pa.string())
    s = pc.utf8_trim_whitespace(arr)
    return pc.if_else(pc.equal(s, ""), pa.scalar(None, pa.string()), s)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value)


def _idx(mask: np.ndarray) -> list[int]:
    return np.flatnonzero(mask).tolist()


def _numbers(arr: pa.Array, integer: bool) -> tuple[pa.Array, list[tuple[int, str]]]:
    what = "an integer" if integer else "a number"
    errs: list[tuple[int, str]] = []
    if pa.types.is_integer(arr.type) or pa.types.is_floating(arr.type):
        # null -> NaN; a NaN stored in a float column is empty too
        vals = pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False).copy()
        raw: np.ndarray | None = None
    elif pa.types.is_boolean(arr.type):
        vals = pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False).copy()
        raw = None
    else:
        s = _strings(arr)
        raw = s.to_numpy(zero_copy_only=False)
        try:
            vals = pc.cast(s, pa.float64()).to_numpy(zero_copy_only=False).copy()
            parsed_nan = np.isnan(vals) & pc.is_valid(s).to_numpy(zero_copy_only=False)
        except pa.ArrowInvalid:
            vals = np.full(len(s), np.nan)
            parsed_nan = np.zeros(len(s), dtype=bool)
            for i, v in enumerate(raw):
                if v is None:
                    continue
                try:
                    vals[i] = float(v)
                except ValueError:
                    errs.append((i, f"expected {what}, got {v!r}"))
                    continue
                parsed_nan[i] = np.isnan(vals[i])
        for i in _idx(parsed_nan):
            errs.append((i, f"expected {what}, got {raw[i]!r}"))
    bad_inf = np.isinf(vals)
    for i in _idx(bad_inf):
        errs.append((i, f"expected a finite number, got {_fmt(float(vals[i]))}"))
    vals[bad_inf] = np.nan
    if integer:
        frac = np.isfinite(vals) & (vals != np.floor(vals))
        for i in _idx(frac):
            got = repr(raw[i]) if raw is not None else _fmt(float(vals[i]))
            errs.append((i, f"expected an integer, got {got}"))
        vals[frac] = np.nan
        huge = np.abs(np.nan_to_num(vals)) > 2.0**53
        for i in _idx(huge):
            got = repr(raw[i]) if raw is not None else _fmt(float(vals[i]))
            errs.append((i, f"integer out of range, got {got}"))
        vals[huge] = np.nan
        mask = np.isnan(vals)
        out = pa.array(np.where(mask, 0, vals).astype(np.int64), pa.int64(), mask=mask)
    else:
        out = pa.array(vals, pa.float64(), mask=np.isnan(vals))
    return out, errs


def _dates(arr: pa.Array) -> tuple[pa.Array, list[tuple[int, str]]]:
    if pa.types.is_date(arr.type):
        return pc.cast(arr, pa.date32()), []
    if pa.types.is_timestamp(arr.type):
        return pc.cast(pc.cast(arr, pa.timestamp("s"), safe=False), pa.date32()), []
    s = _strings(arr)
    parsed = pc.strptime(s, format="%Y-%m-%d", unit="s", error_is_null=True)
    back = pc.strftime(parsed, format="%Y-%m-%d")
    iso = pc.match_substring_regex(s, _ISO_DATE)
    ok = pc.and_kleene(iso, pc.equal(back, s))
    bad = pc.and_(pc.is_valid(s), pc.invert(pc.fill_null(ok, False)))
    bad_np = bad.to_numpy(zero_copy_only=False)
    errs: list[tuple[int, str]] = []
    if bad_np.any():
        raw = s.to_numpy(zero_copy_only=False)
        iso_np = pc.fill_null(iso, False).to_numpy(zero_copy_only=False)
        for i in _idx(bad_np):
            if iso_np[i]:
                errs.append((i, f"impossible date {raw[i]!r}"))
            else:
                errs.append((i, f"unparseable date {raw[i]!r}; expected YYYY-MM-DD"))
    out = pc.if_else(bad, pa.scalar(None, pa.date32()), pc.cast(parsed, pa.date32()))
    return out, errs


def _map_strings(
    s: pa.Array, table: dict[str, Any], out_type: pa.DataType
) -> tuple[pa.Array, np.ndarray]:
    """Look each lower-cased string up in ``table``, once per distinct value.

    Returns the mapped Arrow array (null where empty or unknown) and the mask of unknown values.
    """
    enc = pc.utf8_lower(s).dictionary_encode()
    if isinstance(enc, pa.ChunkedArray):
        enc = enc.combine_chunks()
    keys = enc.dictionary.to_pylist()
    bad_key = np.array([k not in table for k in keys] + [False], dtype=bool)
    mapped = pa.array([table.get(k) for k in keys] + [None], out_type)
    idx = pc.fill_null(enc.indices, len(keys)).to_numpy(zero_copy_only=False).astype(np.int64)
    return mapped.take(pa.array(idx)), bad_key[idx]


def _booleans(arr: pa.Array, f: Field) -> tuple[pa.Array, list[tuple[int, str]]]:
    if pa.types.is_boolean(arr.type):
        return arr, []
    if pa.types.is_integer(arr.type):
        v = pc.cast(arr, pa.int64()).to_numpy(zero_copy_only=False)
        mask = pc.is_null(arr).to_numpy(zero_copy_only=False)
        bad = ~mask & (v != 0) & (v != 1)
        errs = [(i, f"expected a boolean, got {int(v[i])}") for i in _idx(bad)]
        return pa.array(v == 1, pa.bool_(), mask=mask | bad), errs
    s = _strings(arr)
    table: dict[str, Any] = dict.fromkeys(f.true_values, True) | dict.fromkeys(
        f.false_values, False
    )
    vals, bad = _map_strings(s, table, pa.bool_())
    errs: list[tuple[int, str]] = []
    if bad.any():
        raw = s.to_numpy(zero_copy_only=False)
        pairs = zip(f.true_values[:3], f.false_values[:3], strict=False)
        spell = "/".join(f"{t}|{fv}" for t, fv in pairs)
        errs = [(i, f"expected a boolean ({spell}), got {raw[i]!r}") for i in _idx(bad)]
    return vals, errs


def _strings_field(arr: pa.Array, f: Field) -> tuple[pa.Array, list[tuple[int, str]]]:
    s = _strings(arr)
    if f.enum is None:
        return s, []
    table: dict[str, Any] = {v.lower(): v for v in f.enum}
    table |= {k.lower(): v for k, v in f.aliases.items()}
    vals, bad = _map_strings(s, table, pa.string())
    errs: list[tuple[int, str]] = []
    if bad.any():
        raw = s.to_numpy(zero_copy_only=False)
        allowed = ", ".join(f.enum)
        errs = [(i, f"{raw[i]!r} is not one of {allowed}") for i in _idx(bad)]
    return vals, errs


def _coerce_field(arr: pa.Array, f: Field) -> tuple[pa.Array, list[tuple[int, str]]]:
    if f.type == "number":
        return _numbers(arr, integer=False)
    if f.type == "integer":
        return _numbers(arr, integer=True)
    if f.type == "date":
        return _dates(arr)
    if f.type == "boolean":
        return _booleans(arr, f)
    return _strings_field(arr, f)


def _limits(out: pa.Array, f: Field) -> list[tuple[int, str]]:
    if f.type not in ("number", "integer") or (f.minimum is None and f.maximum is None):
        return []
    vals = pc.cast(out, pa.float64()).to_numpy(zero_copy_only=False)
    errs: list[tuple[int, str]] = []
    with np.errstate(invalid="ignore"):
        if f.minimum is not None:
            for i in _idx(vals < f.minimum):
                errs.append((i, f"must be >= {f.minimum:g}, got {_fmt(float(vals[i]))}"))
        if f.maximum is not None:
            for i in _idx(vals > f.maximum):
                errs.append((i, f"must be <= {f.maximum:g}, got {_fmt(float(vals[i]))}"))
    return errs


def coerce_batch(
    raw: pa.Table,
    rows: np.ndarray,
    mapping: dict[str, str],
    file: str,
    schema: Schema | None = None,
) -> tuple[pa.Table, list[Problem]]:
    """The canonical table of one raw batch, and the problems of its cells.

    Every schema column is present in the result, in schema order, plus ``row``; absent columns
    and empty cells take the field's default (or stay null); bad cells become null.

    >>> raw = pa.table(
    ...     {
    ...         "case_id": ["a", "b"],
    ...         "judgment_date": ["2020-01-31", "2020-02-30"],
    ...         "sentence_months": ["12", ""],
    ...         "victims_minor": ["1", "-2"],
    ...     }
    ... )
    >>> m = {c: c for c in raw.column_names}
    >>> t, probs = coerce_batch(raw, np.array([1, 2]), m, "c.csv")
    >>> for p in probs:
    ...     print(p)
    c.csv:2:judgment_date: impossible date '2020-02-30'
    c.csv:2:victims_minor: must be >= 0, got -2
    >>> t.column("victims_slight").to_pylist(), t.column("sentence_months").to_pylist()
    ([0, 0], [12.0, None])
    """
    schema = schema or load_schema()
    n = raw.num_rows
    columns: list[pa.Array] = []
    problems: list[Problem] = []
    for f in schema.fields:
        atype = _ARROW_TYPES[f.type]
        if f.name in mapping:
            src = raw.column(mapping[f.name]).combine_chunks()
            out, errs = _coerce_field(src, f)
            errs += _limits(out, f)
            if errs:
                bad = np.zeros(n, dtype=bool)
                bad[[i for i, _ in errs]] = True
                out = pc.if_else(pa.array(bad), pa.scalar(None, atype), out)
            for i, msg in errs:
                problems.append(Problem(file, int(rows[i]), f.name, msg))
            if f.value_required:
                empty = pc.is_null(out).to_numpy(zero_copy_only=False)
                already = {i for i, _ in errs}
                for i in _idx(empty):
                    if i not in already:
                        problems.append(
                            Problem(
                                file, int(rows[i]), f.name, f"empty value; {f.name} is required"
                            )
                        )
            if f.default is not None:
                out = pc.fill_null(out, pa.scalar(f.default, atype))
        elif f.default is not None:
            out = pa.array([f.default] * n, atype)
        else:
            out = pa.nulls(n, atype)
        columns.append(out)
    columns.append(pa.array(rows, pa.int64()))
    problems.sort(key=lambda p: p.row)
    return pa.Table.from_arrays(columns, schema=canonical_arrow_schema(schema)), problems


# ---------------------------------------------------------------------------------------------


class CaseStream:
    """Iterable of canonical ``pyarrow.Table`` batches in replay order (see :func:`read_cases`).

    Attributes:
        path: the input file.
        spec: the feature spec whose column mapping applies.
        batch_size: rows per yielded table (the last may be shorter).
        source_sha256: hex SHA-256 of the input file's bytes.
        n_rows: total data rows.
        n_no_term: rows without a month term (life, death, exempt or empty ``sentence_months``):
            yielded, predicted, not learned from.
        sorted_on_disk: whether the file was already in replay order (then it is streamed).
        warnings: the validation warnings (at most ``limit`` of them kept).
    """

    def __init__(
        self,
        path: Path,
        spec: FeatureSpec,
        batch_size: int,
        limit: int = 1000,
        required: tuple[str, ...] | None = None,
    ) -> None:
        from sentencing_cli.data.validate import validate_cases

        self.path = path
        self.spec = spec
        self.batch_size = batch_size
        report = validate_cases(path, spec, limit=limit, batch_size=batch_size, required=required)
        if report.n_errors:
            first = next(p for p in report.problems if p.severity == "error")
            more = report.n_errors - 1
            tail = f" (and {more} more errors; run `sentencing validate`)" if more else ""
            raise DataError(f"{first}{tail}")
        self.source_sha256: str = report.sha256
        self.n_rows: int = report.n_rows
        self.n_no_term: int = report.n_no_term
        self.sorted_on_disk: bool = report.sorted
        self.warnings: list[Problem] = [p for p in report.problems if p.severity == "warning"]
        self._mapping = report.mapping

    def _canonical(self) -> Iterator[pa.Table]:
        for raw, rows, _ in raw_batches(self.path, self.batch_size):
            table, _ = coerce_batch(raw, rows, self._mapping, self.path.name)
            yield table

    def __iter__(self) -> Iterator[pa.Table]:
        if self.sorted_on_disk:
            yield from self._canonical()
            return
        whole = pa.concat_tables(list(self._canonical()))
        order = pc.sort_indices(
            whole, sort_keys=[("judgment_date", "ascending"), ("case_id", "ascending")]
        )
        whole = whole.take(order)
        for start in range(0, whole.num_rows, self.batch_size):
            yield whole.slice(start, self.batch_size)

    def read_all(self) -> pa.Table:
        """All batches concatenated into one table (for small files and tests)."""
        return pa.concat_tables(list(self), promote_options="none")


def read_cases(
    path: str | Path,
    spec: FeatureSpec | None = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
    required: tuple[str, ...] | None = None,
) -> CaseStream:
    """Validate a case table and return the stream of its canonical batches in replay order.

    ``spec`` None means the default feature spec (its ``[columns]`` mapping applies);
    ``required`` replaces the schema's required columns (see :func:`resolve_columns`). Raises
    :class:`DataError` with ``file:row:column: message`` on the first error, before any batch.

    >>> from sentencing_cli.data.paths import sample_dir
    >>> stream = read_cases(sample_dir() / "cases.csv", batch_size=2000)
    >>> [t.num_rows for t in stream], stream.n_rows, len(stream.source_sha256)
    ([2000, 2000, 1000], 5000, 64)
    """
    from sentencing_cli.data.features import load_feature_spec

    if batch_size < 1:
        raise DataError(f"batch_size must be >= 1, got {batch_size}")
    spec = spec if spec is not None else load_feature_spec(None)
    return CaseStream(Path(path), spec, batch_size, required=required)


def write_table(table: pa.Table, path: str | Path) -> None:
    """Write a canonical table as CSV, Parquet or JSON Lines by extension (``row`` dropped).

    CSV cells: integers without decimals, other numbers with ``repr``, booleans ``true|false``,
    dates ISO, nulls empty. Used for round trips and conversions.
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
