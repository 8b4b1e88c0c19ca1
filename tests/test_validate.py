"""``sentencing validate``: every problem type, its exact message and the exit code."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from tests.conftest import write_csv

runner = CliRunner()


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run in the test's folder, so that paths are given (and named back) as a user types them."""
    monkeypatch.chdir(tmp_path)


def _as_typed(arg: str) -> str:
    """A path under the current folder, as a user in it would type it (``c.csv``)."""
    here = str(Path.cwd())
    return os.path.relpath(arg) if arg.startswith(here + os.sep) else arg


def run(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, ["validate", *(_as_typed(str(a)) for a in args)])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    return result.exit_code, result.output


def first_line(output: str) -> str:
    return output.splitlines()[0]


def test_valid_table_exits_0(tmp_path: Path, good_rows: list[str]) -> None:
    code, out = run(str(write_csv(tmp_path / "c.csv", good_rows)))
    assert code == 0
    assert out.splitlines()[-1] == "c.csv: 3 rows, 1 without a month term; 0 errors, 1 warning"
    assert first_line(out) == (
        "c.csv:4:sentence_months: warning: no month term for a fixed_term sentence:"
        " predicted, not learned from"
    )


GOOD = "A9,2020-01-01,12,1,0,Henan,true"
CELL_ERRORS = [
    ("A9,2020-01-01,12,abc,0,Henan,true", "victims_minor", "expected an integer, got 'abc'"),
    ("A9,2020-01-01,12,1.5,0,Henan,true", "victims_minor", "expected an integer, got '1.5'"),
    ("A9,2020-01-01,x,1,0,Henan,true", "sentence_months", "expected a number, got 'x'"),
    ("A9,2020-01-01,inf,1,0,Henan,true", "sentence_months", "expected a finite number, got inf"),
    (
        "A9,01/02/2020,12,1,0,Henan,true",
        "judgment_date",
        "unparseable date '01/02/2020'; expected year-month-day: 2021-03-05, 2021/03/05,"
        " 2021.03.05 or 2021年3月5日",
    ),
    ("A9,2020/02/30,12,1,0,Henan,true", "judgment_date", "impossible date '2020/02/30'"),
    ("A9,2023-02-29,12,1,0,Henan,true", "judgment_date", "impossible date '2023-02-29'"),
    ("A9,2023-13-01,12,1,0,Henan,true", "judgment_date", "impossible date '2023-13-01'"),
    ("A9,,12,1,0,Henan,true", "judgment_date", "empty value; judgment_date is required"),
    (",2020-01-01,12,1,0,Henan,true", "case_id", "empty value; case_id is required"),
    ("A9,2020-01-01,12,-1,0,Henan,true", "victims_minor", "must be >= 0, got -1"),
    ("A9,2020-01-01,12,1e30,0,Henan,true", "victims_minor", "integer out of range, got '1e30'"),
    ("A9,2020-01-01,-3,1,0,Henan,true", "sentence_months", "must be >= 0, got -3"),
    (
        "A9,2020-01-01,12,1,0,Henan,maybe",
        "surrender",
        "expected a boolean (true|false/1|0/yes|no), got 'maybe'",
    ),
    ("A1,2020-01-05,12,1,0,Henan,true", "case_id", "duplicate case_id 'A1' (first at line 2)"),
    ("A9,2020-01-01,12,1,0,Henan", "-", "expected 7 fields, got 6; row skipped"),
]


@pytest.mark.parametrize(("row", "column", "message"), CELL_ERRORS)
def test_cell_errors(
    tmp_path: Path, good_rows: list[str], row: str, column: str, message: str
) -> None:
    code, out = run(str(write_csv(tmp_path / "c.csv", [*good_rows, row])))
    assert code == 1
    errors = [line for line in out.splitlines() if "warning" not in line]
    assert errors[0] == f"c.csv:5:{column}: {message}"


def test_rows_after_a_malformed_row_keep_their_numbers(tmp_path: Path) -> None:
    rows = ["A1,2020-01-01,12,1,0,Henan,true", "A2,2020-01-01", "A3,2020-02-30,12,1,0,Henan,true"]
    code, out = run(str(write_csv(tmp_path / "c.csv", rows)))
    assert code == 1
    assert out.splitlines()[:2] == [
        "c.csv:3:-: expected 7 fields, got 2; row skipped",
        "c.csv:4:judgment_date: impossible date '2020-02-30'",
    ]


