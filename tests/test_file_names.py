"""A path whose name is not valid UTF-8 (bytes of a Latin-1 or GBK file name on a UTF-8 system):
one line naming it, exit 2, nothing written. Arrow, which reads and writes every table, cannot
open such a name; it used to be a ``UnicodeEncodeError`` traceback in every command."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sentencing_cli.data.paths import sample_dir

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="bytes in file names (Linux)")

BAD = os.fsdecode(b"caf\xe9.csv")  # "café.csv" in Latin-1
SHOWN = "caf\\xe9.csv"  # how the message writes it


def _sentencing(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sentencing_cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        errors="backslashreplace",
        check=False,
    )


@pytest.mark.parametrize(
    "args",
    [
        ["validate", BAD],
        ["replay", BAD, "--out", "out"],
        ["init", BAD, "--target", "sentence_months", "--out", "spec.toml"],
    ],
)
def test_a_table_name_that_is_not_utf8_is_one_line(tmp_path: Path, args: list[str]) -> None:
    shutil.copyfile(sample_dir() / "cases.csv", tmp_path / BAD)
    res = _sentencing(tmp_path, *args)
    assert res.returncode == 2
    assert res.stderr == (
        f"error: {SHOWN}: the name is not valid UTF-8 (bytes of another encoding): rename it\n"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == [BAD]  # nothing written


def test_an_output_folder_that_is_not_utf8_is_refused_before_anything_is_written(
    tmp_path: Path,
) -> None:
    out = os.fsdecode(b"runs-\xff")
    res = _sentencing(tmp_path, "replay", str(sample_dir() / "cases.csv"), "--out", out)
    assert res.returncode == 2
    assert res.stderr.strip().startswith("error: runs-\\xff: the name is not valid UTF-8")
    assert list(tmp_path.iterdir()) == []


def test_validate_keeps_a_name_with_a_newline_on_one_line_per_message(tmp_path: Path) -> None:
    """Each problem was escaped, the summary line was not: it printed on two lines."""
    res = _sentencing(tmp_path, "validate", "no\nsuch.csv")
    assert res.returncode == 1
    assert res.stdout.splitlines() == [
        "no\\nsuch.csv:header:-: no such file",
        "no\\nsuch.csv: 0 rows, 0 without a month term; 1 error, 0 warnings",
    ]
