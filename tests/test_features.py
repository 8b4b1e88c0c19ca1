"""Feature specs and the causal featuriser."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sentencing_cli.data.features import CaseBatch, FeatureSpec, Featuriser, load_feature_spec
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.stream import read_cases
from sentencing_cli.errors import DataError
from tests.conftest import write_csv

SPEC = load_feature_spec(None)
TABLE = read_cases(sample_dir() / "cases.csv").read_all().slice(0, 800)
WHOLE = Featuriser(SPEC).transform(TABLE)


def test_default_spec_shape_and_names() -> None:
    feat = Featuriser(SPEC)
    assert feat.dim == 71 == len(feat.names)
    assert feat.names[:3] == ["intercept", "victims_slight", "victims_minor"]
    assert "tier_serious:surrender" in feat.names
    assert feat.names[-1] == "province=<other>"
    assert WHOLE.phi.shape == (800, 71)
    assert WHOLE.phi.flags["C_CONTIGUOUS"]
    assert WHOLE.phi.dtype == np.float64
    assert np.all(WHOLE.lower < WHOLE.upper)
    assert np.array_equal(WHOLE.learn, np.isfinite(WHOLE.y))
    assert WHOLE.oracle is not None
    assert np.array_equal(np.isfinite(WHOLE.oracle), WHOLE.learn)
    assert set(np.unique(WHOLE.phi[:, 6:])) <= {0.0, 1.0}  # flags, interactions, one-hot


@settings(max_examples=25, deadline=None)
@given(k=st.integers(1, 800))
def test_causal_truncated_table_gives_the_same_first_rows(k: int) -> None:
    part = Featuriser(SPEC).transform(TABLE.slice(0, k))
    np.testing.assert_array_equal(part.phi, WHOLE.phi[:k])
    np.testing.assert_array_equal(part.lower, WHOLE.lower[:k])
    np.testing.assert_array_equal(part.y, WHOLE.y[:k])


@settings(max_examples=10, deadline=None)
@given(size=st.integers(1, 300))
def test_batching_does_not_change_phi(size: int) -> None:
    feat = Featuriser(SPEC)
    parts = [feat.transform(TABLE.slice(s, size)) for s in range(0, 800, size)]
    np.testing.assert_array_equal(np.vstack([p.phi for p in parts]), WHOLE.phi)


def test_resumed_featuriser_continues_identically() -> None:
    first = Featuriser(SPEC)
    a = first.transform(TABLE.slice(0, 300))
    state = json.loads(json.dumps(first.to_dict()))
    resumed = Featuriser.from_dict(state, SPEC)
    b = resumed.transform(TABLE.slice(300))
    np.testing.assert_array_equal(np.vstack([a.phi, b.phi]), WHOLE.phi)
    full = Featuriser(SPEC)
    full.transform(TABLE)
    assert resumed.to_dict() == full.to_dict()
    assert resumed.names == full.names


def test_from_dict_rejects_other_spec() -> None:
    state = Featuriser(SPEC).to_dict()
    other = FeatureSpec(numeric=("victims_minor",))
    with pytest.raises(DataError, match="saved with a different feature spec"):
        Featuriser.from_dict(state, other)
    with pytest.raises(DataError, match="featuriser_version"):
        Featuriser.from_dict({}, SPEC)


def test_new_levels_take_free_slots_then_overflow(tmp_path: Path) -> None:
    rows = [f"A{i},2020-01-0{i + 1},5,1,0,{p},false" for i, p in enumerate("XYZX")]
    table = read_cases(write_csv(tmp_path / "c.csv", rows)).read_all()
    spec = FeatureSpec(categorical=("province",), max_levels={"province": 2})
    feat = Featuriser(spec)
    batch = feat.transform(table)
    assert feat.names == ["intercept", "province=X", "province=Y", "province=<other>"]
    np.testing.assert_array_equal(
        batch.phi, [[1, 1, 0, 0], [1, 0, 1, 0], [1, 0, 0, 1], [1, 1, 0, 0]]
    )


def test_interactions_bounds_columns_and_derived(tmp_path: Path) -> None:
    header = (
        "case_id,judgment_date,sentence_months,victims_serious,surrender,disability_grade,"
        "defendant_age,statutory_min_months,statutory_max_months"
    )
    rows = ["A,2020-01-01,30,1,true,8,17,24,", "B,2020-01-02,40,1,false,,80,,"]
    table = read_cases(write_csv(tmp_path / "c.csv", rows, header)).read_all()
    spec = FeatureSpec(
        intercept=False,
        numeric=("disability_severity",),
        flags=("surrender", "minor_offender", "elderly_offender", "tier_serious"),
        interactions=(("tier_serious", "surrender"),),
    )
    batch = Featuriser(spec).transform(table)
    np.testing.assert_array_equal(batch.phi, [[3, 1, 1, 0, 1, 1], [0, 0, 0, 1, 1, 0]])
    np.testing.assert_array_equal(batch.lower, [24.0, 36.0])  # column, else tier
    np.testing.assert_array_equal(batch.upper, [120.0, 120.0])
    chosen = FeatureSpec(bounds=("statutory_min_months", "statutory_max_months"))
    assert Featuriser(chosen).transform(table).lower.tolist() == [24.0, 36.0]


def test_casebatch_fields() -> None:
    assert isinstance(WHOLE, CaseBatch)
    assert len(WHOLE) == 800
    assert WHOLE.judgment_date.dtype == np.dtype("datetime64[D]")
    assert WHOLE.row.dtype == np.int64
    assert WHOLE.row[0] == 1
    assert set(WHOLE.tier) <= {"minor", "serious", "grave"}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[features\n", "spec.toml: invalid TOML:"),
        ("spec_version = 3\n", "spec.toml: spec_version 3 is not supported (expected 1 or 2)"),
        (
            'spec_version = 2\nprofile = "generc"\n',
            "spec.toml: unknown profile 'generc' (did you mean 'generic'?)",
        ),
        ("[featurs]\n", "spec.toml: unknown key 'featurs' (did you mean 'features'?)"),
        ("[features]\nnumeric = ['height']\n", "spec.toml: numeric feature 'height' is not one of"),
        ("[features]\ncategorical = ['case_id']\n", "spec.toml: categorical feature 'case_id'"),
        ("[features]\ncolour = 1\n", "spec.toml: unknown key features.colour"),
        ("[columns]\n'x' = 'nope'\n", "spec.toml: [columns] maps 'x' to 'nope', which is not"),
        ("[features]\ninteractions = [['weapon']]\n", "spec.toml: features.interactions must be"),
        ("[bounds]\nlower = 'statutory_min_months'\n", "spec.toml: [bounds] needs both lower"),
        (
            "[features]\ncategorical = ['province']\nmax_levels = {province = 0}\n",
            "spec.toml: max_levels.province must be an integer in [1, 10000], got 0",
        ),
    ],
)
def test_bad_specs(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "spec.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DataError) as info:
        load_feature_spec(path)
    assert str(info.value).startswith(f"{tmp_path}/{message}")  # the path as given


@pytest.mark.parametrize(
    ("text", "hint"),
    [
        ("[features]\nflags = ['surender']\n", " (did you mean 'surrender'?)"),
        ("[features]\nnumeric = ['victim_minor']\n", " (did you mean 'victims_minor'?)"),
        ("[features]\ncategorical = ['provnce']\n", " (did you mean 'province'?)"),
    ],
)
def test_misspelt_feature_names_get_a_did_you_mean(tmp_path: Path, text: str, hint: str) -> None:
    p = tmp_path / "spec.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(DataError) as info:
        load_feature_spec(p)
    assert str(info.value).endswith(hint)


def test_missing_spec_file(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such feature spec"):
        load_feature_spec(tmp_path / "none.toml")


def test_empty_table_transform() -> None:
    batch = Featuriser(SPEC).transform(TABLE.slice(0, 0))
    assert batch.phi.shape == (0, 71)
    assert isinstance(TABLE, pa.Table)


def _spec_file(tmp_path: Path, bounds: str) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(
        "[features]\nintercept = true\nnumeric = ['victims_minor']\n" + bounds, encoding="utf-8"
    )
    return p


def test_the_default_spec_offsets_every_case_by_its_floor() -> None:
    spec = load_feature_spec(None)
    assert spec.offset == "lower"
    batch = Featuriser(spec).transform(read_cases(sample_dir() / "cases.csv", spec).read_all())
    assert batch.offset is not None
    np.testing.assert_array_equal(batch.offset, batch.lower)
    assert set(np.unique(batch.offset)) >= {1.0, 36.0, 120.0}


@pytest.mark.parametrize(
    ("bounds", "expected"),
    [
        ("", None),
        ("[bounds]\noffset = 'none'\n", None),
        ("[bounds]\noffset = 'lower'\n", "lower"),
        ("[bounds]\noffset = 'victims_serious'\n", "victims_serious"),
    ],
)
def test_offset_choices(tmp_path: Path, bounds: str, expected: str | None) -> None:
    spec = load_feature_spec(_spec_file(tmp_path, bounds))
    assert spec.offset == expected
    table = read_cases(sample_dir() / "cases.csv", spec).read_all().slice(0, 50)
    batch = Featuriser(spec).transform(table)
    if expected is None:
        assert batch.offset is None
    elif expected == "victims_serious":
        np.testing.assert_array_equal(batch.offset, table.column("victims_serious").to_numpy())


@pytest.mark.parametrize(
    ("bounds", "message"),
    [
        ("[bounds]\noffset = 'upper_bound'\n", 'offset must be "lower" or a numeric schema column'),
        ("[bounds]\noffset = 3\n", "[bounds] offset must be a string"),
        ("[bounds]\nshift = 'lower'\n", "[bounds] takes only lower, upper and offset"),
    ],
)
def test_bad_offsets_are_refused(tmp_path: Path, bounds: str, message: str) -> None:
    with pytest.raises(DataError) as info:
        load_feature_spec(_spec_file(tmp_path, bounds))
    assert message in str(info.value)
    assert str(info.value).startswith(f"{tmp_path}/spec.toml: ")
