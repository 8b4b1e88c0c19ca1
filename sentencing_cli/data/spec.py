"""Feature specs of version 2: the ``generic`` profile, for any table of cases.

A version 1 spec (``spec_version = 1``, or no version) and a version 2 spec with
``profile = "article234"`` describe the built-in intentional-injury schema
(:class:`~sentencing_cli.data.features.FeatureSpec`). A version 2 spec with ``profile = "generic"``
describes any table: which column is the target, which (if any) the case id and the date, how the
cases are ordered, and which columns become features. It is parsed into a :class:`GenericSpec`.

Every unknown key is refused with a "did you mean" suggestion, so that a typo never silently
drops a setting:

>>> raw = {
...     "spec_version": 2,
...     "profile": "generic",
...     "table": {"target": "y", "order": "row"},
...     "features": {"numerc": ["x"]},
... }
>>> parse_generic_spec(raw)
Traceback (most recent call last):
...
sentencing_cli.errors.DataError: feature spec: unknown key features.numerc (did you mean 'numeric'?)
>>> raw["features"] = {"numeric": ["x"], "scale": "standardize"}
>>> spec = parse_generic_spec(raw)
>>> spec.target, spec.order, spec.numeric, spec.scale, spec.target_unit
('y', 'row', ('x',), 'standardize', 'months')

Defaults of the sections a spec leaves out (``docs/tables.md`` lists them too): no ``[columns]``
means every column's type is inferred from its feature kind; no ``[features]`` means an
intercept and nothing else (with a warning, see :attr:`GenericSpec.notes`); no ``[bounds]`` means
unbounded on both sides (the saturated model is then the linear one); no ``[report]`` means
breakdowns by year only (when there is a date).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sentencing_cli.errors import DataError

__all__ = [
    "COLUMN_TYPES",
    "PROFILES",
    "TARGET_TRANSFORMS",
    "ColumnDecl",
    "GenericSpec",
    "did_you_mean",
    "parse_generic_spec",
    "spec_profile",
]

SPEC_VERSION = 2
#: The profiles a version 2 spec may name; ``article234`` is the built-in schema (the default).
PROFILES: tuple[str, ...] = ("article234", "generic")
#: Declarable column types (the schema's types).
COLUMN_TYPES: tuple[str, ...] = ("integer", "number", "boolean", "string", "date")
#: Transforms of the target and of numeric features.
TARGET_TRANSFORMS: tuple[str, ...] = ("none", "log", "log1p")
ORDERS: tuple[str, ...] = ("date", "row")
SCALES: tuple[str, ...] = ("none", "standardize")
DEFAULT_MAX_LEVELS = 32
DEFAULT_UNIT = "months"

_TOP = ("spec_version", "profile", "table", "columns", "features", "bounds", "report", "source")
_TABLE = ("id", "date", "order", "predict_at", "target", "target_unit", "target_transform")
_COLUMN = ("type", "minimum", "maximum", "required", "true_values", "false_values")
_FEATURES = (
    "intercept",
    "numeric",
    "flags",
    "categorical",
    "interactions",
    "scale",
    "transform",
    "max_levels",
)
_BOUNDS = ("lower", "upper", "offset")
_REPORT = ("by", "group")


def did_you_mean(word: str, choices: tuple[str, ...] | list[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices``, or ``""`` if none is close.

    >>> did_you_mean("numerc", ["numeric", "flags"]), did_you_mean("zzz", ["numeric"])
    (" (did you mean 'numeric'?)", '')
    """
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def spec_profile(raw: dict[str, Any], where: str = "feature spec") -> str:
    """The profile of a parsed spec: ``article234`` (version 1, or version 2 by default) or
    ``generic``. Raises :class:`DataError` for an unknown version or profile.

    >>> spec_profile({}), spec_profile({"spec_version": 2, "profile": "generic"})
    ('article234', 'generic')
    >>> spec_profile({"spec_version": 2, "profile": "generc"})
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.DataError: feature spec: unknown profile 'generc' (did you mean ...?)
    """
    version = raw.get("spec_version", 1)
    if version not in (1, 2) or isinstance(version, bool):
        raise DataError(f"{where}: spec_version {version!r} is not supported (expected 1 or 2)")
    profile = raw.get("profile", "article234")
    if version == 1 and "profile" in raw:
        raise DataError(f'{where}: "profile" needs spec_version = 2')
    if profile not in PROFILES:
        raise DataError(
            f"{where}: unknown profile {profile!r}{did_you_mean(str(profile), PROFILES)}"
        )
    return str(profile)


