"""One of a thing is singular in what the commands print: "1 row", not "1 rows".

``init`` wrote "(1 rows)" in its spec and "1 rows in all have the wrong number of fields" in
its error; ``replay``, ``predict``, ``sample`` and ``sweep`` said "1 cases", "1 cells".
"""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.cli.replay_cmds import _predict_lines, _rows_line
from sentencing_cli.cli.sweep_cmds import SweepRun

runner = CliRunner()


def test_init_on_a_table_of_one_row(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("months,x\n3,1\n", encoding="utf-8")
    res = runner.invoke(app, ["init", str(path), "--target", "months"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0] == "# Starter feature spec for t.csv (1 row), written by `sentencing init`."
    assert 'type = "integer"  # inferred from 1 filled cell' in lines
    path.write_text("months,x\n3,1\n4,2\n", encoding="utf-8")
    res = runner.invoke(app, ["init", str(path), "--target", "months"])
    assert res.output.splitlines()[0].endswith(" (2 rows), written by `sentencing init`.")
    assert 'type = "integer"  # inferred from 2 filled cells' in res.output.splitlines()


def test_init_on_one_row_of_the_wrong_width(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("months,x\n3,1\n4,2,9\n5,3\n", encoding="utf-8")
    res = runner.invoke(app, ["init", str(path), "--target", "months"])
    assert res.exit_code == 1
    assert res.stderr == (
        f"error: {path}:3:-: expected 2 fields, got 3"
        " (1 row in all has the wrong number of fields: fix it first)\n"
    )


def test_replay_of_one_case() -> None:
    assert _rows_line({"replayed": 1, "learned_from": 1}) == "replayed 1 case, learned from 1"
    assert _rows_line({"replayed": 2, "learned_from": 0}) == "replayed 2 cases, learned from 0"


def test_predict_of_one_case() -> None:
    one = {
        "predicted": 1,
        "algorithms": ["proposed"],
        "unseen_levels": {"court": ["east"]},
        "not_after_model": 1,
        "model_last_judgment_date": "2021-03-01",
    }
    assert _predict_lines(one, Path("p.csv")) == [
        "predicted 1 case with proposed",
        "note: 1 court level the fit never met: east",
        "note: 1 case is dated on or before the model's last case (2021-03-01): the fit may have"
        " learned from it",
        "-> p.csv",
    ]
    two = {**one, "predicted": 2, "unseen_levels": {"court": ["east", "west"]}}
    two["not_after_model"] = 2
    assert _predict_lines(two, Path("p.csv"))[:3] == [
        "predicted 2 cases with proposed",
        "note: 2 court levels the fit never met: east, west",
        "note: 2 cases are dated on or before the model's last case (2021-03-01): the fit may"
        " have learned from them",
    ]


def test_sample_of_one_case(tmp_path: Path) -> None:
    out = tmp_path / "s.csv"
    res = runner.invoke(app, ["sample", "--n", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert res.output.startswith(f"wrote 1 case to {out} in ")


def test_sweep_of_one_cell(capsys: pytest.CaptureFixture[str]) -> None:
    summary = {"study": {"metrics": {"primary": "mae"}}, "subsets": {}, "n_rows": 1}
    SweepRun().report(summary, Path("s"))
    assert capsys.readouterr().out == "1 cell -> s/report.html (best figures are optimistic)\n"
