"""Validation of a case table against the schema: every problem as ``file:line:column: message``.

Problems found (errors unless marked):

* the file: unknown extension, not what its extension says, undecodable bytes, unparseable
  content, no data rows;
* the header: missing required column, two columns mapped to one name, a column not in the
  schema (warning: ignored);
* a cell: wrong type, unparseable or impossible date, a value outside the field's limits
  (negative counts, disability grade outside 1-10, ...), an empty required value, a value not in
  an enum;
* across rows: duplicate ``case_id``; lower bound not below the upper bound;
* warnings: a sentence above its upper bound ``U_k``; a sentence below its lower bound ``L_k``
  unless it is lawful mitigation below the floor (减轻处罚, Criminal Law Article 63(1)): the case
  has a statutory ground for it (:data:`MITIGATION_GROUNDS`: surrender, accessory, attempt, an
  offender under 18 or aged 75 or more) and the term is within the next lower tier's range (not
  below its floor, :func:`~sentencing_cli.data.tiers.mitigated_floor`); a month term missing
  for a fixed-term, detention or surveillance sentence, a month term given for life, death or
  exemption (ignored), a judgment date outside the schema's plausible range.

Rows without a month term are counted (``n_no_term``), never dropped.

>>> from sentencing_cli.data.paths import sample_dir
>>> report = validate_cases(sample_dir() / "cases.csv")
>>> report.ok, report.n_rows, report.n_errors
(True, 5000, 0)
"""

from __future__ import annotations

import contextlib
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from sentencing_cli.data.coerce import coerce_batch, coerce_column, trimmed_strings
from sentencing_cli.data.columns import MISSING_COLUMN, resolve_columns, separator_problem
from sentencing_cli.data.features import (
    FeatureSpec,
    _floats,
    case_bounds,
    case_targets,
    case_tier_codes,
    load_feature_spec,
)
from sentencing_cli.data.keys import KeyScan, hash_strings
from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.data.problems import Problem, ProblemError, located, printable, where_in
from sentencing_cli.data.readers import count_rows, raw_batches, source_columns
from sentencing_cli.data.schema import NO_TERM_TYPES, load_schema
from sentencing_cli.data.sniff import CsvQuotes, FileStamp, detect_format, scan_table
from sentencing_cli.data.tiers import TIERS, mitigated_floor
from sentencing_cli.io.background import ahead
from sentencing_cli.io.progress import phase

TERM_TYPES = ("fixed_term", "detention", "surveillance")
#: Statutory grounds that allow a term below the tier's floor (Article 63(1); Articles 17, 17-1,
#: 23, 27 and 67 of the Criminal Law): the flag columns, and the offender's age.
MITIGATION_GROUNDS = ("surrender", "accessory", "attempted")
#: Raw batches parsed ahead of the coercion and checks, in a thread of their own (one: a CSV
#: batch of 65,536 rows is about 10 MB of text columns).
PARSE_AHEAD = 1


def mitigation_ground(table: pa.Table) -> np.ndarray:
    """Whether each case has a statutory ground for a term below the tier's floor: surrender,
    accessory, attempt, or an offender under 18 or aged 75 or more."""
    out = np.zeros(table.num_rows, dtype=bool)
    for name in MITIGATION_GROUNDS:
        out |= np.nan_to_num(_floats(table, name), nan=0.0) > 0
    age = _floats(table, "defendant_age")
    with np.errstate(invalid="ignore"):
        out |= (age < 18) | (age >= 75)
    return out


class HashedProblemError(ProblemError):
    """A :class:`ProblemError` found after the whole file was hashed, with its hash."""

    def __init__(self, problem: Problem, sha256: str) -> None:
        super().__init__(problem)
        self.sha256 = sha256


def file_sha256(path: Path) -> str:
    """The hex SHA-256 of a file's bytes (the ``sha256`` of a report that a problem stopped
    before its hash was taken); "" when the file cannot be read at all (missing, a folder, not
    readable)."""
    digest = hashlib.sha256()
    try:
        with path.open("rb") as fh:
            while chunk := fh.read(1 << 20):
                digest.update(chunk)
    except OSError:
        return ""
    return digest.hexdigest()


