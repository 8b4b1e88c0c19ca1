"""Readers: a CSV, Parquet or JSON Lines case table as record batches with their row numbers.

:func:`raw_batches` yields the source table in batches of at most ``batch_size`` rows, with the
source column names (before any mapping): CSV and JSON Lines cells as strings, Parquet columns in
their own types. Each batch comes with the 1-based data-row number of every record, so that every
problem found later can name its row. :func:`source_columns` gives the header alone.

Each format has its own batch reader (:func:`_csv_batches`, :func:`_parquet_batches`,
:func:`_jsonl_batches`); none of them validates anything beyond parsing.
"""

from __future__ import annotations

import csv
import io
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.data.problems import AtLine, Problem, ProblemError, fatal, one_line
from sentencing_cli.data.sniff import CsvQuotes, byte_place, csv_quotes, detect_format

__all__ = ["DEFAULT_BATCH_SIZE", "RawBatch", "count_rows", "raw_batches", "source_columns"]

#: Bytes of CSV read at a time; grown (x4) up to ``_CSV_BLOCK_MAX`` for a file with huge rows.
_CSV_BLOCK = 1 << 22
_CSV_BLOCK_MAX = 1 << 28


#: ``(table, rows, problems)``: source columns, 1-based data-row numbers (int64), records that
#: could not be parsed at all (skipped).
RawBatch = tuple[pa.Table, np.ndarray, list[Problem]]


def _text_encoding(encoding: str) -> str:
    """Python's name for reading text: UTF-8 drops a byte-order mark."""
    import codecs

    return "utf-8-sig" if codecs.lookup(encoding).name == "utf-8" else encoding


def _arrow_encoding(encoding: str) -> str:
    """Arrow's name: ``utf8`` reads UTF-8 as it is; any other is transcoded by Python's codec."""
    return "utf8" if _text_encoding(encoding) == "utf-8-sig" else encoding


def _csv_header(path: Path, encoding: str = "utf-8") -> list[str]:
    return _csv_header_lines(path, encoding)[0]