@dataclass(frozen=True)
class ColumnDecl:
    """A ``[columns.X]`` declaration: the column's type and constraints.

    Attributes:
        type: ``integer``, ``number``, ``boolean``, ``string`` or ``date`` (None: inferred from
            the column's role).
        minimum, maximum: inclusive limits of a numeric column.
        required: an empty cell is an error.
        true_values, false_values: extra spellings of a boolean column (lower-cased).
    """

    type: str | None = None
    minimum: float | None = None
    maximum: float | None = None
    required: bool = False
    true_values: tuple[str, ...] = ()
    false_values: tuple[str, ...] = ()


@dataclass(frozen=True)
class GenericSpec:
    """A version 2 spec with ``profile = "generic"`` (see ``docs/tables.md``).

    Attributes:
        target: the numeric column predicted.
        id: the case-id column (None: the 1-based row number is the id).
        date: the date column (None: a table without dates).
        order: ``"date"`` (date ascending, ties by id) or ``"row"`` (file order).
        predict_at: a date column: delayed labels (each case predicted at that time).
        target_unit: free text shown in reports.
        target_transform: ``none``, ``log`` or ``log1p``: the scale the model learns on.
        columns: declared columns.
        intercept, numeric, flags, categorical, interactions: the features.
        scale: ``none`` or ``standardize`` (running mean and sd, causal).
        transform: per numeric feature, ``none``, ``log`` or ``log1p`` (before scaling).
        max_levels: per categorical feature, the number of one-hot slots.
        lower, upper: the saturation bounds, each a number, a column name or None (unbounded).
        offset: None, ``"lower"`` or a numeric column: a known term of the index.
        report_by: columns the report breaks results down by.
        report_group: the column that groups cases for group-wise baselines (None: none).
        notes: warnings about what the spec leaves to defaults (printed by the commands).
        path: where the spec was read from.
        encoding: the text encoding of a CSV or JSON Lines table (``[source] encoding``, as in
            a sentencing spec; ``--encoding`` overrides it).
        missing: spellings of a missing value (``[source] missing``, e.g. ``("NA",)``): a text
            cell that is one of them, after trimming, is an empty cell, in every column.
    """

    target: str
    id: str | None = None
    date: str | None = None
    order: str = "date"
    predict_at: str | None = None
    target_unit: str = DEFAULT_UNIT
    target_transform: str = "none"
    columns: dict[str, ColumnDecl] = field(default_factory=dict)
    intercept: bool = True
    numeric: tuple[str, ...] = ()
    flags: tuple[str, ...] = ()
    categorical: tuple[str, ...] = ()
    interactions: tuple[tuple[str, str], ...] = ()
    scale: str = "none"
    transform: dict[str, str] = field(default_factory=dict)
    max_levels: dict[str, int] = field(default_factory=dict)
    lower: float | str | None = None
    upper: float | str | None = None
    offset: str | None = None
    report_by: tuple[str, ...] = ()
    report_group: str | None = None
    notes: tuple[str, ...] = ()
    path: Path | None = None
    encoding: str = "utf-8"
    missing: tuple[str, ...] = ()

    profile = "generic"

    def levels(self, column: str) -> int:
        """Number of one-hot slots of a categorical feature."""
        return int(self.max_levels.get(column, DEFAULT_MAX_LEVELS))

    @property
    def report_columns(self) -> tuple[str, ...]:
        """The ``[report] by`` columns, then the ``group`` column, each once."""
        group = (self.report_group,) if self.report_group else ()
        return tuple(dict.fromkeys((*self.report_by, *group)))

    @property
    def bound_columns(self) -> tuple[str, ...]:
        """The columns named by ``lower``, ``upper`` and ``offset``."""
        out = [b for b in (self.lower, self.upper) if isinstance(b, str)]
        if self.offset not in (None, "lower"):
            out.append(str(self.offset))
        return tuple(out)

    def kinds(self) -> dict[str, str]:
        """Every column the spec uses, with the type it is read as.

        Declared types win; otherwise numeric features, the target and bound columns are
        ``number``, flags ``boolean``, categorical features, ``[report] by`` and ``group``
        columns ``string``, the date and ``predict_at`` columns ``date``, the id ``string``.
        """
        out: dict[str, str] = {}
        roles: list[tuple[tuple[str, ...], str]] = [
            ((self.target,), "number"),
            (self.numeric, "number"),
            (self.bound_columns, "number"),
            (self.flags, "boolean"),
            (self.categorical, "string"),
            (self.report_by, "string"),
            ((self.report_group,) if self.report_group else (), "string"),
            ((self.date,) if self.date else (), "date"),
            ((self.predict_at,) if self.predict_at else (), "date"),
            ((self.id,) if self.id else (), "string"),
        ]
        for names, kind in roles:
            for n in names:
                out.setdefault(n, kind)
        for name, decl in self.columns.items():
            if decl.type is not None:
                out[name] = decl.type
        return out


