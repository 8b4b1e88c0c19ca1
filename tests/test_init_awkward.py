"""``sentencing init`` on awkward tables: its spec validates on the table it was made from.

Each table is one a tester found init wrong on: Parquet list, struct and map columns and
integers past 2**53 (tracebacks), integer case numbers in a CSV (never the id, a feature the
reader refused past 2**53), a 0.0/1.0 column (a flag the reader refuses), a column without a
name (a spec that did not load), semicolon-separated files and rows of the wrong width
(misleading errors). The expected spec lines and messages are written out by hand; every spec
init writes is then checked with ``sentencing validate`` (0 errors), every refusal is one line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app

runner = CliRunner()

BASE = {
    "id": ["a", "b", "c"],
    "when": ["2021-01-01", "2021-01-02", "2021-01-03"],
    "months": [1.0, 2.0, 3.0],
    "x": [1, 2, 3],
}


def init_spec(path: Path, target: str = "months") -> list[str]:
    """The lines of init's spec for ``path``, after checking that it validates on ``path``."""
    spec = path.with_suffix(".toml")
    res = runner.invoke(app, ["init", str(path), "--target", target, "--out", str(spec), "--force"])
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.output
    check = runner.invoke(app, ["validate", str(path), "--features", str(spec)])
    assert check.exit_code == 0, check.output
    assert " 0 errors" in check.output, check.output
    return spec.read_text(encoding="utf-8").splitlines()


def init_error(path: Path, target: str = "months") -> str:
    """init's one-line error for ``path`` (a non-zero exit, no traceback)."""
    res = runner.invoke(app, ["init", str(path), "--target", target])
    assert res.exit_code != 0, res.output
    assert "Traceback" not in res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    return lines[0]


# ------------------------------------------------------------------ 4: nested and binary Parquet
@pytest.mark.parametrize(
    ("column", "note"),
    [
        (pa.array([["p"], [], ["q", "r"]]), "nested column (list<element: string>): not usable"),
        (
            pa.array([[1], [2, 3], None], pa.large_list(pa.int64())),
            "nested column (large_list<element: int64>): not usable",
        ),
        (
            pa.array([[1, 2], [3, 4], [5, 6]], pa.list_(pa.int64(), 2)),
            "nested column (fixed_size_list<element: int64>[2]): not usable",
        ),
        (
            pa.array([{"a": 1}, {"a": 2}, None]),
            "nested column (struct<a: int64>): not usable",
        ),
        (
            pa.array([[("k", 1)], [], None], pa.map_(pa.string(), pa.int64())),
            "nested column (map<string, int64 ('tags')>): not usable",
        ),
        (
            pa.array([b"p", b"\xff", b"q"]),
            "binary cells that are not text (Invalid UTF8 payload): not usable",
        ),
    ],
)
def test_columns_the_reader_cannot_read_are_left_out(
    tmp_path: Path, column: pa.Array, note: str
) -> None:
    """They were a traceback (``Unsupported cast from list<element: string> to utf8``). (The
    types as Parquet gives them back: a list's item is called ``element``, a map's field is
    named after the column.)"""
    path = tmp_path / "t.parquet"
    pq.write_table(pa.table({**BASE, "tags": column}), path)
    lines = init_spec(path)
    assert f'# left out: "tags": {note}' in lines
    assert 'numeric = ["x"]  # numeric features' in lines
    assert not any(line.startswith('[columns."tags"]') for line in lines)


def test_a_nested_target_is_refused_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "t.parquet"
    pq.write_table(pa.table({**BASE, "tags": pa.array([[1.0], [2.0], []])}), path)
    assert init_error(path, "tags") == (
        f"error: {path}: the target 'tags' must be numeric;"
        " nested column (list<element: double>): not usable"
    )


