"""`sentencing simulate control` and `sentencing simulate examples` through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.simulate.runner import CONTROL_FILES, EXAMPLE_FILES

runner = CliRunner()


def _run(*args: str) -> object:
    return runner.invoke(app, list(args))


@pytest.mark.parametrize("cmd", [["simulate"], ["simulate", "control"], ["simulate", "examples"]])
def test_help(cmd: list[str]) -> None:
    result = _run(*cmd, "--help")
    assert result.exit_code == 0
    assert "Usage" in result.output


@pytest.fixture(scope="module")
def control_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two identical control runs (a, b) and one with another seed (c), shared by the tests."""
    root = tmp_path_factory.mktemp("control")
    for d, seed in (("a", "3"), ("b", "3"), ("c", "4")):
        r = _run("simulate", "control", "--n", "300", "--seed", seed, "--out", str(root / d))
        assert r.exit_code == 0, r.output
        (root / f"{d}.stdout").write_text(r.output)
    return root


def test_control_writes_every_output(control_runs: Path) -> None:
    out = control_runs / "a"
    output = (control_runs / "a.stdout").read_text()
    assert "proposed" in output
    assert "classical" in output
    written = [p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()]
    assert sorted(written) == sorted(CONTROL_FILES)
    summary = json.loads((out / "summary.json").read_text())
    for alg in ("proposed", "classical"):
        s = summary["algorithms"][alg]
        assert {"average_regret_final", "tracking_mse_last_1000", "theorem1_ratio_final"} <= set(s)
    table = pd.read_parquet(out / "trajectory.parquet")
    assert len(table) == 600
    assert {"y", "u", "regret", "theta_error", "theorem1_ratio"} <= set(table.columns)
    assert (out / "figures" / "average_regret.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (out / "figures" / "tracking.svg").read_bytes()[:500]


def test_control_is_byte_identical_per_seed(control_runs: Path) -> None:
    for name in CONTROL_FILES:
        a = (control_runs / "a" / name).read_bytes()
        assert a == (control_runs / "b" / name).read_bytes(), name
    a = (control_runs / "a" / "summary.json").read_bytes()
    assert a != (control_runs / "c" / "summary.json").read_bytes()


def test_control_monte_carlo_band(tmp_path: Path) -> None:
    out = tmp_path / "mc"
    r = _run(
        "simulate", "control", "--n", "200", "--seed", "5", "--seeds", "3", "-q", "--out", str(out)
    )
    assert r.exit_code == 0
    assert r.output == ""
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [5, 6, 7]
    s = summary["algorithms"]["proposed"]
    assert len(s["per_seed"]["average_regret_final"]) == 3
    lo, hi = s["band_5_95"]["average_regret_final"]
    assert lo <= s["average_regret_final"] <= hi
    assert sorted(pd.read_parquet(out / "trajectory.parquet")["seed"].unique()) == [5, 6, 7]


def test_control_options_reach_the_config(tmp_path: Path) -> None:
    out = tmp_path / "o"
    args = [
        "--n",
        "100",
        "--target",
        "-0.3",
        "--noise-sd",
        "0.1",
        "--mu",
        "0.2",
        "--beta1",
        "0.6",
        "--beta2",
        "0",
        "--beta3",
        "3",
        "--r0",
        "2",
        "--theta0",
        "0.05",
        "--gain-floor",
        "0.01",
    ]
    r = _run("simulate", "control", *args, "--quiet", "--out", str(out))
    assert r.exit_code == 0, r.output
    cfg = json.loads((out / "summary.json").read_text())["config"]
    assert cfg == {
        **cfg,
        "n": 100,
        "target": -0.3,
        "noise_sd": 0.1,
        "mu": 0.2,
        "beta1": 0.6,
        "beta2": 0.0,
        "beta3": 3.0,
        "r0": 2.0,
        "theta0": 0.05,
        "gain_floor": 0.01,
    }


def test_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    out = tmp_path / "c"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "tracking.svg").write_text("the user's own file")
    r = _run("simulate", "control", "--n", "60", "-q", "--out", str(out))
    assert r.exit_code == 1
    assert "error:" in r.output
    assert "tracking.svg already exists (use --force" in r.output
    assert "Traceback" not in r.output
    assert [p.name for p in out.rglob("*")] == ["figures", "tracking.svg"]  # nothing written
    assert (out / "figures" / "tracking.svg").read_text() == "the user's own file"
    r = _run("simulate", "control", "--n", "60", "-q", "--force", "--out", str(out))
    assert r.exit_code == 0
    assert json.loads((out / "summary.json").read_text())["config"]["n"] == 60
    assert (out / "figures" / "tracking.svg").read_bytes().startswith(b"<?xml")
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    assert (out / "summary.json").stat().st_mode & 0o044  # not mkstemp's private 0600


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--n", "0"], "n must be a positive integer"),
        (["--n", "-5"], "n must be a positive integer"),
        (["--seeds", "0"], "--seeds must be >= 1"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--target", "1.5"], "target must be in (-1, 1)"),
        (["--mu", "0"], "mu must be > 0"),
        (["--gain-floor", "0"], "gain_floor must be > 0"),
        (["--noise-sd", "-1"], "noise_sd must be >= 0"),
    ],
)
def test_control_errors(tmp_path: Path, args: list[str], message: str) -> None:
    r = _run("simulate", "control", *args, "--out", str(tmp_path / "x"))
    assert r.exit_code == 2
    assert f"error: {message}" in r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "x").exists()


