"""The schema file and its documentation."""

from __future__ import annotations

import json

import pytest

from sentencing_cli.data.coerce import ROW_COLUMN, canonical_arrow_schema
from sentencing_cli.data.paths import schema_dir
from sentencing_cli.data.schema import load_schema, parse_schema
from sentencing_cli.data.tiers import TIER_BOUNDS
from sentencing_cli.errors import DataError


def test_schema_is_a_table_schema_with_a_version() -> None:
    raw = json.loads((schema_dir() / "cases.schema.json").read_text(encoding="utf-8"))
    assert raw["schema_version"] == load_schema().version
    assert raw["primaryKey"] == ["case_id"]
    for field in raw["fields"]:
        assert set(field) >= {"name", "type", "description"}


def test_every_column_is_documented() -> None:
    readme = (schema_dir() / "README.md").read_text(encoding="utf-8")
    for name in load_schema().names:
        assert f"`{name}`" in readme
    assert f"schema {load_schema().version}" in readme


def test_arrow_schema_follows_the_schema() -> None:
    arrow = canonical_arrow_schema()
    assert arrow.names == [*load_schema().names, ROW_COLUMN]


def test_tier_bounds_are_article_234() -> None:
    assert TIER_BOUNDS == {"minor": (1, 36), "serious": (36, 120), "grave": (120, 180)}


def test_bad_schema() -> None:
    with pytest.raises(DataError, match="missing schema_version"):
        parse_schema({"fields": []})
    with pytest.raises(DataError, match="needs a name and a type"):
        parse_schema({"schema_version": "1", "fields": [{"name": "a", "type": "blob"}]})
    with pytest.raises(DataError, match="required column 'b' is not a field"):
        parse_schema({"schema_version": "1", "fields": [], "x-requiredColumns": ["b"]})


def test_data_commands_are_documented() -> None:
    readme = (schema_dir() / "README.md").read_text(encoding="utf-8")
    for command in ("sentencing validate", "sentencing sample"):
        assert command in readme
