"""Empty lines in a CSV file: Arrow skips them and numbers no row for them, so a problem after
one names the line an editor shows only by the file's line map, which the quote scan provides
when it finds an empty line before a record (as it does for quoted line breaks).

Each table is written as the list of its physical lines (``LINES[i]`` is line ``i + 1``), and
every expected line number is counted by hand from that list; the comments beside the lines say
which record is where. An empty line comes before every problem, so that ``row + 1`` would name
a line too small.
"""

from __future__ import annotations

import csv
import io
import json
import random
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data import sniff
from sentencing_cli.data.sniff import CsvLines, _QuoteScan, csv_quotes, scan_table
from sentencing_cli.data.validate import validate_cases
from tests.conftest import write_lines

runner = CliRunner()

#: The built-in profile's table: empty lines right after the header, between records (two in a
#: row) and at the end, then an impossible date, a number that is not one, a repeated case_id, a
#: record of a field too many and an empty month term (a warning).
BUILT_IN = [
    "case_id,judgment_date,sentence_months,sentence_type",  # 1 header
    "",  # 2 empty
    "A1,2020-01-01,12,fixed_term",  # 3 row 1
    "A2,2020-01-02,3,fixed_term",  # 4 row 2
    "",  # 5 empty
    "",  # 6 empty
    "A3,2020-02-30,4,fixed_term",  # 7 row 3: impossible date
    "A4,2020-01-04,abc,fixed_term",  # 8 row 4: not a number (so: no month term)
    "",  # 9 empty
    "A1,2020-01-05,5,fixed_term",  # 10 row 5: A1 again (first at line 3)
    "A6,2020-01-06,6,fixed_term,extra",  # 11 row 6: a field more (skipped)
    "A7,2020-01-07,,fixed_term",  # 12 row 7: no month term (a warning)
    "",  # 13 empty (at the end: changes nothing)
]
NO_TERM = "no month term for a fixed_term sentence: predicted, not learned from"


def _run(*args: object) -> object:
    return runner.invoke(app, [str(a) for a in args])


def _problems(output: str) -> list[tuple[int, int, str | None, str]]:
    return [
        (p["row"], p["line"], p["column"], p["severity"]) for p in json.loads(output)["problems"]
    ]


# ------------------------------------------------------------------------------ the quote scan


@pytest.mark.parametrize(
    ("data", "blank"),
    [
        (b"a,b\n1,2\n3,4\n", False),
        (b"a,b\n1,2\n\n3,4\n", True),
        (b"a,b\r\n1,2\r\n\r\n3,4\r\n", True),  # CRLF
        (b"a,b\r1,2\r\r3,4\r", True),  # lone \r
        (b"a,b\n\n1,2\n", True),  # right after the header
        (b"\xef\xbb\xbfa,b\r\n\r\n1,2\r\n", True),  # after a byte-order mark and the header
        (b"a,b\n1,2\n\r\n3,4\n", True),  # an empty line ended by \r\n in a \n file
        (b"a,b\r\n1,2\r\r\n3,4\r\n", True),  # a lone \r, then an empty line
        (b"a,b\r\n1,2\r\n3,4\r\n", False),
        (b"a,b\n1,2\n\n\n", False),  # at the end only: nothing after them is numbered
        (b"a,b\r\n1,2\r\n\r\n\r\n", False),
        (b"a,b\n1,2\n  \n3,4\n", False),  # spaces: a record (of one field, for Arrow)
        (b'a,b\n1,"x"\n\n3,4\n', True),  # in a chunk with a quote
        (b'a,b\n1,"x\n\ny"\n3,4\n', True),  # in a quoted field (a line break there too)
    ],
)
def test_the_quote_scan_finds_empty_lines(tmp_path: Path, data: bytes, blank: bool) -> None:
    path = tmp_path / "t.csv"
    path.write_bytes(data)
    quotes = csv_quotes(path)
    assert quotes.blank_lines is blank
    assert (quotes.lines is not None) is quotes.differ
    assert scan_table(path)[1] == quotes
    for size in (1, 2, 3, 5):  # the same, fed in chunks cut anywhere
        scan = _QuoteScan()
        for k in range(0, len(data), size):
            scan.feed(data[k : k + size])
        assert scan.result() == quotes, size


