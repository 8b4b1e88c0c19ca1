"""The new algorithms through the CLI: every name, the references beside them, the league table
in the report, refusals (one line, no traceback), fit/resume with an algorithm's own state."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli import EngineState
from sentencing_cli.cli import app
from sentencing_cli.data.generator import write_sample
from sentencing_cli.engine.algorithms import REFERENCES

runner = CliRunner()


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("alg") / "cases.parquet"
    write_sample(path, 300, seed=5)
    return path


def invoke(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


def test_run_with_new_algorithms_ranks_everything(cases: Path, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    result = invoke("run", cases, "--out", out, "--algorithms", "proposed,nlms,adagrad,rls",
                    "--quiet")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    names = [r["name"] for r in metrics["league"]["rows"]]
    assert sorted(names) == sorted(["proposed", "nlms", "adagrad", "rls", *REFERENCES, "oracle"])
    crit = [r["criterion"] for r in metrics["league"]["rows"]]
    assert crit == sorted(crit)
    # the league's criterion is the overall table's, computed by another path
    prop = next(r for r in metrics["league"]["rows"] if r["name"] == "proposed")
    assert prop["criterion"] == pytest.approx(metrics["algorithms"]["proposed"]["criterion"])
    assert set(metrics["league"]["against_proposed"]) == set(names) - {"proposed"}
    report = (out / "report.md").read_text()
    assert report.index("## League table") < report.index("## Overall")
    assert "hindsight_ols (not online" in report
    # references have predictions in their own file (predictions.parquet is the algorithms'
    # alone, the same bytes as without references) but no state file
    table = pq.read_table(out / "references.parquet")
    assert table.column_names == [f"pred_{r}" for r in REFERENCES]
    assert table.num_rows == pq.read_table(out / "predictions.parquet").num_rows
    assert not any(
        c.endswith(REFERENCES) for c in pq.read_schema(out / "predictions.parquet").names
    )
    assert not (out / "state_median.json").exists()
    rls = EngineState.load(out / "state_rls.json")
    assert np.array(rls.aux["P"]).shape == (rls.dim, rls.dim)


def test_references_can_be_algorithms_and_can_be_skipped(cases: Path, tmp_path: Path) -> None:
    result = invoke("replay", cases, "--out", tmp_path / "r", "--algorithms",
                    "median,group_median,hindsight_ols", "--no-references", "--quiet")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    cols = pq.read_table(tmp_path / "r" / "predictions.parquet").column_names
    assert [c for c in cols if c.startswith("pred_") and c != "pred_oracle"] == [
        "pred_median", "pred_group_median", "pred_hindsight_ols",
    ]  # fmt: skip
    manifest = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert "references" not in manifest["config"]
    assert not (tmp_path / "r" / "references.parquet").exists()


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--algorithms", "adam"], "unknown algorithm 'adam'"),
        (["--algorithms", "nlms", "--eps", "0"], "eps must be > 0"),
        (["--algorithms", "rls", "--forgetting", "1.5"], "forgetting factor must be in (0, 1]"),
        (["--algorithms", "rls", "--rls-delta", "-2"], "rls_delta must be > 0"),
    ],
)
def test_nonsense_is_refused_in_one_line(
    cases: Path, tmp_path: Path, args: list[str], fragment: str
) -> None:
    result = invoke("replay", cases, "--out", tmp_path / "r", *args)
    assert result.exit_code != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert fragment in lines[0]
    assert "Traceback" not in result.stdout + result.stderr
    assert not (tmp_path / "r").exists()


def test_fit_in_two_parts_equals_one_pass_for_rls_and_median(cases: Path, tmp_path: Path) -> None:
    table = pq.read_table(cases)
    first, second = tmp_path / "a.parquet", tmp_path / "b.parquet"
    pq.write_table(table.slice(0, 120), first)
    pq.write_table(table.slice(120), second)
    algs = ["--algorithms", "rls,adagrad,median,group_median", "--quiet"]
    assert invoke("fit", cases, "--out", tmp_path / "one.json", *algs).exit_code == 0
    assert invoke("fit", first, "--out", tmp_path / "p1.json", *algs).exit_code == 0
    result = invoke("fit", second, "--resume", tmp_path / "p1.json", "--out",
                    tmp_path / "p2.json", "--quiet")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    one = json.loads((tmp_path / "one.json").read_text())["algorithms"]
    two = json.loads((tmp_path / "p2.json").read_text())["algorithms"]
    for a in ("rls", "adagrad", "median", "group_median"):
        for key in ("theta", "aux", "k", "r"):
            assert one[a][key] == two[a][key], (a, key)
