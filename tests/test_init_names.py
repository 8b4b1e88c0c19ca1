"""``sentencing init`` on awkward file and column names: the spec it writes always parses.

A file name holding a newline (or another control character) went raw into the spec's header
comment: a newline ended the comment and started a line that is not TOML, a control character
is forbidden in a TOML comment; either way init stopped with a traceback. Column names are
TOML strings; the comments name the file escaped as ``repr`` does, and its command quoted for
bash (``$'...'``) when the name is not printable.
"""

from __future__ import annotations

import csv
import shlex
import shutil
import subprocess
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data.infer import _shell_word, starter_spec

runner = CliRunner()

N_ROWS = 12
LEVELS = ("red", "blue", "green")


def write_csv(path: Path, names: list[str]) -> None:
    """``months`` (the target, 1..12), then the columns of ``names``: an id (unique strings), a
    date, a constant (left out), then numeric (1, 2, 3 over and over) and categorical (three
    colours) in turn."""
    with path.open("w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["months", *names])
        for r in range(N_ROWS):
            rest = [r % 3 + 1 if i % 2 == 0 else LEVELS[r % 3] for i in range(len(names) - 3)]
            w.writerow([r + 1, f"c{r}", f"2021-01-{r + 1:02d}", "same", *rest])


def escaped(text: str) -> str:
    """``text`` with each character that is not printable written as ``repr`` writes it."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


#: Any character but a surrogate (not text); a file name holds no ``/`` nor NUL.
_CHARS = st.characters(blacklist_categories=("Cs",))
_FILE_CHARS = st.characters(blacklist_categories=("Cs",), blacklist_characters="/\x00")
#: Quotes, backslashes, ``#``, ``=``, brackets, newlines, control characters, unicode.
_AWKWARD = st.sampled_from(['"', "'", "\\", "#", "=", "[", "]", "\n", "\r", "\t", "\x01", "\x7f",
                            "\x85", "\u2028", "\ufeff", "é", "案", "\U0001f600"])  # fmt: skip
_TEXT = st.lists(st.one_of(_CHARS, _AWKWARD), min_size=1, max_size=10).map("".join)
# the reader strips a header's whitespace (data/readers.py): the names it reads
_NAME = _TEXT.map(str.strip).filter(lambda s: s and s != "months" and "\x00" not in s)
_FILE = st.lists(st.one_of(_FILE_CHARS, _AWKWARD), min_size=1, max_size=20).map("".join)


@given(file=_FILE, names=st.lists(_NAME, min_size=3, max_size=7, unique=True))
@settings(max_examples=80, deadline=None)
def test_the_spec_of_any_file_and_column_names_parses_and_names_the_columns(
    file: str, names: list[str]
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{file}.csv"
        write_csv(path, names)
        text = starter_spec(path, "months")
    spec = tomllib.loads(text)
    id_, date, constant = names[:3]
    numeric, categorical = names[3::2], names[4::2]
    assert spec["table"]["target"] == "months"
    assert spec["table"]["id"] == id_
    assert spec["table"]["date"] == date
    assert list(spec["columns"]) == ["months", id_, date, *names[3:]]
    assert constant not in spec["columns"]  # left out (in a comment)
    assert spec["features"]["numeric"] == numeric
    assert spec["features"]["categorical"] == categorical
    assert list(spec["features"].get("max_levels", {})) == categorical
    assert spec["report"]["by"] == categorical[:2]
    lines = text.splitlines()
    assert lines[0] == (
        f"# Starter feature spec for {escaped(file)}.csv ({N_ROWS} rows), written by"
        " `sentencing init`."
    )
    assert lines[2].startswith("#   sentencing run ")
    assert lines[2].endswith(" --features <this file>")
    if f"{file}.csv".isprintable():
        word = lines[2].removeprefix("#   sentencing run ").removesuffix(" --features <this file>")
        assert shlex.split(word) == [f"{file}.csv"]


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
@pytest.mark.parametrize(
    "name", ["a\nb.csv", "it's\t.csv", "\x01\x7f.csv", "x\\y\u2028.csv", "\U0001f600\x1b.csv"]
)
def test_the_command_for_a_name_that_is_not_printable_is_one_bash_word(name: str) -> None:
    word = _shell_word(name)
    assert word.isprintable()
    out = subprocess.run(
        ["bash", "-c", f"printf %s {word}"], capture_output=True, check=True, text=True
    )
    assert out.stdout == name


def test_init_on_a_file_named_with_a_newline(tmp_path: Path) -> None:
    # it stopped with a traceback: the newline ended the header comment (invalid TOML)
    path = tmp_path / "custody\n2023.csv"
    path.write_text("id,months,x\na,1,2\nb,2,3\nc,3,1\n", encoding="utf-8")
    spec = tmp_path / "s.toml"
    res = runner.invoke(app, ["init", str(path), "--target", "months", "--out", str(spec)])
    assert res.exit_code == 0, res.output
    lines = spec.read_text(encoding="utf-8").splitlines()
    assert lines[0] == (
        "# Starter feature spec for custody\\n2023.csv (3 rows), written by `sentencing init`."
    )
    assert lines[2] == "#   sentencing run $'custody\\x0a2023.csv' --features <this file>"
    check = runner.invoke(app, ["validate", str(path), "--features", str(spec)])
    assert check.exit_code == 0, check.output
    assert " 0 errors" in check.output
