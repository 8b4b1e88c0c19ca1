"""Problems in a CSV file whose quoted fields hold line breaks name the line an editor shows: the
line the record starts on, not ``row + 1``.

Each table is written as the list of its physical lines (``LINES[i]`` is line ``i + 1``), and
every expected line number is counted by hand from that list; the comments beside the lines say
which record starts where. A record with a multi-line cell comes before every problem, so that
``row + 1`` would name a line too small.
"""

from __future__ import annotations

import csv
import io
import json
import random
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data import sniff
from sentencing_cli.data.problems import Problem
from sentencing_cli.data.sniff import CsvLines, csv_quotes, scan_table
from sentencing_cli.data.validate import validate_cases
from tests.conftest import write_lines

runner = CliRunner()

#: The built-in profile's table: a header on two lines (a quoted column name holding a line
#: break, not in the schema: a warning), text cells of two and three lines, then an impossible
#: date, a number that is not one, a repeated case_id and an empty month term (a warning).
BUILT_IN = [
    'case_id,judgment_date,sentence_months,sentence_type,"case',  # 1 header
    'note"',  # 2 header
    'A1,2020-01-01,12,fixed_term,"first line',  # 3 row 1
    'second line"',  # 4
    'A2,2020-01-02,3,fixed_term,"a',  # 5 row 2
    "b",  # 6
    'c"',  # 7
    "A3,2020-02-30,4,fixed_term,plain",  # 8 row 3: impossible date
    'A4,2020-01-04,abc,fixed_term,"x',  # 9 row 4: not a number (so: no month term)
    'y"',  # 10
    "A1,2020-01-05,5,fixed_term,dup",  # 11 row 5: A1 again (first at line 3)
    'A6,2020-01-06,,fixed_term,"no',  # 12 row 6: no month term (a warning)
    'term"',  # 13
]
NO_TERM = "no month term for a fixed_term sentence: predicted, not learned from"


def _run(*args: object) -> object:
    return runner.invoke(app, [str(a) for a in args])


# ------------------------------------------------------------------------------ the line map


def test_the_line_map_counts_every_kind_of_line_break(tmp_path: Path) -> None:
    data = (
        b'\xef\xbb\xbf"id\nx",note\r\n'  # 1-2 the header (after a byte-order mark)
        b'a,"one\r\ntwo\r\nthree"\r\n'  # 3-5 row 1
        b"\r\n"  # 6 a blank line: no record (Arrow skips it)
        b"b,plain\r"  # 7 row 2, ended by a lone \r
        b'c,"x\ry"\n'  # 8-9 row 3 (a lone \r in a quoted field is a line break too)
        b"d,last"  # 10 row 4, without a line end
    )
    path = tmp_path / "c.csv"
    path.write_bytes(data)
    lines = csv_quotes(path).lines
    assert lines is not None
    assert [lines.line(r) for r in (1, 2, 3, 4)] == [3, 7, 8, 10]
    assert lines.line(0) == 0  # the header
    fresh = CsvLines(path)  # asked out of order, from a fresh scan
    assert [fresh.line(r) for r in (3, 1, 4, 2)] == [8, 3, 10, 7]


def test_the_line_map_is_found_in_small_pieces_as_well(tmp_path: Path, monkeypatch) -> None:
    # chunks of a few bytes: a record, a quoted field, a \r\n cut anywhere
    path = write_lines(tmp_path / "c.csv", BUILT_IN, "\r\n")
    for size in (1, 2, 3, 7):
        monkeypatch.setattr(sniff, "_CHUNK", size)
        lines = CsvLines(path)
        assert [lines.line(r) for r in range(1, 7)] == [3, 5, 8, 9, 11, 12], size