def test_only_malformed_rows(tmp_path: Path) -> None:
    code, out = run(str(write_csv(tmp_path / "c.csv", ["A1,2020-01-01"])))
    assert code == 1
    assert out.splitlines()[:2] == [
        "c.csv:header:-: the table has no data rows",
        "c.csv:2:-: expected 7 fields, got 2; row skipped",
    ]


def test_missing_required_column(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "c.csv", ["A1,12"], header="case_id,sentence_months")
    code, out = run(str(path))
    assert code == 1
    assert first_line(out) == "c.csv:header:judgment_date: missing required column"


def _resaved(tmp_path: Path, sep: str, rows: int = 5) -> tuple[Path, str]:
    """The bundled sample's header and first rows, separated by ``sep`` (Excel's export in
    many locales); also a decimal comma in a row, which the reader sees as two fields."""
    sample = Path(__file__).resolve().parent.parent / "data" / "sample" / "cases.csv"
    lines = sample.read_text(encoding="utf-8").splitlines()[: rows + 1]
    lines = [line.replace(",", sep) for line in lines]
    lines[-1] = lines[-1].replace(".", ",", 1)
    path = tmp_path / "resaved.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path, lines[0]


@pytest.mark.parametrize(("sep", "word"), [(";", "semicolon"), ("\t", "tab")])
def test_a_semicolon_or_tab_separated_file_is_named_so(tmp_path: Path, sep: str, word: str) -> None:
    # it said which required columns the one column lacked (and counted its rows as cases
    # without a month term); now, as `init` does, what the file is
    path, header = _resaved(tmp_path, sep)
    assert header.startswith(f"case_id{sep}judgment_date{sep}sentence_months{sep}")
    code, out = run(str(path))
    assert code == 1
    assert out.splitlines() == [
        f"resaved.csv:header:-: looks like a {word}-separated file; only commas are read:"
        f" save it as comma-separated CSV (the header is one column, {header!r})",
        "resaved.csv: 0 rows, 0 without a month term; 1 error, 0 warnings",
    ]
    for command in ("replay", "run"):  # (the same reader)
        result = runner.invoke(app, [command, "resaved.csv", "--out", "r"])
        assert result.exit_code == 1
        assert result.stderr == f"error: {out.splitlines()[0]}\n"
        assert not (tmp_path / "r").exists()


def test_only_a_one_column_header_is_taken_for_another_separator(
    tmp_path: Path,
) -> None:
    path = tmp_path / "c.csv"
    path.write_text("case_id;note\nA1;x\n", encoding="utf-8")
    code, out = run(str(path), "--json")
    assert code == 1
    assert [p["message"] for p in json.loads(out)["problems"]] == [
        "looks like a semicolon-separated file; only commas are read: save it as"
        " comma-separated CSV (the header is one column, 'case_id;note')"
    ]
    two = tmp_path / "d.csv"  # two columns (one holding a semicolon): the columns it lacks
    two.write_text("case_id;note,other\nA1;x,y\n", encoding="utf-8")
    code, out = run(str(two))
    assert code == 1
    assert "d.csv:header:case_id: missing required column" in out.splitlines()


def test_unknown_column_is_a_warning(tmp_path: Path) -> None:
    header = "case_id,judgment_date,sentence_months,victim_minor"
    path = write_csv(tmp_path / "c.csv", ["A1,2020-01-01,12,x"], header)
    code, out = run(str(path))
    assert code == 0
    assert (
        first_line(out)
        == "c.csv:header:victim_minor: warning: column is not in the schema; ignored"
    )


def test_bounds_min_above_max(tmp_path: Path) -> None:
    header = "case_id,judgment_date,sentence_months,statutory_min_months,statutory_max_months"
    path = write_csv(
        tmp_path / "c.csv", ["A1,2020-01-01,12,1,36", "A2,2020-01-01,38,40,36"], header
    )
    code, out = run(str(path))
    assert code == 1
    assert first_line(out) == (
        "c.csv:3:statutory_min_months: lower bound 40 is not below the upper bound 36"
    )


NO_GROUND = (
    "; no ground for a term below the floor (surrender, accessory, attempt, age under 18 or 75+)"
)


