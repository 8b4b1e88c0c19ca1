"""Missing-value markers: R's ``NA``, Stata's ``.``, ``NULL``, ``N/A``, ``-``...

R's ``write.csv`` writes ``NA`` for a missing number, pandas writes an empty cell. Before
``[source] missing``, ``init`` profiled a numeric column with a few ``NA`` cells as text (a
categorical feature with ``NA`` among its levels, or a target refused as "not numeric"), silently;
a spec that declared it numeric made each ``NA`` an error. Now ``init`` notices a column that is
a number, a date or boolean but for such markers and writes ``missing = [...]`` into the spec's
``[source]``, naming the columns; every command then reads those cells as empty cells, exactly as
if the table had been written with empty cells (the tests compare the two tables' runs). Without
the option, a text cell ``NA`` stays text. The tables are made up by hand; the expected lines and
values are written out.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data.infer import starter_spec

runner = CliRunner()


def cli(*args: object) -> object:
    return runner.invoke(app, [str(a) for a in args])


#: A parole board's table as R's write.csv writes it: row names in a nameless first column,
#: strings quoted, NA unquoted for a missing value of any type.
R_PAROLE = """\
"","file_no","decided","months_inside","prior_terms","age","risk","drug","region"
"1","P-0101","2021-01-04",4,0,23.5,-0.8,TRUE,"Coast"
"2","P-0102","2021-01-06",12,NA,41,1.9,FALSE,"Valley"
"3","P-0103","2021-01-11",2,0,NA,-1.4,TRUE,"Coast"
"4","P-0104","2021-01-15",7,1,35.7,0.3,NA,"Hills"
"5","P-0105","2021-02-01",NA,5,52.3,2.6,FALSE,"Valley"
"6","P-0106","2021-02-03",3,0,28.9,NA,TRUE,NA
"7","P-0107","2021-02-17",9,2,44.1,1.1,TRUE,"Coast"
"8","P-0108","2021-03-01",1,0,21.6,-1.9,FALSE,"Valley"
"9","P-0109","2021-03-09",6,1,30.4,0,TRUE,"Hills"
"10","P-0110","2021-03-22",12,4,38.8,2.2,FALSE,"Coast"
"11","P-0111","2021-04-06",5,1,26,-0.2,TRUE,"Valley"
"12","P-0112","2021-04-19",NA,2,47.5,0.9,FALSE,"Hills"
"""


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _init(table: Path, target: str) -> tuple[Path, str]:
    spec = table.with_suffix(".toml")
    res = cli("init", table, "--target", target, "--out", spec, "--force", "-q")
    assert res.exit_code == 0, res.output
    return spec, spec.read_text(encoding="utf-8")


def _replay(table: Path, spec: Path, out: Path) -> list[dict[str, object]]:
    res = cli("replay", table, "--features", spec, "--out", out, "-q")
    assert res.exit_code == 0, res.output
    return pq.read_table(out / "predictions.parquet").to_pylist()


def test_init_reads_r_na_as_missing_and_says_where(tmp_path: Path) -> None:
    table = _write(tmp_path, "parole.csv", R_PAROLE)
    spec, text = _init(table, "months_inside")
    lines = text.splitlines()
    at = lines.index("[source]  # how the file is read")
    assert lines[at + 1 :] == [
        'missing = ["NA"]  # cells read as empty, in every column (docs/tables.md)',
        '# "NA" found in "months_inside" (2 cells), "prior_terms" (1 cell), "age" (1 cell),'
        ' "risk" (1 cell), "drug" (1 cell), "region" (1 cell)',
    ]
    raw = tomllib.loads(text)
    assert raw["source"] == {"missing": ["NA"]}
    assert raw["table"]["id"] == "file_no"
    assert raw["table"]["date"] == "decided"
    assert raw["table"]["target"] == "months_inside"
    assert raw["features"]["numeric"] == ["prior_terms", "age", "risk"]
    assert raw["features"]["flags"] == ["drug"]
    assert raw["features"]["categorical"] == ["region"]
    assert raw["features"]["max_levels"] == {"region": 5}  # Coast, Valley, Hills: NA is none
    assert 'type = "integer"  # inferred from 10 filled cells (2 "NA" read as empty)' in lines
    assert 'type = "number"  # inferred from 11 filled cells (1 "NA" read as empty)' in lines
    assert raw["columns"]["prior_terms"] == {"type": "integer", "minimum": 0}
    assert "# left out: column 1: no name in the header (a spec names its columns)" in lines

    check = cli("validate", table, "--features", spec)
    assert check.exit_code == 0, check.output
    assert "12 rows, 2 without a target (months_inside); 0 errors, 0 warnings" in check.output


def test_init_says_so_on_the_terminal(tmp_path: Path) -> None:
    table = _write(tmp_path, "parole.csv", R_PAROLE)
    res = cli("init", table, "--target", "months_inside", "--out", tmp_path / "p.toml")
    assert res.exit_code == 0, res.output
    assert res.output.splitlines()[-1] == (
        "  cells written 'NA' are read as empty, in every column ([source] missing)"
    )


def test_a_target_that_is_not_numeric_names_a_cell(tmp_path: Path) -> None:
    """A marker no list has (``n.a.``) leaves the column text; the refusal names the cell."""
    table = _write(tmp_path, "t.csv", "ref,y,x\nr1,3,1\nr2,n.a.,2\nr3,NA,3\nr4,5,4\n")
    res = cli("init", table, "--target", "y")
    assert res.exit_code == 1
    assert res.output.strip() == (
        f"error: {table}: the target 'y' must be numeric; its values look like string;"
        " 'n.a.' is not a number"
    )


def test_na_cells_run_exactly_as_empty_cells(tmp_path: Path) -> None:
    """The R table with ``missing = ["NA"]`` and the same table with empty cells (as pandas
    writes it), no option: the same predictions, the same cases not learned from."""
    r_table = _write(tmp_path, "parole.csv", R_PAROLE)
    spec, _ = _init(r_table, "months_inside")
    empty = tmp_path / "empty"
    empty.mkdir()
    blank = _write(empty, "parole.csv", R_PAROLE.replace(",NA", ","))
    plain = empty / "parole.toml"
    no_option = spec.read_text(encoding="utf-8").split("[source]")[0]
    plain.write_text(no_option, encoding="utf-8")
    with_na = _replay(r_table, spec, tmp_path / "run_na")
    with_empty = _replay(blank, plain, tmp_path / "run_empty")
    assert with_na == with_empty
    assert [r["case_id"] for r in with_na if not r["learned"]] == ["P-0105", "P-0112"]
    assert [r["by:region"] for r in with_na if r["case_id"] == "P-0106"] == [None]


def test_without_the_option_each_na_is_an_error_that_names_the_option(tmp_path: Path) -> None:
    table = _write(tmp_path, "parole.csv", R_PAROLE)
    spec = _write(
        tmp_path,
        "hand.toml",
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "file_no"\ndate = "decided"\n'
        'target = "months_inside"\n[features]\nnumeric = ["age"]\n',
    )
    res = cli("validate", table, "--features", spec)
    assert res.exit_code == 1
    hint = "; if 'NA' means missing, add missing = [\"NA\"] to the spec's [source] (it applies"
    hint += " to every column)"
    problems = [ln for ln in res.output.splitlines() if ln.startswith(f"{table}:")][:-1]
    assert problems == [  # (the last: the summary)
        f"{table}:4:age: expected a number, got 'NA'" + hint,
        f"{table}:6:months_inside: expected a number, got 'NA'" + hint,
        f"{table}:13:months_inside: expected a number, got 'NA'" + hint,
    ]


#: A Stata-style export: "." for a missing value, integer case ids, a 0/1 indicator.
STATA = """\
caseid,year,sentence_mo,priorfel,female,judge
1001,2015,36,2,0,J07
1002,2015,.,0,1,J03
1003,2016,24,.,0,J07
1004,2016,60,5,.,J11
1005,2016,12,0,1,J03
1006,2017,48,3,0,J11
1007,2017,30,1,1,J07
1008,2017,.,0,0,J03
"""


def test_init_reads_a_stata_dot_as_missing(tmp_path: Path) -> None:
    table = _write(tmp_path, "stata.csv", STATA)
    spec, text = _init(table, "sentence_mo")
    raw = tomllib.loads(text)
    assert raw["source"] == {"missing": ["."]}
    assert '# "." found in "sentence_mo" (2 cells), "priorfel" (1 cell), "female" (1 cell)' in (
        text.splitlines()
    )
    assert raw["table"]["id"] == "caseid"  # unique integers, every cell filled
    assert raw["features"]["numeric"] == ["year", "priorfel"]
    assert raw["features"]["flags"] == ["female"]
    check = cli("validate", table, "--features", spec)
    assert check.exit_code == 0, check.output
    assert "8 rows, 2 without a target (sentence_mo); 0 errors" in check.output


@pytest.mark.parametrize("column", ["caseid", "when"])
def test_a_missing_id_or_date_is_the_error_of_an_empty_one(tmp_path: Path, column: str) -> None:
    rows = ["caseid,when,sentence_mo", "1001,2015-03-02,36", "1002,2015-04-07,12"]
    rows += ["1003,2015-05-11,24"]
    marked = list(rows)
    marked[2] = "1002,.,12" if column == "when" else ".,2015-04-07,12"
    emptied = [r.replace(".,", ",") if r.startswith((".", "1002,.")) else r for r in marked]
    base = (
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "caseid"\ndate = "when"\n'
        'target = "sentence_mo"\n'
    )
    a = tmp_path / "a"
    b = tmp_path / "b"
    a.mkdir()
    b.mkdir()
    t1 = _write(a, "t.csv", "\n".join(marked) + "\n")
    t2 = _write(b, "t.csv", "\n".join(emptied) + "\n")
    s1 = _write(a, "s.toml", base + '[source]\nmissing = ["."]\n')
    s2 = _write(b, "s.toml", base)
    r1 = cli("validate", t1, "--features", s1)
    r2 = cli("validate", t2, "--features", s2)
    assert r1.exit_code == r2.exit_code == 1
    assert f"t.csv:3:{column}: empty value; the spec needs it" in r1.output
    strip = [ln for ln in r1.output.splitlines() if ln.startswith("t.csv:")]
    assert strip == [ln for ln in r2.output.splitlines() if ln.startswith("t.csv:")]


#: Cases of an international tribunal: "NA" is North America, a real value.
TRIBUNAL = """\
case,filed,years,counts,continent
T-01,2019-01-10,12,3,EU
T-02,2019-02-14,7,1,NA
T-03,2019-03-01,20,5,AS
T-04,2019-03-20,4,1,NA
T-05,2019-04-02,15,4,EU
T-06,2019-05-09,9,2,AS
"""


def test_a_text_na_is_a_value_without_the_option(tmp_path: Path) -> None:
    table = _write(tmp_path, "tribunal.csv", TRIBUNAL)
    spec, text = _init(table, "years")
    raw = tomllib.loads(text)
    assert "source" not in raw  # no numeric column needs "NA": it is left alone
    assert raw["features"]["categorical"] == ["continent"]
    assert "3 levels seen" in text
    preds = _replay(table, spec, tmp_path / "run")
    assert [r["by:continent"] for r in preds if r["case_id"] in ("T-02", "T-04")] == ["NA", "NA"]

    # the option applies to every column: with it, North America is an empty cell
    opted = _write(tmp_path, "opted.toml", text + '\n[source]\nmissing = ["NA"]\n')
    preds = _replay(table, opted, tmp_path / "run_opted")
    assert [r["by:continent"] for r in preds if r["case_id"] in ("T-02", "T-04")] == [None, None]


def test_markers_a_text_column_needs_are_not_written(tmp_path: Path) -> None:
    """``n.a`` is no common marker: the column is text, and its ``NA`` with it."""
    table = _write(
        tmp_path,
        "t.csv",
        "ref,y,x\nr1,3,1\nr2,4,NA\nr3,5,n.a\nr4,6,2\nr5,7,3\n",
    )
    _, text = _init(table, "y")
    raw = tomllib.loads(text)
    assert "source" not in raw
    assert raw["columns"]["x"] == {"type": "string"}
    assert raw["features"]["categorical"] == ["x"]
    assert "5 levels seen" in text  # NA counted as the text it is


def test_several_markers_and_a_column_of_markers_only(tmp_path: Path) -> None:
    table = _write(
        tmp_path,
        "t.csv",
        "ref,y,dose,notes,always_na\n"
        "r1,3,1.5,NULL,NA\nr2,NA,2.5,,NA\nr3,5,NULL,seen,NA\nr4,6,0.5,NULL,NA\nr5,7,3.0,-,NA\n",
    )
    _, text = _init(table, "y")
    raw = tomllib.loads(text)
    assert raw["source"]["missing"] == ["NA", "NULL"]  # "-" only in a text column: a value
    assert '# "NULL" found in "dose" (1 cell), "notes" (2 cells)' in text
    assert '# "NA" found in "y" (1 cell), "always_na" (5 cells)' in text
    assert '# left out: "always_na": every cell is empty' in text
    assert raw["features"]["numeric"] == ["dose"]


@pytest.mark.parametrize("batch", [1, 2, 5, 10_000])
def test_the_spec_is_the_same_whatever_the_batch(tmp_path: Path, batch: int) -> None:
    table = _write(tmp_path, "parole.csv", R_PAROLE)
    assert starter_spec(table, "months_inside", batch_size=batch) == starter_spec(
        table, "months_inside"
    )


def test_json_lines_strings_are_read_as_markers(tmp_path: Path) -> None:
    records = [
        {"id": "a", "day": "2020-01-02", "months": 10, "priors": 1},
        {"id": "b", "day": "2020-01-03", "months": "NA", "priors": "NA"},
        {"id": "c", "day": "2020-01-04", "months": 14, "priors": None},
        {"id": "d", "day": "2020-01-05", "months": 6, "priors": 3},
    ]
    table = _write(tmp_path, "t.jsonl", "".join(json.dumps(r) + "\n" for r in records))
    spec, text = _init(table, "months")
    assert tomllib.loads(text)["source"] == {"missing": ["NA"]}
    check = cli("validate", table, "--features", spec)
    assert check.exit_code == 0, check.output
    assert "4 rows, 1 without a target (months); 0 errors" in check.output


@pytest.mark.parametrize(
    ("source", "message"),
    [
        (
            'missing = "NA"',
            'source.missing must be a list of strings, e.g. ["NA", "."], got \'NA\'',
        ),
        ("missing = [1]", 'source.missing must be a list of strings, e.g. ["NA", "."], got [1]'),
        ('missing = [" NA"]', "source.missing: ' NA' has surrounding spaces; cells are compared"),
        (
            'missing = [""]',
            "source.missing: an empty marker (''); an empty cell is missing already",
        ),
        ('mising = ["NA"]', "unknown key source.mising (did you mean 'missing'?)"),
    ],
)
def test_a_bad_missing_option_is_one_line_naming_the_spec(
    tmp_path: Path, source: str, message: str
) -> None:
    table = _write(tmp_path, "t.csv", "y\n1\n2\n")
    spec = _write(
        tmp_path,
        "bad.toml",
        'spec_version = 2\nprofile = "generic"\n[table]\ntarget = "y"\norder = "row"\n'
        f"[source]\n{source}\n",
    )
    res = cli("validate", table, "--features", spec)
    assert res.exit_code != 0
    assert "Traceback" not in res.output
    (line,) = res.output.strip().splitlines()
    assert "bad.toml: " + message in line


def test_parquet_text_cells_are_compared_and_its_numbers_are_not(tmp_path: Path) -> None:
    import pyarrow as pa

    from sentencing_cli.data.features import load_feature_spec
    from sentencing_cli.data.generic import read_generic

    table = tmp_path / "t.parquet"
    pq.write_table(
        pa.table(
            {
                "ref": ["a", "b", "c", "d"],
                "y": [3.0, 4.0, 5.0, 6.0],
                "score": ["1.5", "NA", "-99", "2"],  # text: both markers are read as missing
                "code": pa.array([-99, 7, -99, 8], pa.int64()),  # numbers: -99 stays
                "court": pa.array(["N", "NA", "S", "N"]).dictionary_encode(),
            }
        ),
        table,
    )
    spec = _write(
        tmp_path,
        "s.toml",
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "ref"\ntarget = "y"\n'
        'order = "row"\n[features]\nnumeric = ["score", "code"]\ncategorical = ["court"]\n'
        '[source]\nmissing = ["NA", "-99"]\n',
    )
    got = read_generic(table, load_feature_spec(spec)).read_all()
    assert got.column("score").to_pylist() == [1.5, None, None, 2.0]
    assert got.column("code").to_pylist() == [-99.0, 7.0, -99.0, 8.0]
    assert got.column("court").to_pylist() == ["N", None, "S", "N"]
