"""``sentencing predict``: a fitted model applied to new cases without learning, and
``fit --resume`` from a replay's state files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data.features import FeatureSpec, Featuriser
from sentencing_cli.data.generator import write_sample
from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.state import EngineState
from sentencing_cli.pipeline.fitted import FittedModel, load_model
from sentencing_cli.pipeline.predict import predict_cases

runner = CliRunner()


def invoke(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


def assert_error(result, code: int, fragment: str) -> None:
    assert result.exit_code == code, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: "), lines[0]
    assert fragment in lines[0], lines[0]
    assert "Traceback" not in result.stdout + result.stderr


@pytest.fixture(scope="module")
def tables(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 400-case table split by row into the first 300 (train) and the last 100 (new)."""
    root = tmp_path_factory.mktemp("predict")
    whole = root / "all.csv"
    write_sample(whole, 400, seed=5)
    t = pacsv.read_csv(whole, convert_options=pacsv.ConvertOptions(strings_can_be_null=False))
    paths = {"all": whole, "train": root / "train.csv", "new": root / "new.csv"}
    pacsv.write_csv(t.slice(0, 300), paths["train"])
    pacsv.write_csv(t.slice(300), paths["new"])
    for name in ("train", "new"):  # the CSV writer quotes every string; keep the file as typed
        p = paths[name]
        p.write_text(p.read_text().replace('"', ""))
    return paths