@dataclass
class ValidationReport:
    """The outcome of :func:`validate_cases`.

    ``problems`` keeps at most ``limit`` problems (in file order); ``n_errors`` and ``n_warnings``
    count all of them.
    """

    path: Path
    sha256: str = ""
    schema_version: str = ""
    n_rows: int = 0
    n_no_term: int = 0
    n_errors: int = 0
    n_warnings: int = 0
    sorted: bool = True
    problems: list[Problem] = field(default_factory=list)
    mapping: dict[str, str] = field(default_factory=dict)
    limit: int = 1000
    #: what the rows counted in ``n_no_term`` lack, in the summary line (a generic table's
    #: target is not a month term)
    no_term: str = "a month term"

    @property
    def ok(self) -> bool:
        """No errors (warnings allowed)."""
        return self.n_errors == 0

    def add(self, problem: Problem) -> None:
        """Count a problem, keeping it if fewer than ``limit`` are kept."""
        if problem.severity == "error":
            self.n_errors += 1
        else:
            self.n_warnings += 1
        if len(self.problems) < self.limit:
            self.problems.append(problem)

    def to_dict(self, max_problems: int | None = None) -> dict[str, Any]:
        """Machine-readable report (``sentencing validate --json``)."""
        shown = self.problems if max_problems is None else self.problems[:max_problems]
        return {
            "file": str(self.path),
            "sha256": self.sha256,
            "schema_version": self.schema_version,
            "valid": self.ok,
            "n_rows": self.n_rows,
            "n_no_term": self.n_no_term,
            "n_errors": self.n_errors,
            "n_warnings": self.n_warnings,
            "replay_order_on_disk": self.sorted,
            "problems": [p.to_dict() for p in shown],
            "n_problems_not_shown": self.n_errors + self.n_warnings - len(shown),
        }

    def format(self, max_problems: int = 20) -> str:
        """Human-readable report: at most ``max_problems`` lines, then the count of the rest.

        >>> r = ValidationReport(Path("c.csv"), n_rows=3)
        >>> r.add(Problem("c.csv", 2, "case_id", "duplicate case_id 'a' (first at line 2)"))
        >>> print(r.format())
        c.csv:3:case_id: duplicate case_id 'a' (first at line 2)
        c.csv: 3 rows, 0 without a month term; 1 error, 0 warnings
        """
        lines = [str(p) for p in self.problems[:max_problems]]
        rest = self.n_errors + self.n_warnings - len(lines)
        if rest > 0:
            lines.append(f"... and {rest} more problem{'s' if rest != 1 else ''}")
        e, w = self.n_errors, self.n_warnings
        summary = (
            f"{self.path}: {self.n_rows} rows, {self.n_no_term} without {self.no_term}; "
            f"{e} error{'s' if e != 1 else ''}, {w} warning{'s' if w != 1 else ''}"
        )  # (on one line, as each problem is, whatever the file's name holds)
        lines.append(summary if summary.isprintable() else printable(summary))
        return "\n".join(lines)


_TERM_SET = pa.array(TERM_TYPES, pa.string())
_NO_TERM_SET = pa.array(sorted(NO_TERM_TYPES), pa.string())


def _np(arr: Any) -> np.ndarray:
    return arr.to_numpy(zero_copy_only=False)


