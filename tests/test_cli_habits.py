"""What a person expects of the command line: global flags after the command too, input
problems before output problems, no silent collision of two tables' default report folders."""

from __future__ import annotations

import json
import shlex
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.cli._app import _DEBUG
from sentencing_cli.data.generator import write_sample

runner = CliRunner()


def invoke(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(autouse=True)
def _reset_debug():
    yield
    _DEBUG["on"] = False


@pytest.mark.parametrize("where", ["before", "after"])
def test_json_and_quiet_before_or_after_the_command(tmp_path: Path, where: str) -> None:
    out = tmp_path / "s.csv"
    args = ["sample", "--n", "20", "--out", str(out)]
    result = invoke("--json", *args) if where == "before" else invoke(*args, "--json")
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["n_rows"] == 20
    args[-1] = str(tmp_path / "t.csv")
    result = invoke("--quiet", *args) if where == "before" else invoke(*args, "--quiet")
    assert result.exit_code == 0, result.stderr
    assert result.stdout == ""


def test_debug_after_the_command_shows_the_traceback(tmp_path: Path) -> None:
    missing = tmp_path / "missing.csv"
    plain = invoke("validate", missing)
    assert plain.exit_code == 1
    assert plain.exception is None or isinstance(plain.exception, SystemExit)
    result = invoke("run", missing, "--out", tmp_path / "r", "--debug")
    assert result.exit_code != 0
    assert result.exception is not None
    assert not isinstance(result.exception, SystemExit)


def test_validate_quiet_says_it_with_the_exit_code(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("case_id,judgment_date,sentence_months\na,2020-13-01,3\n")
    result = invoke("validate", bad, "-q")
    assert (result.exit_code, result.stdout) == (1, "")


def test_a_missing_input_is_reported_before_an_existing_output(tmp_path: Path) -> None:
    out = tmp_path / "r"
    out.mkdir()
    (out / "manifest.json").write_text("{}")  # an existing output
    for args in (
        ("replay", tmp_path / "none.csv", "--out", out),
        ("run", tmp_path / "none.csv", "--out", out),
    ):
        result = invoke(*args)
        assert result.exit_code == 1
        assert "none.csv: no such file" in result.stderr, result.stderr


def test_same_stem_tables_do_not_share_a_report_silently(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    write_sample(tmp_path / "c.csv", 120, seed=1)
    write_sample(tmp_path / "c.parquet", 150, seed=2)
    assert invoke("run", "c.csv", "-q").exit_code == 0
    again = invoke("run", "c.csv", "-q", "--force")  # the same table: rewrites its own folder
    assert again.exit_code == 0, again.stderr
    result = invoke("run", "c.parquet", "-q")
    assert result.exit_code == 1
    assert result.stderr.strip() == (
        "error: reports/c holds the report of c.csv, not of c.parquet; give this table its own"
        " folder with --out (or replace that report with --force)"
    )
    manifest = json.loads((tmp_path / "reports" / "c" / "manifest.json").read_text())
    assert manifest["input"]["path"] == "c.csv"
    assert invoke("run", "c.parquet", "-q", "--out", "reports/c-parquet").exit_code == 0
    shutil.rmtree(tmp_path / "reports")


@pytest.mark.parametrize("where", ["before", "after"])
def test_init_quiet_writes_the_spec_and_says_nothing(tmp_path: Path, where: str) -> None:
    table = tmp_path / "t.csv"
    table.write_text("ref,days,court\na1,10,North\na2,20,South\na3,15,North\n")
    args = ["init", str(table), "--target", "days", "--out", str(tmp_path / "s.toml")]
    loud = invoke(*args)
    assert loud.exit_code == 0, loud.stderr
    assert "wrote a starter spec" in loud.stdout
    args[-1] = str(tmp_path / "q.toml")
    quiet = invoke("--quiet", *args) if where == "before" else invoke(*args, "--quiet")
    assert (quiet.exit_code, quiet.stdout) == (0, "")
    assert (tmp_path / "q.toml").read_bytes() == (tmp_path / "s.toml").read_bytes()


def test_init_into_a_missing_folder_creates_it_as_fit_does(tmp_path: Path) -> None:
    table = tmp_path / "t.csv"
    table.write_text("ref,days,court\na1,10,North\na2,20,South\na3,15,North\n")
    out = tmp_path / "missing" / "folder" / "spec.toml"
    result = invoke("init", table, "--target", "days", "--out", out, "--quiet")
    assert (result.exit_code, result.stdout, result.stderr) == (0, "", "")
    assert out.read_text().startswith("#")
    assert sorted(p.name for p in out.parent.iterdir()) == ["spec.toml"]  # no lock, no temp
    (tmp_path / "afile").write_text("mine\n")
    result = invoke("init", table, "--target", "days", "--out", tmp_path / "afile" / "s.toml")
    assert result.exit_code == 1
    assert result.stderr == f"error: {tmp_path / 'afile'}: not a folder, cannot write under it\n"
    assert (tmp_path / "afile").read_text() == "mine\n"


def test_the_commands_init_prints_paste_back_as_the_same_paths(tmp_path: Path) -> None:
    folder = tmp_path / "it's $HOME"
    folder.mkdir()
    table = folder / "my cases `x`.csv"
    table.write_text("ref,days,court\na1,10,North\na2,20,South\na3,15,North\n")
    out = folder / "spec; rm -rf x.toml"
    result = invoke("init", table, "--target", "days", "--out", out)
    assert result.exit_code == 0, result.stderr
    printed = result.stdout.splitlines()[-1]
    assert shlex.split(printed) == ["sentencing", "run", str(table), "--features", str(out)]
    comment = [line for line in out.read_text().splitlines() if "sentencing run" in line]
    assert shlex.split(comment[0].removeprefix("#")) == [
        "sentencing", "run", "my cases `x`.csv", "--features", "<this", "file>"
    ]  # fmt: skip
