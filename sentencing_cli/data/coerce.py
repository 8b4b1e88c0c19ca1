"""Coercion: a raw batch's source columns into the schema's canonical columns and types.

Schema-driven: every :class:`~sentencing_cli.data.schema.Field` names a column type, and the type's
coercer turns one whole source column (an Arrow array: strings from CSV and JSON Lines, native
types from Parquet) into an Arrow array of the type's canonical Arrow type, with the list of its
bad cells as ``(index, message)``. Nothing here loops over cells in Python except to word the
message of a bad cell; an input already in its canonical type (as Parquet written by
``sentencing sample``) passes through untouched after its checks.

The column types are a registry (:data:`COLUMN_TYPES`, :func:`register_type`): a new type is a
name, an Arrow type and one function ``(array, field) -> (array, [(index, message)])``;
:func:`coerce_batch` and :func:`canonical_arrow_schema` need no change for it.

>>> arr, errs = coerce_column(pa.array(["3", " 4 ", "", "x"]), Field("n", "integer"))
>>> arr.to_pylist(), errs
([3, 4, None, None], [(3, "expected an integer, got 'x'")])
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from sentencing_cli.data.problems import Problem
from sentencing_cli.data.schema import Field, Schema, load_schema

__all__ = [
    "COLUMN_TYPES",
    "DATE_FORMATS_HELP",
    "ISO_DATETIME",
    "MISSING_MARKERS",
    "ROW_COLUMN",
    "ColumnType",
    "Errors",
    "bad_cell_hint",
    "blank_markers",
    "canonical_arrow_schema",
    "coerce_batch",
    "coerce_column",
    "normalise_dates",
    "number_cells",
    "register_type",
    "trimmed_strings",
]

ROW_COLUMN = "row"
_ISO_DATE = r"^\d{4}-\d{2}-\d{2}$"
#: Other spellings of year-month-day accepted for a date, normalised to ISO first: 2021/3/5,
#: 2021.03.05, 2021-3-5, 2021年3月5日 (one- or two-digit month and day; day-first forms such as
#: 05.03.2021 are ambiguous and refused).
_YMD_DATE = r"^(\d{4})\s*[-/.年]\s*(\d{1,2})\s*[-/.月]\s*(\d{1,2})\s*日?$"
DATE_FORMATS_HELP = "year-month-day: 2021-03-05, 2021/03/05, 2021.03.05 or 2021年3月5日"


def normalise_dates(s: pa.Array) -> pa.Array:
    """Year-month-day spellings (:data:`_YMD_DATE`) rewritten as ISO ``YYYY-MM-DD``; anything
    else unchanged.

    >>> normalise_dates(
    ...     pa.array(["2021/3/5", "2021年3月15日", "2021.12.01", "5.3.2021"])
    ... ).to_pylist()
    ['2021-03-05', '2021-03-15', '2021-12-01', '5.3.2021']
    """
    out = pc.replace_substring_regex(s, _YMD_DATE, r"\1-0\2-0\3")  # pad, then trim to 2
    return pc.replace_substring_regex(out, r"^(\d{4})-0?(\d{2})-0?(\d{2})$", r"\1-\2-\3")


#: An ISO 8601 date-time (``2019-01-09T00:00+08:00``, ``2019-01-09 08:30:00Z``, ...): its date is
#: the calendar date as written, in the zone it is written in, never converted to UTC.
ISO_DATETIME = (
    r"^\d{4}-\d{2}-\d{2}[T ](?:[01]\d|2[0-3]):[0-5]\d(?::(?:[0-5]\d|60)(?:\.\d{1,9})?)?"
    r"(?:Z|[+-](?:[01]\d|2[0-3])(?::?[0-5]\d)?)?$"
)
_MAX_EXACT_INT = 2**53
#: The spellings of a missing value that other programs write in a numeric column: R's
#: ``write.csv`` (``NA``), Excel (``#N/A``), SQL exports (``NULL``), Stata and SAS (``.``),
#: MATLAB and numpy (``NaN``), Python's ``str(None)``, and the dash of a hand-made table.
#: ``sentencing init`` looks for them (a column that is numeric but for them); the reader
#: reads a cell as missing only when a spec's ``[source] missing`` names its spelling
#: (:func:`blank_markers`), and otherwise says what the option is for.
MISSING_MARKERS: tuple[str, ...] = (
    "NA", "N/A", "n/a", "#N/A", "NULL", "null", "NaN", "nan", "None", ".", "-"
)  # fmt: skip
#: A superset of the text Arrow's cast to float64 accepts as a finite or infinite number
#: (``tests/test_number_syntax.py`` checks that it is one): the shape of the cells
#: :func:`number_cells` gives to Arrow when a batch's cast fails. (NaN, in any of Arrow's
#: spellings, is not a number to the reader, so it need not match.)
_NUMBER_SHAPE = (
    r"^[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?$"  # digits, point, exponent
    r"|^[+-]?(?i:inf|infinity)$"  # the infinities
)
#: Bad cells of one column: ``(index in the batch, message)``.
Errors = list[tuple[int, str]]
Coercer = Callable[[pa.Array, Field], tuple[pa.Array, Errors]]


@dataclass(frozen=True)
class ColumnType:
    """A schema column type: its canonical Arrow type and its coercer.

    ``limits``: the field's ``minimum``/``maximum`` apply to the coerced values.
    """

    name: str
    arrow: pa.DataType
    coerce: Coercer
    limits: bool = False


#: Column types by schema type name (see :func:`register_type`).
COLUMN_TYPES: dict[str, ColumnType] = {}


def register_type(name: str, arrow: pa.DataType, coerce: Coercer, *, limits: bool = False) -> None:
    """Add (or replace) the column type ``name``.

    >>> register_type("upper", pa.string(), lambda a, f: (pc.utf8_upper(trimmed_strings(a)), []))
    >>> coerce_column(pa.array([" ab"]), Field("x", "upper"))[0].to_pylist()
    ['AB']
    >>> del COLUMN_TYPES["upper"]
    """
    COLUMN_TYPES[name] = ColumnType(name, arrow, coerce, limits)
    _ARROW_SCHEMAS.clear()


def _idx(mask: np.ndarray) -> list[int]:
    return np.flatnonzero(mask).tolist()


def _np(arr: pa.Array | pa.ChunkedArray) -> np.ndarray:
    return arr.to_numpy(zero_copy_only=False)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value)


def trimmed_strings(arr: pa.Array) -> pa.Array:
    """Trimmed strings with empty cells as null.

    >>> trimmed_strings(pa.array([" a ", "", None, "b"])).to_pylist()
    ['a', None, None, 'b']
    """
    if not (pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type)):
        arr = pc.cast(arr, pa.string())
    if _nothing_to_trim(arr):
        return arr
    s = pc.utf8_trim_whitespace(arr)
    empty = pc.equal(s, "")
    if not pc.any(empty).as_py():
        return s
    return pc.if_else(empty, pa.scalar(None, pa.string()), s)


_strings = trimmed_strings  # the name other helpers know


def _nothing_to_trim(arr: pa.Array) -> bool:
    """Whether every present string of ``arr`` (a string array) starts and ends with a printable
    ASCII character other than a space (``!`` to ``~``) and none is empty: then
    :func:`trimmed_strings` would return the same values, and the trim (a new copy of every
    string, the better part of coercing an id column) can be skipped. A string whose first or
    last byte is anything else (a space, a control character, any byte of a multi-byte
    character, which might be a Unicode space) is left to Arrow's trim.

    >>> [_nothing_to_trim(pa.array(v)) for v in (["a1", None, "b-2"], ["a ", "b"], ["", "b"])]
    [True, False, False]
    >>> _nothing_to_trim(pa.array(["x", "\u3000y"]).slice(1))  # an ideographic space
    False
    """
    n = len(arr)
    if n == 0:
        return True
    width = np.int64 if pa.types.is_large_string(arr.type) else np.int32
    _validity, offsets_buf, data_buf = arr.buffers()
    offsets = np.frombuffer(offsets_buf, dtype=width)[arr.offset : arr.offset + n + 1]
    start, end = offsets[:-1], offsets[1:]
    if arr.null_count:
        present = pc.is_valid(arr).to_numpy(zero_copy_only=False)
        start, end = start[present], end[present]
        if not start.size:
            return True
    if not (end > start).all():  # an empty string: it becomes null
        return False
    data = np.frombuffer(data_buf, dtype=np.uint8)
    ends = np.concatenate([data[start], data[end - 1]])
    return bool(((ends >= 0x21) & (ends <= 0x7E)).all())


def number_cells(s: pa.Array) -> np.ndarray:
    """The numbers of trimmed text cells (:func:`trimmed_strings`), NaN where a cell is empty
    or not a number: the one rule of what a number is, for the reader and ``sentencing init``.

    A cell is a number when Arrow's cast to float64 accepts it and it is not NaN: ASCII
    digits, a sign, a decimal point, an exponent, ``inf`` (which the reader then refuses as not
    finite). Not ``1_000``, ``1,000``, ``１２`` or ``١٢``, which Python's ``float`` would take.
    When the batch's cast fails, the cells shaped like a number (:data:`_NUMBER_SHAPE`) are
    cast again without the others, and only if Arrow still refuses some is that subset cut in
    halves until each refused cell is found (:func:`_cast_halves`): a few casts for a batch
    of any size.

    >>> number_cells(pa.array(["1", "2.5e1", None, "1_000", "１２", "nan", "-inf"])).tolist()
    [1.0, 25.0, nan, nan, nan, nan, -inf]
    """
    try:
        return _np(pc.cast(s, pa.float64())).copy()
    except pa.ArrowInvalid:
        pass
    shaped = pc.fill_null(pc.match_substring_regex(s, _NUMBER_SHAPE), False)
    at = np.flatnonzero(_np(shaped))
    vals = np.full(len(s), np.nan)
    if at.size:
        vals[at] = _cast_halves(s.filter(shaped))
    return vals


def _cast_halves(s: pa.Array) -> np.ndarray:
    """Arrow's float64 cast of each cell, NaN where Arrow refuses one: the whole array cast at
    once, else each half, and so on down to the refused cells (casts: about ``2 * bad *
    log2(n / bad)``).

    >>> _cast_halves(pa.array(["1", "x", "3", "4"])).tolist()
    [1.0, nan, 3.0, 4.0]
    """
    out = np.full(len(s), np.nan)
    todo = [(0, len(s))]
    while todo:
        lo, hi = todo.pop()
        try:
            out[lo:hi] = _np(pc.cast(s.slice(lo, hi - lo), pa.float64()))
        except pa.ArrowInvalid:
            if hi - lo > 1:
                mid = (lo + hi) // 2
                todo += [(lo, mid), (mid, hi)]
    return out


def _other_digits(value: str) -> str | None:
    """``value`` with its decimal digits of other scripts (Arabic-Indic, Persian, Devanagari,
    fullwidth...) written as 0-9; None when it has none.

    >>> _other_digits("١٢٫٥"), _other_digits("１２"), _other_digits("12")
    ('12٫5', '12', None)
    """
    if value.isascii():
        return None
    import unicodedata

    out = "".join(
        str(unicodedata.decimal(c)) if c.isdecimal() and not c.isascii() else c for c in value
    )
    return out if out != value else None


def bad_cell_hint(value: str) -> str:
    """What to do about a cell that is not what its column's type wants, when it has digits
    of another script (the reader reads 0-9 only); else ``""``.

    >>> bad_cell_hint("١٢")
    " (digits other than 0-9: convert them first; in 0-9 it reads '12')"
    """
    ascii_ = _other_digits(value)
    if ascii_ is None:
        return ""
    return f" (digits other than 0-9: convert them first; in 0-9 it reads {ascii_!r})"


def blank_markers(arr: pa.Array, markers: tuple[str, ...]) -> pa.Array:
    """``arr`` with its text cells that are one of ``markers`` (after trimming, case as
    written) made empty (null); any other array, or no markers, unchanged.

    >>> blank_markers(pa.array(["3", " NA", "NA!", None]), ("NA",)).to_pylist()
    ['3', None, 'NA!', None]
    """
    if not markers:
        return arr
    if pa.types.is_dictionary(arr.type):
        arr = pc.cast(arr, arr.type.value_type)
    if not (pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type)):
        return arr
    s = arr if _nothing_to_trim(arr) else pc.utf8_trim_whitespace(arr)
    hit = pc.is_in(s, value_set=pa.array(markers, arr.type))
    if not pc.any(hit).as_py():
        return arr
    return pc.if_else(hit, pa.scalar(None, arr.type), arr)


def _numbers_native(arr: pa.Array, integer: bool) -> tuple[pa.Array, Errors] | None:
    """The fast path for numeric Arrow input: checks with Arrow kernels, values untouched.

    None when the slower general path is needed (fractional or non-finite values to report).
    """
    if pa.types.is_integer(arr.type):
        if integer:
            big = pc.or_(pc.greater(arr, _MAX_EXACT_INT), pc.less(arr, -_MAX_EXACT_INT))
            if pc.any(big).as_py():
                return None
            return pc.cast(arr, pa.int64()), []
        out = pc.cast(arr, pa.float64())
        if pc.any(pc.is_inf(out)).as_py():
            return None
        return out, []
    if pa.types.is_floating(arr.type):
        out = pc.cast(arr, pa.float64())
        if integer or pc.any(pc.is_inf(out)).as_py():
            return None
        nan = pc.is_nan(out)
        if pc.any(nan).as_py():  # a NaN stored in a float column is an empty cell
            out = pc.if_else(nan, pa.scalar(None, pa.float64()), out)
        return out, []
    return None


def _numbers_text(arr: pa.Array, integer: bool) -> tuple[pa.Array, Errors] | None:
    """The fast path for text that parses as it is (no empty cell, no space, no error to
    report); None otherwise (the general path trims, parses and words every bad cell)."""
    if not (pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type)) or arr.null_count:
        return None
    try:
        vals = pc.cast(arr, pa.float64())
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None
    if pc.any(pc.is_nan(vals)).as_py() or pc.any(pc.is_inf(vals)).as_py():
        return None
    if not integer:
        return vals, []
    v = _np(vals)
    if not (np.all(v == np.floor(v)) and np.all(np.abs(v) <= float(_MAX_EXACT_INT))):
        return None
    return pa.array(v.astype(np.int64), pa.int64()), []


def _numbers(arr: pa.Array, integer: bool) -> tuple[pa.Array, Errors]:
    fast = _numbers_native(arr, integer)
    if fast is None:
        fast = _numbers_text(arr, integer)
    if fast is not None:
        return fast
    what = "an integer" if integer else "a number"
    errs: Errors = []
    if pa.types.is_integer(arr.type) or pa.types.is_floating(arr.type):
        # null -> NaN; a NaN stored in a float column is empty too
        vals = _np(pc.cast(arr, pa.float64())).copy()
        raw: pa.Array | None = None
    elif pa.types.is_boolean(arr.type):
        vals = _np(pc.cast(arr, pa.float64())).copy()
        raw = None
    else:
        raw = trimmed_strings(arr)  # (its cells taken one by one for the messages only)
        vals = number_cells(raw)
        for i in _idx(np.isnan(vals) & _np(pc.is_valid(raw))):
            cell = raw[i].as_py()
            errs.append((i, f"expected {what}, got {cell!r}{bad_cell_hint(cell)}"))
    bad_inf = np.isinf(vals)
    for i in _idx(bad_inf):
        errs.append((i, f"expected a finite number, got {_fmt(float(vals[i]))}"))
    vals[bad_inf] = np.nan
    if integer:
        frac = np.isfinite(vals) & (vals != np.floor(vals))
        for i in _idx(frac):
            got = repr(raw[i].as_py()) if raw is not None else _fmt(float(vals[i]))
            errs.append((i, f"expected an integer, got {got}"))
        vals[frac] = np.nan
        huge = np.abs(np.nan_to_num(vals)) > float(_MAX_EXACT_INT)
        for i in _idx(huge):
            got = repr(raw[i].as_py()) if raw is not None else _fmt(float(vals[i]))
            errs.append((i, f"integer out of range, got {got}"))
        vals[huge] = np.nan
        mask = np.isnan(vals)
        out = pa.array(np.where(mask, 0, vals).astype(np.int64), pa.int64(), mask=mask)
    else:
        out = pa.array(vals, pa.float64(), mask=np.isnan(vals))
    return out, errs


def _dates(arr: pa.Array) -> tuple[pa.Array, Errors]:
    """Dates from dates, timestamps or text (:func:`_date_cells`); text of few distinct values
    (a judgment date repeats across the cases of a day) is parsed once per distinct value.

    >>> out, errs = _dates(pa.array(["2021-03-05", "2021/3/5", None, "2021-02-30"] * 20))
    >>> out[:4].to_pylist()
    [datetime.date(2021, 3, 5), datetime.date(2021, 3, 5), None, None]
    >>> len(errs), errs[:2]
    (20, [(3, "impossible date '2021-02-30'"), (7, "impossible date '2021-02-30'")])
    """
    if not (pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type)) or len(arr) < 64:
        return _date_cells(arr)
    enc = arr.dictionary_encode()
    if isinstance(enc, pa.ChunkedArray):
        enc = enc.combine_chunks()
    if len(enc.dictionary) * 4 > len(arr):  # mostly distinct: parse every cell
        return _date_cells(arr)
    values, errs = _date_cells(enc.dictionary)
    out = values.take(enc.indices)
    if not errs:
        return out, []
    codes = _np(pc.fill_null(enc.indices, -1)).astype(np.int64)
    message = dict(errs)
    bad_codes = np.array(sorted(message), dtype=np.int64)
    rows = np.flatnonzero(np.isin(codes, bad_codes))
    return out, [(int(i), message[int(codes[i])]) for i in rows]


def _date_cells(arr: pa.Array) -> tuple[pa.Array, Errors]:
    """Each cell as a date (see :func:`coerce_column`)."""
    if pa.types.is_date(arr.type):
        return pc.cast(arr, pa.date32()), []
    if pa.types.is_timestamp(arr.type):
        if arr.type.tz is not None:  # the calendar date where it was written, not in UTC
            arr = pc.local_timestamp(arr)
        return pc.cast(pc.cast(arr, pa.timestamp("s"), safe=False), pa.date32()), []
    s = trimmed_strings(arr)
    out, bad, iso = _iso_dates(s)
    if _np(bad).any():  # date-times: their calendar date as written (looked for only then)
        with_time = pc.and_(bad, pc.fill_null(pc.match_substring_regex(s, ISO_DATETIME), False))
        if _np(with_time).any():
            out, bad, iso = _iso_dates(pc.if_else(with_time, pc.utf8_slice_codeunits(s, 0, 10), s))
    if _np(bad).any():  # other year-month-day spellings: 2021/3/5, 2021年3月5日 (only then)
        spelled = pc.and_(bad, pc.fill_null(pc.match_substring_regex(s, _YMD_DATE), False))
        if _np(spelled).any():
            fixed_out, fixed_bad, fixed_iso = _iso_dates(normalise_dates(s))
            out = pc.if_else(spelled, fixed_out, out)
            bad = pc.if_else(spelled, fixed_bad, bad)
            iso = pc.if_else(spelled, fixed_iso, iso)
    bad_np = _np(bad)
    errs: Errors = []
    if bad_np.any():
        raw = _np(s)
        iso_np = _np(pc.fill_null(iso, False))
        for i in _idx(bad_np):
            if iso_np[i]:
                errs.append((i, f"impossible date {raw[i]!r}"))
            else:
                hint = bad_cell_hint(raw[i])
                errs.append((i, f"unparseable date {raw[i]!r}; expected {DATE_FORMATS_HELP}{hint}"))
    return out, errs


def _iso_dates(s: pa.Array) -> tuple[pa.Array, pa.Array, pa.Array]:
    """``YYYY-MM-DD`` strings as dates: ``(dates, bad, looks_iso)`` (bad and empty cells null)."""
    parsed = pc.strptime(s, format="%Y-%m-%d", unit="s", error_is_null=True)
    back = pc.strftime(parsed, format="%Y-%m-%d")
    iso = pc.match_substring_regex(s, _ISO_DATE)
    ok = pc.and_kleene(iso, pc.equal(back, s))
    bad = pc.and_(pc.is_valid(s), pc.invert(pc.fill_null(ok, False)))
    out = pc.if_else(bad, pa.scalar(None, pa.date32()), pc.cast(parsed, pa.date32()))
    return out, bad, iso


def _map_strings(
    s: pa.Array, table: dict[str, Any], out_type: pa.DataType
) -> tuple[pa.Array, np.ndarray]:
    """Look each lower-cased string up in ``table``, once per distinct value.

    Returns the mapped Arrow array (null where empty or unknown) and the mask of unknown values.
    """
    enc = s.dictionary_encode()
    if isinstance(enc, pa.ChunkedArray):
        enc = enc.combine_chunks()
    keys = pc.utf8_lower(enc.dictionary).to_pylist()  # lower-cased once per distinct value
    bad_key = np.array([k not in table for k in keys] + [False], dtype=bool)
    mapped = pa.array([table.get(k) for k in keys] + [None], out_type)
    idx = _np(pc.fill_null(enc.indices, len(keys))).astype(np.int64)
    return mapped.take(pa.array(idx)), bad_key[idx]


def _trimmed_dictionary(arr: pa.Array) -> pa.Array:
    """:func:`trimmed_strings` computed once per distinct value: the trimmed strings, with nulls
    for empty cells, as a plain string array (for columns of few distinct values)."""
    if not (pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type)):
        return trimmed_strings(arr)
    enc = arr.dictionary_encode()
    if isinstance(enc, pa.ChunkedArray):
        enc = enc.combine_chunks()
    if len(enc.dictionary) * 4 > len(arr) + 16:  # many distinct values: trim every cell
        return trimmed_strings(arr)
    values = trimmed_strings(enc.dictionary)
    return values.take(enc.indices)


def _booleans(arr: pa.Array, f: Field) -> tuple[pa.Array, Errors]:
    if pa.types.is_boolean(arr.type):
        return arr, []
    if pa.types.is_integer(arr.type):
        v = _np(pc.cast(arr, pa.int64()))
        mask = _np(pc.is_null(arr))
        bad = ~mask & (v != 0) & (v != 1)
        errs = [(i, f"expected a boolean, got {int(v[i])}") for i in _idx(bad)]
        return pa.array(v == 1, pa.bool_(), mask=mask | bad), errs
    s = _trimmed_dictionary(arr)
    table: dict[str, Any] = dict.fromkeys(f.true_values, True) | dict.fromkeys(
        f.false_values, False
    )
    vals, bad = _map_strings(s, table, pa.bool_())
    errs: Errors = []
    if bad.any():
        raw = _np(s)
        pairs = zip(f.true_values[:3], f.false_values[:3], strict=False)
        spell = "/".join(f"{t}|{fv}" for t, fv in pairs)
        errs = [
            (i, f"expected a boolean ({spell}), got {raw[i]!r}{bad_cell_hint(raw[i])}")
            for i in _idx(bad)
        ]
    return vals, errs


def _strings_field(arr: pa.Array, f: Field) -> tuple[pa.Array, Errors]:
    if f.enum is None:
        return trimmed_strings(arr), []
    s = _trimmed_dictionary(arr)
    distinct = pc.unique(s).drop_null().to_pylist()
    if all(v in f.enum for v in distinct):  # already canonical spellings: nothing to map
        return s, []
    table: dict[str, Any] = {v.lower(): v for v in f.enum}
    table |= {k.lower(): v for k, v in f.aliases.items()}
    vals, bad = _map_strings(s, table, pa.string())
    errs: Errors = []
    if bad.any():
        raw = _np(s)
        allowed = ", ".join(f.enum)
        errs = [(i, f"{raw[i]!r} is not one of {allowed}") for i in _idx(bad)]
    return vals, errs


def _column_type(f: Field) -> ColumnType:
    try:
        return COLUMN_TYPES[f.type]
    except KeyError:
        raise KeyError(f"column {f.name!r}: no coercer for type {f.type!r}") from None


def _limits(out: pa.Array, f: Field) -> Errors:
    if not _column_type(f).limits or (f.minimum is None and f.maximum is None):
        return []
    errs: Errors = []
    checks = (
        (f.minimum, pc.less, ">="),
        (f.maximum, pc.greater, "<="),
    )
    for bound, op, word in checks:
        if bound is None:
            continue
        outside = op(out, bound)
        if not pc.any(outside).as_py():
            continue
        vals = _np(pc.cast(out, pa.float64()))
        for i in _idx(_np(pc.fill_null(outside, False))):
            errs.append((i, f"must be {word} {bound:g}, got {_fmt(float(vals[i]))}"))
    errs.sort(key=lambda e: e[0])  # stable: a row below its minimum is never above its maximum
    return errs


def coerce_column(arr: pa.Array, f: Field) -> tuple[pa.Array, Errors]:
    """One source column coerced to the field's type, with the field's limits checked.

    Bad cells are reported and become null; empty cells stay null (defaults are filled by
    :func:`coerce_batch`).

    >>> coerce_column(pa.array([1.5, -2.0]), Field("x", "number", minimum=0))
    (<pyarrow.lib.DoubleArray object at ...>
    [
      1.5,
      null
    ], [(1, 'must be >= 0, got -2')])
    """
    out, errs = _coerce_typed(arr, f)
    errs = errs + _limits(out, f)
    if errs:
        bad = np.zeros(len(out), dtype=bool)
        bad[[i for i, _ in errs]] = True
        out = pc.if_else(pa.array(bad), pa.scalar(None, out.type), out)
    return out, errs


def _coerce_typed(arr: pa.Array, f: Field) -> tuple[pa.Array, Errors]:
    """The type's coercer; a source type it cannot read (a list, a struct...) makes every
    non-null cell an error instead of an Arrow exception."""
    if pa.types.is_dictionary(arr.type) and not pa.types.is_nested(arr.type.value_type):
        arr = pc.cast(arr, arr.type.value_type)
    if not pa.types.is_nested(arr.type) and not pa.types.is_dictionary(arr.type):
        try:
            return _column_type(f).coerce(arr, f)
        except (pa.ArrowNotImplementedError, pa.ArrowInvalid, pa.ArrowTypeError):
            pass
    valid = _np(pc.is_valid(arr))
    article = "an" if f.type[:1] in "aeiou" else "a"
    msg = f"expected {article} {f.type}, got a value of type {arr.type}"
    return pa.nulls(len(arr), _column_type(f).arrow), [(i, msg) for i in _idx(valid)]


_ARROW_SCHEMAS: dict[int, tuple[Schema, pa.Schema]] = {}


def _arrow_schema(schema: Schema) -> pa.Schema:
    hit = _ARROW_SCHEMAS.get(id(schema))
    if hit is not None and hit[0] is schema:
        return hit[1]
    fields = [pa.field(f.name, _column_type(f).arrow) for f in schema.fields]
    out = pa.schema([*fields, pa.field(ROW_COLUMN, pa.int64())])
    if len(_ARROW_SCHEMAS) > 16:
        _ARROW_SCHEMAS.clear()
    _ARROW_SCHEMAS[id(schema)] = (schema, out)
    return out


def canonical_arrow_schema(schema: Schema | None = None) -> pa.Schema:
    """The Arrow schema of every canonical table (schema columns, then ``row``).

    >>> canonical_arrow_schema().field("judgment_date").type
    DataType(date32[day])
    """
    return _arrow_schema(schema or load_schema())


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
    c.csv:3:judgment_date: impossible date '2020-02-30'
    c.csv:3:victims_minor: must be >= 0, got -2
    >>> t.column("victims_slight").to_pylist(), t.column("sentence_months").to_pylist()
    ([0, 0], [12.0, None])
    """
    schema = schema or load_schema()
    n = len(rows)  # (a table without columns has no rows of its own)
    columns: list[pa.Array] = []
    problems: list[Problem] = []
    for f in schema.fields:
        atype = _column_type(f).arrow
        if f.name in mapping:
            src = raw.column(mapping[f.name]).combine_chunks()
            out, errs = coerce_column(src, f)
            for i, msg in errs:
                problems.append(Problem(file, int(rows[i]), f.name, msg))
            if f.value_required and out.null_count:
                already = {i for i, _ in errs}
                for i in _idx(_np(pc.is_null(out))):
                    if i not in already:
                        problems.append(
                            Problem(
                                file, int(rows[i]), f.name, f"empty value; {f.name} is required"
                            )
                        )
            if f.default is not None and out.null_count:
                out = pc.fill_null(out, pa.scalar(f.default, atype))
        elif f.default is not None:
            out = pa.repeat(pa.scalar(f.default, atype), n)
        else:
            out = pa.nulls(n, atype)
        columns.append(out)
    columns.append(pa.array(rows, pa.int64()))
    problems.sort(key=lambda p: p.row)
    return pa.Table.from_arrays(columns, schema=canonical_arrow_schema(schema)), problems


register_type("number", pa.float64(), lambda a, f: _numbers(a, integer=False), limits=True)
register_type("integer", pa.int64(), lambda a, f: _numbers(a, integer=True), limits=True)
register_type("date", pa.date32(), lambda a, f: _dates(a))
register_type("boolean", pa.bool_(), _booleans)
register_type("string", pa.string(), _strings_field)
