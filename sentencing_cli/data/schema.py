"""The canonical case-table schema, loaded from ``data/schema/cases.schema.json``.

The schema is a `Frictionless Table Schema <https://specs.frictionlessdata.io/table-schema/>`_ with
a few ``x-`` extensions (defaults, accepted aliases of enum values, columns that must be present).
Everything else in the library reads column names, types and constraints from here, so the JSON
file is the single source of truth; ``data/schema/README.md`` is its human page.

>>> schema = load_schema()
>>> schema.version
'1.0.0'
>>> schema.field("victims_minor").type, schema.field("victims_minor").default
('integer', 0)
>>> schema.required_columns
('case_id', 'judgment_date', 'sentence_months')
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from sentencing_cli.data.paths import schema_dir
from sentencing_cli.errors import DataError

SCHEMA_FILE = "cases.schema.json"
FIELD_TYPES = ("string", "date", "number", "integer", "boolean")
#: Sentence types without a month term (``sentence_type``): predicted, never learned from.
NO_TERM_TYPES: frozenset[str] = frozenset({"life", "death", "exempt"})


@dataclass(frozen=True)
class Field:
    """One canonical column.

    Attributes:
        name: canonical column name.
        type: one of ``string``, ``date``, ``number``, ``integer``, ``boolean``.
        description: what the column means.
        value_required: an empty value is an error (Frictionless ``constraints.required``).
        unique: values must be unique.
        minimum, maximum: inclusive numeric limits, or None.
        enum: allowed values of a string column, or None.
        aliases: other spellings accepted for enum values (for example Chinese labels).
        default: value used when the column is absent or the cell empty (None: stays empty).
        true_values, false_values: accepted spellings of booleans (compared case-insensitively).
        plausible: ``(minimum, maximum)`` of ``x-plausibleRange``: values outside are accepted
            with a warning (for dates, ISO strings), or None.
    """

    name: str
    type: str
    description: str = ""
    value_required: bool = False
    unique: bool = False
    minimum: float | None = None
    maximum: float | None = None
    enum: tuple[str, ...] | None = None
    aliases: dict[str, str] = field(default_factory=dict)
    default: Any = None
    true_values: tuple[str, ...] = ()
    false_values: tuple[str, ...] = ()
    plausible: tuple[Any, Any] | None = None


@dataclass(frozen=True)
class Schema:
    """The canonical columns, in order, with the schema version."""

    version: str
    fields: tuple[Field, ...]
    required_columns: tuple[str, ...]

    @property
    def names(self) -> tuple[str, ...]:
        """Canonical column names in schema order."""
        return tuple(f.name for f in self.fields)

    def field(self, name: str) -> Field:
        """The field called ``name``; ``KeyError`` if there is none."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(name)

    def __contains__(self, name: object) -> bool:
        return any(f.name == name for f in self.fields)


def _parse_field(raw: dict[str, Any], where: str) -> Field:
    name = raw.get("name")
    type_ = raw.get("type")
    if not isinstance(name, str) or type_ not in FIELD_TYPES:
        raise DataError(f"{where}: field needs a name and a type among {', '.join(FIELD_TYPES)}")
    cons = raw.get("constraints", {})
    enum = cons.get("enum")
    return Field(
        name=name,
        type=type_,
        description=raw.get("description", ""),
        value_required=bool(cons.get("required", False)),
        unique=bool(cons.get("unique", False)),
        minimum=cons.get("minimum"),
        maximum=cons.get("maximum"),
        enum=tuple(enum) if enum is not None else None,
        aliases=dict(raw.get("x-aliases", {})),
        default=raw.get("x-default"),
        true_values=tuple(v.lower() for v in raw.get("trueValues", ["true"])),
        false_values=tuple(v.lower() for v in raw.get("falseValues", ["false"])),
        plausible=(
            (raw["x-plausibleRange"].get("minimum"), raw["x-plausibleRange"].get("maximum"))
            if isinstance(raw.get("x-plausibleRange"), dict)
            else None
        ),
    )


def parse_schema(raw: dict[str, Any], where: str = SCHEMA_FILE) -> Schema:
    """Build a :class:`Schema` from the parsed JSON of a Table Schema.

    >>> s = parse_schema({"schema_version": "9", "fields": [{"name": "a", "type": "date"}]})
    >>> s.names, s.required_columns
    (('a',), ())
    """
    version = raw.get("schema_version")
    if not isinstance(version, str):
        raise DataError(f"{where}: missing schema_version")
    fields = tuple(_parse_field(f, where) for f in raw.get("fields", []))
    required = tuple(raw.get("x-requiredColumns", []))
    names = {f.name for f in fields}
    for name in required:
        if name not in names:
            raise DataError(f"{where}: required column {name!r} is not a field")
    return Schema(version=version, fields=fields, required_columns=required)


@lru_cache(maxsize=4)
def _load(path: Path) -> Schema:
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: cannot read the schema: {exc}") from None
    return parse_schema(raw, str(path))


def load_schema(path: str | Path | None = None) -> Schema:
    """The case-table schema; ``None`` means the bundled ``data/schema/cases.schema.json``."""
    return _load(Path(path) if path is not None else schema_dir() / SCHEMA_FILE)