def check_rows(
    table: pa.Table, spec: FeatureSpec, mapping: dict[str, str], file: str
) -> tuple[list[Problem], int]:
    """The rules across the columns of each row of a canonical batch; ``(problems, n_no_term)``.

    Errors: the lower bound not below the upper bound. Warnings: a judgment date outside the
    schema's plausible range, a sentence above its upper bound or below its lower bound but not
    lawful mitigation (see the module's docstring), a month term given for life, death or
    exemption, a month term missing for a term sentence.

    >>> from sentencing_cli.data.coerce import coerce_batch
    >>> raw = pa.table(
    ...     {
    ...         "case_id": ["a"],
    ...         "judgment_date": ["2020-01-01"],
    ...         "sentence_months": ["50"],
    ...         "victims_minor": ["1"],
    ...     }
    ... )
    >>> table, _ = coerce_batch(raw, np.array([7]), {c: c for c in raw.column_names}, "c.csv")
    >>> found, n_no_term = check_rows(table, load_feature_spec(None), {}, "c.csv")
    >>> [str(p) for p in found], n_no_term  # data row 7 is line 8 of a CSV file
    (['c.csv:8:sentence_months: warning: 50 months is above the upper bound 36 (minor tier)'], 0)
    """
    problems: list[Problem] = []
    n = table.num_rows
    if n == 0:
        return problems, 0
    rows = _np(table.column("row"))
    date_range = load_schema().field("judgment_date").plausible
    if date_range is not None:
        problems += _implausible_dates(table, rows, file, date_range)
    lo_col = spec.bounds[0] or "statutory_min_months"
    hi_col = spec.bounds[1] or "statutory_max_months"
    tiers = case_tier_codes(table)
    lower, upper = case_bounds(table, spec)
    for i in np.flatnonzero(~(lower < upper)):
        msg = f"lower bound {lower[i]:g} is not below the upper bound {upper[i]:g}"
        problems.append(Problem(file, int(rows[i]), lo_col, msg))
    y = case_targets(table)
    n_no_term = int(np.count_nonzero(~np.isfinite(y)))
    months_col = table.column("sentence_months")
    kinds_col = table.column("sentence_type")
    given = _np(months_col.is_valid())
    no_term = _np(pc.is_in(kinds_col, value_set=_NO_TERM_SET))
    flagged = np.flatnonzero(given & no_term)
    missing = np.flatnonzero(~given & _np(pc.is_in(kinds_col, value_set=_TERM_SET)))
    if flagged.size or missing.size:
        months = _np(months_col)
        kinds = _np(kinds_col)
        for i in flagged:
            msg = f"sentence_months {months[i]:g} ignored for a {kinds[i]} sentence"
            problems.append(Problem(file, int(rows[i]), "sentence_months", msg, "warning"))
        if "sentence_months" in mapping:
            for i in missing:
                msg = f"no month term for a {kinds[i]} sentence: predicted, not learned from"
                problems.append(Problem(file, int(rows[i]), "sentence_months", msg, "warning"))
    with np.errstate(invalid="ignore"):
        below = y < lower
        above = y > upper
    if below.any():  # lawful mitigation below the floor: a statutory ground, the next range
        ground = mitigation_ground(table)
        floor63 = mitigated_floor(tiers)
        with np.errstate(invalid="ignore"):
            below &= ~(ground & (y >= floor63))
    out = np.flatnonzero(below | above)
    if out.size:
        lo_given = _np(table.column(lo_col).is_valid())
        hi_given = _np(table.column(hi_col).is_valid())
        for i in out:
            where = "below the lower" if below[i] else "above the upper"
            bound = lower[i] if below[i] else upper[i]
            from_column = lo_given[i] if below[i] else hi_given[i]
            source = (lo_col if below[i] else hi_col) if from_column else f"{TIERS[tiers[i]]} tier"
            msg = f"{y[i]:g} months is {where} bound {bound:g} ({source})"
            if below[i]:
                msg += (
                    "; no ground for a term below the floor (surrender, accessory, attempt,"
                    " age under 18 or 75+)"
                    if not ground[i]
                    else f"; even mitigated, not below {floor63[i]:g} (the next lower tier's floor)"
                )
            problems.append(Problem(file, int(rows[i]), "sentence_months", msg, "warning"))
    return problems, n_no_term


def _implausible_dates(
    table: pa.Table, rows: np.ndarray, name: str, bounds: tuple[Any, Any]
) -> list[Problem]:
    """A warning for each judgment date outside the schema's plausible range (a typo such as
    year 0001 or 9999 would otherwise move the case to one end of the replay silently)."""
    lo, hi = (np.datetime64(b, "D") if b else None for b in bounds)
    dates = table.column("judgment_date").to_numpy(zero_copy_only=False).astype("datetime64[D]")
    valid = ~np.isnat(dates)
    out = valid & (((dates < lo) if lo is not None else False) | ((dates > hi) if hi else False))
    return [
        Problem(
            name,
            int(rows[i]),
            "judgment_date",
            f"date {dates[i]} is outside the plausible range {bounds[0]} to {bounds[1]}",
            "warning",
        )
        for i in np.flatnonzero(out)
    ]


