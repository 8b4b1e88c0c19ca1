"""Reading and featurising any table of cases under a generic spec (:mod:`.spec`).

:func:`read_generic` checks the file (format, bytes, header), coerces every column the spec uses to
its declared or inferred type column by column with the schema's coercions (numbers, the schema's
boolean vocabulary plus declared spellings, ISO dates, strings), reports every bad cell as
``file:row:column: message``, and returns a :class:`GenericStream`: the canonical table in replay
order (``order = "date"``: date ascending, ties by id; ``order = "row"``: file order), yielded in
slices. A :class:`GenericFeaturiser` turns each slice into a :class:`GenericBatch`.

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

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from sentencing_cli.data.coerce import coerce_column
from sentencing_cli.data.features import Featuriser
from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.data.problems import Problem, ProblemError, where_in
from sentencing_cli.data.readers import raw_batches, source_columns
from sentencing_cli.data.scaling import RunningStandardiser
from sentencing_cli.data.schema import Field, load_schema
from sentencing_cli.data.sniff import scan_bytes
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


@dataclass
class GenericStream:
    """The coerced table of a generic spec, in replay order (see :func:`read_generic`).

    Attributes:
        path: the input file.
        spec: the spec.
        table: the used columns in their types, plus ``row`` (1-based source row), in replay order.
        batch_size: rows per yielded slice.
        source_sha256: hex SHA-256 of the file.
        n_rows: data rows.
        n_no_term: rows with an empty target (predicted, not learned from).
        unused: source columns the spec does not use.
        warnings: non-fatal problems (target outside its bounds).
    """

    path: Path
    spec: GenericSpec
    table: pa.Table
    batch_size: int
    source_sha256: str
    n_rows: int
    n_no_term: int
    unused: list[str] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)

    @property
    def sorted_on_disk(self) -> bool:
        """Whether the file was already in replay order (always true for ``order = "row"``)."""
        return bool(np.all(np.diff(self.table.column(ROW).to_numpy()) > 0))

    def __iter__(self) -> Iterator[pa.Table]:
        for start in range(0, self.table.num_rows, self.batch_size):
            yield self.table.slice(start, self.batch_size)

    def read_all(self) -> pa.Table:
        """The whole table in replay order."""
        return self.table


def check_generic(
    path: str | Path, spec: GenericSpec, *, batch_size: int = DEFAULT_BATCH_SIZE
) -> tuple[GenericStream | None, list[Problem], str]:
    """Read and check a table under a generic spec: ``(stream or None, problems, sha256)``.

    Never raises for a bad table; every problem is a :class:`Problem` (the stream is None when
    there is an error).
    """
    p = Path(path)
    name = p.name
    problems: list[Problem] = []
    try:
        sha = scan_bytes(p)
        headers = source_columns(p)
    except ProblemError as exc:
        return None, [exc.problem], ""
    fields = _fields(spec)
    seen: set[str] = set()
    for h in headers:
        if h in seen:
            problems.append(Problem(name, 0, h, f"duplicate column {h!r} in the header"))
        seen.add(h)
    for col in fields:
        if col not in seen:
            hint = did_you_mean(col, headers)
            problems.append(Problem(name, 0, col, f"missing column (used by the spec){hint}"))
    if problems:
        return None, problems, sha
    used = list(fields)
    parts: list[pa.Table] = []
    try:
        for raw, rows, parse_problems in raw_batches(p, batch_size, columns=used):
            problems += parse_problems
            cols: dict[str, pa.Array] = {}
            for col, f in fields.items():
                src = raw.column(col).combine_chunks()
                out, errs = coerce_column(src, f)  # the schema's coercion and limits
                if col == spec.target:
                    errs += _domain_errors(out, spec.target_transform, "target_transform")
                elif col in spec.transform:
                    errs += _domain_errors(out, spec.transform[col], f"transform {col}:")
                if errs:
                    bad = np.zeros(raw.num_rows, dtype=bool)
                    bad[[i for i, _ in errs]] = True
                    out = pc.if_else(pa.array(bad), pa.scalar(None, _ARROW[f.type]), out)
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
            parts.append(pa.table(cols))
    except ProblemError as exc:
        problems.append(exc.problem)
        return None, sorted(problems, key=lambda q: q.row), sha
    table = pa.concat_tables(parts) if parts else pa.table({})
    if table.num_rows == 0:
        problems.append(Problem(name, 0, None, "the table has no data rows"))
        return None, problems, sha
    problems += _across_rows(table, spec, name)
    problems.sort(key=lambda q: q.row)
    errors = [q for q in problems if q.severity == "error"]
    if errors:
        return None, problems, sha
    table = _replay_order(table, spec)
    y = table.column(spec.target)
    stream = GenericStream(
        path=p,
        spec=spec,
        table=table,
        batch_size=batch_size,
        source_sha256=sha,
        n_rows=table.num_rows,
        n_no_term=y.null_count,
        unused=[h for h in headers if h not in fields],
        warnings=[q for q in problems if q.severity == "warning"],
    )
    return stream, problems, sha


def _bound_values(table: pa.Table, bound: float | str | None, default: float) -> np.ndarray:
    n = table.num_rows
    if bound is None:
        return np.full(n, default)
    if isinstance(bound, float):
        return np.full(n, bound)
    v = pc.cast(table.column(bound), pa.float64()).to_numpy(zero_copy_only=False).copy()
    v[np.isnan(v)] = default  # an empty cell leaves that side unbounded
    return v


def _duplicate_ids(ids: pa.ChunkedArray, rows: np.ndarray, column: str, name: str) -> list[Problem]:
    """An error for each case whose (string) id an earlier case has, naming the first.

    Candidates are found on 64-bit hashes (:func:`~sentencing_cli.data.keys.hash_strings`:
    8 bytes a case and a sort, where a dictionary encoding of ten million distinct ids held a
    copy of them all and its hash table, about a gigabyte at the peak) and confirmed on the
    strings, so a collision of two different ids reports nothing.

    >>> found = _duplicate_ids(
    ...     pa.chunked_array([["a", "b", None, "a", "b", "a"]]), np.arange(2, 8), "id", "t.csv"
    ... )
    >>> [str(p) for p in found]  # doctest: +NORMALIZE_WHITESPACE
    ["t.csv:6:id: duplicate id 'a' (first at line 3)",
     "t.csv:7:id: duplicate id 'b' (first at line 4)",
     "t.csv:8:id: duplicate id 'a' (first at line 3)"]
    """
    from sentencing_cli.data.keys import hash_strings, repeated

    arr = ids.combine_chunks()
    where = np.flatnonzero(pc.is_valid(arr).to_numpy(zero_copy_only=False))
    present = arr if arr.null_count == 0 else arr.take(pa.array(where))
    step = 1 << 16  # (hash_strings' temporaries grow with the slice: a batch at a time)
    parts = [hash_strings(present.slice(i, step)) for i in range(0, len(present), step)]
    twice = repeated([np.sort(p) for p in parts])
    if not twice.size:
        return []
    h = np.concatenate(parts)
    picked = np.flatnonzero(np.isin(h, twice))  # in table order
    out: list[Problem] = []
    first: dict[str, int] = {}
    for i, val in zip(where[picked], present.take(pa.array(picked)).to_pylist(), strict=True):
        if val in first:
            msg = f"duplicate id {val!r} (first at {where_in(name, first[val])})"
            out.append(Problem(name, int(rows[i]), column, msg))
        else:
            first[val] = int(rows[i])
    return out


def _across_rows(table: pa.Table, spec: GenericSpec, name: str) -> list[Problem]:
    """Duplicate ids, ``lower >= upper``, ``predict_at`` after the date, and (warnings) targets
    outside their bounds."""
    out: list[Problem] = []
    rows = table.column(ROW).to_numpy()
    if spec.id is not None and pa.types.is_string(table.column(spec.id).type):
        out += _duplicate_ids(table.column(spec.id), rows, spec.id, name)
    elif spec.id is not None:
        ids = table.column(spec.id)
        enc = pc.dictionary_encode(ids).combine_chunks()
        codes = pc.fill_null(enc.indices, -1).to_numpy(zero_copy_only=False)
        counts = np.bincount(codes[codes >= 0], minlength=len(enc.dictionary))
        if (counts > 1).any():
            first: dict[int, int] = {}
            for i in np.flatnonzero((codes >= 0) & (counts[np.maximum(codes, 0)] > 1)):
                c = int(codes[i])
                if c in first:
                    val = enc.dictionary[c].as_py()
                    msg = f"duplicate id {val!r} (first at {where_in(name, first[c])})"
                    out.append(Problem(name, int(rows[i]), spec.id, msg))
                else:
                    first[c] = int(rows[i])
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


def _replay_order(table: pa.Table, spec: GenericSpec) -> pa.Table:
    """``order = "date"``: date ascending, ties by id (the row number without an id); ``"row"``:
    file order. The sort is stable."""
    if spec.order == "row":
        return table
    keys = [(spec.date, "ascending"), (spec.id or ROW, "ascending")]
    if _in_order(table.column(spec.date), table.column(spec.id or ROW)):
        return table  # already in replay order: the same rows, without sorting or copying
    return table.take(pc.sort_indices(table, sort_keys=keys))


def _in_order(dates: pa.ChunkedArray, ids: pa.ChunkedArray, step: int = 1 << 20) -> bool:
    """Whether the rows are already sorted by date, then id (as ``pc.sort_indices`` sorts:
    strings byte by byte), checked a slice at a time; False where a date or id is empty or
    the date is not an Arrow date (the sort decides then).

    >>> d = pa.chunked_array([pa.array([1, 1, 2], pa.int32()).cast(pa.date32())])
    >>> (
    ...     _in_order(d, pa.chunked_array([["a", "b", "a"]])),
    ...     _in_order(d, pa.chunked_array([["b", "a", "c"]])),
    ... )
    (True, False)
    """
    from sentencing_cli.data.keys import OrderScan

    if not pa.types.is_date32(dates.type):
        return False
    order = OrderScan()
    for lo in range(0, len(dates), step):
        order.add(ids.slice(lo, step).combine_chunks(), dates.slice(lo, step).combine_chunks())
    return order.sorted


def validate_generic(
    path: str | Path, spec: GenericSpec, *, limit: int = 1000, batch_size: int = DEFAULT_BATCH_SIZE
) -> Any:
    """``sentencing validate`` under a generic spec: a
    :class:`~sentencing_cli.data.validate.ValidationReport` of every problem (never raises for a
    bad table)."""
    from sentencing_cli.data.schema import load_schema
    from sentencing_cli.data.validate import ValidationReport

    p = Path(path)
    report = ValidationReport(p, schema_version=load_schema().version, limit=limit)
    stream, problems, sha = check_generic(p, spec, batch_size=batch_size)
    report.sha256 = sha
    for prob in problems:
        report.add(prob)
    if stream is not None:
        report.n_rows, report.n_no_term = stream.n_rows, stream.n_no_term
        report.sorted = stream.sorted_on_disk
    elif sha:
        from sentencing_cli.data.readers import count_rows

        report.n_rows = count_rows(p) or 0
    return report


def read_generic(
    path: str | Path, spec: GenericSpec, batch_size: int = DEFAULT_BATCH_SIZE
) -> GenericStream:
    """Check a table under a generic spec and return its stream in replay order; raises
    :class:`DataError` naming the first problem (``file:row:column: message``) and the count."""
    if batch_size < 1:
        raise DataError(f"batch_size must be >= 1, got {batch_size}")
    stream, problems, _ = check_generic(path, spec, batch_size=batch_size)
    errors = [q for q in problems if q.severity == "error"]
    if stream is None:
        more = len(errors) - 1
        tail = f" (and {more} more errors; run `sentencing validate`)" if more > 0 else ""
        raise DataError(f"{errors[0]}{tail}")
    return stream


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
    """

    def __init__(self, spec: GenericSpec) -> None:  # type: ignore[override]
        super().__init__(spec)  # type: ignore[arg-type]
        self.gspec = spec
        self.scaler = RunningStandardiser(spec.numeric) if spec.scale == "standardize" else None

    def _numeric(self, table: pa.Table) -> np.ndarray:
        cols = []
        for name in self.gspec.numeric:
            cols.append(
                forward_target(_floats(table, name), self.gspec.transform.get(name, "none"))
            )
        x = np.column_stack(cols) if cols else np.zeros((table.num_rows, 0))
        if self.scaler is not None:
            return self.scaler.transform(x)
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