def test_sentence_outside_bounds_is_a_warning(tmp_path: Path) -> None:
    rows = ["A1,2020-01-01,24,0,1,Henan,false", "A2,2020-01-02,40,1,0,Henan,false"]
    code, out = run(str(write_csv(tmp_path / "c.csv", rows)))
    assert code == 0
    assert out.splitlines()[:2] == [
        "c.csv:2:sentence_months: warning: 24 months is below the lower bound 36 (serious tier)"
        + NO_GROUND,
        "c.csv:3:sentence_months: warning: 40 months is above the upper bound 36 (minor tier)",
    ]


def test_year_month_day_dates_in_other_spellings(tmp_path: Path) -> None:
    """Chinese exports often write 2021/3/5 or 2021年3月5日: read as 2021-03-05."""
    from sentencing_cli.data.stream import read_cases

    rows = [
        "A1,2021/3/5,12,1,0,Henan,true",
        "A2,2021年3月6日,12,1,0,Henan,true",
        "A3,2021.03.07,12,1,0,Henan,true",
        "A4,2021-03-08,12,1,0,Henan,true",
    ]
    path = write_csv(tmp_path / "c.csv", rows)
    code, out = run(str(path))
    assert code == 0, out
    dates = read_cases(path).read_all().column("judgment_date").to_pylist()
    assert [d.isoformat() for d in dates] == [f"2021-03-0{d}" for d in (5, 6, 7, 8)]


def test_lawful_mitigation_below_the_floor_is_not_a_warning(tmp_path: Path) -> None:
    """Article 63(1): with a statutory ground (here surrender, or an offender aged 16) a serious
    case may be sentenced within the minor tier's range, a grave one within the serious tier's
    range [36, 120], not below it."""
    header = (
        "case_id,judgment_date,sentence_months,victims_serious,victims_dead,surrender,defendant_age"
    )
    rows = [
        "A1,2020-01-01,24,1,0,true,40",  # serious, surrender: 24 in [1, 36] is lawful
        "A2,2020-01-02,30,1,0,false,16",  # serious, minor offender: lawful
        "A3,2020-01-03,60,0,1,true,40",  # grave, surrender: 60 in [36, 120] is lawful
        "A4,2020-01-04,30,0,1,true,40",  # grave, surrender: 30 is below 36
        "A5,2020-01-05,30,1,0,false,40",  # serious, no ground
    ]
    code, out = run(str(write_csv(tmp_path / "c.csv", rows, header)))
    assert code == 0
    assert out.splitlines()[:2] == [
        "c.csv:5:sentence_months: warning: 30 months is below the lower bound 120 (grave tier);"
        " even mitigated, not below 36 (the next lower tier's floor)",
        "c.csv:6:sentence_months: warning: 30 months is below the lower bound 36 (serious tier)"
        + NO_GROUND,
    ]
    assert out.splitlines()[-1].endswith("0 errors, 2 warnings")


def test_generated_tables_have_no_warnings(tmp_path: Path) -> None:
    """The generator sentences below a floor only with a statutory ground, within the next lower
    tier's range: the check and the generator agree."""
    from sentencing_cli.data.generator import write_sample
    from sentencing_cli.data.validate import validate_cases

    path = tmp_path / "g.parquet"
    write_sample(path, 20_000, seed=3)
    report = validate_cases(path)
    assert (report.n_errors, report.n_warnings) == (0, 0), report.format(5)


def test_outside_statutory_bounds_names_the_column(tmp_path: Path) -> None:
    header = "case_id,judgment_date,sentence_months,statutory_min_months,statutory_max_months"
    path = write_csv(tmp_path / "c.csv", ["A1,2020-01-01,12,24,"], header)
    code, out = run(str(path))
    assert code == 0
    assert first_line(out) == (
        "c.csv:2:sentence_months: warning: 12 months is below the lower bound 24"
        " (statutory_min_months)" + NO_GROUND
    )


def test_life_and_exempt_are_counted_not_dropped(tmp_path: Path) -> None:
    header = "case_id,judgment_date,sentence_months,sentence_type,victims_dead"
    rows = ["A1,2020-01-01,,life,1", "A2,2020-01-02,,免予刑事处罚,0", "A3,2020-01-03,200,death,1"]
    code, out = run(str(write_csv(tmp_path / "c.csv", rows, header)))
    assert code == 0
    assert out.splitlines() == [
        "c.csv:4:sentence_months: warning: sentence_months 200 ignored for a death sentence",
        "c.csv: 3 rows, 3 without a month term; 0 errors, 1 warning",
    ]