class TableCheck:
    """Every check of one case table, batch by batch: the single reading pass.

    Construction sniffs the file (hashing it) and maps its header; :meth:`batches` then reads it
    once, yielding each canonical batch with its problems (cells, rows), while counting rows and
    rows without a month term; :meth:`finish` adds the problems only the whole table shows (no
    rows, duplicate ``case_id``). Fatal problems (the file cannot be read) raise
    :class:`~sentencing_cli.data.problems.ProblemError`.

    ``keys``: follow the replay order and the ``case_id`` hashes here (:class:`KeyScan`); a
    caller that scanned the keys beforehand passes False. ``required`` replaces the schema's
    required columns (new cases to predict have no outcome).

    >>> from sentencing_cli.data.paths import sample_dir
    >>> check = TableCheck(sample_dir() / "cases.csv", load_feature_spec(None), 2000)
    >>> [t.num_rows for t, _found in check.batches()]
    [2000, 2000, 1000]
    >>> check.n_rows, check.n_no_term, check.keys.sorted, check.finish()
    (5000, 111, True, [])
    """

    def __init__(
        self,
        path: Path,
        spec: FeatureSpec,
        batch_size: int = DEFAULT_BATCH_SIZE,
        required: tuple[str, ...] | None = None,
    ) -> None:
        self.path = path
        self.spec = spec
        self.batch_size = batch_size
        self.schema = load_schema()
        self.stamp = FileStamp.of(path)  # (before the hash: checked after the last read)
        self.sha256, self.quotes = scan_table(path, spec.encoding)
        # where a quoted field holds a line break: the line each row starts on, found only when
        # a problem's line is asked for (None: row r is line r + 1)
        self.lines = self.quotes.lines if self.quotes is not None else None
        try:
            headers = source_columns(path, spec.encoding)
            self.mapping, self.header_problems = resolve_columns(
                headers, spec, str(path), required=required
            )
            if any(p.message == MISSING_COLUMN for p in self.header_problems):
                # (only then) a table separated by semicolons or tabs: say that, not which
                # columns its one column lacks
                wrong = (
                    separator_problem(str(path), headers) if detect_format(path) == "csv" else None
                )
                if wrong is not None:
                    raise ProblemError(wrong)
        except ProblemError as exc:  # the file is hashed: the report gives its hash
            raise HashedProblemError(exc.problem, self.sha256) from None
        self.has_keys = "case_id" in self.mapping and "judgment_date" in self.mapping
        self.keys = KeyScan()
        self.n_rows = 0
        self.n_no_term = 0
        self.expected_rows = count_rows(path)

    def batches(self, keys: bool = True) -> Any:
        """Yield ``(canonical table, problems of its rows sorted by row)`` for each batch."""
        name = str(self.path)
        # the file is parsed one batch ahead in a thread of its own (Arrow's CSV and Parquet
        # readers release the GIL), while this thread coerces and checks the batch before; the
        # same batches in the same order (io/background.py)
        raw = raw_batches(
            self.path, self.batch_size, encoding=self.spec.encoding, quotes=self.quotes
        )
        with contextlib.closing(ahead(raw, PARSE_AHEAD, name="sentencing-parse")) as parsed:
            yield from self._checked(parsed, name, keys)
        self.stamp.check(self.path)  # (the rows read are those the hash was taken of)

    def _checked(self, parsed: Any, name: str, keys: bool) -> Any:
        for raw, rows, parse_problems in parsed:
            table, problems = coerce_batch(raw, rows, self.mapping, name, self.schema)
            row_problems, no_term = check_rows(table, self.spec, self.mapping, name)
            self.n_rows += table.num_rows
            self.n_no_term += no_term
            if keys and self.has_keys and table.num_rows:
                self.keys.add(table.column("case_id"), table.column("judgment_date"), rows)
            found = parse_problems + problems + row_problems
            found.sort(key=lambda prob: prob.row)  # stable: file order within a row
            yield table, located(found, self.lines)

    def scan_keys(self) -> None:
        """Read only the two key columns and follow their order and hashes (:class:`KeyScan`)."""
        if not self.has_keys:
            return
        id_src, date_src = self.mapping["case_id"], self.mapping["judgment_date"]
        id_field, date_field = self.schema.field("case_id"), self.schema.field("judgment_date")
        cols = list(dict.fromkeys([id_src, date_src]))
        for raw, rows, _ in raw_batches(
            self.path,
            self.batch_size,
            columns=cols,
            encoding=self.spec.encoding,
            quotes=self.quotes,
        ):
            ids, _e = coerce_column(raw.column(id_src).combine_chunks(), id_field)
            dates, _e = coerce_column(raw.column(date_src).combine_chunks(), date_field)
            self.keys.add(ids, dates, rows)

    def finish_keys(self) -> list[Problem]:
        """Every repeated ``case_id`` (after :meth:`batches` or :meth:`scan_keys`), in order."""
        dup = self.keys.duplicate_hashes()
        if not dup.size:
            return []
        return _duplicates(
            self.path,
            dup,
            self.mapping["case_id"],
            self.batch_size,
            self.spec.encoding,
            self.quotes,
        )

    def finish(self) -> list[Problem]:
        """The problems of the whole table: no data rows, duplicate ``case_id``."""
        out: list[Problem] = []
        if self.n_rows == 0:
            out.append(Problem(str(self.path), 0, None, "the table has no data rows"))
        return out + self.finish_keys()


