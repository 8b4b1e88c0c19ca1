"""Usage errors (unknown option or command, bad or missing value) are one line and exit code 2."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app

runner = CliRunner()


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["replay", "cases.csv", "--out", "x", "--bogus"], "No such option: --bogus"),
        (["replay", "cases.csv", "--out", "x", "--mu", "abc"], "Invalid value for '--mu'"),
        (["replay"], "Missing argument"),
        (["nosuch"], "No such command 'nosuch'"),
        (["simulate", "control", "--seeds", "many"], "Invalid value for '--seeds'"),
    ],
)
def test_usage_errors_are_one_line(args: list[str], fragment: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    assert fragment in lines[0]
    assert lines[0].endswith("--help')")
    assert "Traceback" not in result.output


def test_no_arguments_shows_the_help() -> None:
    result = runner.invoke(app, [])
    assert "Usage: sentencing" in result.stdout
    assert "error:" not in result.stderr


def test_every_command_has_help_with_an_example() -> None:
    for args in (
        ["run"], ["replay"], ["fit"], ["report"], ["validate"], ["sample"], ["init"],
        ["simulate", "control"], ["simulate", "examples"],
    ):  # fmt: skip
        result = runner.invoke(app, [*args, "--help"])
        assert result.exit_code == 0, args
        assert "Example" in result.stdout, args