def test_binary_utf8_text_is_text(tmp_path: Path) -> None:
    """Binary cells that are UTF-8 (Parquet written without the string annotation) are read as
    strings by the reader: a categorical column."""
    path = tmp_path / "t.parquet"
    pq.write_table(pa.table({**BASE, "court": pa.array([b"N", b"S", b"N"])}), path)
    lines = init_spec(path)
    assert 'categorical = ["court"]  # one-hot, vocabulary grown online' in lines


# ------------------------------------------------------------------ 5 and 8: integers past 2**53
@pytest.mark.parametrize("arrow_type", [pa.int64(), pa.uint64()])
def test_parquet_integers_past_2_53_are_strings(tmp_path: Path, arrow_type: pa.DataType) -> None:
    """They were a traceback (``Integer value 9007199254740993 not in range``); the reader can
    read them only as text, so init calls them strings: ``big`` (3 values in 3 cells) a
    category, and a unique column past 2**53 in its second batch only, the id."""
    path = tmp_path / "t.parquet"
    big = pa.array([2**53 + 1, 5, 6], arrow_type)
    pq.write_table(pa.table({**BASE, "big": big}), path)
    lines = init_spec(path)
    assert '[columns."big"]  # declared so that a bad cell is an error' in lines
    assert 'type = "string"  # inferred from 3 filled cells' in lines
    assert 'categorical = ["big"]  # one-hot, vocabulary grown online' in lines
    n = 12
    case_no = pa.array([k if k < 6 else 2**53 + k for k in range(n)], arrow_type)
    table = {"case_no": case_no, "months": [float(k % 5) for k in range(n)]}
    pq.write_table(pa.table(table), path, row_group_size=6)
    lines = init_spec(path)
    assert 'id = "case_no"  # unique strings in every row: the case id' in lines
    assert lines[
        lines.index('[columns."case_no"]  # declared so that a bad cell is an error') + 1
    ] == ('type = "string"  # inferred from 12 filled cells')


def test_csv_integer_case_numbers_are_the_id(tmp_path: Path) -> None:
    """18-digit case numbers (past 2**53) were a numeric feature the reader refused on every
    row (``integer out of range``); small ones silently a feature. Both are the id now, as
    the same table in Parquet already gave."""
    path = tmp_path / "caseno.csv"
    rows = ["case_number,when,months,x"] + [
        f"{320102199001010000 + i * 7919},2021-01-{i + 1:02d},{i % 9 + 1},{i % 3}"
        for i in range(20)
    ]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    lines = init_spec(path)
    assert 'id = "case_number"  # unique strings in every row: the case id' in lines
    assert 'numeric = ["x"]  # numeric features' in lines
    rows = ["case_number,when,months,x"] + [
        f"{i + 1},2021-01-{i + 1:02d},{i % 9 + 1},{i % 3}" for i in range(20)
    ]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    lines = init_spec(path)
    assert 'id = "case_number"  # unique strings in every row: the case id' in lines
    assert 'numeric = ["x"]  # numeric features' in lines


def test_csv_integers_not_all_distinct_or_not_named_as_ids_stay_features(tmp_path: Path) -> None:
    """A repeated case number is no id; unique integers not named like one (``priors``) stay a
    numeric feature."""
    path = tmp_path / "t.csv"
    nos = [*range(1, 20), 1]
    rows = ["case_no,priors,months"] + [f"{k},{i + 5},{i % 9 + 1}" for i, k in enumerate(nos)]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    lines = init_spec(path)
    assert "# id = ...  # no column of unique strings: the 1-based row number is the id" in lines
    assert 'numeric = ["case_no", "priors"]  # numeric features' in lines


