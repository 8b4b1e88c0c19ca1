"""Quoted fields of a CSV file: a quote never closed is an error, not a cell that swallows the
rest of the file; a quoted line break is read wherever it falls (also across Arrow's blocks).

The tables are written by the tests; the expected messages are written out by hand.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data import readers
from sentencing_cli.data.readers import raw_batches
from sentencing_cli.data.sniff import CsvQuotes, _QuoteScan, csv_quotes

runner = CliRunner()

SPEC = """spec_version = 2
profile = "generic"
[table]
id = "id"
date = "when"
target = "months"
[features]
numeric = ["x"]
"""


def _spec(d: Path) -> Path:
    path = d / "spec.toml"
    path.write_text(SPEC, encoding="utf-8")
    return path


def _unterminated(d: Path) -> Path:
    """20 records; the ``court`` cell of the 5th (line 6) opens a quote it never closes."""
    rows = ["id,when,months,x,court"]
    rows += [f"C{i:02d},2021-01-{i + 1:02d},{i % 9 + 1},{i % 4},A" for i in range(20)]
    rows[5] = rows[5].replace(",A", ',"A')
    path = d / "unterm.csv"
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


UNTERMINATED = (
    "unterm.csv:6:court: unterminated quoted field: the quote that opens it is never closed"
)


@pytest.mark.parametrize("command", ["validate", "replay", "init"])
def test_an_unterminated_quote_is_an_error_naming_its_line_and_column(
    tmp_path: Path, command: str
) -> None:
    src = _unterminated(tmp_path)
    args = {
        "validate": ["validate", str(src), "--features", str(_spec(tmp_path))],
        "replay": [
            "replay",
            str(src),
            "--features",
            str(_spec(tmp_path)),
            "--out",
            str(tmp_path / "out"),
            "--quiet",
        ],
        "init": ["init", str(src), "--target", "months", "--out", str(tmp_path / "new.toml")],
    }[command]
    result = runner.invoke(app, args)
    assert result.exit_code == 1, result.output
    assert f"{tmp_path}/{UNTERMINATED}" in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "out").exists()
    assert not (tmp_path / "new.toml").exists()


def test_the_built_in_profile_refuses_an_unterminated_quote(tmp_path: Path) -> None:
    header = "case_id,judgment_date,sentence_months,province"
    rows = [header, "A1,2020-01-01,12,Henan", 'A2,2020-01-02,3,"Hebei', "A3,2020-01-03,4,Henan"]
    path = tmp_path / "c.csv"
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 1, result.output
    msg = f"{path}:3:province: unterminated quoted field: the quote that opens it is never closed"
    assert msg in result.output


def test_an_unterminated_quote_in_the_header(tmp_path: Path) -> None:
    path = tmp_path / "h.csv"
    path.write_text('id,"when\nA,1\n', encoding="utf-8")
    with pytest.raises(readers.ProblemError) as err:
        list(raw_batches(path))
    assert str(err.value) == (
        f"{path}:header:-: unterminated quoted field: the quote that opens it is never closed"
    )


def test_quoted_newlines_are_read_across_arrows_blocks(tmp_path: Path, monkeypatch) -> None:
    # a block of 1 KiB (instead of 4 MiB): the same cut of a record at a block's end, on a
    # small file
    monkeypatch.setattr(readers, "_CSV_BLOCK", 1 << 10)
    path = tmp_path / "ml.csv"
    with path.open("w", encoding="utf-8", newline="") as f:
        f.write("id,when,months,x,note\n")
        for i in range(2000):
            f.write(f'M{i:06d},2021-01-01,{i % 9 + 1},{i % 4},"line one\nline two"\n')
    result = runner.invoke(app, ["validate", str(path), "--features", str(_spec(tmp_path))])
    assert result.exit_code == 0, result.output
    assert (
        f"{path.name}: 2000 rows, 0 without a target (months); 0 errors, 0 warnings"
        in result.output
    )
    notes = [t.column("note") for t, _, _ in raw_batches(path, 500)]
    assert sum(len(n) for n in notes) == 2000
    assert {v.as_py() for n in notes for v in n} == {"line one\nline two"}


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (b"a,b\n1,2\n", CsvQuotes()),
        (b'a,b\n1,"x\ny"\n', CsvQuotes(newlines=True)),
        (b'a,b\n1,"x\ry"\n', CsvQuotes(newlines=True)),
        (b'a,b\n1,"say ""hi"""\n', CsvQuotes()),
        (b'a,b\n1,12" pipe\n2,"x\n', CsvQuotes(17, 3, 15, True)),  # a quote inside a field: a char
        (b'a,b\n1,"x"y"z\n2,3\n', CsvQuotes()),  # after the closing quote: chars
        (b'a,b\n1,"x"""\n2,"a""\n', CsvQuotes(14, 3, 12, True)),  # opened at the field, not at ""
        (b'\xef\xbb\xbf"a",b\n1,2\n', CsvQuotes()),  # the mark is not part of the first field
        (b'a,b\n1,"x\n2,3\n', CsvQuotes(6, 2, 4, True)),  # (a line break inside: true)
    ],
)
def test_the_quote_scan(tmp_path: Path, data: bytes, expected: CsvQuotes) -> None:
    path = tmp_path / "t.csv"
    path.write_bytes(data)
    assert csv_quotes(path) == expected
    for size in (1, 2, 3, 5):  # the same, fed in chunks cut anywhere
        scan = _QuoteScan()
        for k in range(0, len(data), size):
            scan.feed(data[k : k + size])
        assert scan.result() == expected, size