def validate_cases(
    path: str | Path,
    spec: FeatureSpec | None = None,
    *,
    limit: int = 1000,
    batch_size: int = DEFAULT_BATCH_SIZE,
    required: tuple[str, ...] | None = None,
) -> ValidationReport:
    """Check a case table (CSV, Parquet or JSON Lines) and report every problem.

    Never raises for a bad table: everything wrong with it is a :class:`Problem` in the report.
    ``required`` replaces the schema's required columns (see :class:`TableCheck`).
    """
    p = Path(path)
    spec = spec if spec is not None else load_feature_spec(None)
    schema = load_schema()
    report = ValidationReport(p, schema_version=schema.version, limit=limit)
    try:
        check = TableCheck(p, spec, batch_size, required)
        report.sha256 = check.sha256
        report.mapping = check.mapping
        for prob in check.header_problems:
            report.add(prob)
        try:
            with phase(f"checking {path}", total=check.expected_rows) as step:
                for table, problems in check.batches():
                    for prob in problems:
                        report.add(prob)
                    step.advance(table.num_rows)
        finally:
            report.n_rows = check.n_rows
            report.n_no_term = check.n_no_term
        for prob in check.finish():
            report.add(prob)
        report.sorted = check.keys.sorted
    except ProblemError as exc:
        report.add(exc.problem)
        if not report.sha256:  # a fatal problem: the file's hash all the same, if it was read
            report.sha256 = exc.sha256 if isinstance(exc, HashedProblemError) else file_sha256(p)
    report.problems.sort(key=lambda prob: prob.row)  # stable: file order within a row
    return report


def _duplicates(
    p: Path,
    dup: np.ndarray,
    source: str,
    batch_size: int,
    encoding: str = "utf-8",
    quotes: CsvQuotes | None = None,
) -> list[Problem]:
    """Every repeated ``case_id`` among the rows whose hash is in ``dup``, confirmed on the
    strings, in file order: ``duplicate case_id 'x' (first at line r)``, the line an editor
    shows (:attr:`CsvQuotes.lines <sentencing_cli.data.sniff.CsvQuotes.lines>`)."""
    lines = quotes.lines if quotes is not None else None
    out: list[Problem] = []
    first: dict[str, int] = {}
    for raw, rows, _ in raw_batches(p, batch_size, [source], encoding, quotes):
        ids = trimmed_strings(raw.column(source).combine_chunks())
        present = _np(ids.is_valid())
        h = np.zeros(len(ids), dtype=np.uint64)
        h[present] = hash_strings(ids.filter(pa.array(present)))
        hit = np.flatnonzero(present & np.isin(h, dup))
        if not hit.size:
            continue
        values = ids.take(pa.array(hit)).to_pylist()
        for i, cid in zip(hit.tolist(), values, strict=True):
            if cid in first:
                at = where_in(str(p), first[cid], lines)
                msg = f"duplicate case_id {cid!r} (first at {at})"
                out.append(Problem(str(p), int(rows[i]), "case_id", msg, lines=lines))
            else:
                first[cid] = int(rows[i])
    return out