def test_bad_enum(tmp_path: Path) -> None:
    header = "case_id,judgment_date,sentence_months,sentence_type"
    code, out = run(str(write_csv(tmp_path / "c.csv", ["A1,2020-01-01,3,prison"], header)))
    assert code == 1
    assert first_line(out) == (
        "c.csv:2:sentence_type: 'prison' is not one of fixed_term, detention, surveillance,"
        " life, death, exempt"
    )


def test_empty_table(tmp_path: Path) -> None:
    code, out = run(str(write_csv(tmp_path / "c.csv", [])))
    assert code == 1
    assert first_line(out) == "c.csv:header:-: the table has no data rows"


def test_zero_byte_file(tmp_path: Path) -> None:
    (tmp_path / "c.csv").write_bytes(b"")
    code, out = run(str(tmp_path / "c.csv"))
    assert code == 1
    assert first_line(out) == "c.csv:header:-: empty file: no header and no data rows"


def test_text_file_named_parquet(tmp_path: Path, good_rows: list[str]) -> None:
    path = write_csv(tmp_path / "c.parquet", good_rows)
    code, out = run(str(path))
    assert code == 1
    assert (
        first_line(out)
        == "c.parquet:header:-: not a Parquet file (the PAR1 magic bytes are missing)"
    )


def test_parquet_file_named_csv(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({"a": [1]}), tmp_path / "c.csv")
    code, out = run(str(tmp_path / "c.csv"))
    assert code == 1
    assert (
        first_line(out) == "c.csv:header:-: this is a Parquet file, not CSV; rename it to .parquet"
    )


def test_binary_file_named_csv(tmp_path: Path) -> None:
    (tmp_path / "c.csv").write_bytes(b"case_id\n\x00\x01\x02")
    code, out = run(str(tmp_path / "c.csv"))
    assert code == 1
    assert first_line(out) == "c.csv:2:-: binary data (NUL byte at offset 8), not csv"


def test_undecodable_bytes(tmp_path: Path, good_rows: list[str]) -> None:
    path = write_csv(tmp_path / "c.csv", good_rows)
    path.write_bytes(path.read_bytes() + "A4,2020-01-03,5,1,0,Hen\xe4n,true\n".encode("latin-1"))
    code, out = run(str(path))
    assert code == 1
    offset = len(path.read_bytes().split(b"\xe4")[0])
    assert first_line(out) == (
        f"c.csv:5:-: undecodable bytes: not UTF-8 at byte offset {offset}; they decode as"
        " GB18030: if that is the file's encoding (or GBK), pass --encoding gb18030"
    )


def test_unknown_extension(tmp_path: Path) -> None:
    (tmp_path / "c.xlsx").write_bytes(b"PK")
    code, out = run(str(tmp_path / "c.xlsx"))
    assert code == 1
    assert first_line(out) == (
        "c.xlsx:header:-: unknown file type '.xlsx'; expected one of .csv, .jsonl, .ndjson,"
        " .parquet, .pq"
    )


def test_missing_file(tmp_path: Path) -> None:
    code, out = run(str(tmp_path / "nope.csv"))
    assert code == 1
    assert first_line(out) == "nope.csv:header:-: no such file"


def test_bad_jsonl(tmp_path: Path) -> None:
    (tmp_path / "c.jsonl").write_text(
        '{"case_id": "A", "judgment_date": "2020-01-01", "sentence_months": 3}\n[1, 2]\n',
        encoding="utf-8",
    )
    code, out = run(str(tmp_path / "c.jsonl"))
    assert code == 1
    assert first_line(out) == "c.jsonl:2:-: a JSON Lines record must be an object {...}"


def test_max_problems_and_count_of_the_rest(tmp_path: Path) -> None:
    rows = [f"A{i},2020-01-01,12,-1,0,Henan,true" for i in range(10)]
    code, out = run(str(write_csv(tmp_path / "c.csv", rows)), "--max-problems", "3")
    assert code == 1
    lines = out.splitlines()
    assert lines[3] == "... and 7 more problems"
    assert lines[4] == "c.csv: 10 rows, 0 without a month term; 10 errors, 0 warnings"


def test_json_report(tmp_path: Path, good_rows: list[str]) -> None:
    rows = [*good_rows, "A9,2023-02-29,12,1,0,Henan,true"]
    code, out = run(str(write_csv(tmp_path / "c.csv", rows)), "--json", "--max-problems", "1")
    assert code == 1
    report = json.loads(out)
    assert report["valid"] is False
    assert (report["n_rows"], report["n_no_term"], report["n_errors"]) == (4, 1, 1)
    assert report["problems"] == [
        {
            "row": 3,
            "line": 4,
            "column": "sentence_months",
            "severity": "warning",
            "message": "no month term for a fixed_term sentence: predicted, not learned from",
        }
    ]
    assert report["n_problems_not_shown"] == 1


