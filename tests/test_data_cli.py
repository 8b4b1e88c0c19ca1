"""The data commands through the CLI: help, sample, exit codes."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app

runner = CliRunner()


@pytest.mark.parametrize("command", ["validate", "sample"])
def test_help(command: str) -> None:
    result = runner.invoke(app, [command, "--help"])
    assert result.exit_code == 0
    assert "Usage" in result.output


def test_sample_writes_and_refuses_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "s.parquet"
    result = runner.invoke(app, ["sample", "--n", "50", "--seed", "1", "--out", str(out)])
    assert result.exit_code == 0
    assert result.output.startswith(f"wrote 50 cases to {out} in ")
    result = runner.invoke(app, ["sample", "--n", "50", "--out", str(out)])
    assert result.exit_code == 1
    assert result.output == f"error: {out}: already exists; pass --force to overwrite it\n"
    result = runner.invoke(app, ["sample", "--n", "50", "--out", str(out), "--force"])
    assert result.exit_code == 0
    result = runner.invoke(app, ["validate", str(out)])
    assert result.exit_code == 0


def test_sample_bad_arguments(tmp_path: Path) -> None:
    result = runner.invoke(app, ["sample", "--n", "10", "--out", str(tmp_path / "s.xlsx")])
    assert result.exit_code == 1
    assert result.output.startswith(f"error: {tmp_path / 's.xlsx'}:header:-: unknown file type")
    result = runner.invoke(app, ["sample", "--n", "10", "--out", str(tmp_path / "s.jsonl")])
    assert (
        result.output
        == f"error: {tmp_path / 's.jsonl'}: sample writes .csv or .parquet, not JSON Lines\n"
    )
    result = runner.invoke(app, ["sample", "--n", "0"])
    assert result.exit_code == 2  # typer's usage error
