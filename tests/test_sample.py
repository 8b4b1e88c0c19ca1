"""The bundled sample reproduces byte-for-byte from its documented command."""

from __future__ import annotations

import hashlib
from pathlib import Path

from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data.paths import sample_dir


def test_sample_checksum_matches_file() -> None:
    line = (sample_dir() / "SHA256SUMS").read_text(encoding="utf-8").split()
    assert line[1] == "cases.csv"
    assert hashlib.sha256((sample_dir() / "cases.csv").read_bytes()).hexdigest() == line[0]


def test_regenerating_the_sample_reproduces_it(tmp_path: Path) -> None:
    readme = (sample_dir() / "README.md").read_text(encoding="utf-8")
    command = "python -m sentencing_cli sample --n 5000 --seed 0 --out data/sample/cases.csv"
    assert command in readme
    out = tmp_path / "cases.csv"
    result = CliRunner().invoke(app, ["sample", "--n", "5000", "--seed", "0", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes() == (sample_dir() / "cases.csv").read_bytes()