# ------------------------------------------------------------------ 9: 0.0/1.0 is not a flag
def test_a_zero_one_column_written_by_pandas_is_numeric(tmp_path: Path) -> None:
    """pandas writes a 0/1 column with an empty cell as 0.0/1.0, which the reader's boolean
    vocabulary refuses: init called it a flag, and validate refused every row. ``zo`` (0/1)
    and ``yn`` (yes/no) are still flags."""
    path = tmp_path / "pd.csv"
    n = 20
    pd.DataFrame(
        {
            "id": [f"F{i}" for i in range(n)],
            "when": [f"2021-01-{i + 1:02d}" for i in range(n)],
            "months": [i % 9 + 1 for i in range(n)],
            "weapon": [np.nan if i == 3 else float(i % 2) for i in range(n)],
            "zo": [i % 2 for i in range(n)],
            "yn": ["yes" if i % 3 else "no" for i in range(n)],
        }
    ).to_csv(path, index=False)
    lines = init_spec(path)
    assert 'numeric = ["weapon"]  # numeric features' in lines
    assert 'flags = ["zo", "yn"]  # 0/1 features (booleans)' in lines
    at = lines.index('[columns."weapon"]  # declared so that a bad cell is an error')
    assert lines[at + 1 : at + 3] == [
        'type = "integer"  # inferred from 19 filled cells',
        "minimum = 0  # every value seen is >= 0",
    ]


# ------------------------------------------------------------------ 14: columns without a name
def test_a_column_without_a_name_is_left_out(tmp_path: Path) -> None:
    """The spec did not load (``features.numeric must be a list of column names``)."""
    path = tmp_path / "noname.csv"
    path.write_text("id,when,months,\nA,2021-01-01,3,1\nB,2021-01-02,4,2\n", encoding="utf-8")
    lines = init_spec(path)
    assert "# left out: column 4: no name in the header (a spec names its columns)" in lines
    assert "numeric = []  # numeric features" in lines


def test_two_columns_without_a_name_are_named_in_the_error(tmp_path: Path) -> None:
    """(Was ``duplicate column '' in the header``.) The reader refuses the table too."""
    path = tmp_path / "t.csv"
    path.write_text("id,when,months,,\nA,2021-01-01,3,,\nB,2021-01-02,4,,\n", encoding="utf-8")
    assert (
        init_error(path)
        == f"error: {path}:header:-: columns 4, 5 have no name in the header: name them"
    )


# ------------------------------------------------------------------ 15: other separators, bad rows
@pytest.mark.parametrize(
    ("text", "word"),
    [
        ("id;when;months;x\nA;2021-01-01;3,5;1\nB;2021-01-02;4,0;2\n", "semicolon"),
        ("id;when;months;x\nA;2021-01-01;3;1\nB;2021-01-02;4;2\n", "semicolon"),
        ("id\twhen\tmonths\tx\nA\t2021-01-01\t3\t1\nB\t2021-01-02\t4\t2\n", "tab"),
    ],
)
def test_a_semicolon_or_tab_separated_file_is_named_so(
    tmp_path: Path, text: str, word: str
) -> None:
    """With decimal commas every row has two fields and init said ``the table has no data
    rows``; without, ``no column 'months' for --target``."""
    path = tmp_path / "t.csv"
    path.write_text(text, encoding="utf-8")
    header = text.splitlines()[0]
    assert init_error(path) == (
        f"error: {path}:header:-: looks like a {word}-separated file; only commas are read:"
        f" save it as comma-separated CSV (the header is one column, {header!r})"
    )


def test_rows_of_the_wrong_width_are_not_dropped_silently(tmp_path: Path) -> None:
    """The reader skips them; init profiled the rest as if they were not there. Line 3 (data
    row 2) has 5 fields, line 5 has 3."""
    path = tmp_path / "t.csv"
    path.write_text(
        "id,when,months,x\nA,2021-01-01,3,1\nB,2021-01-02,4,2,9\nC,2021-01-03,5,1\nD,2021-01-04,6\n",
        encoding="utf-8",
    )
    assert init_error(path) == (
        f"error: {path}:3:-: expected 4 fields, got 5"
        " (2 rows in all have the wrong number of fields: fix them first)"
    )
