"""The case stream: a table read once, checked while it is read, in canonical batches in replay
order.

:func:`read_cases` wires the parts of :mod:`sentencing_cli.data` together: the file is sniffed and
hashed (:mod:`~sentencing_cli.data.sniff`), its header mapped (:mod:`~sentencing_cli.data.columns`),
and its two key columns (``case_id``, ``judgment_date``) read alone first
(:meth:`~sentencing_cli.data.validate.TableCheck.scan_keys`): a replay cannot take back a case it
has learned from, so whether the file is in replay order, and whether a ``case_id`` repeats, must
be known before the first batch is handed out. Then every batch is read (:mod:`~.readers`),
coerced (:mod:`~.coerce`) and checked (:mod:`~.validate`) once, and yielded at once.

On the first error the stream checks the rest of the file without yielding anything more, then
raises :class:`~sentencing_cli.errors.DataError` with ``file:line:column: message`` and the count
of the other errors; the caller writes into a staging folder, so nothing half-written is left.

Replay order is ``judgment_date`` ascending, ties by ``case_id`` (Unicode code-point order). An
input already in replay order (as ``sentencing sample`` writes it) is streamed with memory bounded
by the batch size, plus 8 bytes per row for the duplicate check; an input not in replay order is
read whole into one canonical Arrow table, sorted with a stable Arrow sort and yielded in slices.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.compute as pc

from sentencing_cli.data.problems import Problem, ProblemError
from sentencing_cli.data.readers import DEFAULT_BATCH_SIZE
from sentencing_cli.data.schema import load_schema
from sentencing_cli.data.validate import TableCheck, ValidationReport
from sentencing_cli.errors import DataError

if TYPE_CHECKING:
    from sentencing_cli.data.features import FeatureSpec

__all__ = ["DEFAULT_BATCH_SIZE", "CaseStream", "KeysFirstError", "read_cases"]


class KeysFirstError(Exception):
    """A stream opened with ``keys_later`` met a table that needs its keys known first: out of
    replay order, a repeated ``case_id``, no data rows, or any error. Nothing it yielded may be
    used; the caller opens the table again the ordinary way (which reports the errors as
    always)."""


class CaseStream:
    """Iterable of canonical ``pyarrow.Table`` batches in replay order (see :func:`read_cases`).

    Attributes:
        path: the input file.
        spec: the feature spec whose column mapping applies.
        batch_size: rows per yielded table (the last may be shorter).
        source_sha256: hex SHA-256 of the input file's bytes.
        n_rows: total data rows (known before the first batch).
        n_no_term: rows without a month term (life, death, exempt or empty ``sentence_months``):
            yielded, predicted, not learned from; counted as the batches are read.
        sorted_on_disk: whether the file was already in replay order (then it is streamed).
        warnings: the validation warnings found so far (at most ``limit`` of them kept).
    """

    def __init__(
        self,
        path: Path,
        spec: FeatureSpec,
        batch_size: int,
        limit: int = 1000,
        required: tuple[str, ...] | None = None,
        keys_later: bool = False,
    ) -> None:
        self.path = path
        self.spec = spec
        self.batch_size = batch_size
        self.limit = limit
        self.keys_later = keys_later
        self.warnings: list[Problem] = []
        try:
            self._check = TableCheck(path, spec, batch_size, required)
            self._raise_first(self._check.header_problems)
            self._pending: list[Problem] = []
            if not keys_later:
                self._check.scan_keys()
                self._pending = self._check.finish_keys()
        except ProblemError as exc:
            raise DataError(str(exc.problem)) from None
        self.source_sha256: str = self._check.sha256
        self.n_rows: int | None = self._check.keys.n_rows
        self.sorted_on_disk: bool = self._check.keys.sorted
        self._mapping = self._check.mapping
        self._used = False
        if keys_later:  # known once the stream has been read (Parquet: from its footer)
            self.n_rows = self._check.expected_rows
            return
        if self.n_rows == 0:
            empty = Problem(str(path), 0, None, "the table has no data rows")
            self._fail(self._check.batches(keys=False), [empty, *self._pending])

    @property
    def n_no_term(self) -> int:
        """Rows without a month term among the rows read so far."""
        return self._check.n_no_term

    def _raise_first(self, problems: list[Problem]) -> None:
        errors = [p for p in problems if p.severity == "error"]
        if errors:
            raise DataError(str(errors[0]))
        self._keep_warnings(problems)

    def _keep_warnings(self, problems: list[Problem]) -> None:
        room = self.limit - len(self.warnings)
        if room > 0:
            self.warnings += [p for p in problems if p.severity == "warning"][:room]

    def _fail(self, batches: Iterator[tuple[pa.Table, list[Problem]]], seen: list[Problem]) -> None:
        """Check the rest of the file, then raise the first error with the count of the rest."""
        report = ValidationReport(self.path, limit=self.limit)
        for prob in seen:
            report.add(prob)
        try:
            for _table, problems in batches:
                for prob in problems:
                    report.add(prob)
        except ProblemError as exc:
            report.add(exc.problem)
        report.problems.sort(key=lambda prob: prob.row)
        first = next(p for p in report.problems if p.severity == "error")
        more = report.n_errors - 1
        tail = f" (and {more} more errors; run `sentencing validate`)" if more else ""
        raise DataError(f"{first}{tail}")

    def _checked(self) -> Iterator[pa.Table]:
        """Every canonical batch in file order, checked; raises at the first error."""
        if self._used:
            raise DataError(f"{self.path}: the case stream was already read")
        self._used = True
        batches = self._check.batches(keys=False)
        pending = list(self._pending)  # duplicate case_id, found by the key scan
        try:
            for table, problems in batches:
                if table.num_rows and pending:
                    last = int(table.column("row")[-1].as_py())
                    here = [p for p in pending if p.row <= last]
                    pending = [p for p in pending if p.row > last]
                    problems = sorted(problems + here, key=lambda prob: prob.row)
                if any(p.severity == "error" for p in problems):
                    self._fail(batches, problems + pending)
                self._keep_warnings(problems)
                yield table
        except ProblemError as exc:
            raise DataError(str(exc.problem)) from None
        if pending:
            self._fail(iter(()), pending)

    def _checked_keys_later(self) -> Iterator[pa.Table]:
        """Every canonical batch in file order, the keys followed as they pass; raises
        :class:`KeysFirstError` at the first error, or at the end if the table is out of replay
        order, repeats a ``case_id`` or has no rows."""
        if self._used:
            raise DataError(f"{self.path}: the case stream was already read")
        self._used = True
        try:
            for table, problems in self._check.batches(keys=True):
                if any(p.severity == "error" for p in problems):
                    raise KeysFirstError
                self._keep_warnings(problems)
                yield table
            keys = self._check.keys
            if not self._check.n_rows or not keys.sorted or self._check.finish_keys():
                raise KeysFirstError
        except ProblemError:
            raise KeysFirstError from None
        self.n_rows, self.sorted_on_disk = self._check.n_rows, True

    def __iter__(self) -> Iterator[pa.Table]:
        if self.keys_later:
            yield from self._checked_keys_later()
            return
        if self.sorted_on_disk:
            yield from self._checked()
            return
        tables = list(self._checked())
        whole = pa.concat_tables(tables) if tables else _empty()
        order = pc.sort_indices(
            whole, sort_keys=[("judgment_date", "ascending"), ("case_id", "ascending")]
        )
        whole = whole.take(order)
        for start in range(0, whole.num_rows, self.batch_size):
            yield whole.slice(start, self.batch_size)

    def read_all(self) -> pa.Table:
        """All batches concatenated into one table (for small files and tests)."""
        return pa.concat_tables(list(self), promote_options="none")


def _empty() -> pa.Table:
    from sentencing_cli.data.coerce import canonical_arrow_schema

    return canonical_arrow_schema(load_schema()).empty_table()


def read_cases(
    path: str | Path,
    spec: FeatureSpec | None = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
    required: tuple[str, ...] | None = None,
    keys_later: bool = False,
) -> CaseStream:
    """Open a case table as the stream of its canonical batches in replay order.

    ``keys_later``: do not read the key columns first; follow them while the batches are read
    and raise :class:`KeysFirstError` (at the first error, or at the end when the table is out of
    replay order or repeats a ``case_id``) instead of reporting. For a caller whose pass learns
    nothing irreversible (the hindsight fit's), which then opens the table the ordinary way:
    a clean table in replay order is read once instead of twice.

    ``spec`` None means the default feature spec (its ``[columns]`` mapping applies);
    ``required`` replaces the schema's required columns. Raises
    :class:`DataError` with ``file:line:column: message`` on the first error: problems of the
    file, its header or its keys before any batch, problems of a cell or a row when the stream
    reaches it.

    >>> from sentencing_cli.data.paths import sample_dir
    >>> stream = read_cases(sample_dir() / "cases.csv", batch_size=2000)
    >>> [t.num_rows for t in stream], stream.n_rows, len(stream.source_sha256)
    ([2000, 2000, 1000], 5000, 64)
    """
    from sentencing_cli.data.features import load_feature_spec

    if batch_size < 1:
        raise DataError(f"batch_size must be >= 1, got {batch_size}")
    spec = spec if spec is not None else load_feature_spec(None)
    return CaseStream(Path(path), spec, batch_size, required=required, keys_later=keys_later)