#: SHA-256 of the files below (``printf ... | sha256sum``).
SEMICOLONS = b"case_id;note\nA1;x\n"
SEMICOLONS_SHA = "9f19275c5423e16466cc77740bb412d8f83eb0a6715739af0388ff47f6913274"
NUL = b"case_id\n\x00\x01\x02"
NUL_SHA = "c79e42a5323ea1f3926e88eeaf5b864d3d028c106b64c61a2f5d2b5c1b455f76"
EMPTY_SHA = "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
NOT_OBJECTS = b"[1, 2]\n"
NOT_OBJECTS_SHA = "1fb3ffcf3df89e31f56932d4a64a23eede8a2f6707898bf14d1fc42a78286868"
GENERIC = 'spec_version = 2\nprofile = "generic"\n[table]\norder = "row"\ntarget = "days"\n'


@pytest.mark.parametrize(
    ("name", "content", "sha"),
    [
        ("c.csv", SEMICOLONS, SEMICOLONS_SHA),  # found once the file was hashed
        ("c.csv", NUL, NUL_SHA),  # found while it was hashed
        ("c.csv", b"", EMPTY_SHA),
        ("c.jsonl", NOT_OBJECTS, NOT_OBJECTS_SHA),
    ],
)
@pytest.mark.parametrize("generic", [False, True])
def test_json_report_of_a_fatal_problem_gives_the_files_hash(
    tmp_path: Path, name: str, content: bytes, sha: str, generic: bool
) -> None:
    # it gave "sha256": "" although the file was hashed before the problem was found
    (tmp_path / name).write_bytes(content)
    spec = ["--features", str(tmp_path / "g.toml")] if generic else []
    (tmp_path / "g.toml").write_text(GENERIC, encoding="utf-8")
    result = runner.invoke(app, ["validate", name, "--json", *spec])
    assert result.exit_code == 1
    report = json.loads(result.stdout)
    assert (report["valid"], report["n_errors"], report["sha256"]) == (False, 1, sha)


@pytest.mark.parametrize("generic", [False, True])
def test_json_report_of_a_file_that_cannot_be_read_has_no_hash(
    tmp_path: Path, generic: bool
) -> None:
    (tmp_path / "g.toml").write_text(GENERIC, encoding="utf-8")
    (tmp_path / "folder.csv").mkdir()
    spec = ["--features", "g.toml"] if generic else []
    for name in ("nope.csv", "folder.csv"):
        result = runner.invoke(app, ["validate", name, "--json", *spec])
        assert result.exit_code == 1
        report = json.loads(result.stdout)
        assert (report["problems"][0]["message"], report["sha256"]) == ("no such file", "")


def test_bom_csv_validates(tmp_path: Path, good_rows: list[str]) -> None:
    code, _ = run(str(write_csv(tmp_path / "c.csv", good_rows, bom=True)))
    assert code == 0


def test_chinese_headers_with_default_mapping(tmp_path: Path) -> None:
    header = "案号,判决日期,刑期,轻伤人数,省份,自首,刑罚种类"
    rows = [
        "(2020)豫0102刑初1号,2020-01-02,10,1,河南,是,有期徒刑",
        "(2020)豫0102刑初2号,2020-01-03,4,1,河南,否,拘役",
    ]
    code, out = run(str(write_csv(tmp_path / "c.csv", rows, header)))
    assert code == 0, out


def test_custom_mapping_spec(tmp_path: Path) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text(
        '[columns]\n"编号" = "case_id"\n"日期" = "judgment_date"\n"月" = "sentence_months"\n'
    )
    path = write_csv(tmp_path / "c.csv", ["X1,2021-05-06,7"], "编号,日期,月")
    code, out = run(str(path), "--features", str(spec))
    assert code == 0, out
    code, out = run(str(path))
    assert code == 1
    assert "c.csv:header:case_id: missing required column" in out


def test_bad_feature_spec(tmp_path: Path, good_rows: list[str]) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text('[features]\nflags = ["sentence_months"]\n')
    write_csv(tmp_path / "c.csv", good_rows)
    result = runner.invoke(app, ["validate", "c.csv", "--features", "spec.toml"])
    assert result.exit_code == 1
    assert result.output.startswith("error: spec.toml: flag 'sentence_months' is not one of")
    spec.write_text("[features\n")
    result = runner.invoke(app, ["validate", "c.csv", "--features", "spec.toml"])
    assert result.exit_code == 1
    assert result.output.startswith("error: spec.toml: invalid TOML:")