def test_out_is_a_file(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    r = _run("simulate", "control", "--n", "10", "--out", str(f))
    assert r.exit_code != 0
    assert "error:" in r.output
    assert "not a folder" in r.output


def test_non_integer_n_is_a_usage_error(tmp_path: Path) -> None:
    r = _run("simulate", "control", "--n", "ten", "--out", str(tmp_path / "x"))
    assert r.exit_code == 2


@pytest.fixture(scope="module")
def examples_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("examples")
    for d in ("a", "b"):
        r = _run("simulate", "examples", "--n", "120", "--out", str(root / d))
        assert r.exit_code == 0, r.output
    return root


def test_examples_writes_every_output(examples_runs: Path) -> None:
    out = examples_runs / "a"
    written = [p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()]
    assert sorted(written) == sorted(EXAMPLE_FILES)
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["examples"]) == [
        "hinge",
        "saturated",
        "logistic",
        "quadratic_network",
        "feedback",
    ]
    md = (out / "summary.md").read_text()
    assert md.count("\n| Example") == 4
    assert "Feedback loop" in md
    table = pd.read_parquet(out / "trajectory.parquet")
    assert len(table) == 5 * 2 * 120


def test_examples_byte_identical(examples_runs: Path) -> None:
    for name in EXAMPLE_FILES:
        a = (examples_runs / "a" / name).read_bytes()
        assert a == (examples_runs / "b" / name).read_bytes(), name


def test_examples_options(tmp_path: Path) -> None:
    out = tmp_path / "e"
    args = [
        "--n",
        "150",
        "--seed",
        "2",
        "--seeds",
        "2",
        "--only",
        "logistic",
        "--only",
        "feedback",
        "--labels",
        "paper",
        "--mu",
        "0.2",
        "--beta1",
        "0.75",
        "--beta2",
        "0",
        "--beta3",
        "1.5",
        "--r0",
        "3",
    ]
    r = _run("simulate", "examples", *args, "--quiet", "--out", str(out))
    assert r.exit_code == 0
    assert r.output == ""
    s = json.loads((out / "summary.json").read_text())
    assert list(s["examples"]) == ["logistic", "feedback"]
    assert s["seeds"] == [2, 3]
    assert s["settings"] == {
        **s["settings"],
        "labels": "paper",
        "mu": 0.2,
        "beta1": 0.75,
        "beta2": 0.0,
        "beta3": 1.5,
        "r0": 3.0,
    }
    r = _run("simulate", "examples", *args, "--quiet", "--out", str(out))
    assert r.exit_code == 1
    assert "already exists" in r.output
    assert _run("simulate", "examples", *args, "-q", "--force", "--out", str(out)).exit_code == 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--only", "nope"], "unknown example 'nope'"),
        (["--labels", "probit"], "unknown label generator"),
        (["--n", "0"], "n must be a positive integer"),
        (["--seeds", "0"], "--seeds must be >= 1"),
        (["--beta3", "0.5"], "beta3"),
    ],
)
def test_examples_errors(tmp_path: Path, args: list[str], message: str) -> None:
    r = _run("simulate", "examples", *args, "--out", str(tmp_path / "x"))
    assert r.exit_code == 2, r.output
    assert f"error: {message}" in r.output
    assert "Traceback" not in r.output
