"""Reading and featurising any table of cases under a generic spec (:mod:`.spec`).

:func:`read_generic` checks the file (format, bytes, header), coerces every column the spec uses to
its declared or inferred type column by column with the schema's coercions (numbers, the schema's
boolean vocabulary plus declared spellings, ISO dates, strings), reports every bad cell as
``file:row:column: message``, and returns a :class:`GenericStream`: the canonical batches in
replay order (``order = "date"``: date ascending, ties by id; ``order = "row"``: file order),
each checked as it is read (:class:`GenericCheck`; a table in order is never held whole). A
:class:`GenericFeaturiser` turns each batch into a :class:`GenericBatch`.

The model learns on the target's scale after ``target_transform`` (``log`` or ``log1p``), with the
bounds transformed alike; :func:`inverse_target` brings predictions back to the original scale.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = (d / "t.csv").write_text("days,priors,court\\n10,1,A\\n20,3,B\\n15,2.5,A\\n")
>>> from sentencing_cli.data.spec import parse_generic_spec
>>> spec = parse_generic_spec(
...     {
...         "spec_version": 2,
...         "profile": "generic",
...         "table": {"target": "days", "order": "row"},
...         "features": {
...             "numeric": ["priors"],
...             "categorical": ["court"],
...             "scale": "standardize",
...             "max_levels": {"court": 2},
...         },
...     }
... )
>>> stream = read_generic(d / "t.csv", spec)
>>> feat = GenericFeaturiser(spec)
>>> batch = feat.transform(stream.read_all())
>>> feat.names
['intercept', 'priors', 'court=A', 'court=B', 'court=<other>']
>>> batch.phi.round(4).tolist()
[[1.0, 0.0, 1.0, 0.0, 0.0], [1.0, 0.7071, 0.0, 1.0, 0.0], [1.0, 0.3203, 1.0, 0.0, 0.0]]
>>> batch.case_id.tolist(), batch.y.tolist()
(['1', '2', '3'], [10.0, 20.0, 15.0])
"""

from __future__ import annotations

import contextlib
import copy
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from sentencing_cli.data.coerce import (
    MISSING_MARKERS,
    blank_markers,
    coerce_column,
    trimmed_strings,
)
from sentencing_cli.data.columns import separator_problem
from sentencing_cli.data.features import Featuriser
from sentencing_cli.data.keys import OrderScan, id_keys, repeated
from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.data.problems import LineMap, Problem, ProblemError, located, where_in
from sentencing_cli.data.readers import count_rows, raw_batches, source_columns
from sentencing_cli.data.scaling import RunningStandardiser, StatisticsOverflowError
from sentencing_cli.data.schema import Field, load_schema
from sentencing_cli.data.sniff import FileStamp, detect_format, scan_table
from sentencing_cli.data.spec import GenericSpec, did_you_mean
from sentencing_cli.errors import DataError

__all__ = [
    "GENERIC_FEATURISER_VERSION",
    "GenericBatch",
    "GenericFeaturiser",
    "GenericStream",
    "forward_target",
    "inverse_target",
    "read_generic",
]

GENERIC_FEATURISER_VERSION = 1
#: A table out of replay order of at most this many rows is held whole to be sorted; above it,
#: spilled in buckets of about :data:`BUCKET_ROWS` rows (:class:`GenericStream`).
GATHER_ROWS = 1 << 20
BUCKET_ROWS = 1 << 18
#: At most this many bucket files are open at once: a table of more than ``MAX_BUCKETS *
#: BUCKET_ROWS`` rows (67 M) gets larger buckets instead of more files (a process may open
#: only 1,024 files on many systems).
MAX_BUCKETS = 256
#: Files above this many bytes are parsed a batch ahead of their checks (``GenericCheck._ahead``).
AHEAD_BYTES = 1 << 22
#: The source-row column added to the coerced table; a name no real header has.
ROW = "\x00row"
_ARROW = {
    "string": pa.string(),
    "date": pa.date32(),
    "number": pa.float64(),
    "integer": pa.int64(),
    "boolean": pa.bool_(),
}


