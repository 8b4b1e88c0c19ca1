"""The README's quickstart and the CI script must not drift apart."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _quickstart_commands() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Quickstart", 1)[1]
    block = re.search(r"```(?:bash|sh)?\n(.*?)```", section, re.S)
    assert block, "the Quickstart section has no code block"
    return [
        ln.strip() for ln in block.group(1).splitlines() if ln.strip() and not ln.startswith("#")
    ]


def test_quickstart_is_two_commands_and_ci_runs_the_test_one_verbatim() -> None:
    commands = _quickstart_commands()
    assert len(commands) == 2, commands
    run, test = commands
    assert "sentencing run" in run
    assert "pytest" in test
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert test in ci, "CI must run exactly the README's test command"
    assert run in ci, "CI must run exactly the README's first command"


def test_python_dash_m_runs_the_cli() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "sentencing_cli", "--version"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("sentencing-cli ")


def test_the_readme_python_example_runs() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "the README shows no Python example"
    for code in blocks:
        namespace: dict = {}
        exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["criterion"] < 0.5
    assert namespace["more"].state.n_seen == 5010


def test_the_schema_limits_say_what_a_later_json_lines_key_does(tmp_path: Path) -> None:
    # they said later keys "are ignored"; the reader refuses them (a column lost otherwise)
    from typer.testing import CliRunner

    from sentencing_cli.cli import app

    path = tmp_path / "c.jsonl"
    path.write_text('{"case_id": "A"}\n{"case_id": "B", "y": 1}\n', encoding="utf-8")
    res = CliRunner().invoke(app, ["validate", str(path)])
    assert res.exit_code == 1
    assert f"{path}:2:y: key 'y' is not in the first record, " in res.output
    limits = (ROOT / "data" / "schema" / "README.md").read_text(encoding="utf-8")
    limits = limits.split("## 8. Limits", 1)[1].split("\n## ", 1)[0]
    (item,) = [i for i in limits.split("\n* ") if i.startswith("JSON Lines")]
    assert "`key 'y' is not in the first record, ...`" in item
    assert "ignored" not in item
