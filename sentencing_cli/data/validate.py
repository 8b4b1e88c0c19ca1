"""Validation of a case table against the schema: every problem as ``file:row:column: message``.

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
  exemption (ignored).

Rows without a month term are counted (``n_no_term``), never dropped.

>>> from sentencing_cli.data.paths import sample_dir
>>> report = validate_cases(sample_dir() / "cases.csv")
>>> report.ok, report.n_rows, report.n_errors
(True, 5000, 0)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from sentencing_cli.data.features import (
    FeatureSpec,
    _floats,
    case_bounds,
    case_targets,
    case_tiers,
    load_feature_spec,
)
from sentencing_cli.data.ingest import (
    DEFAULT_BATCH_SIZE,
    Problem,
    ProblemError,
    _strings,
    coerce_batch,
    raw_batches,
    resolve_columns,
    scan_bytes,
    source_columns,
)
from sentencing_cli.data.schema import NO_TERM_TYPES, load_schema
from sentencing_cli.data.tiers import mitigated_floor

TERM_TYPES = ("fixed_term", "detention", "surveillance")
#: Statutory grounds that allow a term below the tier's floor (Article 63(1); Articles 17, 17-1,
#: 23, 27 and 67 of the Criminal Law): the flag columns, and the offender's age.
MITIGATION_GROUNDS = ("surrender", "accessory", "attempted")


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
        >>> r.add(Problem("c.csv", 2, "case_id", "duplicate case_id 'a' (first at row 1)"))
        >>> print(r.format())
        c.csv:2:case_id: duplicate case_id 'a' (first at row 1)
        c.csv: 3 rows, 0 without a month term; 1 error, 0 warnings
        """
        lines = [str(p) for p in self.problems[:max_problems]]
        rest = self.n_errors + self.n_warnings - len(lines)
        if rest > 0:
            lines.append(f"... and {rest} more problem{'s' if rest != 1 else ''}")
        e, w = self.n_errors, self.n_warnings
        lines.append(
            f"{self.path.name}: {self.n_rows} rows, {self.n_no_term} without a month term; "
            f"{e} error{'s' if e != 1 else ''}, {w} warning{'s' if w != 1 else ''}"
        )
        return "\n".join(lines)