def _where(path: Path | None) -> str:
    return path.name if path is not None else "feature spec"


def _check_keys(table: Any, allowed: tuple[str, ...], prefix: str, where: str) -> dict[str, Any]:
    label = prefix.rstrip(".") or "the spec"
    if not isinstance(table, dict):
        raise DataError(f"{where}: [{label}] must be a table")
    for key in table:
        if key not in allowed:
            hint = did_you_mean(key, allowed)
            raise DataError(f"{where}: unknown key {prefix}{key}{hint}")
    return table


def _names(value: Any, key: str, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise DataError(f"{where}: {key} must be a list of column names")
    return tuple(value)


def _opt_str(value: Any, key: str, where: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise DataError(f"{where}: {key} must be a column name (a non-empty string)")
    return value


def _choice(value: Any, choices: tuple[str, ...], key: str, where: str) -> str:
    if value not in choices:
        hint = did_you_mean(str(value), choices)
        raise DataError(f"{where}: {key} must be one of {', '.join(choices)}, got {value!r}{hint}")
    return str(value)


def _number(value: Any, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DataError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def _column_decl(name: str, raw: Any, where: str) -> ColumnDecl:
    raw = _check_keys(raw, _COLUMN, f"columns.{name}.", where)
    type_ = raw.get("type")
    if type_ is not None:
        type_ = _choice(type_, COLUMN_TYPES, f"columns.{name}.type", where)
    lo = raw.get("minimum")
    hi = raw.get("maximum")
    lo = None if lo is None else _number(lo, f"columns.{name}.minimum", where)
    hi = None if hi is None else _number(hi, f"columns.{name}.maximum", where)
    if (lo is not None or hi is not None) and type_ not in (None, "integer", "number"):
        raise DataError(f"{where}: columns.{name}: minimum/maximum need a numeric type")
    if lo is not None and hi is not None and lo > hi:
        raise DataError(f"{where}: columns.{name}: minimum {lo:g} is above maximum {hi:g}")
    required = raw.get("required", False)
    if not isinstance(required, bool):
        raise DataError(f"{where}: columns.{name}.required must be true or false")
    spell: dict[str, tuple[str, ...]] = {}
    for key in ("true_values", "false_values"):
        vals = raw.get(key, [])
        if not isinstance(vals, list) or not all(isinstance(v, str) and v.strip() for v in vals):
            raise DataError(f"{where}: columns.{name}.{key} must be a list of strings")
        if vals and type_ not in (None, "boolean"):
            raise DataError(f'{where}: columns.{name}.{key} needs type = "boolean"')
        spell[key] = tuple(v.strip().lower() for v in vals)
    both = set(spell["true_values"]) & set(spell["false_values"])
    if both:
        raise DataError(f"{where}: columns.{name}: {sorted(both)[0]!r} is both true and false")
    return ColumnDecl(type_, lo, hi, required, spell["true_values"], spell["false_values"])


def _bound(value: Any, key: str, where: str) -> float | str | None:
    if value is None:
        return None
    if isinstance(value, str):
        if not value:
            raise DataError(f"{where}: bounds.{key} must be a number or a column name")
        return value
    return _number(value, f"bounds.{key}", where)


def parse_generic_spec(raw: dict[str, Any], path: Path | None = None) -> GenericSpec:
    """A :class:`GenericSpec` from a parsed TOML document; :class:`DataError` when it is wrong.

    >>> base = {"spec_version": 2, "profile": "generic"}
    >>> parse_generic_spec({**base, "table": {"target": "y"}})
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.DataError: feature spec: [table] has no date, so order must be given: \
"row" (file order) ...
    >>> s = parse_generic_spec({**base, "table": {"target": "y", "order": "row"}})
    >>> s.intercept, s.numeric, s.notes[0][:37]
    (True, (), 'the spec has no [features]: the model')
    """
    where = _where(path)
    _check_keys(raw, _TOP, "", where)
    if spec_profile(raw, where) != "generic":
        raise DataError(f'{where}: not a generic spec (profile = "generic" is needed)')
    if raw.get("spec_version") != SPEC_VERSION:
        raise DataError(f"{where}: the generic profile needs spec_version = 2")
    notes: list[str] = []
    if "table" not in raw:
        raise DataError(f"{where}: [table] is missing; it must name at least the target column")
    table = _check_keys(raw["table"], _TABLE, "table.", where)
    target = _opt_str(table.get("target"), "table.target", where)
    if target is None:
        raise DataError(f"{where}: table.target is missing (the numeric column to predict)")
    id_col = _opt_str(table.get("id"), "table.id", where)
    date = _opt_str(table.get("date"), "table.date", where)
    predict_at = _opt_str(table.get("predict_at"), "table.predict_at", where)
    if "order" not in table:
        if date is None:
            raise DataError(
                f'{where}: [table] has no date, so order must be given: "row" (file order)'
                ' or add date = "<column>" with order = "date"'
            )
        order = "date"
    else:
        order = _choice(table["order"], ORDERS, "table.order", where)
    if order == "date" and date is None:
        raise DataError(f'{where}: order = "date" needs table.date (the date column)')
    if predict_at is not None and (date is None or order != "date"):
        raise DataError(f'{where}: predict_at needs a date column and order = "date"')
    unit = table.get("target_unit", DEFAULT_UNIT)
    if not isinstance(unit, str) or not unit.strip() or len(unit) > 40:
        raise DataError(f"{where}: table.target_unit must be a short text, got {unit!r}")
    ttf = _choice(
        table.get("target_transform", "none"), TARGET_TRANSFORMS, "table.target_transform", where
    )

    cols_raw = raw.get("columns", {})
    if not isinstance(cols_raw, dict):
        raise DataError(f"{where}: [columns] must hold one [columns.NAME] table per column")
    columns = {str(k): _column_decl(str(k), v, where) for k, v in cols_raw.items()}

    if "features" not in raw:
        notes.append(
            "the spec has no [features]: the model has an intercept only; list columns under"
            " [features] numeric/flags/categorical (`sentencing init` writes a starter spec)"
        )
    feats = _check_keys(raw.get("features", {}), _FEATURES, "features.", where)
    intercept = feats.get("intercept", True)
    if not isinstance(intercept, bool):
        raise DataError(f"{where}: features.intercept must be true or false")
    numeric = _names(feats.get("numeric", []), "features.numeric", where)
    flags = _names(feats.get("flags", []), "features.flags", where)
    categorical = _names(feats.get("categorical", []), "features.categorical", where)
    if "features" in raw and not (numeric or flags or categorical):
        notes.append("[features] lists no column: the model has an intercept only")
    inter = feats.get("interactions", [])
    if not isinstance(inter, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p) for p in inter
    ):
        raise DataError(f"{where}: features.interactions must be a list of [name, name] pairs")
    scale = _choice(feats.get("scale", "none"), SCALES, "features.scale", where)
    transform_raw = feats.get("transform", {})
    if not isinstance(transform_raw, dict):
        raise DataError(f"{where}: [features.transform] must be a table")
    transform: dict[str, str] = {}
    for name, tf in transform_raw.items():
        if name not in numeric:
            hint = did_you_mean(name, numeric)
            raise DataError(f"{where}: features.transform.{name}: not a numeric feature{hint}")
        transform[name] = _choice(tf, TARGET_TRANSFORMS, f"features.transform.{name}", where)
    levels_raw = feats.get("max_levels", {})
    if not isinstance(levels_raw, dict):
        raise DataError(f"{where}: [features.max_levels] must be a table")
    max_levels: dict[str, int] = {}
    for name, k in levels_raw.items():
        if name not in categorical:
            hint = did_you_mean(name, categorical)
            raise DataError(f"{where}: features.max_levels.{name}: not a categorical feature{hint}")
        if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= 10_000:
            raise DataError(f"{where}: features.max_levels.{name} must be an integer in [1, 10000]")
        max_levels[name] = k

    bounds = _check_keys(raw.get("bounds", {}), _BOUNDS, "bounds.", where)
    lower = _bound(bounds.get("lower"), "lower", where)
    upper = _bound(bounds.get("upper"), "upper", where)
    if isinstance(lower, float) and isinstance(upper, float) and not lower < upper:
        raise DataError(f"{where}: bounds.lower {lower:g} must be below bounds.upper {upper:g}")
    offset = bounds.get("offset", "none")
    if not isinstance(offset, str) or not offset:
        raise DataError(f'{where}: bounds.offset must be "none", "lower" or a column name')
    if offset == "lower" and lower is None:
        raise DataError(f'{where}: bounds.offset = "lower" needs bounds.lower')

    report = _check_keys(raw.get("report", {}), _REPORT, "report.", where)
    report_by = _names(report.get("by", []), "report.by", where)
    group = _opt_str(report.get("group"), "report.group", where)
    source = _check_keys(raw.get("source", {}), ("encoding", "missing"), "source.", where)
    encoding = source.get("encoding", "utf-8")
    if not isinstance(encoding, str):
        raise DataError(f'{where}: source.encoding must be a string (e.g. "gb18030")')
    check_encoding(encoding, f"{where}: source.encoding")
    missing = _markers(source.get("missing", []), where)

    spec = GenericSpec(
        target=target,
        id=id_col,
        date=date,
        order=order,
        predict_at=predict_at,
        target_unit=unit.strip(),
        target_transform=ttf,
        columns=columns,
        intercept=intercept,
        numeric=numeric,
        flags=flags,
        categorical=categorical,
        interactions=tuple((a, b) for a, b in inter),
        scale=scale,
        transform=transform,
        max_levels=max_levels,
        lower=lower,
        upper=upper,
        offset=None if offset == "none" else offset,
        report_by=report_by,
        report_group=group,
        notes=tuple(notes),
        path=path,
        encoding=encoding,
        missing=missing,
    )
    _check_roles(spec, where)
    return spec


def _markers(value: Any, where: str) -> tuple[str, ...]:
    """``[source] missing``: a list of non-empty strings without surrounding spaces (cells are
    compared after trimming, so such a marker would never match).

    >>> _markers(["NA", "."], "s.toml")
    ('NA', '.')
    >>> _markers("NA", "s.toml")
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.DataError: s.toml: source.missing must be a list of strings, ...'NA'
    """
    example = 'e.g. ["NA", "."]'
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise DataError(
            f"{where}: source.missing must be a list of strings, {example}, got {value!r}"
        )
    for v in value:
        if not v.strip():
            raise DataError(
                f"{where}: source.missing: an empty marker ({v!r}); an empty cell is missing"
                " already"
            )
        if v != v.strip():
            raise DataError(
                f"{where}: source.missing: {v!r} has surrounding spaces; cells are compared"
                f" trimmed: write {v.strip()!r}"
            )
    return tuple(dict.fromkeys(value))


def _check_roles(spec: GenericSpec, where: str) -> None:
    """Cross-checks: no column in two feature lists, the target never a feature, types that
    fit the roles, interactions of known numeric or flag features."""
    feats = [*spec.numeric, *spec.flags, *spec.categorical]
    seen: set[str] = set()
    for name in feats:
        if name in seen:
            raise DataError(f"{where}: feature {name!r} is listed twice")
        seen.add(name)
    for role, col in (("id", spec.id), ("date", spec.date), ("predict_at", spec.predict_at)):
        if col is not None and col in seen:
            raise DataError(f"{where}: {col!r} is the {role} column and cannot be a feature")
        if col is not None and col == spec.target:
            raise DataError(f"{where}: {col!r} is both the target and the {role} column")
    if spec.target in seen:
        raise DataError(f"{where}: the target {spec.target!r} cannot be a feature (it would leak)")
    if spec.target in spec.bound_columns:
        raise DataError(f"{where}: the target {spec.target!r} cannot give a bound or the offset")
    if spec.predict_at is not None and spec.predict_at == spec.date:
        raise DataError(f"{where}: predict_at must be another column than the date")
    names = set(spec.numeric) | set(spec.flags)
    for a, b in spec.interactions:
        for x in (a, b):
            if x not in names:
                hint = did_you_mean(x, sorted(names))
                raise DataError(
                    f"{where}: interaction [{a!r}, {b!r}]: {x!r} is not a numeric or flag"
                    f" feature{hint}"
                )
    kinds = spec.kinds()
    want = {n: ("integer", "number") for n in (*spec.numeric, spec.target, *spec.bound_columns)}
    want |= {n: ("boolean",) for n in spec.flags}
    want |= {n: ("date",) for n in (spec.date, spec.predict_at) if n is not None}
    for name, ok in want.items():
        if kinds[name] not in ok:
            raise DataError(
                f"{where}: columns.{name}.type = {kinds[name]!r} does not fit its role"
                f" (expected {' or '.join(ok)})"
            )
    if spec.target_transform != "none" and isinstance(spec.lower, float):
        floor = 0.0 if spec.target_transform == "log" else -1.0
        if spec.lower < floor:
            raise DataError(
                f"{where}: bounds.lower {spec.lower:g} is outside the domain of"
                f" target_transform = {spec.target_transform!r}"
            )


def check_encoding(name: str, where: str = "--encoding") -> str:
    """``name`` if Python knows the text encoding, else a one-line :class:`DataError`.

    >>> check_encoding("GB18030")
    'GB18030'
    >>> check_encoding("gb2312x")
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.DataError: --encoding: unknown text encoding 'gb2312x' (for example ...)
    """
    import codecs

    try:
        codecs.lookup(name)
    except (LookupError, TypeError):
        raise DataError(
            f"{where}: unknown text encoding {name!r} (for example utf-8, gb18030, gbk, big5)"
        ) from None
    return name