def test_a_crlf_cut_by_a_chunk_is_one_line_end() -> None:
    scan = _QuoteScan()
    for chunk in (b"a,b\r", b"\n1,2\r\n\r\n"):  # the empty line: at the end only
        scan.feed(chunk)
    assert not scan.result().blank_lines
    scan.feed(b"3,4\r\n")  # now before a record
    assert scan.result().blank_lines


def test_the_quote_scan_finds_an_empty_line_across_big_chunks(tmp_path: Path) -> None:
    # 1 MB chunks: an empty line in the second, at its start (cut between the two line ends),
    # or after trailing line ends at the end of a chunk
    row = b"A1,2020-01-01,12,fixed_term\n"
    head = b"case_id,judgment_date,sentence_months,sentence_type\n"
    body = head + row * ((1 << 20) // len(row) + 10)
    cut = (1 << 20) - len(head)  # (bytes of rows in the first chunk)
    cut -= cut % len(row)
    for data, blank in [
        (body, False),
        (body + b"\n" + row, True),
        (body[: len(head) + cut] + b"\n" + body[len(head) + cut :], True),
        (head + row * (cut // len(row)) + b"\n" * 5 + b"\n" * (1 << 20) + row, True),
        (body + b"\r\n" * (1 << 20), False),
    ]:
        path = tmp_path / "big.csv"
        path.write_bytes(data)
        assert scan_table(path)[1].blank_lines is blank


def test_the_empty_lines_found_are_those_a_record_follows(tmp_path: Path, monkeypatch) -> None:
    """Random CSV text of line breaks, quotes and separators: the scan says there is an empty
    line where the bytes hold one a record follows; where it says nothing (and no quoted field
    holds a line break), every record starts on line ``row + 1``, as Python's csv module reads
    them (empty lines are no records)."""
    rng = random.Random(20240612)
    pieces = ["a", "中", ",", '"', '"x"', "\n", "\r", "\r\n", "\n\n", " "]
    empty = re.compile(rb"(\n\n|\n\r|\r\r)(?=[\s\S]*[^\r\n])")
    path = tmp_path / "r.csv"
    for _ in range(400):
        text = "".join(rng.choice(pieces) for _ in range(rng.randint(0, 30)))
        data = text.encode("utf-8")
        path.write_bytes(data)
        monkeypatch.setattr(sniff, "_CHUNK", rng.choice([1, 2, 3, 1 << 20]))
        quotes = csv_quotes(path)
        assert quotes.blank_lines is bool(empty.search(b"\n" + data)), repr(text)
        if quotes.differ or quotes.open_quote is not None:
            continue
        reader = csv.reader(io.StringIO(text, newline=""))
        starts, end = [], 0
        for i, record in enumerate(reader):
            if i and record:
                starts.append(end + 1)
            end = reader.line_num
        assert starts == [r + 2 for r in range(len(starts))], repr(text)


def test_the_line_map_skips_empty_lines(tmp_path: Path) -> None:
    path = write_lines(tmp_path / "c.csv", BUILT_IN, "\r\n")
    lines = scan_table(path)[1].lines
    assert isinstance(lines, CsvLines)
    assert [lines.line(r) for r in range(1, 8)] == [3, 4, 7, 8, 10, 11, 12]


def test_a_clean_table_with_empty_lines_scans_no_lines(tmp_path: Path, monkeypatch) -> None:
    """The line map is made only where a problem's line is asked for (here: it would raise)."""
    path = write_lines(tmp_path / "ok.csv", [*BUILT_IN[:4], "", "A3,2020-01-03,4,fixed_term"])

    def refuse(self: CsvLines, row: int) -> None:
        raise AssertionError(f"scanned for row {row}")

    monkeypatch.setattr(CsvLines, "_scan_to", refuse)
    report = validate_cases(path)
    assert report.ok, [str(p) for p in report.problems]
    assert report.n_rows == 3


# ------------------------------------------------------------------------------ built-in profile


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
def test_validate_names_the_lines_after_empty_ones(tmp_path: Path, newline: str) -> None:
    path = write_lines(tmp_path / "c.csv", BUILT_IN, newline)
    result = _run("validate", path)
    assert result.exit_code == 1, result.output
    assert result.output.splitlines() == [
        f"{path}:7:judgment_date: impossible date '2020-02-30'",
        f"{path}:8:sentence_months: expected a number, got 'abc'",
        f"{path}:8:sentence_months: warning: {NO_TERM}",
        f"{path}:10:case_id: duplicate case_id 'A1' (first at line 3)",
        f"{path}:11:-: expected 4 fields, got 5; row skipped",
        f"{path}:12:sentence_months: warning: {NO_TERM}",
        f"{path}: 6 rows, 2 without a month term; 4 errors, 2 warnings",
    ]
    result = _run("validate", path, "--json")
    assert result.exit_code == 1, result.output
    assert _problems(result.output) == [
        (3, 7, "judgment_date", "error"),
        (4, 8, "sentence_months", "error"),
        (4, 8, "sentence_months", "warning"),
        (5, 10, "case_id", "error"),
        (6, 11, None, "error"),
        (7, 12, "sentence_months", "warning"),
    ]


def test_a_line_of_spaces_is_a_record(tmp_path: Path) -> None:
    lines = [
        "case_id,judgment_date,sentence_months,sentence_type",  # 1 header
        "A1,2020-01-01,12,fixed_term",  # 2 row 1
        "   ",  # 3 row 2: spaces, one field (skipped)
        "A3,2020-02-30,4,fixed_term",  # 4 row 3: impossible date
    ]
    path = write_lines(tmp_path / "s.csv", lines)
    assert scan_table(path)[1].lines is None  # (no empty line: row r is line r + 1)
    result = _run("validate", path)
    assert result.exit_code == 1, result.output
    assert result.output.splitlines()[:2] == [
        f"{path}:3:-: expected 4 fields, got 1; row skipped",
        f"{path}:4:judgment_date: impossible date '2020-02-30'",
    ]


def test_empty_lines_at_the_end_change_nothing(tmp_path: Path) -> None:
    lines = [
        "case_id,judgment_date,sentence_months,sentence_type",  # 1 header
        "A1,2020-01-01,12,fixed_term",  # 2 row 1
        "A2,2020-02-30,4,fixed_term",  # 3 row 2: impossible date
        "",  # 4 empty
        "",  # 5 empty
    ]
    path = write_lines(tmp_path / "t.csv", lines, "\r\n")
    assert scan_table(path)[1].lines is None
    result = _run("validate", path)
    assert result.exit_code == 1, result.output
    assert result.output.splitlines()[0] == f"{path}:3:judgment_date: impossible date '2020-02-30'"


def test_replay_names_the_line_of_the_first_error(tmp_path: Path) -> None:
    path = write_lines(tmp_path / "c.csv", BUILT_IN, "\r\n")
    out = tmp_path / "out"
    result = _run("replay", path, "--out", out, "--quiet")
    assert result.exit_code == 1, result.output
    assert (
        f"error: {path}:7:judgment_date: impossible date '2020-02-30'"
        " (and 3 more errors; run `sentencing validate`)"
    ) in result.output
    assert not out.exists()


def test_replay_names_the_lines_of_a_repeated_case_id(tmp_path: Path) -> None:
    # found by the key scan, before the first batch: both lines are named
    lines = [*BUILT_IN[:4], "", "A1,2020-01-05,5,fixed_term"]  # 6 row 3: A1 again
    path = write_lines(tmp_path / "d.csv", lines)
    result = _run("replay", path, "--out", tmp_path / "out", "--quiet")
    assert result.exit_code == 1, result.output
    assert f"error: {path}:6:case_id: duplicate case_id 'A1' (first at line 3)" in result.output


# ------------------------------------------------------------------------------ generic profile

GENERIC_SPEC = """spec_version = 2
profile = "generic"
[table]
id = "id"
date = "when"
target = "months"
[columns.x]
type = "integer"
[features]
numeric = ["x"]
scale = "standardize"
"""
GENERIC = [
    "id,when,months,x",  # 1 header
    "",  # 2 empty
    "C1,2021-01-01,3,1",  # 3 row 1
    "",  # 4 empty
    "C2,2021-02-30,4,2",  # 5 row 2: impossible date
    "C3,2021-01-03,5,zz",  # 6 row 3: not an integer
    "",  # 7 empty
    "",  # 8 empty
    "C1,2021-01-04,6,1",  # 9 row 4: C1 again (first at line 3)
    "C5,2021-01-05,7,1,extra",  # 10 row 5: a field more (skipped)
]


def _spec(tmp_path: Path) -> Path:
    spec = tmp_path / "g.toml"
    spec.write_text(GENERIC_SPEC, encoding="utf-8")
    return spec


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_generic_validate_names_the_lines_after_empty_ones(tmp_path: Path, newline: str) -> None:
    path = write_lines(tmp_path / "g.csv", GENERIC, newline)
    result = _run("validate", path, "--features", _spec(tmp_path))
    assert result.exit_code == 1, result.output
    assert result.output.splitlines() == [  # (the file named as given, as the built-in does)
        f"{path}:5:when: impossible date '2021-02-30'",
        f"{path}:6:x: expected an integer, got 'zz'",
        f"{path}:9:id: duplicate id 'C1' (first at line 3)",
        f"{path}:10:-: expected 4 fields, got 5; row skipped",
        f"{path}: 4 rows, 0 without a target (months); 4 errors, 0 warnings",
    ]
    result = _run("validate", path, "--features", _spec(tmp_path), "--json")
    assert _problems(result.output) == [
        (2, 5, "when", "error"),
        (3, 6, "x", "error"),
        (4, 9, "id", "error"),
        (5, 10, None, "error"),
    ]


def test_generic_replay_names_the_lines_after_empty_ones(tmp_path: Path) -> None:
    spec = _spec(tmp_path)
    path = write_lines(tmp_path / "g.csv", GENERIC, "\r\n")
    result = _run("replay", path, "--features", spec, "--out", tmp_path / "out", "--quiet")
    assert result.exit_code == 1, result.output
    assert (
        f"error: {path}:5:when: impossible date '2021-02-30'"
        " (and 3 more errors; run `sentencing validate`)"
    ) in result.output
    dup = write_lines(tmp_path / "dup.csv", [*GENERIC[:4], "C1,2021-01-03,5,1"], "\r\n")  # 5 row 2
    result = _run("replay", dup, "--features", spec, "--out", tmp_path / "out", "--quiet")
    assert result.exit_code == 1, result.output
    assert f"error: {dup}:5:id: duplicate id 'C1' (first at line 3)" in result.output


def test_a_featurisers_error_names_the_line_after_empty_ones(tmp_path: Path) -> None:
    # the running statistics of x overflow at 1e200, on row 3: line 6
    lines = [
        "id,when,months,x",  # 1 header
        "A,2021-01-01,3,1",  # 2 row 1
        "",  # 3 empty
        "B,2021-01-02,4,2",  # 4 row 2
        "",  # 5 empty
        "C,2021-01-03,5,1e200",  # 6 row 3
    ]
    path = write_lines(tmp_path / "t.csv", lines)
    spec = tmp_path / "s.toml"
    spec.write_text(GENERIC_SPEC.replace('[columns.x]\ntype = "integer"\n', ""), encoding="utf-8")
    result = _run("replay", path, "--features", spec, "--out", tmp_path / "out", "--quiet")
    assert result.exit_code == 1, result.output
    assert f"error: {path}:6:x: standardising 'x': " in result.output


# ------------------------------------------------------------------------------ byte problems

#: A multi-line cell and an empty line come before the bad bytes put in the last record: row 2,
#: line 5 (``row + 1`` would say line 3, and the physical line minus 1 would say row 4).
BYTES = [
    "case_id,judgment_date,sentence_months,sentence_type,note",  # 1 header
    'A1,2020-01-01,12,fixed_term,"two',  # 2 row 1
    'lines"',  # 3
    "",  # 4 empty
    "A2,2020-01-02,3,fixed_term,{bad}",  # 5 row 2: the bad bytes
    "A3,2020-01-03,4,fixed_term,x",  # 6 row 3
]


def _bytes_table(tmp_path: Path, bad: bytes, newline: str = "\n") -> Path:
    path = tmp_path / "b.csv"
    text = newline.join(BYTES) + newline
    path.write_bytes(text.encode("utf-8").replace(b"{bad}", bad))
    return path


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
@pytest.mark.parametrize(
    ("bad", "column", "message"),
    [
        (b"x\xff", None, "undecodable bytes: not UTF-8 at byte offset"),
        (b"x\x00", None, "binary data (NUL byte at offset"),
        (b'"open', "note", "unterminated quoted field: the quote that opens it is never closed"),
    ],
)
def test_a_problem_in_the_bytes_gives_its_data_row_and_line(
    tmp_path: Path, newline: str, bad: bytes, column: str | None, message: str
) -> None:
    path = _bytes_table(tmp_path, bad, newline)
    if newline == "\r":  # (the quote scan finds a record's start by \n only: not the column)
        column = None
    result = _run("validate", path, "--json")
    assert result.exit_code == 1, result.output
    [found] = [p for p in json.loads(result.output)["problems"] if p["severity"] == "error"]
    assert (found["row"], found["line"], found["column"]) == (2, 5, column)
    assert found["message"].startswith(message)
    result = _run("validate", path)
    assert f"{path}:5:{column or '-'}: {message}" in result.output


def test_a_problem_in_the_bytes_of_a_generic_table(tmp_path: Path) -> None:
    path = _bytes_table(tmp_path, b'"open')
    spec = tmp_path / "s.toml"
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "case_id"\n'
        'date = "judgment_date"\ntarget = "sentence_months"\n',
        encoding="utf-8",
    )
    result = _run("validate", path, "--features", spec, "--json")
    assert result.exit_code == 1, result.output
    [found] = json.loads(result.stdout)["problems"]  # (a warning on stderr: no [features])
    assert (found["row"], found["line"], found["column"]) == (2, 5, "note")
    result = _run("replay", path, "--features", spec, "--out", tmp_path / "out", "--quiet")
    assert result.exit_code == 1, result.output
    assert f"error: {path}:5:note: unterminated quoted field" in result.output


def test_a_problem_in_the_bytes_of_the_header(tmp_path: Path) -> None:
    path = tmp_path / "h.csv"
    lines = [
        'case_id,judgment_date,sentence_months,"sentence',  # 1 header
        'type\x00"',  # 2 header: a NUL byte
        "A1,2020-01-01,12,fixed_term",  # 3 row 1
    ]
    write_lines(path, lines)
    result = _run("validate", path, "--json")
    assert result.exit_code == 1, result.output
    [found] = json.loads(result.output)["problems"]
    assert (found["row"], found["line"]) == (0, 0)  # (the header: printed "header")
    assert _run("validate", path).output.startswith(f"{path}:header:-: binary data (NUL byte")


def test_a_problem_in_the_bytes_of_a_non_utf8_table(tmp_path: Path) -> None:
    path = tmp_path / "gb.csv"
    lines = [
        "case_id,judgment_date,sentence_months,province",  # 1 header
        'A1,2020-01-01,12,"河',  # 2 row 1
        '南"',  # 3
        "",  # 4 empty
        "A2,2020-01-02,3,河北\x00",  # 5 row 2: a NUL byte
    ]
    write_lines(path, lines, "\r\n", "gb18030")
    result = _run("validate", path, "--encoding", "gb18030", "--json")
    assert result.exit_code == 1, result.output
    [found] = json.loads(result.output)["problems"]
    assert (found["row"], found["line"]) == (2, 5)
