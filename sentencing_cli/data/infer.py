"""``sentencing init``: a commented starter spec (generic profile) for any table.

:func:`infer_columns` reads the table column by column (Arrow compute, no per-cell Python) and
infers each column's type: ``boolean`` (every value in the schema's boolean vocabulary, 0/1
included), ``integer``, ``number``, ``date`` (ISO ``YYYY-MM-DD``) or ``string``.
:func:`starter_spec` then guesses each column's role:

* the target: the column named by ``--target`` (it must be numeric);
* the id: the first string column whose values are all present and unique;
* the date: the first date column (replay order ``date``; without one, ``row``);
* flags: boolean columns; numeric features: the other numeric columns;
* categorical: string columns with at most :data:`MAX_CATEGORIES` distinct values that are not
  near-unique; other string columns (free text, near-unique codes) are left out, with a comment
  saying why; so are empty and constant columns.

The spec has a comment on every line, ``scale = "standardize"`` on, and bounds from the target's
observed range left commented out. It is parsed back before it is returned, so it always loads.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = (d / "t.csv").write_text(
...     "ref,held_days,priors,court,violent\\n"
...     "a1,10,1,North,yes\\na2,20,3,South,no\\na3,15,2.5,North,Y\\n"
... )
>>> text = starter_spec(d / "t.csv", "held_days")
>>> for line in text.splitlines():
...     if line.startswith(("id =", "order =", "target_unit", "numeric", "flags", "categorical")):
...         print(line)
id = "ref"  # unique strings in every row: the case id
order = "row"  # no dates: the cases are replayed in file order
target_unit = "days"  # guessed from the name 'held_days'
numeric = ["priors"]  # numeric features
flags = ["violent"]  # 0/1 features (booleans)
categorical = ["court"]  # one-hot, vocabulary grown online
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from sentencing_cli.data.coerce import trimmed_strings
from sentencing_cli.data.readers import raw_batches, source_columns
from sentencing_cli.data.sniff import scan_bytes
from sentencing_cli.data.spec import did_you_mean, parse_generic_spec
from sentencing_cli.errors import DataError

__all__ = ["MAX_CATEGORIES", "ColumnProfile", "infer_columns", "starter_spec"]

#: A string column with more distinct values than this is not made categorical.
MAX_CATEGORIES = 200
#: Nor one whose distinct values exceed this share of its non-empty cells (near-unique).
NEAR_UNIQUE = 0.5
_UNITS = (("day", "days"), ("week", "weeks"), ("month", "months"), ("year", "years"))


@dataclass(frozen=True)
class ColumnProfile:
    """What :func:`infer_columns` found in one column.

    Attributes:
        name: the header.
        type: ``boolean``, ``integer``, ``number``, ``date``, ``string`` or ``empty``.
        n: non-empty cells.
        distinct: distinct non-empty values.
        minimum, maximum: of a numeric column (None otherwise).
        unique: every cell present and distinct.
    """

    name: str
    type: str
    n: int
    distinct: int
    minimum: float | None = None
    maximum: float | None = None
    unique: bool = False


def _bool_words() -> set[str]:
    from sentencing_cli.data.generic import _boolean_vocabulary

    t, f = _boolean_vocabulary()
    return set(t) | set(f)


def _profile(name: str, arr: pa.Array, n_rows: int) -> ColumnProfile:
    t = arr.type
    if pa.types.is_boolean(t):
        valid = pc.drop_null(arr)
        return ColumnProfile(name, "boolean", len(valid), len(pc.unique(valid)))
    if pa.types.is_date(t) or pa.types.is_timestamp(t):
        valid = pc.drop_null(arr)
        return ColumnProfile(name, "date", len(valid), len(pc.unique(valid)))
    if pa.types.is_integer(t) or pa.types.is_floating(t):
        f = pc.cast(arr, pa.float64())
        return _numeric_profile(name, f, integer=pa.types.is_integer(t), n_rows=n_rows)
    s = pc.drop_null(trimmed_strings(arr))
    n = len(s)
    if n == 0:
        return ColumnProfile(name, "empty", 0, 0)
    uniq = pc.unique(s)
    distinct = len(uniq)
    lowered = set(pc.utf8_lower(uniq).to_pylist()) if distinct <= 12 else None
    if lowered is not None and lowered <= _bool_words() and not lowered <= {"0", "1"}:
        return ColumnProfile(name, "boolean", n, distinct)
    try:
        f = pc.cast(s, pa.float64())
    except pa.ArrowInvalid:
        f = None
    if f is not None and not np.isnan(f.to_numpy(zero_copy_only=False)).any():
        prof = _numeric_profile(name, f, integer=None, n_rows=n_rows)
        return ColumnProfile(prof.name, prof.type, n, prof.distinct, prof.minimum, prof.maximum)
    parsed = pc.strptime(s, format="%Y-%m-%d", unit="s", error_is_null=True)
    iso = pc.match_substring_regex(s, r"^\d{4}-\d{2}-\d{2}$")
    if parsed.null_count == 0 and pc.all(iso).as_py():
        return ColumnProfile(name, "date", n, distinct)
    return ColumnProfile(name, "string", n, distinct, unique=n == n_rows and distinct == n)


def _numeric_profile(name: str, f: pa.Array, *, integer: bool | None, n_rows: int) -> ColumnProfile:
    v = f.to_numpy(zero_copy_only=False)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return ColumnProfile(name, "empty", 0, 0)
    whole = bool(np.all(v == np.floor(v))) if integer is None else integer
    distinct = int(np.unique(v).size)
    if distinct <= 2 and set(np.unique(v).tolist()) <= {0.0, 1.0}:
        kind = "boolean"
    else:
        kind = "integer" if whole else "number"
    return ColumnProfile(
        name,
        kind,
        int(v.size),
        distinct,
        float(v.min()),
        float(v.max()),
        unique=v.size == n_rows and distinct == v.size,
    )


def infer_columns(path: str | Path) -> tuple[list[ColumnProfile], int]:
    """Every column's :class:`ColumnProfile` and the number of rows.

    Reads the whole table once (in batches, then column by column).
    """
    p = Path(path)
    scan_bytes(p)  # the file is what its extension says, and decodable
    headers = source_columns(p)
    dup = sorted({h for h in headers if headers.count(h) > 1})
    if dup:
        raise DataError(f"{p.name}:header:{dup[0]}: duplicate column {dup[0]!r} in the header")
    parts = [raw for raw, _, _ in raw_batches(p)]
    if not parts or sum(t.num_rows for t in parts) == 0:
        raise DataError(f"{p.name}: the table has no data rows")
    table = pa.concat_tables(parts)
    n = table.num_rows
    return [_profile(h, table.column(h).combine_chunks(), n) for h in headers], n


def _q(text: str) -> str:
    r"""A TOML basic string: JSON's escapes are valid TOML, and TOML also forbids a raw DEL.

    >>> print(_q('say "hi" \x7f'))
    "say \"hi\" \u007f"
    """
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _list(names: list[str]) -> str:
    return "[" + ", ".join(_q(n) for n in names) + "]"


def _unit(target: str) -> tuple[str, str]:
    low = target.lower()
    for word, unit in _UNITS:
        if word in low:
            return unit, f"guessed from the name {target!r}"
    return "months", "a guess: say what the target counts"


def _id_like(name: str) -> bool:
    """Whether a column name reads like a case number.

    >>> _id_like("case_no"), _id_like("BookingID"), _id_like("age")
    (True, True, False)
    """
    low = name.lower()
    words = set(low.replace("-", "_").replace(" ", "_").split("_"))
    return bool(words & {"id", "no", "nr", "num", "number", "ref"}) or low.endswith("id")


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def starter_spec(path: str | Path, target: str) -> str:
    """The text of a starter generic spec for the table, with a comment on every line.

    Raises :class:`DataError` when the target is missing or not numeric.
    """
    p = Path(path)
    profiles, n_rows = infer_columns(p)
    by_name = {c.name: c for c in profiles}
    if target not in by_name:
        hint = did_you_mean(target, list(by_name))
        raise DataError(f"{p.name}: no column {target!r} for --target{hint}")
    tgt = by_name[target]
    numeric_01 = tgt.type == "boolean" and tgt.minimum is not None  # a 0/1 numeric column
    if tgt.type not in ("integer", "number") and not numeric_01:
        raise DataError(
            f"{p.name}: the target {target!r} must be numeric; its values look like {tgt.type}"
        )
    if numeric_01:
        tgt = ColumnProfile(tgt.name, "integer", tgt.n, tgt.distinct, tgt.minimum, tgt.maximum)
        by_name[target] = tgt
        profiles = [tgt if c.name == target else c for c in profiles]
    id_col = next((c.name for c in profiles if c.type == "string" and c.unique), None)
    if id_col is None:  # unique integers named like a case number (``case_no``, ``ref_id``)
        id_col = next(
            (c.name for c in profiles if c.type == "integer" and c.unique and _id_like(c.name)),
            None,
        )
    date_col = next((c.name for c in profiles if c.type == "date" and c.n == n_rows), None)
    numeric: list[str] = []
    flags: list[str] = []
    categorical: list[tuple[str, int]] = []
    left_out: list[tuple[str, str]] = []
    for c in profiles:
        if c.name in (target, id_col, date_col):
            continue
        if c.type == "empty":
            left_out.append((c.name, "every cell is empty"))
        elif c.distinct <= 1:
            left_out.append((c.name, "constant: the same value in every filled cell"))
        elif c.type == "date" and date_col is None:
            left_out.append((c.name, "a date column with empty cells: not a replay order"))
        elif c.type == "date":
            left_out.append((c.name, "a second date column (could be table.predict_at)"))
        elif c.type == "boolean":
            flags.append(c.name)
        elif c.type in ("integer", "number"):
            numeric.append(c.name)
        elif c.distinct > MAX_CATEGORIES:
            left_out.append((c.name, f"{c.distinct} distinct values: free text or codes"))
        elif c.n >= 10 and c.distinct > NEAR_UNIQUE * c.n:
            left_out.append((c.name, f"near-unique ({c.distinct} values in {c.n} cells)"))
        else:
            categorical.append((c.name, c.distinct))
    unit, why_unit = _unit(target)
    lines = [
        f"# Starter feature spec for {p.name} ({n_rows} rows), written by `sentencing init`.",
        "# Every setting is a guess from the data: read each line, then run",
        f"#   sentencing run {p.name} --features <this file>",
        "# Reference: docs/tables.md.",
        "spec_version = 2  # the spec format with profiles",
        'profile = "generic"  # any table (not the built-in Article 234 schema)',
        "",
        "[table]  # which column is what",
    ]
    if id_col:
        lines.append(f"id = {_q(id_col)}  # unique strings in every row: the case id")
    else:
        lines.append("# id = ...  # no column of unique strings: the 1-based row number is the id")
    if date_col:
        lines.append(f"date = {_q(date_col)}  # ISO dates in every row: the replay order")
        lines.append('order = "date"  # date ascending, ties by id')
    else:
        lines.append("# date = ...  # no complete date column found")
        lines.append('order = "row"  # no dates: the cases are replayed in file order')
    lines.append(f"target = {_q(target)}  # the column predicted ({tgt.type})")
    lines.append(f"target_unit = {_q(unit)}  # {why_unit}")
    hint = ""
    if tgt.minimum is not None and tgt.minimum >= 0:
        hint = '; "log1p" suits right-skewed durations (see docs/tables.md)'
    lines.append(f'target_transform = "none"  # or "log", "log1p"{hint}')
    for c in profiles:
        if c.name in (*numeric, *flags, *(n for n, _ in categorical), id_col, date_col, target):
            kind = "string" if c.name == id_col else c.type
            lines.append("")
            lines.append(f"[columns.{_q(c.name)}]  # declared so that a bad cell is an error")
            lines.append(f"type = {_q(kind)}  # inferred from {c.n} filled cells")
            if kind in ("integer", "number") and c.minimum is not None and c.minimum >= 0:
                lines.append("minimum = 0  # every value seen is >= 0")
    lines += [
        "",
        "[features]  # what becomes phi_k",
        "intercept = true  # a constant-1 feature",
        f"numeric = {_list(numeric)}  # numeric features",
        f"flags = {_list(flags)}  # 0/1 features (booleans)",
        f"categorical = {_list([n for n, _ in categorical])}  # one-hot, vocabulary grown online",
        'scale = "standardize"  # running mean and sd of cases 1..k (causal)',
    ]
    if categorical:
        lines.append("")
        lines.append("[features.max_levels]  # one-hot slots; later new levels share <other>")
        for name, k in categorical:
            room = min(k + max(2, k // 2), 10_000)  # headroom for levels not seen yet
            lines.append(f"{_q(name)} = {room}  # {k} levels seen, room for {room - k} more")
    for name, why in left_out:
        lines.append(f"# left out: {_q(name)}: {why}")
    lines += ["", "[bounds]  # saturation bounds of the saturated model; absent = unbounded"]
    if tgt.minimum is not None and tgt.maximum is not None:
        lines.append(f"# lower = {_fmt(tgt.minimum)}  # the smallest target seen")
        lines.append(f"# upper = {_fmt(tgt.maximum)}  # the largest seen (a legal cap, if any?)")
    lines.append('offset = "none"  # or "lower" (start every case at its lower bound)')
    by = [n for n, k in categorical if k <= 12][:2]
    lines += [
        "",
        "[report]  # breakdowns of the report (by year comes with a date)",
        f"by = {_list(by)}  # categorical columns with few levels",
    ]
    text = "\n".join(lines) + "\n"
    parse_generic_spec(tomllib.loads(text))  # the starter spec must load as written
    return text