def _csv_header_lines(path: Path, encoding: str = "utf-8") -> tuple[list[str], int]:
    """The header's names and the physical lines it spans (a quoted name may hold a newline)."""
    with path.open(encoding=_text_encoding(encoding), newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise fatal(path, "empty file: no header and no data rows") from None
        except csv.Error as exc:
            raise fatal(path, f"cannot parse the header: {exc}") from None
    return [h.strip() for h in header], max(reader.line_num, 1)


def _parquet_file(path: Path) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(path)
    except (pa.ArrowException, OSError) as exc:
        raise fatal(path, f"cannot read the Parquet file: {one_line(exc)}") from None


def source_columns(path: str | Path, encoding: str = "utf-8") -> list[str]:
    """The column names of the file as written (before any mapping); ``encoding`` of a CSV or
    JSON Lines file.

    >>> from sentencing_cli.data.paths import sample_dir
    >>> source_columns(sample_dir() / "cases.csv")[:2]
    ['case_id', 'judgment_date']
    """
    p = Path(path)
    fmt = detect_format(p)
    if fmt == "csv":
        return _csv_header(p, encoding)
    if fmt == "parquet":
        return list(_parquet_file(p).schema_arrow.names)
    with p.open(encoding=_text_encoding(encoding)) as fh:
        for line_no, line in enumerate(fh, start=1):
            if line.strip():
                record = _json_record(p, line, line_no)
                return list(record)
    raise fatal(p, "empty file: no records")


def count_rows(path: str | Path) -> int | None:
    """The number of data rows when the file says it without being read (Parquet), else None."""
    p = Path(path)
    if detect_format(p) != "parquet":
        return None
    return int(_parquet_file(p).metadata.num_rows)


def _json_record(path: Path, line: str, line_no: int) -> dict[str, Any]:
    try:
        record = json.loads(line)
    except json.JSONDecodeError as exc:
        raise fatal(path, f"not valid JSON: {exc.msg} (column {exc.colno})", line_no) from None
    except RecursionError:
        raise fatal(path, "not valid JSON: values nested too deeply", line_no) from None
    except ValueError:  # an integer of more digits than Python converts (sys.int_info)
        raise fatal(
            path,
            f"not valid JSON: a number with more than {sys.get_int_max_str_digits()} digits",
            line_no,
        ) from None
    if not isinstance(record, dict):
        raise fatal(path, "a JSON Lines record must be an object {...}", line_no)
    if "\\u" in line:  # only an escape can produce a lone surrogate (the bytes are UTF-8)
        _check_unicode(path, record, line_no)
    return record


def _check_unicode(path: Path, record: dict[str, Any], line_no: int) -> None:
    """Refuse a lone surrogate escape (``"\\ud800"``): not a character, cannot be stored."""
    for key, value in record.items():
        try:
            key.encode("utf-8")
            if not isinstance(value, int | float | bool) and value is not None:
                json.dumps(value, ensure_ascii=False).encode("utf-8")
        except UnicodeEncodeError as exc:
            bad = exc.object[exc.start : exc.end].encode("unicode_escape").decode("ascii")
            raise fatal(
                path,
                f"invalid text: a lone surrogate escape ({bad}) is not a character",
                line_no,
                key,
            ) from None
        except RecursionError:
            raise fatal(path, "values nested too deeply", line_no, key) from None


def _json_cell(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float | str):
        return str(value)
    return json.dumps(value, ensure_ascii=False)


def raw_batches(
    path: str | Path,
    batch_size: int = DEFAULT_BATCH_SIZE,
    columns: list[str] | None = None,
    encoding: str = "utf-8",
    quotes: CsvQuotes | None = None,
) -> Iterator[RawBatch]:
    """The source table in batches of at most ``batch_size`` rows, with source column names.

    Yields ``(table, rows, problems)``: ``rows`` the 1-based data-row numbers (int64) of the
    records, ``problems`` records that could not be parsed at all (a CSV row with the wrong number
    of fields, skipped). ``columns`` restricts the source columns read; ``encoding`` is that of a
    CSV or JSON Lines file (transcoded to UTF-8 on the way); ``quotes`` what
    :func:`~sentencing_cli.data.sniff.scan_table` found in a CSV file (scanned here when not
    given). Raises :class:`~sentencing_cli.errors.DataError` when the file cannot be parsed.

    >>> from sentencing_cli.data.paths import sample_dir
    >>> [(t.num_rows, int(r[0])) for t, r, _ in raw_batches(sample_dir() / "cases.csv", 3000)]
    [(3000, 1), (2000, 3001)]
    """
    p = Path(path)
    fmt = detect_format(p)
    try:
        if fmt == "csv":
            yield from _csv_batches(
                p, batch_size, columns, encoding, quotes or csv_quotes(p, encoding)
            )
        elif fmt == "parquet":
            yield from _parquet_batches(p, batch_size, columns)
        else:
            yield from _jsonl_batches(p, batch_size, columns, encoding)
    except pa.ArrowException as exc:
        raise fatal(p, f"cannot parse the {fmt} file: {one_line(exc)}") from None
    except OSError as exc:  # Arrow's errors of a corrupt Parquet page (bit width, snappy) too
        raise fatal(p, f"cannot read the {fmt} file: {one_line(exc)}") from None


def _csv_batches(
    path: Path,
    batch_size: int,
    columns: list[str] | None,
    encoding: str = "utf-8",
    quotes: CsvQuotes | None = None,
) -> Iterator[RawBatch]:
    quotes = quotes or CsvQuotes()
    if quotes.open_quote is not None:
        raise _unterminated(path, quotes, encoding)
    header, header_lines = _csv_header_lines(path, encoding)
    seen: set[str] = set()
    for h in header:
        if h in seen:
            raise fatal(path, f"duplicate column {h!r} in the header", 0, h)
        seen.add(h)
    bad: list[Problem] = []
    reported: set[int] = set()

    def on_invalid(row: Any) -> str:
        line = row.number if row.number is not None else 0
        if line not in reported:  # (a re-read after growing the block sees it again)
            reported.add(line)
            msg = f"expected {row.expected_columns} fields, got {row.actual_columns}; row skipped"
            row_no = max(line - header_lines, 0)  # (Arrow numbers records, not lines)
            bad.append(Problem(str(path), row_no, None, msg, lines=quotes.lines))
        return "skip"

    tables = _csv_tables(path, header, on_invalid, columns, header_lines, encoding, quotes)
    yield from _rebatch(tables, batch_size, bad, columns if columns is not None else header)


def _unterminated(path: Path, quotes: CsvQuotes, encoding: str = "utf-8") -> ProblemError:
    """The error for a quote never closed: Arrow would read the rest of the file into that one
    cell, and the records after it would be lost without a word. It names the line of the quote
    and, in a data row, the column of its cell; its row is the data row of the record holding
    the quote (:func:`~sentencing_cli.data.sniff.byte_place`)."""
    assert quotes.open_quote is not None
    msg = "unterminated quoted field: the quote that opens it is never closed"
    row, line = byte_place(path, quotes.open_quote, encoding)
    if not row:  # in the header
        return fatal(path, msg)
    column = None
    if quotes.open_record:  # (0 in a file of lone \r line ends: the scan follows \n only)
        with path.open("rb") as fh:
            fh.seek(quotes.open_record)
            before = fh.read(quotes.open_quote - quotes.open_record)
        header = _csv_header(path, encoding)
        text = before.decode(_text_encoding(encoding), errors="replace")
        index = len(next(csv.reader(io.StringIO(text, newline="")), [""])) - 1
        column = header[index] if index < len(header) else None
    return fatal(path, msg, row, column, lines=AtLine(line))


def _csv_tables(
    path: Path,
    header: list[str],
    on_invalid: Any,
    columns: list[str] | None,
    header_lines: int = 1,
    encoding: str = "utf-8",
    quotes: CsvQuotes | None = None,
) -> Iterator[pa.Table]:
    """The CSV records as tables. Arrow reads blocks of ``_CSV_BLOCK`` bytes and cannot parse a
    row much larger than one block ("straddling object"): the file is then read again with a
    block four times larger, skipping the records already yielded, up to ``_CSV_BLOCK_MAX``.
    ``quotes``: what the quote scan found (:class:`CsvQuotes`: whether a quoted field holds a
    line break)."""
    quotes = quotes or CsvQuotes()
    newlines = quotes.newlines
    block, done = _CSV_BLOCK, 0
    while True:
        skip = done
        try:
            for b in _open_csv(
                path, header, on_invalid, columns, block, header_lines, encoding, newlines
            ):
                t = pa.Table.from_batches([b])
                if skip:
                    cut = min(skip, t.num_rows)
                    t, skip = t.slice(cut), skip - cut
                    if not t.num_rows:
                        continue
                done += t.num_rows
                yield t
            return
        except pa.ArrowInvalid as exc:
            if "straddl" not in str(exc):
                raise
            if block >= _CSV_BLOCK_MAX:
                row = _first_long_row(path, _CSV_BLOCK_MAX, encoding)
                mib = _CSV_BLOCK_MAX >> 20
                msg = f"a row larger than {mib} MiB, the largest CSV row accepted"
                raise fatal(path, msg, row, lines=quotes.lines) from None
            block *= 4


def _open_csv(
    path: Path,
    header: list[str],
    on_invalid: Any,
    columns: list[str] | None,
    block: int,
    header_lines: int = 1,
    encoding: str = "utf-8",
    newlines: bool = False,
) -> pacsv.CSVStreamingReader:
    return pacsv.open_csv(
        path,
        read_options=pacsv.ReadOptions(
            use_threads=False,
            block_size=block,
            skip_rows=header_lines,  # (physical lines)
            column_names=header,
            encoding=_arrow_encoding(encoding),
        ),
        # a line break in a quoted field: Arrow must then cut its blocks at record ends, not at
        # any line break (a record cut in two at a block's end is refused); only then, so that
        # every other file is read exactly as before
        parse_options=pacsv.ParseOptions(
            invalid_row_handler=on_invalid, newlines_in_values=newlines
        ),
        convert_options=pacsv.ConvertOptions(
            column_types={h: pa.string() for h in header},
            strings_can_be_null=False,
            quoted_strings_can_be_null=False,
            include_columns=columns,
        ),
    )


def _first_long_row(path: Path, limit: int, encoding: str = "utf-8") -> int:
    """1-based data row of the first CSV record longer than ``limit`` characters (0: unknown),
    numbered as Arrow numbers them (a blank line is no record)."""
    old = csv.field_size_limit(sys.maxsize)
    row = 0
    try:
        with path.open(encoding=_text_encoding(encoding), newline="") as fh:
            for i, rec in enumerate(csv.reader(fh)):
                if i and not rec:
                    continue
                if sum(len(c) + 1 for c in rec) > limit:
                    return row  # (the header is row 0)
                row += 1
    finally:
        csv.field_size_limit(old)
    return 0


def _parquet_batches(path: Path, batch_size: int, columns: list[str] | None) -> Iterator[RawBatch]:
    pf = _parquet_file(path)
    start = 1
    for batch in pf.iter_batches(batch_size=batch_size, columns=columns):
        n = batch.num_rows
        yield pa.Table.from_batches([batch]), np.arange(start, start + n, dtype=np.int64), []
        start += n


def _jsonl_batches(
    path: Path, batch_size: int, columns: list[str] | None, encoding: str = "utf-8"
) -> Iterator[RawBatch]:
    """JSON Lines records in batches; the first record's keys are the columns (a later key
    outside them is an error: ignoring it would drop that column's values silently)."""
    names: list[str] | None = None
    known: set[str] = set()
    buf: list[dict[str, Any]] = []
    rows: list[int] = []

    def flush() -> RawBatch:
        assert names is not None
        wanted = names if columns is None else [c for c in names if c in columns]
        data = {c: pa.array([_json_cell(r.get(c)) for r in buf], pa.string()) for c in wanted}
        out = (pa.table(data), np.asarray(rows, dtype=np.int64), [])
        buf.clear()
        rows.clear()
        return out

    with path.open(encoding=_text_encoding(encoding)) as fh:
        for line_no, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            record = _json_record(path, line, line_no)
            if names is None:
                names = list(record)
                known = set(names)
            elif not known.issuperset(record):  # a column the first record did not give
                new = next(k for k in record if k not in known)
                raise fatal(
                    path,
                    f"key {new!r} is not in the first record, whose keys are the table's"
                    " columns; give every column in the first record (null when empty)",
                    line_no,
                    new,
                )
            buf.append(record)
            rows.append(line_no)
            if len(buf) >= batch_size:
                yield flush()
    if buf:
        yield flush()


def _rebatch(
    tables: Iterator[pa.Table], size: int, problems: list[Problem], names: list[str]
) -> Iterator[RawBatch]:
    """Re-cut a stream of tables into tables of exactly ``size`` rows (the last may be shorter).

    ``problems`` fills up with the records the parser skipped; their data-row numbers are left
    out of the numbering, so the rows after a malformed record keep their true numbers.
    """
    pending: list[pa.Table] = []
    n_pending = 0
    start = 1
    skipped: list[int] = []

    def emit(table: pa.Table) -> RawBatch:
        nonlocal start
        found = list(problems)
        problems.clear()
        skipped.extend(p.row for p in found)
        n = table.num_rows
        if not skipped:
            rows = np.arange(start, start + n, dtype=np.int64)
        else:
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