def forward_target(values: np.ndarray, transform: str) -> np.ndarray:
    """The model scale: ``log(y)``, ``log1p(y)`` or ``y`` (``log(0) = -inf``: an absent bound).

    >>> forward_target(np.array([1.0, np.e, 0.0]), "log").tolist()
    [0.0, 1.0, -inf]
    """
    v = np.asarray(values, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        if transform == "log":
            return np.log(v)
        if transform == "log1p":
            return np.log1p(v)
    return v.copy()


def inverse_target(values: np.ndarray, transform: str) -> np.ndarray:
    """Back to the original scale: ``exp``, ``expm1`` or the identity.

    A back-transformed prediction of ``log y`` is a *median* of ``y`` when the error on the log
    scale is symmetric, not a mean (``docs/tables.md``).

    >>> inverse_target(np.array([0.0, 1.0]), "log1p").round(6).tolist()
    [0.0, 1.718282]
    """
    v = np.asarray(values, dtype=np.float64)
    with np.errstate(over="ignore"):
        if transform == "log":
            return np.exp(v)
        if transform == "log1p":
            return np.expm1(v)
    return v.copy()


def _boolean_vocabulary() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The spellings of true and false the schema's boolean columns accept (是/否 included)."""
    for f in load_schema().fields:
        if f.type == "boolean":
            return f.true_values, f.false_values
    return ("true",), ("false",)  # pragma: no cover - the bundled schema has booleans


def _fields(spec: GenericSpec) -> dict[str, Field]:
    """A schema :class:`Field` for every column the spec uses (declared constraints applied)."""
    true_v, false_v = _boolean_vocabulary()
    out: dict[str, Field] = {}
    for name, kind in spec.kinds().items():
        decl = spec.columns.get(name)
        required = name in (spec.date, spec.predict_at, spec.id) or bool(decl and decl.required)
        out[name] = Field(
            name=name,
            type=kind,
            value_required=required,
            unique=name == spec.id,
            minimum=decl.minimum if decl else None,
            maximum=decl.maximum if decl else None,
            true_values=tuple(dict.fromkeys(true_v + (decl.true_values if decl else ()))),
            false_values=tuple(dict.fromkeys(false_v + (decl.false_values if decl else ()))),
        )
    return out


def _domain_errors(values: pa.Array, transform: str, what: str) -> list[tuple[int, str]]:
    """Cells outside the domain of ``log`` (must be > 0) or ``log1p`` (must be > -1)."""
    if transform == "none":
        return []
    v = pc.cast(values, pa.float64()).to_numpy(zero_copy_only=False)
    floor = 0.0 if transform == "log" else -1.0
    with np.errstate(invalid="ignore"):
        bad = np.flatnonzero(v <= floor)
    sign = ">" if transform == "log" else "> -1 for"
    need = f"{sign} 0" if transform == "log" else f"{sign} log1p"
    return [(int(i), f"{what} {transform} needs values {need}, got {v[i]:g}") for i in bad]


class GenericCheck:
    """Every check of one table under a generic spec, batch by batch (the generic profile's
    :class:`~sentencing_cli.data.validate.TableCheck`).

    Construction sniffs and hashes the file and checks its header (``header_problems``);
    :meth:`batches` reads it, coercing every used column and checking every row of a batch on
    that batch alone (bad cells, empty required values, ``lower >= upper``, ``predict_at`` after
    the date, targets outside their bounds), while counting rows and empty targets and, with
    ``keys``, following the replay order (:class:`~sentencing_cli.data.keys.OrderScan`) and a
    64-bit key of every id (:func:`~sentencing_cli.data.keys.id_keys`); :meth:`scan_keys` follows
    the same from the key columns alone. :meth:`duplicates` then confirms the repeated keys on
    the ids themselves. Nothing holds more than a batch of the table: 8 bytes a row for the ids'
    keys, and each distinct ``predict_at`` day. Fatal problems raise
    :class:`~sentencing_cli.data.problems.ProblemError`.
    """

    def __init__(self, path: Path, spec: GenericSpec, batch_size: int = DEFAULT_BATCH_SIZE):
        self.path = path
        self.name = str(path)  # (every problem names the file as given, as the built-in does)
        self.spec = spec
        self.batch_size = batch_size
        self.stamp = FileStamp.of(path)  # (before the hash: checked after the last read)
        self.sha256, self.quotes = scan_table(path, spec.encoding)
        # where a quoted field holds a line break: the line each row starts on, found only when
        # a problem's line is asked for (None: row r is line r + 1)
        self.lines = self.quotes.lines if self.quotes is not None else None
        self.headers = source_columns(path, spec.encoding)
        self.fields = _fields(spec)
        self.header_problems: list[Problem] = []
        seen: set[str] = set()
        for h in self.headers:
            if h in seen:
                self.header_problems.append(
                    Problem(self.name, 0, h, f"duplicate column {h!r} in the header")
                )
            seen.add(h)
        for col in self.fields:
            if col not in seen:
                hint = did_you_mean(col, self.headers)
                msg = f"missing column (used by the spec){hint}"
                self.header_problems.append(Problem(self.name, 0, col, msg))
        if not seen.issuperset(self.fields) and detect_format(path) == "csv":
            # (only then) a table separated by semicolons or tabs: say that instead
            wrong = separator_problem(self.name, self.headers)
            if wrong is not None:
                self.header_problems = [wrong]
        self.unused = [h for h in self.headers if h not in self.fields]
        self.n_rows = 0
        self.n_no_term = 0
        self.order = OrderScan()
        self._keys: list[np.ndarray] = []
        self._times: list[np.ndarray] = []
        self._held: list[tuple[pa.Array, pa.Array]] = []  # (date, tie) of scan_keys, in order

    def fresh(self) -> GenericCheck:
        """The same check with nothing read yet (the file is not sniffed or hashed again)."""
        new = copy.copy(self)
        new.n_rows, new.n_no_term, new.order = 0, 0, OrderScan()
        new._keys, new._times, new._held = [], [], []
        return new

    @property
    def sorted(self) -> bool:
        """Whether the rows followed so far are in replay order (always, for ``order = "row"``)."""
        return self.spec.order == "row" or self.order.sorted

    @property
    def key_columns(self) -> list[str]:
        """The columns whose every value must be known before the first batch in replay order:
        the id (repeats), the date (order) and ``predict_at`` (the days to snapshot at)."""
        spec = self.spec
        cols = [spec.id, spec.date if spec.order == "date" else None, spec.predict_at]
        return list(dict.fromkeys(c for c in cols if c is not None))

    def _follow(self, cols: dict[str, pa.Array], rows: np.ndarray) -> None:
        spec = self.spec
        if spec.id is not None:
            ids = cols[spec.id]
            present = ids if ids.null_count == 0 else ids.filter(pc.is_valid(ids))
            self._keys.append(np.sort(id_keys(present)))
        if spec.order == "date":
            ties = cols[spec.id] if spec.id is not None else pa.array(rows, pa.int64())
            self.order.add(ties, cols[spec.date])
        if spec.predict_at is not None:
            at = cols[spec.predict_at].to_numpy(zero_copy_only=False).astype("datetime64[D]")
            self._times.append(np.unique(at[~np.isnat(at)]))

    def _ahead(self, raw: Iterator[Any]) -> Iterator[Any]:
        """``raw`` parsed one batch ahead in a thread of its own (Arrow's readers release the
        GIL), as the built-in profile's ``TableCheck`` does: for a file of more than
        :data:`AHEAD_BYTES` only. (A small file gains nothing from the thread, and Arrow's CSV
        reader run in a thread on a file with a header and no rows sometimes aborts the process
        at its exit: ``terminate called without an active exception``.)"""
        if self.path.stat().st_size <= AHEAD_BYTES:
            return raw
        from sentencing_cli.io.background import ahead

        return ahead(raw, 1, name="sentencing-parse")

    def batches(
        self, keys: bool = False
    ) -> Iterator[tuple[pa.Table, list[Problem], list[Problem]]]:
        """Yield ``(table, cell problems, row problems)`` for each batch, in file order.

        ``table``: the used columns in their types plus :data:`ROW`; cell problems: records the
        parser skipped, bad cells and empty required values (in that order, column by column);
        row problems: the checks across the columns of a row.
        """
        raw = raw_batches(
            self.path,
            self.batch_size,
            list(self.fields),
            encoding=self.spec.encoding,
            quotes=self.quotes,
        )
        with contextlib.closing(self._ahead(raw)) as parsed:
            for batch, rows, parse_problems in parsed:
                table, cells = _coerce_batch(batch, rows, self.fields, self.spec, self.name)
                self.n_rows += table.num_rows
                self.n_no_term += table.column(self.spec.target).null_count
                if keys and table.num_rows:
                    self._follow(
                        {c: table.column(c).combine_chunks() for c in table.column_names}, rows
                    )
                found = _row_checks(table, self.spec, self.name)
                yield table, located(parse_problems + cells, self.lines), located(found, self.lines)
        self.stamp.check(self.path)  # (the rows read are those the hash was taken of)

    def scan_keys(self) -> bool:
        """Read only :attr:`key_columns` and follow them; False at the first problem of theirs
        (a skipped record, a bad or empty cell: an error the full check reports) or when the
        table has no rows. Raises ``ProblemError`` as :meth:`batches` would."""
        cols = self.key_columns
        raw = raw_batches(
            self.path, self.batch_size, cols, encoding=self.spec.encoding, quotes=self.quotes
        )
        with contextlib.closing(self._ahead(raw)) as parsed:
            for batch, rows, parse_problems in parsed:
                if parse_problems:
                    return False
                self.n_rows += batch.num_rows
                coerced: dict[str, pa.Array] = {}
                for col in cols:
                    out, errs = _coerced_column(
                        batch.column(col).combine_chunks(), col, self.fields[col], self.spec
                    )
                    if errs or out.null_count:  # (every key column is required)
                        return False
                    coerced[col] = out
                if batch.num_rows:
                    self._follow(coerced, rows)
                    if self.spec.order == "date" and self.spec.date is not None:
                        tie = coerced[self.spec.id] if self.spec.id else pa.array(rows, pa.int64())
                        self._held.append((coerced[self.spec.date], tie))
        if self.sorted:
            self._held = []  # (kept for the sort only)
        return self.n_rows > 0

    def replay_positions(self) -> np.ndarray:
        """After :meth:`scan_keys` of a table out of order: the file position (0-based) of the
        row at each replay position, by a stable Arrow sort of the key columns alone (date
        ascending, ties by id, or the row number without one), which are then let go (and read
        again for another call)."""
        held, self._held = self._held, []
        if not held:  # (read already: the key columns are read again)
            again = self.fresh()
            again.scan_keys()
            held = again._held
        keys = pa.table(
            {
                "date": pa.chunked_array([d for d, _ in held]),
                "tie": pa.chunked_array([t for _, t in held]),
            }
        )
        del held
        order = pc.sort_indices(keys, sort_keys=[("date", "ascending"), ("tie", "ascending")])
        del keys
        small = np.int32 if len(order) < 2**31 else np.int64  # (4 bytes a row where they do)
        return order.to_numpy(zero_copy_only=False).astype(small)

    def duplicates(self) -> list[Problem]:
        """An error for each row whose id an earlier row has, naming the first (in file order):
        ``duplicate id 'a' (first at line 3)``. The ids whose key repeats are read again and
        confirmed on their values, so a collision of two different ids reports nothing."""
        twice = repeated(self._keys)
        if self.spec.id is None or not twice.size:
            return []
        col = self.spec.id
        found_rows: list[np.ndarray] = []
        found: list[pa.Array] = []
        for batch, rows, _ in raw_batches(
            self.path, self.batch_size, [col], encoding=self.spec.encoding, quotes=self.quotes
        ):
            ids, _e = _coerced_column(
                batch.column(col).combine_chunks(), col, self.fields[col], self.spec
            )
            present = pc.is_valid(ids).to_numpy(zero_copy_only=False)
            k = np.zeros(len(ids), dtype=np.uint64)
            k[present] = id_keys(ids.filter(pa.array(present)))
            hit = np.flatnonzero(present & np.isin(k, twice))
            if hit.size:
                found_rows.append(rows[hit])
                found.append(ids.take(pa.array(hit)))
        if not found:
            return []  # pragma: no cover - (the keys were of these very rows)
        ids, rows = pa.concat_arrays(found), np.concatenate(found_rows)
        return _confirmed(ids, rows, col, self.name, self.lines)

    def forget_keys(self) -> None:
        """Let the ids' keys go (8 bytes a row), once :meth:`duplicates` has used them."""
        self._keys = []

    def predict_times(self) -> np.ndarray:
        """Every distinct ``predict_at`` day followed (``datetime64[D]``, ascending)."""
        if not self._times:
            return np.zeros(0, dtype="datetime64[D]")
        return np.unique(np.concatenate(self._times))


def _coerced_column(
    src: pa.Array, col: str, f: Field, spec: GenericSpec
) -> tuple[pa.Array, list[tuple[int, str]]]:
    """One source column in its type: the spec's missing-value markers made empty cells, the
    schema's coercion and limits, then the target's and the features' transform domains; every
    bad cell null, with ``(index, message)``."""
    if spec.missing:
        src = blank_markers(src, spec.missing)
    out, errs = coerce_column(src, f)  # the schema's coercion and limits
    if errs and f.type != "string":
        errs = _marker_hints(src, errs)
    if col == spec.target:
        errs += _domain_errors(out, spec.target_transform, "target_transform")
    elif col in spec.transform:
        errs += _domain_errors(out, spec.transform[col], f"transform {col}:")
    if errs:
        bad = np.zeros(len(src), dtype=bool)
        bad[[i for i, _ in errs]] = True
        out = pc.if_else(pa.array(bad), pa.scalar(None, _ARROW[f.type]), out)
    return out, errs


def _marker_hints(src: pa.Array, errs: list[tuple[int, str]]) -> list[tuple[int, str]]:
    """The bad cells' messages, with a hint for a cell that is a common missing-value marker
    (:data:`~sentencing_cli.data.coerce.MISSING_MARKERS`) the spec does not name: the option
    that reads it as an empty cell."""
    if not (pa.types.is_string(src.type) or pa.types.is_large_string(src.type)):
        return errs
    cells = trimmed_strings(src.take(pa.array([i for i, _ in errs], pa.int64()))).to_pylist()
    out = []
    for (i, msg), cell in zip(errs, cells, strict=True):
        if cell in MISSING_MARKERS:
            msg += (
                f"; if {cell!r} means missing, add missing = [{_q(cell)}] to the spec's [source]"
                " (it applies to every column)"
            )
        out.append((i, msg))
    return out


def _q(text: str) -> str:
    """A TOML string (JSON's escapes are TOML's)."""
    import json

    return json.dumps(text, ensure_ascii=False)


def _coerce_batch(
    raw: pa.Table, rows: np.ndarray, fields: dict[str, Field], spec: GenericSpec, name: str
) -> tuple[pa.Table, list[Problem]]:
    """A raw batch coerced column by column, plus :data:`ROW`; with its bad cells and empty
    required values (``file:row:column: message``), column by column."""
    problems: list[Problem] = []
    cols: dict[str, pa.Array] = {}
    for col, f in fields.items():
        out, errs = _coerced_column(raw.column(col).combine_chunks(), col, f, spec)
        problems += [Problem(name, int(rows[i]), col, msg) for i, msg in errs]
        if f.value_required:
            flagged = {i for i, _ in errs}
            empty = np.flatnonzero(pc.is_null(out).to_numpy(zero_copy_only=False))
            problems += [
                Problem(name, int(rows[i]), col, "empty value; the spec needs it")
                for i in empty
                if int(i) not in flagged
            ]
        cols[col] = out
    cols[ROW] = pa.array(rows, pa.int64())
    return pa.table(cols), problems


class GenericStream:
    """The checked batches of a table under a generic spec, in replay order (see
    :func:`read_generic`): read, coerced and checked a batch at a time as they are yielded.

    A table already in replay order (and any table with ``order = "row"``) is never held whole:
    memory is bounded by the batch size. For a table out of order, the key columns read before
    the first batch were kept and sorted (a stable Arrow sort of the date and the id, or the
    row number, alone): each row's replay position is known. A table of at most
    :data:`GATHER_ROWS` rows is then held (its checked batches) and yielded in slices gathered
    from it; a larger one is cut, as its checked batches pass, into buckets of consecutive
    replay positions, each spilled to an Arrow IPC file (:class:`~.spill.BatchSpill`, in
    ``spill_folder``), then read back one bucket at a time and yielded in slices gathered from
    it: memory bounded by a bucket, plus 8 bytes a row for the positions.

    Attributes:
        path: the input file.
        spec: the spec.
        batch_size: rows per yielded table.
        source_sha256: hex SHA-256 of the file.
        n_rows: data rows (None until known: a CSV file without key columns, before it is read).
        n_no_term: rows with an empty target (predicted, not learned from): known once the stream
            has been read.
        sorted_on_disk: whether the file was already in replay order (always for ``"row"``).
        unused: source columns the spec does not use.
        warnings: non-fatal problems (target outside its bounds), all of them, in row order:
            complete once the stream has been read.
        spill_folder: where the buckets of a large table out of order are spilled (None: the
            system's temporary folder); a replay sets its staging folder.
    """

    def __init__(
        self,
        check: GenericCheck,
        *,
        n_rows: int | None,
        n_no_term: int = 0,
        warnings: list[Problem] | None = None,
    ) -> None:
        self._check = check
        self.path = check.path
        self.spec = check.spec
        self.batch_size = check.batch_size
        self.source_sha256 = check.sha256
        self.sorted_on_disk = check.sorted
        self.unused = list(check.unused)
        self.n_rows = n_rows
        self.n_no_term = n_no_term
        self.warnings: list[Problem] = list(warnings or [])
        self._read = warnings is not None  # the warnings and counts are complete
        self._times = check.predict_times()
        self.spill_folder: Path | None = None

    def predict_times(self) -> np.ndarray:
        """Every distinct ``predict_at`` day of the table (``datetime64[D]``, ascending; empty
        without ``predict_at``): the days a replay with delayed labels snapshots its state at."""
        return self._times

    def _checked(self) -> Iterator[pa.Table]:
        """Every batch in file order, checked; at the first error, the whole table is checked
        (:func:`check_generic`) and its first error raised with the count of the others."""
        check = self._check.fresh()
        warnings: list[Problem] = []
        try:
            for table, cells, rows in check.batches():
                if any(q.severity == "error" for q in cells + rows):
                    _raise_first(self.path, self.spec, self.batch_size)
                warnings += [q for q in _in_row_order(cells, [], rows) if q.severity == "warning"]
                yield table
        except ProblemError:
            _raise_first(self.path, self.spec, self.batch_size)
        if check.n_rows == 0:
            _raise_first(self.path, self.spec, self.batch_size)
        self._done(check, warnings)

    def _done(self, check: GenericCheck, warnings: list[Problem]) -> None:
        if not self._read:
            self.n_rows, self.n_no_term, self.warnings = check.n_rows, check.n_no_term, warnings
            self._read = True

    def __iter__(self) -> Iterator[pa.Table]:
        if self.sorted_on_disk:
            yield from self._checked()
            return
        order = self._check.replay_positions()
        if len(order) <= GATHER_ROWS:
            yield from _gathered(pa.concat_tables(list(self._checked())), order, self.batch_size)
            return
        with contextlib.ExitStack() as stack:
            folder = self.spill_folder
            if folder is None:
                folder = Path(
                    stack.enter_context(tempfile.TemporaryDirectory(prefix="sentencing-"))
                )
            yield from _bucketed(self._checked(), order, self.batch_size, folder, stack)

    def read_all(self) -> pa.Table:
        """The whole table in replay order (for small files, tests and the sweep)."""
        return pa.concat_tables(list(self))


def _gathered(whole: pa.Table, order: np.ndarray, batch_size: int) -> Iterator[pa.Table]:
    """The rows ``order`` (positions in ``whole``) of ``whole``, in slices of ``batch_size``.

    >>> t = pa.table({"x": ["a", "b", "c", "d"]})
    >>> [s.column("x").to_pylist() for s in _gathered(t, np.array([2, 0, 3, 1]), 3)]
    [['c', 'a', 'd'], ['b']]
    """
    for start in range(0, len(order), batch_size):
        yield whole.take(pa.array(order[start : start + batch_size]))


def _ceil_div(a: int, b: int) -> int:
    return -(-a // b)


def _bucketed(
    tables: Iterator[pa.Table],
    order: np.ndarray,
    batch_size: int,
    folder: Path,
    stack: contextlib.ExitStack,
    bucket_rows: int | None = None,
    max_buckets: int | None = None,
) -> Iterator[pa.Table]:
    """:func:`_gathered` of the concatenation of ``tables`` (in file order) without holding it:
    the rows go, as they pass, to buckets of about ``bucket_rows`` consecutive replay positions
    (a multiple of ``batch_size``; :data:`BUCKET_ROWS` if None), one
    :class:`~.spill.BatchSpill` each (closed by ``stack``); then each bucket is read back whole
    and yielded in slices in replay order. Buckets grow beyond ``bucket_rows`` where more than
    ``max_buckets`` (:data:`MAX_BUCKETS` if None) files would be needed. The slices are the
    same whatever the buckets: the rows of replay positions ``i * batch_size`` on.

    >>> import tempfile
    >>> t = pa.table({"x": list("abcdefg")})
    >>> order = np.array([6, 0, 5, 1, 4, 2, 3])
    >>> with tempfile.TemporaryDirectory() as d, contextlib.ExitStack() as stack:
    ...     parts = (t.slice(i, 3) for i in range(0, 7, 3))
    ...     got = [s.column("x").to_pylist() for s in _bucketed(parts, order, 2, Path(d), stack, 4)]
    >>> got
    [['g', 'a'], ['f', 'b'], ['e', 'c'], ['d']]
    """
    from sentencing_cli.data.spill import BatchSpill

    n = len(order)
    rows_each = BUCKET_ROWS if bucket_rows is None else bucket_rows
    most = MAX_BUCKETS if max_buckets is None else max_buckets
    bucket = max(1, rows_each // batch_size) * batch_size  # a whole number of batches
    if _ceil_div(n, bucket) > most:  # too many files: ceil(n / most) rows each, whole batches
        bucket = _ceil_div(_ceil_div(n, most), batch_size) * batch_size
    where = np.empty(n, dtype=order.dtype)
    where[order] = np.arange(n, dtype=order.dtype)  # each row's replay position
    spills = [
        stack.enter_context(BatchSpill(folder, memory_limit=0, read_once=True))
        for _ in range(0, n, bucket)
    ]
    start = 0
    for table in tables:
        to = where[start : start + table.num_rows] // bucket
        start += table.num_rows
        for b in np.unique(to).tolist():
            spills[b].add(table.take(pa.array(np.flatnonzero(to == b))))
    del where
    for b, spill in enumerate(spills):
        spill.seal()
        lo = b * bucket
        rows = order[lo : lo + bucket]
        whole = pa.concat_tables(list(spill))  # the bucket's rows in file order (the file is
        # removed meanwhile, in the background: read once)
        local = np.searchsorted(np.sort(rows), rows)  # each position's row within the bucket
        yield from _gathered(whole, local, batch_size)
        del whole


def _raise_first(path: Path, spec: GenericSpec, batch_size: int) -> None:
    """Check the whole table (:func:`check_generic`) and raise its first error, with the count
    of the others: ``file:row:column: message (and N more errors; run `sentencing validate`)``."""
    _stream, problems, _ = check_generic(path, spec, batch_size=batch_size)
    errors = [q for q in problems if q.severity == "error"]
    if not errors:  # pragma: no cover - (called only where an error was seen)
        raise DataError(f"{path}: the file changed while it was being read")
    more = len(errors) - 1
    tail = f" (and {more} more errors; run `sentencing validate`)" if more > 0 else ""
    raise DataError(f"{errors[0]}{tail}")


def _in_row_order(cells: list[Problem], dups: list[Problem], rows: list[Problem]) -> list[Problem]:
    """Problems sorted by row, and within a row: the cells' (and skipped records'), a duplicate
    id, then the row's checks, each kind in the order found (a stable sort)."""
    ranked = [(q.row, 0, q) for q in cells] + [(q.row, 1, q) for q in dups]
    ranked += [(q.row, 2, q) for q in rows]
    ranked.sort(key=lambda t: (t[0], t[1]))
    return [q for _, _, q in ranked]


def check_generic(
    path: str | Path, spec: GenericSpec, *, batch_size: int = DEFAULT_BATCH_SIZE
) -> tuple[GenericStream | None, list[Problem], str]:
    """Read and check a table under a generic spec: ``(stream or None, problems, sha256)``.

    Never raises for a bad table; every problem is a :class:`Problem` (the stream is None when
    there is an error), sorted by row. One pass over the table (:meth:`GenericCheck.batches`),
    a batch at a time, and a second over its id column when an id's key repeats.
    """
    stream, problems, check = _check_table(Path(path), spec, batch_size)
    return stream, problems, check.sha256 if check is not None else ""


def _check_table(
    p: Path, spec: GenericSpec, batch_size: int
) -> tuple[GenericStream | None, list[Problem], GenericCheck | None]:
    """:func:`check_generic` with the check itself (None: the file could not be opened), whose
    counts are those of the rows read, with or without errors."""
    try:
        check = GenericCheck(p, spec, batch_size)
    except ProblemError as exc:
        return None, [exc.problem], None
    if check.header_problems:
        return None, check.header_problems, check
    cells: list[Problem] = []
    rows: list[Problem] = []
    try:
        for _table, cell_problems, row_problems in check.batches(keys=True):
            cells += cell_problems
            rows += row_problems
    except ProblemError as exc:  # (the checks across rows are not reported then)
        cells.append(exc.problem)
        return None, sorted(cells, key=lambda q: q.row), check
    if check.n_rows == 0:
        cells.append(Problem(check.name, 0, None, "the table has no data rows"))
        return None, cells, check
    problems = _in_row_order(cells, check.duplicates(), rows)
    if any(q.severity == "error" for q in problems):
        return None, problems, check
    stream = GenericStream(
        check,
        n_rows=check.n_rows,
        n_no_term=check.n_no_term,
        warnings=[q for q in problems if q.severity == "warning"],
    )
    return stream, problems, check


def _bound_values(table: pa.Table, bound: float | str | None, default: float) -> np.ndarray:
    n = table.num_rows
    if bound is None:
        return np.full(n, default)
    if isinstance(bound, float):
        return np.full(n, bound)
    v = pc.cast(table.column(bound), pa.float64()).to_numpy(zero_copy_only=False).copy()
    v[np.isnan(v)] = default  # an empty cell leaves that side unbounded
    return v


def _confirmed(
    ids: pa.Array, rows: np.ndarray, column: str, name: str, lines: LineMap | None = None
) -> list[Problem]:
    """An error for each of ``ids`` (the candidates: every row whose id's key repeats, in file
    order) whose value an earlier one has, naming the first. Strings are compared as strings,
    other ids as Arrow's dictionary encoding compares them. ``lines``: the file's line map
    (:attr:`GenericCheck.lines`), for the lines named.

    >>> found = _confirmed(pa.array(["a", "b", "a", "b", "a"]), np.arange(3, 8), "id", "t.csv")
    >>> [str(p) for p in found]  # doctest: +NORMALIZE_WHITESPACE
    ["t.csv:6:id: duplicate id 'a' (first at line 4)",
     "t.csv:7:id: duplicate id 'b' (first at line 5)",
     "t.csv:8:id: duplicate id 'a' (first at line 4)"]
    >>> [p.message for p in _confirmed(pa.array([5, 6, 5]), np.arange(1, 4), "n", "t.parquet")]
    ['duplicate id 5 (first at row 1)']
    """
    out: list[Problem] = []
    if pa.types.is_string(ids.type):
        first: dict[str, int] = {}
        for i, val in enumerate(ids.to_pylist()):
            if val in first:
                msg = f"duplicate id {val!r} (first at {where_in(name, first[val], lines)})"
                out.append(Problem(name, int(rows[i]), column, msg, lines=lines))
            else:
                first[val] = int(rows[i])
        return out
    enc = pc.dictionary_encode(ids)
    codes = pc.fill_null(enc.indices, -1).to_numpy(zero_copy_only=False)
    counts = np.bincount(codes[codes >= 0], minlength=len(enc.dictionary))
    seen: dict[int, int] = {}
    for i in np.flatnonzero((codes >= 0) & (counts[np.maximum(codes, 0)] > 1)):
        c = int(codes[i])
        if c in seen:
            val = enc.dictionary[c].as_py()
            msg = f"duplicate id {val!r} (first at {where_in(name, seen[c], lines)})"
            out.append(Problem(name, int(rows[i]), column, msg, lines=lines))
        else:
            seen[c] = int(rows[i])
    return out


def _row_checks(table: pa.Table, spec: GenericSpec, name: str) -> list[Problem]:
    """The checks across the columns of each row of a batch: ``lower >= upper``, a missing lower
    bound under ``offset = "lower"``, ``predict_at`` after the date, and (warnings) targets
    outside their bounds; each kind in row order."""
    out: list[Problem] = []
    if table.num_rows == 0:
        return out
    rows = table.column(ROW).to_numpy()
    lo = _bound_values(table, spec.lower, -np.inf)
    hi = _bound_values(table, spec.upper, np.inf)
    lo_name = spec.lower if isinstance(spec.lower, str) else "bounds.lower"
    for i in np.flatnonzero(~(lo < hi)):
        msg = f"lower bound {lo[i]:g} is not below the upper bound {hi[i]:g}"
        out.append(Problem(name, int(rows[i]), lo_name, msg))
    if spec.offset == "lower":
        for i in np.flatnonzero(~np.isfinite(lo)):
            msg = 'offset = "lower" needs a lower bound for every case; this cell is empty'
            out.append(Problem(name, int(rows[i]), lo_name, msg))
    if spec.predict_at is not None:
        d = table.column(spec.date).to_numpy(zero_copy_only=False).astype("datetime64[D]")
        pa_ = table.column(spec.predict_at).to_numpy(zero_copy_only=False).astype("datetime64[D]")
        with np.errstate(invalid="ignore"):
            late = np.flatnonzero(~np.isnat(d) & ~np.isnat(pa_) & (pa_ > d))
        for i in late:
            msg = f"predict_at {pa_[i]} is after the case's date {d[i]} (its label would be known)"
            out.append(Problem(name, int(rows[i]), spec.predict_at, msg))
    y = pc.cast(table.column(spec.target), pa.float64()).to_numpy(zero_copy_only=False)
    with np.errstate(invalid="ignore"):
        below, above = y < lo, y > hi
    for i in np.flatnonzero(below | above):
        side, b = ("below the lower", lo[i]) if below[i] else ("above the upper", hi[i])
        msg = f"{y[i]:g} {spec.target_unit} is {side} bound {b:g}"
        out.append(Problem(name, int(rows[i]), spec.target, msg, "warning"))
    return out


def validate_generic(
    path: str | Path, spec: GenericSpec, *, limit: int = 1000, batch_size: int = DEFAULT_BATCH_SIZE
) -> Any:
    """``sentencing validate`` under a generic spec: a
    :class:`~sentencing_cli.data.validate.ValidationReport` of every problem (never raises for a
    bad table)."""
    from sentencing_cli.data.schema import load_schema
    from sentencing_cli.data.validate import ValidationReport, file_sha256

    p = Path(path)
    report = ValidationReport(
        p, schema_version=load_schema().version, limit=limit, no_term=f"a target ({spec.target})"
    )
    stream, problems, check = _check_table(p, spec, batch_size)
    for prob in problems:
        report.add(prob)
    if check is not None:
        report.sha256 = check.sha256
        # the rows the check read (every row, bad cells or not, unless a fatal problem stopped
        # it); none read (a header problem): what a Parquet file says, as the check never began
        report.n_rows = check.n_rows or count_rows(p) or 0
        report.n_no_term = check.n_no_term
    else:  # a fatal problem before the check began: the file's hash all the same, if it was read
        report.sha256 = file_sha256(p)
    if stream is not None:
        report.sorted = stream.sorted_on_disk
    return report


def read_generic(
    path: str | Path,
    spec: GenericSpec,
    batch_size: int = DEFAULT_BATCH_SIZE,
) -> GenericStream:
    """Check a table under a generic spec and return its stream in replay order; raises
    :class:`DataError` naming the first problem (``file:row:column: message``) and the count.

    Before the first batch, only what replay order needs is read: the key columns
    (:attr:`GenericCheck.key_columns`; the order, repeated ids, the ``predict_at`` days); a
    problem there, or in any batch later, checks the whole table (:func:`check_generic`) and
    raises its first error exactly as a check of the whole table before the replay would.
    """
    if batch_size < 1:
        raise DataError(f"batch_size must be >= 1, got {batch_size}")
    p = Path(path)
    try:
        check = GenericCheck(p, spec, batch_size)
        if check.header_problems:
            _raise_first(p, spec, batch_size)
        clean = True
        if check.key_columns:
            clean = check.scan_keys() and not check.duplicates()
            check.forget_keys()
    except ProblemError:
        clean = False
    if not clean:
        _raise_first(p, spec, batch_size)
    n_rows = check.n_rows if check.key_columns else count_rows(p)
    return GenericStream(check, n_rows=n_rows)


@dataclass
class GenericBatch:
    """One featurised batch of a generic table; every array has length ``n``.

    ``y``, ``lower``, ``upper`` and ``offset`` are on the model scale (after ``target_transform``);
    ``y_original`` is the target as given (NaN where empty). ``judgment_date`` and ``predict_at``
    are ``datetime64[D]`` arrays or None; ``by`` holds the ``[report] by`` and ``group`` columns;
    ``ids_are_rows``: the table has no id column, so ``case_id`` is the row number in its file.
    """

    case_id: np.ndarray
    judgment_date: np.ndarray | None
    phi: np.ndarray
    y: np.ndarray
    y_original: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    learn: np.ndarray
    row: np.ndarray
    offset: np.ndarray | None = None
    predict_at: np.ndarray | None = None
    by: dict[str, np.ndarray] = field(default_factory=dict)
    oracle: None = None
    ids_are_rows: bool = False

    def __len__(self) -> int:
        return int(self.y.shape[0])


def _floats(table: pa.Table, name: str) -> np.ndarray:
    return pc.cast(table.column(name), pa.float64()).to_numpy(zero_copy_only=False).copy()


def _dates(table: pa.Table, name: str | None) -> np.ndarray | None:
    if name is None:
        return None
    return table.column(name).to_numpy(zero_copy_only=False).astype("datetime64[D]")


class GenericFeaturiser(Featuriser):
    """The causal featuriser of a generic spec: the categorical vocabulary grows online as in
    :class:`~sentencing_cli.data.features.Featuriser`, and numeric features are transformed
    (``[features.transform]``) and, with ``scale = "standardize"``, standardised with running
    statistics (:class:`~sentencing_cli.data.scaling.RunningStandardiser`), both part of the state.

    ``source``: the table's file name as given, which names the file in an error about a value
    (the featuriser sees only batches), and ``lines`` its line map
    (:func:`~sentencing_cli.data.sniff.csv_lines`), for the line named; set by whoever opened
    the table.
    """

    def __init__(self, spec: GenericSpec) -> None:  # type: ignore[override]
        super().__init__(spec)  # type: ignore[arg-type]
        self.gspec = spec
        self.scaler = RunningStandardiser(spec.numeric) if spec.scale == "standardize" else None
        self.source = "table"
        self.lines: LineMap | None = None

    def _numeric(self, table: pa.Table) -> np.ndarray:
        cols = []
        for name in self.gspec.numeric:
            cols.append(
                forward_target(_floats(table, name), self.gspec.transform.get(name, "none"))
            )
        x = np.column_stack(cols) if cols else np.zeros((table.num_rows, 0))
        if self.scaler is not None:
            try:
                return self.scaler.transform(x)
            except StatisticsOverflowError as exc:  # the batch's row i: its file row and column
                row = int(table.column(ROW)[exc.index].as_py())
                found = Problem(self.source, row, exc.column, str(exc), lines=self.lines)
                raise ProblemError(found) from None
        return np.nan_to_num(x, nan=0.0)

    def transform(  # type: ignore[override]
        self, table: pa.Table, out: np.ndarray | None = None
    ) -> GenericBatch:
        """Featurise one slice (in replay order), updating the vocabulary and the statistics.

        As in :meth:`Featuriser.transform`, every feature is computed as a whole column, then
        written into ``phi`` in one pass (:func:`~sentencing_cli.data.phi.fill_phi`): the
        intercept, the numeric features, the flags and the interactions as dense rows, then a 1
        in each categorical column's one-hot slot. ``out``: a C-ordered float64 buffer of at
        least ``n`` rows and ``dim`` columns to fill instead of a new array (the replay's ring;
        the caller must not keep the previous batch's ``phi`` then).
        """
        from sentencing_cli.data.phi import dense_stack, fill_phi  # numba: only when featurising

        spec = self.gspec
        n = table.num_rows
        dense = dense_stack(len(self._fixed), n, self._dense)  # intercept .. interactions
        self._dense = dense.base
        j = 0
        if spec.intercept:
            dense[0] = 1.0
            j = 1
        values: dict[str, np.ndarray] = {}
        num = self._numeric(table)
        for i, name in enumerate(spec.numeric):
            values[name] = num[:, i]
        for name in spec.flags:
            values[name] = np.nan_to_num(_floats(table, name), nan=0.0)
        for name in (*spec.numeric, *spec.flags):
            dense[j] = values[name]
            j += 1
        for a, b in spec.interactions:
            dense[j] = values[a] * values[b]  # interaction: product of the two features
            j += 1
        slots = np.empty((len(spec.categorical), n), dtype=np.int64)
        for i, c in enumerate(spec.categorical):
            slots[i] = self._slots(c, table.column(c))  # -1: no slot (fill_phi leaves zeros)
        offsets = np.array([self._offsets[c] for c in spec.categorical], dtype=np.int64)
        phi = fill_phi(out, dense, slots, offsets, self.dim)
        y_orig = _floats(table, spec.target)
        tf = spec.target_transform
        lower = forward_target(_bound_values(table, spec.lower, -np.inf), tf)
        lower[np.isnan(lower)] = -np.inf  # log(-inf), or a floor below the transform's domain
        upper = forward_target(_bound_values(table, spec.upper, np.inf), tf)
        offset: np.ndarray | None = None
        if spec.offset == "lower":
            offset = lower.copy()
        elif spec.offset is not None:
            offset = np.nan_to_num(_floats(table, spec.offset), nan=0.0)
        row = table.column(ROW).to_numpy(zero_copy_only=False).astype(np.int64)
        if spec.id is not None:
            case_id = table.column(spec.id).to_numpy(zero_copy_only=False).astype(object)
        else:
            case_id = row.astype(str).astype(object)
        by = {  # as text: a report column may also be a numeric feature or a flag
            c: pc.cast(table.column(c), pa.string()).to_numpy(zero_copy_only=False).astype(object)
            for c in spec.report_columns
        }
        y = forward_target(y_orig, tf)
        return GenericBatch(
            case_id=case_id,
            judgment_date=_dates(table, spec.date),
            phi=phi,
            y=y,
            y_original=y_orig,
            lower=lower,
            upper=upper,
            learn=np.isfinite(y),
            row=row,
            offset=offset,
            predict_at=_dates(table, spec.predict_at),
            by=by,
            ids_are_rows=spec.id is None,
        )

    def to_dict(self) -> dict[str, Any]:
        """The layout, the vocabulary and the running statistics."""
        out = super().to_dict()
        out["generic_version"] = GENERIC_FEATURISER_VERSION
        out["scaler"] = None if self.scaler is None else self.scaler.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any], spec: GenericSpec) -> GenericFeaturiser:  # type: ignore[override]
        """Restore :meth:`to_dict` output (vocabulary and statistics) for the same spec."""
        base = Featuriser.from_dict(d, spec)  # type: ignore[arg-type]
        feat = cls(spec)
        feat.vocabulary = base.vocabulary
        if not isinstance(d, dict) or d.get("generic_version") != GENERIC_FEATURISER_VERSION:
            raise DataError("featuriser state: not saved with a generic spec")
        saved = d.get("scaler")
        if (saved is None) != (feat.scaler is None):
            raise DataError("featuriser state: saved with a different scale setting")
        if saved is not None:
            sc = RunningStandardiser.from_dict(saved)
            if sc.names != list(spec.numeric):
                raise DataError("featuriser state: standardised columns differ from the spec")
            feat.scaler = sc
        return feat