def test_corrupt_parquet(tmp_path: Path) -> None:
    (tmp_path / "c.parquet").write_bytes(b"PAR1" + b"\x00garbage" * 10 + b"PAR1")
    code, out = run(str(tmp_path / "c.parquet"))
    assert code == 1
    assert first_line(out).startswith("c.parquet:header:-: cannot read the Parquet file:")


# ------------------------------------------------------------------ never a traceback

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from sentencing_cli.data.schema import load_schema  # noqa: E402
from sentencing_cli.data.stream import read_cases  # noqa: E402
from sentencing_cli.data.validate import validate_cases  # noqa: E402

PREFIXES = [b"", b"case_id,judgment_date,sentence_months\n", b'{"case_id": "A"}\n', b"PAR1"]


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    prefix=st.sampled_from(PREFIXES),
    body=st.binary(max_size=200) | st.text(max_size=200).map(lambda t: t.encode("utf-8")),
    ext=st.sampled_from(["csv", "jsonl", "parquet"]),
)
def test_arbitrary_bytes_never_raise(tmp_path: Path, prefix: bytes, body: bytes, ext: str) -> None:
    path = tmp_path / f"f.{ext}"
    path.write_bytes(prefix + body)
    report = validate_cases(path)
    assert report.n_errors + report.n_warnings >= 0
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code in (0, 1)
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_csv_named_jsonl(tmp_path: Path, good_rows: list[str]) -> None:
    path = write_csv(tmp_path / "c.jsonl", good_rows)
    code, out = run(str(path))
    assert code == 1
    assert first_line(out) == "c.jsonl:1:-: not valid JSON: Expecting value (column 1)"


ALL_COLUMNS = list(load_schema().names)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    cells=st.lists(
        st.lists(st.text(max_size=6), min_size=len(ALL_COLUMNS), max_size=len(ALL_COLUMNS)),
        min_size=1,
        max_size=8,
    )
)
def test_arbitrary_cells_never_raise(tmp_path: Path, cells: list[list[str]]) -> None:
    path = tmp_path / "f.csv"
    with path.open("w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(ALL_COLUMNS)
        w.writerows(cells)
    report = validate_cases(path)
    if report.ok:
        assert sum(t.num_rows for t in read_cases(path)) == len(cells)


GB_TABLE = (
    "案号,判决日期,刑期,province,surrender\nA1,2021年3月5日,12,广东,是\nA2,2021/3/6,10,河南,否\n"
)


@pytest.mark.parametrize("encoding", ["gb18030", "gbk"])
def test_a_chinese_export_in_gb18030_or_gbk(tmp_path: Path, encoding: str) -> None:
    """Without --encoding the error says which one the bytes decode as; with it the table reads,
    Chinese headers mapped, dates in Chinese spelling, 是/否 flags."""
    from sentencing_cli.data.features import load_feature_spec, with_encoding
    from sentencing_cli.data.stream import read_cases

    path = tmp_path / "c.csv"
    path.write_bytes(GB_TABLE.encode(encoding))
    code, out = run(str(path))
    assert code == 1
    assert first_line(out) == (
        "c.csv:header:-: undecodable bytes: not UTF-8 at byte offset 0; they decode as"
        " GB18030: if that is the file's encoding (or GBK), pass --encoding gb18030"
    )
    code, out = run(str(path), "--encoding", encoding)
    assert code == 0, out
    spec = with_encoding(load_feature_spec(None), encoding)
    table = read_cases(path, spec).read_all()
    assert table.column("province").to_pylist() == ["广东", "河南"]
    assert table.column("surrender").to_pylist() == [True, False]
    assert [d.isoformat() for d in table.column("judgment_date").to_pylist()] == [
        "2021-03-05",
        "2021-03-06",
    ]


def test_an_unknown_encoding_is_one_line(tmp_path: Path, good_rows: list[str]) -> None:
    code, out = run(str(write_csv(tmp_path / "c.csv", good_rows)), "--encoding", "klingon")
    assert code == 1
    assert out.strip() == (
        "error: --encoding: unknown text encoding 'klingon' (for example utf-8, gb18030, gbk, big5)"
    )