def _dates_as_int(table: pa.Table) -> np.ndarray:
    d = table.column("judgment_date").to_numpy().astype("datetime64[D]").astype(np.int64)
    return d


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
    ``required`` replaces the schema's required columns (new cases to predict have no outcome).
    """
    p = Path(path)
    spec = spec if spec is not None else load_feature_spec(None)
    schema = load_schema()
    report = ValidationReport(p, schema_version=schema.version, limit=limit)
    try:
        _validate(p, spec, report, batch_size, required)
    except ProblemError as exc:
        report.add(exc.problem)
    report.problems.sort(key=lambda prob: prob.row)  # stable: file order within a row
    return report


def _validate(
    p: Path,
    spec: FeatureSpec,
    report: ValidationReport,
    batch_size: int,
    required: tuple[str, ...] | None = None,
) -> None:
    name = p.name
    report.sha256 = scan_bytes(p)
    mapping, header_problems = resolve_columns(source_columns(p), spec, name, required=required)
    report.mapping = mapping
    for prob in header_problems:
        report.add(prob)
    has_keys = "case_id" in mapping and "judgment_date" in mapping
    hashes: list[np.ndarray] = []
    last_key: tuple[int, str] | None = None
    lo_col = spec.bounds[0] or "statutory_min_months"
    for raw, rows, parse_problems in raw_batches(p, batch_size):
        for prob in parse_problems:
            report.add(prob)
        table, cell_problems = coerce_batch(raw, rows, mapping, name)
        for prob in cell_problems:
            report.add(prob)
        n = table.num_rows
        report.n_rows += n
        if n == 0:
            continue
        ids = table.column("case_id").to_numpy(zero_copy_only=False)
        if has_keys:
            present = table.column("case_id").is_valid().to_numpy(zero_copy_only=False)
            hashes.append(pd.util.hash_array(ids[present].astype(object)))
            if report.sorted:
                report.sorted, last_key = _still_sorted(table, ids, last_key)
        tiers = case_tiers(table)
        lower, upper = case_bounds(table, spec, tiers)
        for i in np.flatnonzero(~(lower < upper)):
            msg = f"lower bound {lower[i]:g} is not below the upper bound {upper[i]:g}"
            report.add(Problem(name, int(rows[i]), lo_col, msg))
        y = case_targets(table)
        report.n_no_term += int(np.count_nonzero(~np.isfinite(y)))
        months = table.column("sentence_months").to_numpy(zero_copy_only=False)
        kinds = table.column("sentence_type").to_numpy(zero_copy_only=False)
        given = np.isfinite(months.astype(np.float64))
        for i in np.flatnonzero(given & np.isin(kinds, list(NO_TERM_TYPES))):
            msg = f"sentence_months {months[i]:g} ignored for a {kinds[i]} sentence"
            report.add(Problem(name, int(rows[i]), "sentence_months", msg, "warning"))
        for i in np.flatnonzero(~given & np.isin(kinds, TERM_TYPES)):
            if "sentence_months" not in mapping:
                break
            msg = f"no month term for a {kinds[i]} sentence: predicted, not learned from"
            report.add(Problem(name, int(rows[i]), "sentence_months", msg, "warning"))
        with np.errstate(invalid="ignore"):
            below = y < lower
            above = y > upper
            lawful_ground = mitigation_ground(table)
            floor63 = mitigated_floor(tiers)
            lawful = lawful_ground & (y >= floor63)
        below &= ~lawful
        hi_col = spec.bounds[1] or "statutory_max_months"
        lo_given = table.column(lo_col).is_valid().to_numpy(zero_copy_only=False)
        hi_given = table.column(hi_col).is_valid().to_numpy(zero_copy_only=False)
        for i in np.flatnonzero(below | above):
            where = "below the lower" if below[i] else "above the upper"
            bound = lower[i] if below[i] else upper[i]
            from_column = lo_given[i] if below[i] else hi_given[i]
            source = (lo_col if below[i] else hi_col) if from_column else f"{tiers[i]} tier"
            msg = f"{y[i]:g} months is {where} bound {bound:g} ({source})"
            if below[i]:
                msg += (
                    "; no ground for a term below the floor (surrender, accessory, attempt,"
                    " age under 18 or 75+)"
                    if not lawful_ground[i]
                    else f"; even mitigated, not below {floor63[i]:g} (the next lower tier's floor)"
                )
            report.add(Problem(name, int(rows[i]), "sentence_months", msg, "warning"))
    if report.n_rows == 0:
        report.add(Problem(name, 0, None, "the table has no data rows"))
    if hashes:
        _duplicates(p, np.concatenate(hashes), mapping["case_id"], report, batch_size)


def _still_sorted(
    table: pa.Table, ids: np.ndarray, last: tuple[int, str] | None
) -> tuple[bool, tuple[int, str] | None]:
    """Whether the rows continue the replay order (date ascending, then case_id)."""
    dates = _dates_as_int(table)
    if table.column("judgment_date").null_count or table.column("case_id").null_count:
        return False, None
    keys_d = dates if last is None else np.concatenate([[last[0]], dates])
    keys_i = ids if last is None else np.concatenate([np.array([last[1]], dtype=object), ids])
    d0, d1 = keys_d[:-1], keys_d[1:]
    i0, i1 = keys_i[:-1], keys_i[1:]
    same = d1 == d0
    ok = bool(np.all(d1 >= d0)) and all(a < b for a, b in zip(i0[same], i1[same], strict=True))
    return ok, (int(dates[-1]), str(ids[-1]))


def _duplicates(
    p: Path, hashes: np.ndarray, source: str, report: ValidationReport, batch_size: int
) -> None:
    """Report every repeated ``case_id`` (found by 64-bit hash, confirmed on the strings)."""
    hashes.sort()
    dup = np.unique(hashes[1:][hashes[1:] == hashes[:-1]])
    if dup.size == 0:
        return
    first: dict[str, int] = {}
    for raw, rows, _ in raw_batches(p, batch_size, columns=[source]):
        ids = _strings(raw.column(source).combine_chunks()).to_numpy(zero_copy_only=False)
        present = np.array([v is not None for v in ids], dtype=bool)
        h = np.zeros(len(ids), dtype=np.uint64)
        h[present] = pd.util.hash_array(ids[present].astype(object))
        for i in np.flatnonzero(present & np.isin(h, dup)):
            cid = str(ids[i])
            if cid in first:
                msg = f"duplicate case_id {cid!r} (first at row {first[cid]})"
                report.add(Problem(p.name, int(rows[i]), "case_id", msg))
            else:
                first[cid] = int(rows[i])
