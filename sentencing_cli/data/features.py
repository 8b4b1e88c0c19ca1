"""Feature specs (TOML) and causal featurisation of canonical case tables into ``phi``.

A :class:`FeatureSpec` says which columns become features; :class:`Featuriser` turns each batch
of :func:`~sentencing_cli.data.stream.read_cases` into a :class:`CaseBatch` of numpy arrays: the
regressors ``phi`` (shape ``(n, dim)``), the targets ``y`` and the saturation bounds ``L, U`` of
the saturated linear model ``y = clip(phi' theta + e, L, U)`` (Example 2 of the paper).

Causality: row ``k`` of ``phi`` depends only on case ``k`` and on the categorical levels seen in
cases ``<= k``: a level first seen at case ``k`` takes the next free one-hot slot from case ``k``
on. ``dim`` is fixed up front by the declared maximum number of levels of each categorical
column (``[features.max_levels]``, default 32); later levels share an ``<other>`` column. No
statistic of the whole table is used (no standardisation, no global vocabulary).

>>> import pyarrow as pa
>>> from sentencing_cli.data.coerce import coerce_batch
>>> raw = pa.table(
...     {
...         "case_id": ["a", "b"],
...         "judgment_date": ["2020-01-01", "2020-01-02"],
...         "sentence_months": ["10", ""],
...         "province": ["Henan", "Hebei"],
...         "victims_minor": ["1", "2"],
...     }
... )
>>> table, _ = coerce_batch(raw, np.array([1, 2]), {c: c for c in raw.column_names}, "x.csv")
>>> spec = FeatureSpec(
...     numeric=("victims_minor",), categorical=("province",), max_levels={"province": 2}
... )
>>> feat = Featuriser(spec)
>>> feat.names
['intercept', 'victims_minor', 'province=<slot 0>', 'province=<slot 1>', 'province=<other>']
>>> batch = feat.transform(table)
>>> batch.phi
array([[1., 1., 1., 0., 0.],
       [1., 2., 0., 1., 0.]])
>>> batch.y, batch.learn, batch.lower, batch.upper
(array([10., nan]), array([ True, False]), array([1., 1.]), array([36., 36.]))
>>> feat.names[2:4]
['province=Henan', 'province=Hebei']
"""

from __future__ import annotations

import threading
import tomllib
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from sentencing_cli.data.paths import schema_dir
from sentencing_cli.data.schema import NO_TERM_TYPES, load_schema
from sentencing_cli.data.spec import check_encoding
from sentencing_cli.data.tiers import TIER_NAMES, TIERS, tier_bounds, tier_codes
from sentencing_cli.errors import DataError

SPEC_VERSION = 1
DEFAULT_MAX_LEVELS = 32
FEATURISER_VERSION = 1
ORACLE_COLUMN = "true_mean_months"

# Derived features, computed from canonical columns of the same case only.
DERIVED_NUMERIC = {"disability_severity": "11 - disability_grade, 0 when there is none"}
DERIVED_FLAGS = {
    "tier_serious": "the Article 234 tier is serious",
    "tier_grave": "the Article 234 tier is grave",
    "minor_offender": "defendant_age < 18",
    "elderly_offender": "defendant_age >= 75",
}
# Outcome columns: never features (they would leak the target).
OUTCOMES = frozenset({"sentence_months", "sentence_type", "suspended", ORACLE_COLUMN})