def test_the_line_map_agrees_with_pythons_csv_module(tmp_path: Path, monkeypatch) -> None:
    """Random CSV text of quotes, separators and line breaks: the lines where the records start
    (blank lines are no records) as Python's csv module finds them."""
    rng = random.Random(20240611)
    pieces = ["a", "中", ",", '"', '""', '"x\ny"', "\n", "\r", "\r\n", " "]
    path = tmp_path / "r.csv"
    for _ in range(300):
        text = "".join(rng.choice(pieces) for _ in range(rng.randint(0, 30)))
        reader = csv.reader(io.StringIO(text, newline=""))
        expected, end = [], 0
        for i, record in enumerate(reader):
            if i and record:
                expected.append(end + 1)
            end = reader.line_num
        encoding = rng.choice(["utf-8", "gb18030"])
        path.write_bytes(text.encode(encoding))
        monkeypatch.setattr(sniff, "_CHUNK", rng.choice([1, 3, 1 << 20]))
        lines = CsvLines(path, encoding)
        assert [lines.line(r) for r in range(1, len(expected) + 1)] == expected, repr(text)


def test_no_line_map_without_a_quoted_line_break(tmp_path: Path) -> None:
    path = tmp_path / "q.csv"
    path.write_text('a,b\n1,"x, ""y"""\n2,z\n', encoding="utf-8")
    assert scan_table(path)[1].lines is None
    assert csv_quotes(path).lines is None
    assert str(Problem(str(path), 2, "b", "bad")) == f"{path}:3:b: bad"


def test_reading_a_clean_table_scans_no_lines(tmp_path: Path, monkeypatch) -> None:
    """The line map is made only where a problem's line is asked for: a table with quoted line
    breaks and no errors is checked and replayed without it (here: it would raise)."""
    path = write_lines(tmp_path / "ok.csv", [*BUILT_IN[:7], 'A3,2020-01-03,,fixed_term,"p', 'q"'])

    def refuse(self: CsvLines, row: int) -> None:
        raise AssertionError(f"scanned for row {row}")

    monkeypatch.setattr(CsvLines, "_scan_to", refuse)
    report = validate_cases(path)
    assert report.ok
    assert [p.severity for p in report.problems] == ["warning", "warning"]  # (not printed)
    out = tmp_path / "out"
    result = _run("replay", path, "--out", out, "--quiet", "--algorithms", "mean")
    assert result.exit_code == 0, result.output
    assert out.is_dir()


# ------------------------------------------------------------------------------ built-in profile


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_validate_names_the_line_a_record_starts_on(tmp_path: Path, newline: str) -> None:
    path = write_lines(tmp_path / "c.csv", BUILT_IN, newline)
    result = _run("validate", path)
    assert result.exit_code == 1, result.output
    name = "case\\r\\nnote" if newline == "\r\n" else "case\\nnote"  # (printed escaped)
    assert result.output.splitlines() == [
        f"{path}:header:{name}: warning: column is not in the schema; ignored",
        f"{path}:8:judgment_date: impossible date '2020-02-30'",
        f"{path}:9:sentence_months: expected a number, got 'abc'",
        f"{path}:9:sentence_months: warning: {NO_TERM}",
        f"{path}:11:case_id: duplicate case_id 'A1' (first at line 3)",
        f"{path}:12:sentence_months: warning: {NO_TERM}",
        f"{path}: 6 rows, 2 without a month term; 3 errors, 3 warnings",
    ]


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_validate_json_gives_the_rows_and_their_lines(tmp_path: Path, newline: str) -> None:
    path = write_lines(tmp_path / "c.csv", BUILT_IN, newline)
    result = _run("validate", path, "--json")
    assert result.exit_code == 1, result.output
    report = json.loads(result.output)
    found = [(p["row"], p["line"], p["column"], p["severity"]) for p in report["problems"]]
    assert found == [
        (0, 0, f"case{newline}note", "warning"),
        (3, 8, "judgment_date", "error"),
        (4, 9, "sentence_months", "error"),
        (4, 9, "sentence_months", "warning"),
        (5, 11, "case_id", "error"),
        (6, 12, "sentence_months", "warning"),
    ]
    assert report["problems"][4]["message"] == "duplicate case_id 'A1' (first at line 3)"


def test_replay_names_the_line_of_the_first_error(tmp_path: Path) -> None:
    path = write_lines(tmp_path / "c.csv", BUILT_IN)
    out = tmp_path / "out"
    result = _run("replay", path, "--out", out, "--quiet")
    assert result.exit_code == 1, result.output
    assert (
        f"error: {path}:8:judgment_date: impossible date '2020-02-30'"
        " (and 2 more errors; run `sentencing validate`)"
    ) in result.output
    assert not out.exists()