@pytest.fixture(scope="module")
def fitted(tables: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("model") / "model.json"
    result = invoke("fit", tables["train"], "--out", out, "-q")
    assert result.exit_code == 0, result.stderr
    return out


def read(path: Path) -> pa.Table:
    return pq.read_table(path) if path.suffix == ".parquet" else pacsv.read_csv(path)


def test_first_new_case_is_predicted_as_the_replay_would(
    tables: dict[str, Path], fitted: Path, tmp_path: Path
) -> None:
    """The replay of the whole table predicts case 301 from the state after case 300: exactly
    what the model fitted on the first 300 cases predicts for it."""
    result = invoke("replay", tables["all"], "--out", tmp_path / "r", "-q")
    assert result.exit_code == 0, result.stderr
    replayed = pq.read_table(tmp_path / "r" / "predictions.parquet").to_pandas()
    result = invoke("predict", fitted, tables["new"], "--out", tmp_path / "p.parquet", "--json")
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["predicted"] == 100
    pred = read(tmp_path / "p.parquet").to_pandas()
    assert len(pred) == 100
    first = pred.iloc[0]
    row = replayed[replayed.case_id == first.case_id].iloc[0]
    assert replayed.index[replayed.case_id == first.case_id][0] == 300  # the 301st case
    for a in ("proposed", "classical"):
        assert first[f"pred_{a}"] == pytest.approx(row[f"pred_{a}"], rel=1e-12, abs=1e-12)


def test_predictions_do_not_depend_on_order_or_outcomes(
    tables: dict[str, Path], fitted: Path, tmp_path: Path
) -> None:
    """Nothing is learned: the same cases, reversed and without any outcome column, get the
    same predictions (joined on case_id)."""
    t = pacsv.read_csv(
        tables["new"], convert_options=pacsv.ConvertOptions(strings_can_be_null=False)
    )
    t = t.drop_columns(["sentence_months", "sentence_type", "suspended", "true_mean_months"])
    t = t.take(np.arange(t.num_rows)[::-1])
    shuffled = tmp_path / "new_reversed.csv"
    pacsv.write_csv(t, shuffled)
    assert invoke("predict", fitted, tables["new"], "--out", tmp_path / "a.csv").exit_code == 0
    result = invoke("predict", fitted, shuffled, "--out", tmp_path / "b.csv")
    assert result.exit_code == 0, result.stderr
    a = read(tmp_path / "a.csv").to_pandas().set_index("case_id").sort_index()
    b = read(tmp_path / "b.csv").to_pandas().set_index("case_id").sort_index()
    assert "sentence_months" in a.columns
    assert "sentence_months" not in b.columns
    np.testing.assert_array_equal(a["pred_proposed"], b["pred_proposed"])
    np.testing.assert_array_equal(a["pred_classical"], b["pred_classical"])


def test_a_replay_state_file_and_folder_are_models_too(
    tables: dict[str, Path], fitted: Path, tmp_path: Path
) -> None:
    """The replay of the training table ends in the same states as the fit on it."""
    assert invoke("replay", tables["train"], "--out", tmp_path / "r", "-q").exit_code == 0
    outs = {}
    for name, model in (
        ("fit", fitted),
        ("state", tmp_path / "r" / "state_proposed.json"),
        ("folder", tmp_path / "r"),
    ):
        outs[name] = tmp_path / f"{name}.parquet"
        result = invoke("predict", model, tables["new"], "--out", outs[name])
        assert result.exit_code == 0, result.stderr
    by_fit = read(outs["fit"])
    assert read(outs["state"]).column_names.count("pred_proposed") == 1
    assert "pred_classical" not in read(outs["state"]).column_names
    assert read(outs["state"]).column("pred_proposed") == by_fit.column("pred_proposed")
    assert read(outs["folder"]).column("pred_classical") == by_fit.column("pred_classical")


def test_fit_resume_from_a_replay_folder_equals_one_pass(
    tables: dict[str, Path], tmp_path: Path
) -> None:
    assert invoke("replay", tables["train"], "--out", tmp_path / "r", "-q").exit_code == 0
    whole = tmp_path / "whole.json"
    assert invoke("fit", tables["all"], "--out", whole, "-q").exit_code == 0
    for source in (tmp_path / "r", tmp_path / "r" / "state_classical.json"):
        out = tmp_path / f"resumed_{source.stem}.json"
        result = invoke("fit", tables["new"], "--resume", source, "--out", out, "-q")
        assert result.exit_code == 0, result.stderr
        resumed, one = load_model(out), load_model(whole)
        for a, st in resumed.states.items():
            np.testing.assert_array_equal(st.theta, one.states[a].theta)
            assert st.r == one.states[a].r
            assert st.k == one.states[a].k


def _hand_model(tmp_path: Path, model: str = "saturated") -> Path:
    """Intercept and one flag, offset = the floor L_k; theta = (2, -1), sigma = 5."""
    spec = FeatureSpec(flags=("surrender",), offset="lower")
    feat = Featuriser(spec)
    cfg = EngineConfig(model=model, noise_sd=5.0)
    state = EngineState(cfg, np.array([2.0, -1.0]), 3.0, 10, 10, feat.names)
    m = FittedModel({"proposed": state}, feat.to_dict(), "2020-01-01", "z", 10, [])
    path = tmp_path / f"{model}.json"
    path.write_text(m.to_json())
    return path


HAND_CASES = (
    "case_id,judgment_date,surrender,statutory_min_months,statutory_max_months,"
    "victims_serious,victims_dead,disability_grade,cruel_means\n"
    "A,2021-01-01,true,6,36,0,0,,false\n"
    "B,2021-01-02,false,36,120,1,0,,false\n"
)


def test_hand_computed_mean_and_interval(tmp_path: Path) -> None:
    """Case A: z = 6 + 2 - 1 = 7, bounds [6, 36]; case B: z = 36 + 2 = 38, bounds [36, 120].
    Central 80%: z -/+ 5 * 1.2815515655446004, clipped. The mean E[clip(z + 5Z, L, U)] is
    checked against a quadrature over Z (an independent computation)."""
    cases = tmp_path / "c.csv"
    cases.write_text(HAND_CASES)
    out = tmp_path / "p.parquet"
    predict_cases(_hand_model(tmp_path), cases, out, interval=0.8)
    t = read(out).to_pandas()
    half = 5 * 1.2815515655446004
    assert t.pred_proposed_low.tolist() == pytest.approx([6.0, 36.0], abs=1e-9)  # both clipped
    assert t.pred_proposed_high.tolist() == pytest.approx([7 + half, 38 + half], abs=1e-9)
    zs = np.linspace(-12, 12, 240_001)
    w = np.exp(-0.5 * zs**2) / np.sqrt(2 * np.pi) * (zs[1] - zs[0])
    for z, lo, hi, got in zip((7, 38), (6, 36), (36, 120), t.pred_proposed, strict=True):
        assert got == pytest.approx(float(np.sum(np.clip(z + 5 * zs, lo, hi) * w)), abs=1e-6)


def test_predictions_into_a_missing_folder_create_it(tmp_path: Path) -> None:
    cases = tmp_path / "c.csv"
    cases.write_text(HAND_CASES)
    out = tmp_path / "new" / "folder" / "p.csv"
    result = invoke("predict", _hand_model(tmp_path), cases, "--out", out, "-q")
    assert (result.exit_code, result.stderr) == (0, ""), result.stderr
    assert read(out).num_rows == 2
    assert sorted(p.name for p in out.parent.iterdir()) == ["p.csv"]  # no lock, no temp left


def test_a_semicolon_separated_table_is_named_so(fitted: Path, tmp_path: Path) -> None:
    # it said which of the model's feature columns the table's one column lacked
    cases = tmp_path / "c.csv"
    cases.write_text("case_id;judgment_date;surrender\nA;2021-01-01;true\n")
    out = tmp_path / "p.csv"
    result = invoke("predict", fitted, cases, "--out", out)
    assert result.exit_code == 1
    assert result.stderr == (
        f"error: {cases}:header:-: looks like a semicolon-separated file; only commas are read:"
        " save it as comma-separated CSV (the header is one column,"
        " 'case_id;judgment_date;surrender')\n"
    )
    assert not out.exists()


def test_unseen_levels_are_counted_and_take_a_fresh_slot(tmp_path: Path) -> None:
    spec = FeatureSpec(categorical=("province",), max_levels={"province": 2})
    feat = Featuriser(spec)
    feat.vocabulary["province"] = {"Henan": 0}
    cfg = EngineConfig(model="linear")
    # intercept 1, Henan 3, free slot 0 (theta_0), <other> 100
    state = EngineState(cfg, np.array([1.0, 3.0, 0.0, 100.0]), 3.0, 5, 5, feat.names)
    path = tmp_path / "m.json"
    path.write_text(FittedModel({"proposed": state}, feat.to_dict(), None, None, 5, []).to_json())
    cases = tmp_path / "c.csv"
    cases.write_text("case_id,judgment_date,province\na,2021-01-01,Henan\nb,2021-01-01,Hubei\n")
    summary = predict_cases(path, cases, tmp_path / "p.csv")
    assert read(tmp_path / "p.csv").column("pred_proposed").to_pylist() == [4.0, 1.0]
    assert summary["unseen_levels"] == {"province": ["Hubei"]}
    assert load_model(path).featuriser["vocabulary"] == {"province": ["Henan"]}  # untouched


def test_refusals_are_one_line(tables: dict[str, Path], fitted: Path, tmp_path: Path) -> None:
    out = tmp_path / "p.parquet"
    assert_error(invoke("predict", fitted, tmp_path / "nope.csv", "--out", out), 1, "no such file")
    assert_error(
        invoke("predict", tmp_path / "none.json", tables["new"], "--out", out), 1, "no such model"
    )
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "something-else"}')
    assert_error(invoke("predict", bad, tables["new"], "--out", out), 1, "state_<algorithm>.json")
    assert_error(
        invoke("predict", fitted, tables["new"], "--out", out, "--interval", "1.5"),
        2,
        "between 0 and 1",
    )
    assert_error(
        invoke("predict", fitted, tables["new"], "--out", tmp_path / "p.xlsx"),
        2,
        ".parquet or .csv",
    )
    linear = _hand_model(tmp_path, "linear")
    cases = tmp_path / "c.csv"
    cases.write_text(HAND_CASES)
    assert_error(
        invoke("predict", linear, cases, "--out", out, "--interval", "0.8"), 2, "uses linear"
    )
    thin = tmp_path / "thin.csv"
    thin.write_text("case_id,judgment_date,province\na,2021-01-01,Henan\n")
    result = invoke("predict", fitted, thin, "--out", out)
    assert_error(result, 1, "need columns")
    assert "surrender" in result.stderr
    assert "victims_dead" in result.stderr
    assert not out.exists()
    out.write_text("mine")
    assert_error(invoke("predict", fitted, tables["new"], "--out", out), 1, "already exists")
    assert out.read_text() == "mine"
    other = tmp_path / "spec.toml"
    other.write_text('[features]\nflags = ["surrender"]\n')
    assert_error(
        invoke("predict", fitted, tables["new"], "--out", tmp_path / "q.csv", "--features", other),
        1,
        "not the feature spec",
    )
