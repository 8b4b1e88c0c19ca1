"""CLI tests for replay, fit, report and run: outputs, summaries and every error path
(one line, exact exit code, no traceback)."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data.generator import write_sample

runner = CliRunner()


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "cases.parquet"
    write_sample(path, 250, seed=11)
    return path


def invoke(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


def assert_error(result, code: int, fragment: str) -> None:
    assert result.exit_code == code, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: "), lines[0]
    assert fragment in lines[0], lines[0]
    assert "Traceback" not in result.stdout + result.stderr


@pytest.mark.parametrize("command", ["replay", "fit", "report", "run"])
def test_help_has_an_example(command: str) -> None:
    result = invoke(command, "--help")
    assert result.exit_code == 0
    assert "Example" in result.stdout


def test_replay_then_report_json(cases: Path, tmp_path: Path) -> None:
    out = tmp_path / "r"
    result = invoke("replay", cases, "--out", out, "--json")
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["rows"]["replayed"] == 250
    assert (out / "predictions.parquet").is_file()
    result = invoke("report", out, "--out", tmp_path / "rep", "--json")
    assert result.exit_code == 0, result.stderr
    metrics = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert json.loads(result.stdout)["algorithms"] == metrics["algorithms"]
    assert set(metrics["algorithms"]) == {"proposed", "classical", "oracle"}


def test_run_writes_everything_under_out(
    cases: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = invoke("run", cases, "--quiet")
    assert result.exit_code == 0, result.stderr
    assert result.stdout == ""
    target = tmp_path / "reports" / "cases"  # reports/<input stem>/
    names = ["metrics.json", "report.md", "report.html", "predictions.parquet", "manifest.json"]
    for name in [*names, "state_proposed.json", "figures/running_criterion.png"]:
        assert (target / name).is_file(), name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reports"]  # no staging left over
    result = invoke("run", cases, "--quiet")
    assert_error(result, 1, "already exists (use --force to overwrite)")
    assert invoke("run", cases, "--quiet", "--force").exit_code == 0


def test_one_algorithm_and_options(cases: Path, tmp_path: Path) -> None:
    result = invoke("replay", cases, "--out", tmp_path / "r", "--algorithms", "classical",
                    "--model", "linear", "--mu", "0.05", "--quiet")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    t = pq.read_table(tmp_path / "r" / "predictions.parquet")
    assert "pred_classical" in t.column_names
    assert "pred_proposed" not in t.column_names
    m = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert m["config"]["engine"]["classical"]["model"] == "linear"
    assert m["config"]["engine"]["classical"]["mu"] == 0.05


def test_theorem_warning_is_one_line(cases: Path, tmp_path: Path) -> None:
    result = invoke("replay", cases, "--out", tmp_path / "r", "--beta1", "0.3", "--quiet")
    assert result.exit_code == 0
    assert result.stderr.splitlines() == [
        "warning: Theorem 1 does not cover this configuration: beta1 must be in [1/2, 1] (got 0.3)"
    ]


def test_fit_and_resume(cases: Path, tmp_path: Path) -> None:
    model = tmp_path / "m.json"
    result = invoke("fit", cases, "--out", model, "--quiet")
    assert result.exit_code == 0, result.stderr
    data = json.loads(model.read_text())
    assert data["format"] == "sentencing-cli/model"
    assert data["version"] == 1
    # resuming on the same (older) cases is refused ...
    result = invoke("fit", cases, "--resume", model, "--out", tmp_path / "m2.json")
    assert_error(result, 1, "not after the model's last case")
    # ... unless told otherwise
    result = invoke("fit", cases, "--resume", model, "--out", tmp_path / "m2.json",
                    "--allow-older", "--json")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["algorithms"]["proposed"]["n_seen"] == 500
    result = invoke("fit", cases, "--resume", model, "--out", tmp_path / "m3.json", "--mu", "0.1")
    assert_error(result, 2, "--resume continues the model file's own configuration")


def test_unknown_model_version_refused(cases: Path, tmp_path: Path) -> None:
    model = tmp_path / "m.json"
    assert invoke("fit", cases, "--out", model, "--quiet").exit_code == 0
    data = json.loads(model.read_text())
    data["version"] = 99
    model.write_text(json.dumps(data))
    result = invoke("fit", cases, "--resume", model, "--out", tmp_path / "m2.json")
    assert_error(result, 1, "unsupported model version 99")
    model.write_text("{not json")
    assert_error(invoke("fit", cases, "--resume", model, "--out", tmp_path / "x.json"), 1,
                 "not valid JSON")  # fmt: skip


# ------------------------------------------------------------------------------ errors
def test_error_missing_file(tmp_path: Path) -> None:
    result = invoke("replay", tmp_path / "nope.csv", "--out", tmp_path / "r")
    assert_error(result, 1, "nope.csv: no such file")
    assert not (tmp_path / "r").exists()


def test_error_bad_table(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("case_id,judgment_date,sentence_months\nA1,2020-02-30,12\n")
    result = invoke("run", bad, "--out", tmp_path / "r")
    assert_error(result, 1, f"{bad}:2:judgment_date:")  # line 2: the header is line 1
    assert not (tmp_path / "r").exists()


def test_error_bad_spec(cases: Path, tmp_path: Path) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text("[features\nintercept = true\n")
    result = invoke("replay", cases, "--features", spec, "--out", tmp_path / "r")
    assert_error(result, 1, "spec.toml")


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--algorithms", "adam"], "unknown algorithm 'adam'"),
        (["--mu", "-1"], "mu must be > 0"),
        (["--model", "cubic"], "cubic"),
        (["--noise-sd", "0"], "noise_sd must be > 0"),
    ],
)
def test_error_bad_option_values(
    cases: Path, tmp_path: Path, args: list[str], fragment: str
) -> None:
    result = invoke("replay", cases, "--out", tmp_path / "r", *args)
    assert_error(result, 2, fragment)


def test_error_unknown_flag(cases: Path, tmp_path: Path) -> None:
    result = invoke("replay", cases, "--out", tmp_path / "r", "--bogus")
    assert result.exit_code == 2
    assert "No such option: --bogus" in result.stderr
    assert "Traceback" not in result.stderr


def test_error_unwritable_output(cases: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = invoke("replay", cases, "--out", blocker / "sub")
    assert_error(result, 1, "not a folder")


def test_error_divergence(cases: Path, tmp_path: Path) -> None:
    result = invoke("replay", cases, "--out", tmp_path / "r", "--model", "linear", "--mu", "1e9")
    assert result.exit_code == 3
    lines = result.stderr.strip().splitlines()
    assert lines[0].startswith("warning: Theorem 1")  # mu outside (0, 1)
    assert lines[1].startswith("error: the recursion diverged at case")
    assert len(lines) == 2
    assert not (tmp_path / "r").exists()


def test_error_report_on_non_replay_folder(tmp_path: Path) -> None:
    assert_error(invoke("report", tmp_path), 1, "manifest.json: missing")


def test_interrupt_exits_130_and_keeps_outputs(
    cases: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sentencing_cli.pipeline import replay as replaying

    out = tmp_path / "r"
    assert invoke("replay", cases, "--out", out, "--quiet").exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(self: object, batch: object, preds: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(replaying.PredictionWriter, "write", boom)
    result = invoke("replay", cases, "--out", out, "--force", "--quiet")
    assert_error(result, 130, "interrupted")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_replay_with_another_loss_records_it_and_changes_the_predictions(
    cases: Path, tmp_path: Path
) -> None:
    base, pinball = tmp_path / "squared", tmp_path / "quantile"
    assert invoke("replay", cases, "--out", base, "--quiet").exit_code == 0
    result = invoke(
        "replay", cases, "--out", pinball, "--loss", "quantile", "--quantile-tau", "0.8", "--quiet"
    )
    assert result.exit_code == 0, result.stderr
    manifest = json.loads((pinball / "manifest.json").read_text())
    text = json.dumps(manifest)
    assert '"loss": "quantile"' in text
    assert '"quantile_tau": 0.8' in text
    a = pq.read_table(base / "predictions.parquet").column("pred_proposed").to_numpy()
    b = pq.read_table(pinball / "predictions.parquet").column("pred_proposed").to_numpy()
    assert a[0] == b[0]  # the first prediction is made before anything is learned
    assert (a != b).any()


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--loss", "l3"], "unknown loss 'l3'; choose one of"),
        (["--loss", "cross_entropy"], "the cross_entropy loss needs the logistic (sigmoid) model"),
        (["--loss", "quantile", "--quantile-tau", "1.5"], "quantile_tau must be in (0, 1)"),
    ],
)
def test_bad_loss_options_are_one_line_errors(
    cases: Path, tmp_path: Path, args: list[str], fragment: str
) -> None:
    assert_error(invoke("replay", cases, "--out", tmp_path / "x", *args), 2, fragment)
    assert not (tmp_path / "x").exists()