@dataclass(frozen=True)
class FeatureSpec:
    """What becomes a feature. See ``data/schema/features.toml`` and ``data/schema/README.md``.

    Attributes:
        columns: source header -> canonical column name (applied before validation).
        intercept: a constant-1 feature first.
        numeric: numeric columns (or derived numerics) used as they are; empty cells are 0.
        flags: boolean columns (or derived flags) as 0/1.
        interactions: pairs of numeric/flag features whose product is a feature.
        categorical: string columns one-hot encoded with an online vocabulary.
        max_levels: declared maximum number of levels per categorical column.
        bounds: ``(lower, upper)`` columns giving ``L_k, U_k`` (None: statutory columns, then tier).
        offset: a known term ``o_k`` of the index, ``f = G(o_k + phi_k' theta)``, whose
            coefficient is fixed at 1: ``"lower"`` (the case's floor ``L_k``, so that every case
            starts at its own tier instead of at 0, where the saturated model's slope vanishes for
            the upper tiers), a numeric column, or None (no offset).
        encoding: the text encoding of CSV and JSON Lines tables (``[source] encoding``;
            default UTF-8, with or without a byte-order mark); GB18030 or GBK for many Chinese
            court exports. ``--encoding`` overrides it.
        path: where the spec was read from (None if built in code).
        notes: warnings about sections a partial spec leaves to their defaults.
    """

    columns: dict[str, str] = field(default_factory=dict)
    intercept: bool = True
    numeric: tuple[str, ...] = ()
    flags: tuple[str, ...] = ()
    interactions: tuple[tuple[str, str], ...] = ()
    categorical: tuple[str, ...] = ()
    max_levels: dict[str, int] = field(default_factory=dict)
    bounds: tuple[str | None, str | None] = (None, None)
    offset: str | None = None
    encoding: str = "utf-8"
    path: Path | None = None
    notes: tuple[str, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        _check_spec(self)

    def levels(self, column: str) -> int:
        """Declared maximum number of levels of a categorical column."""
        return int(self.max_levels.get(column, DEFAULT_MAX_LEVELS))


def _check_spec(spec: FeatureSpec) -> None:
    where = str(spec.path) if spec.path is not None else "feature spec"
    schema = load_schema()
    types = {f.name: f.type for f in schema.fields}

    def bad(msg: str) -> DataError:
        return DataError(f"{where}: {msg}")

    check_encoding(spec.encoding, where)

    for src, canon in spec.columns.items():
        if canon not in types:
            raise bad(f"[columns] maps {src!r} to {canon!r}, which is not a schema column")
    numeric_ok = {n for n, t in types.items() if t in ("number", "integer")} - OUTCOMES
    numeric_ok |= set(DERIVED_NUMERIC)
    flag_ok = ({n for n, t in types.items() if t == "boolean"} - OUTCOMES) | set(DERIVED_FLAGS)
    cat_ok = {n for n, t in types.items() if t == "string"} - OUTCOMES - {"case_id"}
    from sentencing_cli.data.spec import did_you_mean  # (loaded only when a spec is checked)

    for kind, names, ok in (
        ("numeric feature", spec.numeric, numeric_ok),
        ("flag", spec.flags, flag_ok),
        ("categorical feature", spec.categorical, cat_ok),
    ):
        for name in names:
            if name not in ok:
                hint = did_you_mean(name, sorted(ok))
                raise bad(f"{kind} {name!r} is not one of {', '.join(sorted(ok))}{hint}")
    for col, k in spec.max_levels.items():
        if col not in spec.categorical:
            raise bad(f"max_levels names {col!r}, which is not a categorical feature")
        if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= 10_000:
            raise bad(f"max_levels.{col} must be an integer in [1, 10000], got {k!r}")
    for pair in spec.interactions:
        if len(pair) != 2 or any(p not in numeric_ok | flag_ok for p in pair):
            raise bad(f"interaction {list(pair)!r} must name two numeric or flag features")
    names = [*spec.numeric, *spec.flags, *spec.categorical]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise bad(f"feature {sorted(dup)[0]!r} is listed twice")
    for col in spec.bounds:
        if col is not None and col not in numeric_ok - set(DERIVED_NUMERIC):
            raise bad(f"bounds column {col!r} is not a numeric schema column")
    if (spec.bounds[0] is None) != (spec.bounds[1] is None):
        raise bad("[bounds] needs both lower and upper")
    if (
        spec.offset is not None
        and spec.offset != "lower"
        and (spec.offset not in numeric_ok - set(DERIVED_NUMERIC))
    ):
        raise bad(
            f'[bounds] offset must be "lower" or a numeric schema column, got {spec.offset!r}'
        )


_TOP_KEYS = {"spec_version", "columns", "features", "bounds", "source"}


def with_encoding(spec: Any, encoding: str | None) -> Any:
    """The spec (either profile's) with another source encoding (``--encoding``); the same spec
    for None."""
    from dataclasses import replace

    if encoding is None:
        return spec
    return replace(spec, encoding=check_encoding(encoding))


_FEATURE_KEYS = {"intercept", "numeric", "flags", "interactions", "categorical", "max_levels"}


def _str_list(value: Any, key: str, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise DataError(f"{where}: features.{key} must be a list of strings")
    return tuple(value)


def parse_feature_spec(raw: dict[str, Any], path: Path | None = None) -> FeatureSpec:
    """A :class:`FeatureSpec` from the parsed TOML (a dict). Raises :class:`DataError`.

    >>> parse_feature_spec({"features": {"flags": ["surrender"]}}).flags
    ('surrender',)
    >>> parse_feature_spec({"features": {"flags": ["sentence_months"]}})
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.DataError: feature spec: flag 'sentence_months' is not one of ...
    """
    where = str(path) if path is not None else "feature spec"
    from sentencing_cli.data.spec import did_you_mean, parse_generic_spec, spec_profile

    if spec_profile(raw, where) == "generic":  # version 2, any table (data/spec.py)
        return parse_generic_spec(raw, path)  # type: ignore[return-value]
    raw = {k: v for k, v in raw.items() if k not in ("spec_version", "profile")}
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        key = sorted(unknown)[0]
        raise DataError(f"{where}: unknown key {key!r}{did_you_mean(key, sorted(_TOP_KEYS))}")
    columns = raw.get("columns", {})
    if not isinstance(columns, dict) or not all(isinstance(v, str) for v in columns.values()):
        raise DataError(f"{where}: [columns] must map source headers to canonical names")
    feats = raw.get("features", {})
    if not isinstance(feats, dict):
        raise DataError(f"{where}: [features] must be a table")
    unknown = set(feats) - _FEATURE_KEYS
    if unknown:
        key = sorted(unknown)[0]
        hint = did_you_mean(key, sorted(_FEATURE_KEYS))
        raise DataError(f"{where}: unknown key features.{key}{hint}")
    intercept = feats.get("intercept", True)
    if not isinstance(intercept, bool):
        raise DataError(f"{where}: features.intercept must be true or false")
    inter = feats.get("interactions", [])
    if not isinstance(inter, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p) for p in inter
    ):
        raise DataError(f"{where}: features.interactions must be a list of [name, name] pairs")
    max_levels = feats.get("max_levels", {})
    if not isinstance(max_levels, dict):
        raise DataError(f"{where}: features.max_levels must be a table")
    bounds = raw.get("bounds", {})
    if not isinstance(bounds, dict) or set(bounds) - {"lower", "upper", "offset"}:
        raise DataError(f"{where}: [bounds] takes only lower, upper and offset")
    offset = bounds.get("offset")
    if offset is not None and not isinstance(offset, str):
        raise DataError(f"{where}: [bounds] offset must be a string")
    source = raw.get("source", {})
    if not isinstance(source, dict) or set(source) - {"encoding"}:
        raise DataError(f"{where}: [source] takes only encoding")
    encoding = source.get("encoding", "utf-8")
    if not isinstance(encoding, str):
        raise DataError(f"{where}: [source] encoding must be a string")
    return FeatureSpec(
        columns=dict(columns),
        intercept=intercept,
        numeric=_str_list(feats.get("numeric", []), "numeric", where),
        flags=_str_list(feats.get("flags", []), "flags", where),
        interactions=tuple((a, b) for a, b in inter),
        categorical=_str_list(feats.get("categorical", []), "categorical", where),
        max_levels=dict(max_levels),
        bounds=(bounds.get("lower"), bounds.get("upper")),
        offset=None if offset in (None, "none") else offset,
        encoding=encoding,
        path=path,
        notes=_partial_spec_notes(raw, where) if path is not None else (),
    )


def spec_to_dict(spec: FeatureSpec) -> dict[str, Any]:
    """The spec as the dict its TOML file parses to (``path`` left out);
    :func:`parse_feature_spec` reads it back.

    >>> from dataclasses import replace
    >>> spec = load_feature_spec(None)
    >>> parse_feature_spec(spec_to_dict(spec)) == replace(spec, path=None)
    True
    """
    bounds: dict[str, str] = {}
    if spec.bounds[0] is not None and spec.bounds[1] is not None:
        bounds = {"lower": spec.bounds[0], "upper": spec.bounds[1]}
    if spec.offset is not None:
        bounds["offset"] = spec.offset
    return {
        "spec_version": SPEC_VERSION,
        "columns": dict(spec.columns),
        "features": {
            "intercept": spec.intercept,
            "numeric": list(spec.numeric),
            "flags": list(spec.flags),
            "interactions": [list(p) for p in spec.interactions],
            "categorical": list(spec.categorical),
            "max_levels": dict(spec.max_levels),
        },
        "bounds": bounds,
        "source": {"encoding": spec.encoding},
    }


def spec_difference(spec: FeatureSpec, saved: dict[str, Any]) -> str | None:
    """What differs between ``spec`` and a spec saved with a model (:func:`spec_to_dict`), in the
    features, bounds or offset (the ``[columns]`` mapping of source headers may differ: another
    export of the same data); None when they agree.

    >>> saved = spec_to_dict(FeatureSpec(flags=("surrender",), offset="lower"))
    >>> print(spec_difference(FeatureSpec(flags=("surrender",)), saved))
    bounds: {} here, the model has {'offset': 'lower'}
    """
    mine = spec_to_dict(spec)
    for key in ("features", "bounds"):
        if mine[key] != saved.get(key):
            return f"{key}: {mine[key]} here, the model has {saved.get(key)}"
    return None


#: Canonical columns the Article 234 tier is computed from (:func:`case_tiers`).
TIER_COLUMNS = ("victims_serious", "victims_dead", "disability_grade", "cruel_means")
#: Canonical columns each derived feature is computed from.
_DERIVED_FROM: dict[str, tuple[str, ...]] = {
    "disability_severity": ("disability_grade",),
    "tier_serious": TIER_COLUMNS,
    "tier_grave": TIER_COLUMNS,
    "minor_offender": ("defendant_age",),
    "elderly_offender": ("defendant_age",),
}


def feature_columns(spec: FeatureSpec) -> list[str]:
    """The canonical columns the spec's features read, in spec order (derived features name
    the columns they are computed from).

    >>> feature_columns(FeatureSpec(numeric=("disability_severity",), flags=("surrender",)))
    ['disability_grade', 'surrender']
    """
    out: list[str] = []
    names = [*spec.numeric, *spec.flags, *(x for p in spec.interactions for x in p)]
    for name in [*names, *spec.categorical]:
        for col in _DERIVED_FROM.get(name, (name,)):
            if col not in out:
                out.append(col)
    return out


def _partial_spec_notes(raw: dict[str, Any], where: str) -> tuple[str, ...]:
    """What a partial spec silently leaves out: a missing section takes the defaults of the
    :class:`FeatureSpec` fields (no renames, an intercept only, the statutory/tier bounds and no
    offset), not the bundled ``features.toml``'s settings.

    >>> _partial_spec_notes({"columns": {}}, "mine.toml")[0][:62]
    'mine.toml has no [features]: the model has an intercept only, '
    """
    notes = []
    if "features" not in raw:
        notes.append(
            f"{where} has no [features]: the model has an intercept only, none of the bundled"
            " spec's features (copy its [features] section, or see `sentencing init`)"
        )
    if "bounds" not in raw:
        notes.append(
            f"{where} has no [bounds]: no offset (the bundled spec starts each case at its"
            ' floor with offset = "lower")'
        )
    return tuple(notes)


def default_spec_path() -> Path:
    """``data/schema/features.toml``."""
    return schema_dir() / "features.toml"


def load_feature_spec(path: str | Path | None = None) -> FeatureSpec:
    """Read a TOML feature spec; ``None`` is the default ``data/schema/features.toml``.

    >>> spec = load_feature_spec(None)
    >>> spec.columns["判决日期"], Featuriser(spec).dim
    ('judgment_date', 71)
    """
    p = Path(path) if path is not None else default_spec_path()
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{p}: no such feature spec") from None
    except UnicodeDecodeError:
        raise DataError(f"{p}: undecodable bytes, not UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise DataError(f"{p}: invalid TOML: {exc}") from None
    except RecursionError:
        raise DataError(f"{p}: invalid TOML: values nested too deeply") from None
    except IsADirectoryError:
        raise DataError(f"{p}: is a folder, expected a feature spec (.toml)") from None
    return parse_feature_spec(raw, p)


_TEXT_FIELDS = ("case_id", "sentence_type", "province", "tier")


class CaseBatch:
    """One featurised batch; every array has length ``n`` (``phi`` has shape ``(n, dim)``).

    ``y`` is NaN where there is no month term (life, death, exempt, empty); ``learn`` is
    ``isfinite(y)``; ``lower < upper`` are the saturation bounds ``L_k, U_k``; ``oracle`` the
    generator's noise-free mean (``true_mean_months``) or None; ``row`` the 1-based source row;
    ``offset`` the known term ``o_k`` of the index (see :class:`FeatureSpec`) or None.

    The text fields (``case_id``, ``sentence_type``, ``province``, ``tier``) may be given as Arrow
    arrays; they are then kept as such (:meth:`arrow`, for writers) and turned into numpy object
    arrays only when read as attributes.

    >>> b = CaseBatch(
    ...     case_id=pa.array(["a"]),
    ...     judgment_date=np.array(["2020-01-01"], "datetime64[D]"),
    ...     phi=np.ones((1, 1)),
    ...     y=np.array([3.0]),
    ...     lower=np.array([1.0]),
    ...     upper=np.array([36.0]),
    ...     learn=np.array([True]),
    ...     sentence_type=pa.array(["life"]),
    ...     tier=np.array(["minor"], object),
    ...     province=pa.array([None], pa.string()),
    ...     oracle=None,
    ...     row=np.array([1]),
    ... )
    >>> b.case_id, b.arrow("tier").to_pylist(), len(b)
    (array(['a'], dtype=object), ['minor'], 1)
    """

    def __init__(
        self,
        *,
        case_id: Any,
        judgment_date: np.ndarray,
        phi: np.ndarray,
        y: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        learn: np.ndarray,
        sentence_type: Any,
        tier: Any,
        province: Any,
        oracle: np.ndarray | None,
        row: np.ndarray,
        offset: np.ndarray | None = None,
        slots: np.ndarray | None = None,
    ) -> None:
        self.judgment_date = judgment_date
        self.phi = phi
        self.y = y
        self.lower = lower
        self.upper = upper
        self.learn = learn
        self.oracle = oracle
        self.row = row
        self.offset = offset
        self.slots = slots  # one-hot slot of each categorical column (a featuriser's; or None)
        #: Flags of ``phi`` that are a boolean column as it is (empty cells False), by name: what
        #: ``phi != 0`` says in that column, without reading ``phi`` (a featuriser's; or empty).
        self.flag_columns: dict[str, pa.Array] = {}
        #: Whether ``phi`` holds the rows of the learned cases only (``transform``'s
        #: ``learned_only``); then it has ``learn.sum()`` rows.
        self.phi_learned_only = False
        self._text: dict[str, Any] = {
            "case_id": case_id,
            "sentence_type": sentence_type,
            "tier": tier,
            "province": province,
        }
        self._numpy: dict[str, np.ndarray] = {}

    def _as_numpy(self, name: str) -> np.ndarray:
        if name not in self._numpy:
            v = self._text[name]
            if isinstance(v, pa.DictionaryArray):
                v = v.dictionary_decode()
            if isinstance(v, pa.Array | pa.ChunkedArray):
                v = v.to_numpy(zero_copy_only=False)
            self._numpy[name] = np.asarray(v, dtype=object)
        return self._numpy[name]

    @property
    def case_id(self) -> np.ndarray:
        """Case ids (object array of str)."""
        return self._as_numpy("case_id")

    @property
    def sentence_type(self) -> np.ndarray:
        """Sentence types (object array; None where empty)."""
        return self._as_numpy("sentence_type")

    @property
    def tier(self) -> np.ndarray:
        """Article 234 tiers (object array of ``minor``/``serious``/``grave``)."""
        return self._as_numpy("tier")

    @property
    def province(self) -> np.ndarray:
        """Provinces (object array; None where empty)."""
        return self._as_numpy("province")

    def codes(self, name: str) -> tuple[np.ndarray, tuple[str | None, ...]] | None:
        """A text field held as an Arrow dictionary without nulls (the tier): its codes and its
        dictionary's labels (``labels[codes[i]]`` is case ``i``'s value); None otherwise.

        >>> tier = pa.DictionaryArray.from_arrays(pa.array([1, 0], pa.int8()), ["minor", "grave"])
        >>> b = CaseBatch(case_id=pa.array(["a", "b"]), judgment_date=None, phi=np.ones((2, 1)),
        ...               y=np.ones(2), lower=np.ones(2), upper=np.ones(2), learn=np.ones(2, bool),
        ...               sentence_type=None, tier=tier, province=None, oracle=None,
        ...               row=np.arange(2))  # fmt: skip
        >>> codes, labels = b.codes("tier")
        >>> codes.tolist(), labels, b.codes("case_id")
        ([1, 0], ('minor', 'grave'), None)
        """
        v = self._text[name]
        if not isinstance(v, pa.DictionaryArray) or v.null_count:
            return None
        codes = v.indices.to_numpy(zero_copy_only=False).astype(np.int64)
        return codes, tuple(v.dictionary.to_pylist())

    def arrow(self, name: str) -> pa.Array:
        """A text field as an Arrow string array (nulls where empty)."""
        v = self._text[name]
        if isinstance(v, pa.DictionaryArray):
            return v.cast(pa.string())
        if isinstance(v, pa.ChunkedArray):
            return v.combine_chunks()
        if isinstance(v, pa.Array):
            return v
        return pa.array(np.asarray(v, dtype=object), pa.string(), from_pandas=True)

    def __len__(self) -> int:
        return int(self.y.shape[0])


def _floats(table: pa.Table, name: str) -> np.ndarray:
    """A numeric or boolean column as float64, nulls as NaN."""
    col = pc.cast(table.column(name), pa.float64())
    return col.to_numpy().astype(np.float64, copy=True)


def _filled(table: pa.Table, name: str, fill: float) -> np.ndarray:
    """A numeric or boolean column as float64 with empty cells as ``fill`` (read-only).

    Canonical numeric columns hold no NaN or infinity (coercion makes them errors or nulls), so
    this equals ``np.nan_to_num(_floats(table, name), nan=fill)`` at a fraction of the passes.
    """
    col = table.column(name)
    if pa.types.is_boolean(col.type):  # 0/1 as numpy bool: no float copy in Arrow
        if col.null_count:
            col = pc.fill_null(col, bool(fill))
        return col.to_numpy(zero_copy_only=False).astype(np.float64)
    if col.null_count:
        col = pc.fill_null(pc.cast(col, pa.float64()), fill)
    return pc.cast(col, pa.float64()).to_numpy()


#: The derived columns of the last few canonical tables seen (a weak reference to each, then
#: its values by key): the stream's checks and the featuriser compute tiers, bounds and targets
#: of the same batch, in threads of their own (the checks run a batch or two ahead of the
#: featuriser), so the memo keeps :data:`_MEMO_TABLES` tables, behind a lock.
_MEMO: list[tuple[weakref.ref[pa.Table], dict[Any, Any]]] = []
_MEMO_TABLES = 4
_MEMO_LOCK = threading.Lock()


def _memo(table: pa.Table, key: Any, compute: Any) -> Any:
    """``compute()`` once per table and key (the values of a table are its own: a table of
    another thread never sees them).

    >>> t = pa.table({"x": [1]})
    >>> calls = []
    >>> [_memo(t, "k", lambda: calls.append(1) or len(calls)) for _ in range(2)], len(calls)
    ([1, 1], 1)
    """
    with _MEMO_LOCK:
        values = next((v for ref, v in _MEMO if ref() is table), None)
        if values is None:
            values = {}
            _MEMO[:] = [(r, v) for r, v in _MEMO[-(_MEMO_TABLES - 1) :] if r() is not None]
            _MEMO.append((weakref.ref(table), values))
        if key in values:
            return values[key]
    value = compute()  # (outside the lock: the same table's value, whichever thread wins)
    with _MEMO_LOCK:
        return values.setdefault(key, value)


def case_tier_codes(table: pa.Table) -> np.ndarray:
    """The Article 234 tier of every row of a canonical table, as codes (index into ``TIERS``)."""
    return _memo(table, "tiers", lambda: _tier_codes(table)).copy()


def _tier_codes(table: pa.Table) -> np.ndarray:
    return tier_codes(
        _floats(table, "victims_minor"),
        _filled(table, "victims_serious", 0.0),
        _filled(table, "victims_dead", 0.0),
        _floats(table, "disability_grade"),
        _filled(table, "cruel_means", 0.0) > 0,
    )


def case_tiers(table: pa.Table) -> np.ndarray:
    """The Article 234 tier of every row of a canonical table (object array of names)."""
    return TIER_NAMES[case_tier_codes(table)]


def case_bounds(
    table: pa.Table, spec: FeatureSpec, tiers: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Saturation bounds ``(L, U)``: the spec's ``[bounds]`` columns, else ``statutory_min_months``
    / ``statutory_max_months``, each empty cell falling back to the tier's bound."""
    lo_col, hi_col = spec.bounds
    lo_col = lo_col or "statutory_min_months"
    hi_col = hi_col or "statutory_max_months"

    def compute() -> tuple[np.ndarray, np.ndarray]:
        lo_t, hi_t = tier_bounds(case_tier_codes(table) if tiers is None else tiers)
        lo = _floats(table, lo_col)
        hi = _floats(table, hi_col)
        return np.where(np.isnan(lo), lo_t, lo), np.where(np.isnan(hi), hi_t, hi)

    if tiers is not None:  # given by the caller: not necessarily this table's own
        return compute()
    lower, upper = _memo(table, ("bounds", lo_col, hi_col), compute)
    return lower.copy(), upper.copy()


def case_offset(table: pa.Table, spec: FeatureSpec, lower: np.ndarray) -> np.ndarray | None:
    """The offset ``o_k`` the spec asks for: the floor ``L_k``, a column (empty cells 0), None."""
    if spec.offset is None:
        return None
    if spec.offset == "lower":
        return lower.copy()
    return _filled(table, spec.offset, 0.0).copy()


_NO_TERM_SET = pa.array(sorted(NO_TERM_TYPES), pa.string())


def case_targets(table: pa.Table) -> np.ndarray:
    """``sentence_months`` as float64, NaN for life, death, exempt and empty cells."""
    return _memo(table, "targets", lambda: _targets(table)).copy()


def _targets(table: pa.Table) -> np.ndarray:
    y = _floats(table, "sentence_months")
    no_term = pc.is_in(table.column("sentence_type"), value_set=_NO_TERM_SET)
    y[no_term.to_numpy(zero_copy_only=False)] = np.nan
    return y


class Known:
    """What a :class:`Featuriser` derived from one batch besides ``phi``, to featurise the same
    batch again without deriving it again (:meth:`Featuriser.transform`'s ``known``): the tier
    codes, targets, bounds and one-hot slots as a small Arrow table (:meth:`table`, what the
    replay spills beside the batch), and the categorical levels first met in the batch.

    >>> from sentencing_cli.data.coerce import coerce_batch
    >>> raw = pa.table(
    ...     {
    ...         "case_id": ["a", "b"],
    ...         "judgment_date": ["2020-01-01", "2020-01-02"],
    ...         "sentence_months": ["10", ""],
    ...         "province": ["Henan", "Hebei"],
    ...     }
    ... )
    >>> t, _ = coerce_batch(raw, np.array([1, 2]), {c: c for c in raw.column_names}, "x.csv")
    >>> spec = FeatureSpec(categorical=("province",))
    >>> first, again = Featuriser(spec), Featuriser(spec)
    >>> before = {c: len(v) for c, v in first.vocabulary.items()}
    >>> b = first.transform(t)
    >>> known = Known.of(b, first, before)
    >>> known.levels
    {'province': ['Henan', 'Hebei']}
    >>> b2 = again.transform(t, known=Known(known.table(), known.levels))
    >>> b2.phi.tobytes() == b.phi.tobytes(), again.names == first.names
    (True, True)
    """

    def __init__(self, table: pa.Table, levels: dict[str, list[str]]) -> None:
        self._table = table
        self.levels = levels

    @classmethod
    def of(cls, batch: CaseBatch, feat: Featuriser, before: dict[str, int]) -> Known:
        """What ``feat`` derived from ``batch``, its last batch (``before``: the size of each
        vocabulary before it; updated to the sizes after)."""
        levels: dict[str, list[str]] = {}
        for c, vocab in feat.vocabulary.items():
            if len(vocab) > before[c]:
                levels[c] = list(vocab)[before[c] :]
                before[c] = len(vocab)
        assert batch.slots is not None
        cols: dict[str, pa.Array] = {
            "tier": pa.array(np.asarray(batch._text["tier"].indices), pa.int8()),
            "y": pa.array(batch.y, pa.float64()),
            "lower": pa.array(batch.lower, pa.float64()),
            "upper": pa.array(batch.upper, pa.float64()),
        }
        for i, s in enumerate(batch.slots):  # (at most 10,001 slots: int16)
            cols[f"slot{i}"] = pa.array(s.astype(np.int16), pa.int16())
        return cls(pa.Table.from_pydict(cols), levels)

    def table(self) -> pa.Table:
        """The arrays as one Arrow table (no nulls: NaN targets stay NaN)."""
        return self._table

    def arrays(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(tiers, y, lower, upper, slots)`` as the featuriser computes them (fresh arrays)."""
        t = self._table
        if t.num_rows != n:
            raise ValueError(f"known arrays of {t.num_rows} cases for a batch of {n}")

        def col(name: str, dtype: Any) -> np.ndarray:
            return np.array(t.column(name).to_numpy(), dtype=dtype)  # (a copy: writable)

        slot_names = [c for c in t.column_names if c.startswith("slot")]
        slots = np.empty((len(slot_names), n), dtype=np.int64)
        for i, c in enumerate(slot_names):
            slots[i] = t.column(c).to_numpy()
        return (
            col("tier", np.int8),
            col("y", np.float64),
            col("lower", np.float64),
            col("upper", np.float64),
            slots,
        )


class _Plan:
    """What :func:`~sentencing_cli.data.phi.fill_phi_columns` computes a featuriser's dense
    features from: the rows of its stack (the dense features in ``phi``'s order, then any value
    only an interaction names), each a base value or a product of two rows, and the source
    columns the base values read, with their types.

    A derived value is computed as :meth:`Featuriser._value` computes it: the tier flags from
    the tier codes, ``11 - disability_grade`` (0 where empty), ``defendant_age`` compared with
    18 (empty: 99) and 75 (empty: 0); any other feature is its column's value, 0 where empty.
    """

    def __init__(self) -> None:
        self.columns: list[tuple[str, int]] = []  # (name, type) of each source column
        #: (kind, column or None, fill, parameter, stack row) of each base value
        self.values: list[tuple[int, str | None, float, float, int]] = []
        self.products: list[tuple[int, int, int]] = []
        self.k = 0
        self.rows = 0
        self.params = np.zeros((0, 2))

    @classmethod
    def build(cls, feat: Featuriser, schema: pa.Schema) -> _Plan | None:
        from sentencing_cli.data import phi as kinds

        plan = cls()
        types = dict(zip(schema.names, schema.types, strict=True))
        derived = {
            "tier_serious": (kinds.TIER, None, 0.0, float(TIERS.index("serious"))),
            "tier_grave": (kinds.TIER, None, 0.0, float(TIERS.index("grave"))),
            "disability_severity": (kinds.ELEVEN_MINUS, "disability_grade", 0.0, 0.0),
            "minor_offender": (kinds.LESS, "defendant_age", 99.0, 18.0),
            "elderly_offender": (kinds.AT_LEAST, "defendant_age", 0.0, 75.0),
        }
        row_of: dict[str, int] = {}
        spec = feat.spec
        plain = [*spec.numeric, *spec.flags]
        plan.k = len(feat._fixed)
        extra = [x for pair in spec.interactions for x in pair if x not in plain]
        plan.rows = plan.k + len(dict.fromkeys(extra))

        def value(name: str, row: int) -> bool:
            kind, column, fill, param = derived.get(name, (kinds.VALUE, name, 0.0, 0.0))
            if column is not None:
                t = types.get(column)
                stype = (
                    -1 if t is None
                    else kinds.INT if pa.types.is_int64(t)
                    else kinds.FLOAT if pa.types.is_float64(t)
                    else kinds.BOOL if pa.types.is_boolean(t) and kind == kinds.VALUE
                    else -1
                )  # fmt: skip
                if stype < 0:
                    return False
                if (column, stype) not in plan.columns:
                    plan.columns.append((column, stype))
            plan.values.append((kind, column, fill, param, row))
            row_of[name] = row
            return True

        row = 0
        if spec.intercept:
            plan.values.append((kinds.CONST, None, 0.0, 1.0, 0))
            row = 1
        for name in plain:
            if not value(name, row):
                return None
            row += 1
        free = plan.k
        for name in dict.fromkeys(extra):
            if not value(name, free):
                return None
            free += 1
        for a, b in spec.interactions:
            plan.products.append((row, row_of[a], row_of[b]))
            row += 1
        plan.params = np.array([v[2:4] for v in plan.values], np.float64).reshape(-1, 2)
        return plan

    def sources(
        self, table: pa.Table
    ) -> tuple[tuple[tuple[np.ndarray, ...], ...], np.ndarray, np.ndarray]:
        """The source columns of one table as read-only views of its buffers (int64 values,
        float64 values, bitmaps of the boolean values and of the validity of columns with
        empty cells), the bitmaps' bit offsets, and the base values' rows for
        :func:`~sentencing_cli.data.phi.fill_phi_columns`."""
        from sentencing_cli.data import phi as kinds

        ints: list[np.ndarray] = []
        floats: list[np.ndarray] = []
        bits: list[np.ndarray] = []
        bit_offsets: list[int] = []
        at: dict[str, tuple[int, int, int]] = {}
        n = table.num_rows
        for name, stype in self.columns:
            col = table.column(name)
            arr = col.chunk(0) if col.num_chunks == 1 else col.combine_chunks()
            buffers = arr.buffers()
            valid = -1
            if arr.null_count:
                valid = len(bits)
                bits.append(np.frombuffer(buffers[0], np.uint8))
                bit_offsets.append(arr.offset)
            if stype == kinds.BOOL:
                src = len(bits)
                bits.append(np.frombuffer(buffers[1], np.uint8))
                bit_offsets.append(arr.offset)
            else:
                dtype, into = (np.int64, ints) if stype == kinds.INT else (np.float64, floats)
                src = len(into)
                into.append(np.frombuffer(buffers[1], dtype, count=arr.offset + n)[arr.offset :])
            at[name] = (stype, src, valid)
        base = np.array(
            [
                (kind, *(at[column] if column is not None else (-1, -1, -1)), row)
                for kind, column, _, _, row in self.values
            ],
            np.int64,
        ).reshape(-1, 5)
        offsets = np.array(bit_offsets, np.int64)
        return (tuple(ints), tuple(floats), tuple(bits)), offsets, base


class Featuriser:
    """Causal featuriser of a :class:`FeatureSpec`; keeps the online categorical vocabulary.

    Attributes:
        spec: the feature spec.
        dim: number of features, fixed at construction.
        vocabulary: per categorical column, the levels in order of first appearance.
        unseen: per categorical column, levels met while the vocabulary was frozen.
    """

    def __init__(self, spec: FeatureSpec) -> None:
        self.spec = spec
        self.vocabulary: dict[str, dict[str, int]] = {c: {} for c in spec.categorical}
        #: Levels met by ``transform(..., grow=False)`` that are not in the vocabulary.
        self.unseen: dict[str, set[str]] = {}
        fixed: list[str] = ["intercept"] if spec.intercept else []
        fixed += list(spec.numeric) + list(spec.flags)
        fixed += [f"{a}:{b}" for a, b in spec.interactions]
        self._fixed = fixed
        self._offsets: dict[str, int] = {}
        self._dense: np.ndarray | None = None  # the buffer of the dense stack (transform)
        self._stack: np.ndarray | None = None  # the buffer of _phi_from_columns's base values
        self._plans: dict[str, Any] = {}
        self._compiled = False  # whether _phi_from_columns made the last batch's phi
        pos = len(fixed)
        for c in spec.categorical:
            self._offsets[c] = pos
            pos += spec.levels(c) + 1
        self.dim: int = pos

    @property
    def names(self) -> list[str]:
        """Feature names, one per column of ``phi`` (categorical slots named once filled)."""
        out = list(self._fixed)
        for c in self.spec.categorical:
            by_slot = {slot: level for level, slot in self.vocabulary[c].items()}
            out += [
                f"{c}={by_slot[i]}" if i in by_slot else f"{c}=<slot {i}>"
                for i in range(self.spec.levels(c))
            ]
            out.append(f"{c}=<other>")
        return out

    def _value(self, table: pa.Table, name: str, tiers: np.ndarray) -> np.ndarray:
        if name == "tier_serious":
            return (tiers == TIERS.index("serious")).astype(np.float64)
        if name == "tier_grave":
            return (tiers == TIERS.index("grave")).astype(np.float64)
        if name == "disability_severity":
            g = _floats(table, "disability_grade")
            return np.where(np.isnan(g), 0.0, 11.0 - g)
        if name == "minor_offender":
            return (_filled(table, "defendant_age", 99.0) < 18).astype(float)
        if name == "elderly_offender":
            return (_filled(table, "defendant_age", 0.0) >= 75).astype(float)
        return _filled(table, name, 0.0)

    def _slots(
        self, column: str, values: pa.Array | pa.ChunkedArray, grow: bool = True
    ) -> np.ndarray:
        """One-hot slot of each value (-1 for empty), growing the vocabulary in row order.

        With ``grow=False`` the vocabulary is left as it is and every unseen level takes the slot
        it would take if it came next: the first free slot (whose coefficient no case has moved
        from ``theta_0``), or ``<other>`` when the slots are full.
        """
        vocab = self.vocabulary[column]
        cap = self.spec.levels(column)
        if isinstance(values, pa.ChunkedArray):
            values = values.combine_chunks()
        out = np.full(len(values), -1, dtype=np.int64)
        enc = values.dictionary_encode()
        levels = enc.dictionary.to_pylist()  # in order of first appearance
        slot_of_code = np.empty(len(levels), dtype=np.int64)
        for code, level in enumerate(levels):
            if level not in vocab:
                if not grow:
                    self.unseen.setdefault(column, set()).add(level)
                    slot_of_code[code] = min(len(vocab), cap)
                    continue
                if len(vocab) < cap:
                    vocab[level] = len(vocab)
            slot_of_code[code] = vocab.get(level, cap)
        idx = enc.indices
        valid = pc.is_valid(idx).to_numpy(zero_copy_only=False)
        codes = pc.fill_null(idx, 0).to_numpy(zero_copy_only=False).astype(np.int64)
        if len(levels):
            out[valid] = slot_of_code[codes[valid]]
        return out

    def transform(
        self,
        table: pa.Table,
        out: np.ndarray | None = None,
        *,
        grow: bool = True,
        known: Known | None = None,
        learned_only: bool = False,
    ) -> CaseBatch:
        """Featurise one canonical batch (in replay order), updating the vocabulary.

        Every feature is computed as a whole column, then written into ``phi`` in one pass
        (:meth:`_phi_from_columns`). ``out``: a C-ordered float64 buffer of at least ``n`` rows
        and ``dim`` columns to fill instead of a new array (the caller must not keep the
        previous batch's ``phi`` then). ``grow=False`` leaves the vocabulary as it is
        (prediction without learning, see :meth:`_slots`); the unseen levels are collected in
        :attr:`unseen`.

        ``known``: what another featuriser of the same spec derived from this very batch, at
        this point of the same sequence of batches (:meth:`Known.of`; the replay's second pass
        over a table keeps it from the first): the tiers, targets, bounds and one-hot slots
        are taken from it instead of being computed again, and the levels it first met are
        added to the vocabulary in the same order. The batch is the same bit for bit.

        ``learned_only``: ``phi`` may hold the rows of the learned cases only, one after the
        other (what the hindsight fit sums; it then need not gather them): the batch's
        :attr:`~CaseBatch.phi_learned_only` says whether it does (not when ``phi`` is made
        feature by feature). Every other field has all ``n`` cases.
        """
        n = table.num_rows
        if known is not None:
            tiers, y, lower, upper, slots = known.arrays(n)
            for c, levels in known.levels.items():
                vocab = self.vocabulary[c]
                for level in levels:
                    vocab[level] = len(vocab)
        else:
            tiers = case_tier_codes(table)
            slots = np.empty((len(self.spec.categorical), n), dtype=np.int64)
            for i, c in enumerate(self.spec.categorical):
                slots[i] = self._slots(c, table.column(c), grow)
        offsets = np.array([self._offsets[c] for c in self.spec.categorical], dtype=np.int64)
        if known is None:
            y = case_targets(table)
        keep = np.isfinite(y) if learned_only else None
        phi = self._phi_from_columns(table, tiers, slots, offsets, out, keep)
        packed = phi is not None and keep is not None
        if phi is None:
            phi = self._phi_by_column(table, tiers, slots, offsets, out)
        if known is None:
            lower, upper = case_bounds(table, self.spec)
        oracle: np.ndarray | None = None
        if ORACLE_COLUMN in table.column_names and table.column(ORACLE_COLUMN).null_count < n:
            oracle = _floats(table, ORACLE_COLUMN)
        tier_arr = pa.DictionaryArray.from_arrays(
            pa.array(tiers, pa.int8()), pa.array(TIERS, pa.string())
        )
        batch = CaseBatch(
            case_id=table.column("case_id").combine_chunks(),
            judgment_date=table.column("judgment_date").to_numpy().astype("datetime64[D]"),
            phi=phi,
            y=y,
            lower=lower,
            upper=upper,
            learn=np.isfinite(y),
            sentence_type=table.column("sentence_type").combine_chunks(),
            tier=tier_arr,
            province=table.column("province").combine_chunks(),
            oracle=oracle,
            row=table.column("row").to_numpy().astype(np.int64),
            offset=case_offset(table, self.spec, lower),
            slots=slots,
        )
        batch.phi_learned_only = packed
        if not learned_only:  # (the fit reads no flag)
            batch.flag_columns = self._flag_columns(table, self._compiled)
        return batch

    def _flag_columns(self, table: pa.Table, stacked: bool) -> dict[str, pa.Array]:
        """Each flag of the spec as a boolean array, when it is cheap (:attr:`CaseBatch.flag_
        columns`): a boolean column as it is, empty cells False (what ``_filled`` makes of it);
        a derived flag from its row of the stack of :meth:`_phi_from_columns` (``stacked``:
        that path made the batch's ``phi``; the stack is the next batch's once this returns)."""
        from sentencing_cli.data.phi import DENSE_PAD

        out: dict[str, pa.Array] = {}
        plan = self._plans.get("plan") if stacked else None
        start = 1 if self.spec.intercept else 0
        width = table.num_rows + DENSE_PAD  # (the stack's rows: fill_phi_columns)
        for i, name in enumerate(self.spec.flags):
            at = table.schema.get_field_index(name)
            if name not in DERIVED_FLAGS and at >= 0 and pa.types.is_boolean(table.schema[at].type):
                col = table.column(name)
                arr = col.chunk(0) if col.num_chunks == 1 else col.combine_chunks()
                out[name] = pc.fill_null(arr, False) if arr.null_count else arr
            elif plan is not None and self._stack is not None:
                row = start + len(self.spec.numeric) + i  # (the dense features' order)
                values = self._stack[row * width : row * width + table.num_rows]
                out[name] = pa.array(values != 0.0)
        return out

    def _phi_by_column(
        self,
        table: pa.Table,
        tiers: np.ndarray,
        slots: np.ndarray,
        offsets: np.ndarray,
        out: np.ndarray | None,
    ) -> np.ndarray:
        """``phi`` from a dense stack computed feature by feature in numpy and Arrow (the
        definition :meth:`_phi_from_columns` computes in one compiled call)."""
        from sentencing_cli.data.phi import dense_stack, fill_phi  # numba: only when featurising

        # (the stack's buffer is kept for the next batch: fill_phi has copied it into phi)
        dense = dense_stack(len(self._fixed), table.num_rows, self._dense)
        self._dense = dense.base
        j = 0
        if self.spec.intercept:
            dense[0] = 1.0
            j = 1
        cache: dict[str, np.ndarray] = {}

        def value(name: str) -> np.ndarray:
            if name not in cache:
                cache[name] = self._value(table, name, tiers)
            return cache[name]

        for name in (*self.spec.numeric, *self.spec.flags):
            dense[j] = value(name)
            j += 1
        for a, b in self.spec.interactions:
            dense[j] = value(a) * value(b)  # interaction: product of the two features
            j += 1
        return fill_phi(out, dense, slots, offsets, self.dim)

    def _plan(self, table: pa.Table) -> _Plan | None:
        """How :meth:`_phi_from_columns` computes each feature from the columns of tables with
        ``table``'s schema (None when a column has a type it does not read)."""
        key = tuple(table.schema.types)
        if self._plans.get("key") != key:
            self._plans = {"key": key, "plan": _Plan.build(self, table.schema)}
        return self._plans["plan"]  # type: ignore[no-any-return]

    def _phi_from_columns(
        self,
        table: pa.Table,
        tiers: np.ndarray,
        slots: np.ndarray,
        offsets: np.ndarray,
        out: np.ndarray | None,
        keep: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """``phi`` computed from the table's column buffers in one compiled pass
        (:func:`~sentencing_cli.data.phi.fill_phi_columns`): every value the float64 that
        :meth:`_phi_by_column` computes, so the same matrix bit for bit, without the dense stack
        and its dozens of numpy and Arrow passes (about 11 ms less per batch of 65,536 cases).
        None when the table is not one it takes (then :meth:`_phi_by_column` does the work,
        raising what it raises). ``keep``: only these rows, packed (``transform``'s
        ``learned_only``)."""
        from sentencing_cli.data.phi import fill_phi_columns  # numba: only when featurising

        self._compiled = False

        plan = self._plan(table)
        n = table.num_rows
        if plan is None or n == 0:
            return None
        sources, bit_offsets, base = plan.sources(table)
        phi, self._stack = fill_phi_columns(
            out, n, self.dim, plan.k, sources, bit_offsets, tiers, base, plan.params,
            np.array(plan.products, np.int64).reshape(-1, 3), slots, offsets, plan.rows,
            self._stack, keep,
        )  # fmt: skip
        self._compiled = phi is not None
        return phi

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable state: the layout, the vocabulary (levels in slot order) and the
        feature spec itself (:func:`spec_to_dict`), so that a model file or a state file carries
        the bounds, the offset and the column mapping it was fitted with."""
        return {
            "featuriser_version": FEATURISER_VERSION,
            "dim": self.dim,
            "fixed": list(self._fixed),
            "vocabulary": {c: sorted(v, key=v.__getitem__) for c, v in self.vocabulary.items()},
            **({"spec": spec_to_dict(self.spec)} if isinstance(self.spec, FeatureSpec) else {}),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], spec: FeatureSpec) -> Featuriser:
        """Restore a featuriser saved by :meth:`to_dict`; :class:`DataError` if it does not fit.

        >>> spec = load_feature_spec(None)
        >>> f = Featuriser(spec)
        >>> Featuriser.from_dict(f.to_dict(), spec).names == f.names
        True
        """
        feat = cls(spec)
        if not isinstance(d, dict) or d.get("featuriser_version") != FEATURISER_VERSION:
            raise DataError("featuriser state: unknown or missing featuriser_version")
        if d.get("fixed") != feat._fixed or d.get("dim") != feat.dim:
            raise DataError("featuriser state: saved with a different feature spec")
        vocab = d.get("vocabulary")
        if not isinstance(vocab, dict) or set(vocab) != set(spec.categorical):
            raise DataError("featuriser state: vocabulary does not match the categorical features")
        for c, levels in vocab.items():
            if not isinstance(levels, list) or len(levels) > spec.levels(c):
                raise DataError(f"featuriser state: bad vocabulary for {c!r}")
            feat.vocabulary[c] = {str(level): i for i, level in enumerate(levels)}
        return feat