def test_replay_names_the_lines_of_a_repeated_case_id(tmp_path: Path) -> None:
    # found by the key scan, before the first batch: both lines are named
    lines = [*BUILT_IN[:7], "A1,2020-01-05,5,fixed_term,dup"]  # 8 row 3: A1 again
    path = write_lines(tmp_path / "d.csv", lines, "\r\n")
    result = _run("replay", path, "--out", tmp_path / "out", "--quiet")
    assert result.exit_code == 1, result.output
    assert f"error: {path}:8:case_id: duplicate case_id 'A1' (first at line 3)" in result.output


def test_a_skipped_record_names_its_line(tmp_path: Path) -> None:
    lines = [*BUILT_IN[:7], "A3,2020-01-03,4,fixed_term,plain,extra"]  # 8 row 3: a field more
    path = write_lines(tmp_path / "s.csv", lines)
    result = _run("validate", path)
    assert result.exit_code == 1, result.output
    assert f"{path}:8:-: expected 5 fields, got 6; row skipped" in result.output


def test_a_non_utf8_file_maps_its_lines(tmp_path: Path) -> None:
    lines = [
        'case_id,judgment_date,sentence_months,province,"案情',  # 1 header
        '摘要"',  # 2 header
        'A1,2020-01-01,12,河南,"被告人自首，',  # 3 row 1
        "如实供述",  # 4
        '当庭认罪"',  # 5
        "A2,2020-01-02,十二,河北,无",  # 6 row 2: not a number
    ]
    path = write_lines(tmp_path / "gb.csv", lines, "\r\n", "gb18030")
    result = _run("validate", path, "--encoding", "gb18030", "--json")
    assert result.exit_code == 1, result.output
    problems = json.loads(result.output)["problems"]
    assert [(p["row"], p["line"], p["column"], p["message"]) for p in problems[1:2]] == [
        (2, 6, "sentence_months", "expected a number, got '十二'")
    ]


# ------------------------------------------------------------------------------ generic profile

GENERIC_CLEAN = [
    'id,when,months,x,"free',  # 1 header
    'text"',  # 2 header
    'C1,2021-01-01,3,1,"one',  # 3 row 1
    'two"',  # 4
    'C2,2021-01-02,4,2,"a',  # 5 row 2
    "b",  # 6
    "c",  # 7
    'd"',  # 8
    "C3,2021-01-03,5,1,plain",  # 9 row 3
]
GENERIC_BAD = [
    *GENERIC_CLEAN[:8],
    "C3,2021-02-30,5,1,plain",  # 9 row 3: impossible date
    'C4,2021-01-04,6,zz,"q',  # 10 row 4: not an integer
    'r"',  # 11
    "C1,2021-01-05,7,1,dup",  # 12 row 5: C1 again (first at line 3)
    'C6,2021-01-06,,1,"empty',  # 13 row 6: no target (pending: no problem)
    'target"',  # 14
    "C7,2021-01-07,8,1,2,extra",  # 15 row 7: a field more (skipped)
    'C8,2021-01-08,500,1,"big',  # 16 row 8: above the upper bound (a warning)
    'value"',  # 17
]


def _generic_spec(tmp_path: Path, newline: str = "\n") -> Path:
    """The spec ``sentencing init`` writes for the clean table, with an upper bound of 100
    (``newline``: the table's, also in the name of its column ``free text``)."""
    clean = write_lines(tmp_path / "clean.csv", GENERIC_CLEAN, newline)
    spec = tmp_path / "g.toml"
    result = _run("init", clean, "--target", "months", "--out", spec)
    assert result.exit_code == 0, result.output
    text = spec.read_text(encoding="utf-8")
    assert "\n# upper = 5 " in text
    spec.write_text(text.replace("\n# upper = 5 ", "\nupper = 100 #"), encoding="utf-8")
    return spec


def test_generic_validate_names_the_lines(tmp_path: Path) -> None:
    spec = _generic_spec(tmp_path)
    path = write_lines(tmp_path / "g.csv", GENERIC_BAD)
    result = _run("validate", path, "--features", spec)
    assert result.exit_code == 1, result.output
    assert result.output.splitlines() == [  # (every problem names the file as given)
        f"{path}:9:when: impossible date '2021-02-30'",
        f"{path}:10:x: expected an integer, got 'zz'",
        f"{path}:12:id: duplicate id 'C1' (first at line 3)",
        f"{path}:15:-: expected 5 fields, got 6; row skipped",
        f"{path}:16:months: warning: 500 months is above the upper bound 100",
        f"{path}: 7 rows, 1 without a target (months); 4 errors, 1 warning",
    ]
    result = _run("validate", path, "--features", spec, "--json")
    found = [(p["row"], p["line"], p["severity"]) for p in json.loads(result.output)["problems"]]
    errors = [(3, 9, "error"), (4, 10, "error"), (5, 12, "error"), (7, 15, "error")]
    assert found == [*errors, (8, 16, "warning")]


def test_generic_replay_and_init_name_the_lines(tmp_path: Path) -> None:
    spec = _generic_spec(tmp_path, "\r\n")
    path = write_lines(tmp_path / "g.csv", GENERIC_BAD, "\r\n")
    result = _run("replay", path, "--features", spec, "--out", tmp_path / "out", "--quiet")
    assert result.exit_code == 1, result.output
    assert (
        f"error: {path}:9:when: impossible date '2021-02-30'"
        " (and 3 more errors; run `sentencing validate`)"
    ) in result.output
    dup = write_lines(tmp_path / "dup.csv", [*GENERIC_CLEAN[:8], "C1,2021-01-03,5,1,dup"], "\r\n")
    result = _run("replay", dup, "--features", spec, "--out", tmp_path / "out", "--quiet")
    assert result.exit_code == 1, result.output
    assert f"error: {dup}:9:id: duplicate id 'C1' (first at line 3)" in result.output
    result = _run("init", path, "--target", "months", "--out", tmp_path / "new.toml")
    assert result.exit_code == 1, result.output
    assert (
        f"error: {path}:15:-: expected 5 fields, got 6"
        " (1 row in all has the wrong number of fields: fix it first)"
    ) in result.output


def test_generic_non_utf8_spec_encoding(tmp_path: Path) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n[source]\nencoding = "gb18030"\n'
        '[table]\nid = "案号"\norder = "row"\ntarget = "刑期"\n'
        '[columns."刑期"]\ntype = "number"\n',
        encoding="utf-8",
    )
    lines = [
        '案号,刑期,"备注',  # 1 header
        '说明"',  # 2 header
        '甲1,12,"第一行',  # 3 row 1
        "第二行",  # 4
        '第三行"',  # 5
        "甲2,十二,无",  # 6 row 2: not a number
    ]
    path = write_lines(tmp_path / "gb.csv", lines, "\n", "gb18030")
    result = _run("validate", path, "--features", spec)
    assert result.exit_code == 1, result.output
    assert f"{path}:6:刑期: expected a number, got '十二'" in result.output.splitlines()


def test_a_featurisers_error_names_the_line(tmp_path: Path) -> None:
    # the running statistics of x overflow at 1e200, on row 3: line 6
    lines = [
        "id,when,months,x,note",  # 1 header
        'A,2021-01-01,3,1,"a',  # 2 row 1
        'b"',  # 3
        'B,2021-01-02,4,2,"c',  # 4 row 2
        'd"',  # 5
        "C,2021-01-03,5,1e200,e",  # 6 row 3
    ]
    path = write_lines(tmp_path / "t.csv", lines)
    spec = tmp_path / "s.toml"
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "id"\ndate = "when"\n'
        'target = "months"\n[features]\nnumeric = ["x"]\nscale = "standardize"\n',
        encoding="utf-8",
    )
    result = _run("replay", path, "--features", spec, "--out", tmp_path / "out", "--quiet")
    assert result.exit_code == 1, result.output
    assert f"error: {path}:6:x: standardising 'x': " in result.output
