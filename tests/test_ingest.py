"""Reading case tables: formats, replay order, streaming, round trips, Chinese headers."""

from __future__ import annotations

import csv
import hashlib
import json
from datetime import date, timedelta
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sentencing_cli.data.coerce import canonical_arrow_schema
from sentencing_cli.data.features import Featuriser, load_feature_spec
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.stream import read_cases
from sentencing_cli.data.validate import validate_cases
from sentencing_cli.data.writer import write_table
from sentencing_cli.errors import DataError
from tests.conftest import write_csv

SAMPLE = sample_dir() / "cases.csv"


def test_sample_streams_in_replay_order() -> None:
    stream = read_cases(SAMPLE, batch_size=1500)
    tables = list(stream)
    assert [t.num_rows for t in tables] == [1500, 1500, 1500, 500]
    assert stream.n_rows == 5000
    assert stream.sorted_on_disk
    assert stream.source_sha256 == hashlib.sha256(SAMPLE.read_bytes()).hexdigest()
    whole = pa.concat_tables(tables)
    assert whole.schema == canonical_arrow_schema()
    assert whole.column("row").to_pylist() == list(range(1, 5001))
    assert stream.n_no_term == sum(v is None for v in whole.column("sentence_months").to_pylist())


def test_unsorted_input_is_sorted_by_date_then_case_id(tmp_path: Path) -> None:
    rows = [
        "B,2020-01-02,12,1,0,Henan,true",
        "A,2020-01-02,10,1,0,Henan,true",
        "C,2019-12-31,8,1,0,Henan,true",
        "C10,2020-01-02,8,1,0,Henan,true",
    ]
    stream = read_cases(write_csv(tmp_path / "c.csv", rows), batch_size=3)
    assert not stream.sorted_on_disk
    tables = list(stream)
    assert [t.num_rows for t in tables] == [3, 1]
    whole = pa.concat_tables(tables)
    assert whole.column("case_id").to_pylist() == ["C", "A", "B", "C10"]
    assert whole.column("row").to_pylist() == [3, 2, 1, 4]


def test_error_is_raised_at_the_first_bad_cell(tmp_path: Path, good_rows: list[str]) -> None:
    # One pass: the stream checks each batch as it reads it and raises at the first error,
    # naming it and counting the others (the replay writes into a staging folder).
    bad = [*good_rows, "A9,2023-02-29,12,1,0,Henan,true", "A10,2023-02-30,12,1,0,Henan,true"]
    path = write_csv(tmp_path / "cases.csv", bad)
    with pytest.raises(DataError) as info:
        list(read_cases(path))
    assert str(info.value) == (  # the path as given, the line an editor shows (header = 1)
        f"{path}:5:judgment_date: impossible date '2023-02-29'"
        " (and 1 more errors; run `sentencing validate`)"
    )


def test_csv_parquet_csv_round_trip(tmp_path: Path) -> None:
    original = read_cases(SAMPLE).read_all()
    write_table(original, tmp_path / "c.parquet")
    from_parquet = read_cases(tmp_path / "c.parquet").read_all()
    assert from_parquet.equals(original)
    write_table(from_parquet, tmp_path / "c.csv")
    assert read_cases(tmp_path / "c.csv").read_all().equals(original)
    write_table(from_parquet, tmp_path / "c.jsonl")
    assert read_cases(tmp_path / "c.jsonl").read_all().equals(original)


def test_jsonl_with_native_json_types(tmp_path: Path) -> None:
    recs = [
        {"case_id": "A", "judgment_date": "2020-01-01", "sentence_months": 14, "surrender": True},
        {"case_id": "B", "judgment_date": "2020-01-02", "sentence_months": None, "surrender": 0},
    ]
    path = tmp_path / "c.jsonl"
    path.write_text("\n".join(json.dumps(r) for r in recs) + "\n\n", encoding="utf-8")
    table = read_cases(path).read_all()
    assert table.column("sentence_months").to_pylist() == [14.0, None]
    assert table.column("surrender").to_pylist() == [True, False]


def test_parquet_native_types_and_type_errors(tmp_path: Path) -> None:
    t = pa.table(
        {
            "case_id": pa.array([1, 2]),
            "judgment_date": pa.array([date(2020, 1, 1), date(2020, 1, 2)]),
            "sentence_months": pa.array([12.0, None]),
            "victims_minor": pa.array([1.0, 1.5]),
            "weapon": pa.array([True, None]),
        }
    )
    pq.write_table(t, tmp_path / "c.parquet")
    report = validate_cases(tmp_path / "c.parquet")
    assert [str(p) for p in report.problems if p.severity == "error"] == [
        f"{tmp_path / 'c.parquet'}:2:victims_minor: expected an integer, got 1.5"
    ]  # a Parquet file has rows, not lines: row 2


def test_chinese_header_file_validates_and_replays(tmp_path: Path) -> None:
    header = "案号,判决日期,刑期,轻伤人数,重伤人数,省份,自首,刑罚种类,缓刑"
    rows = [
        "(2020)豫0102刑初2号,2020-01-03,4,1,0,河南,否,拘役,是",
        "(2020)豫0102刑初1号,2020-01-02,40,0,1,河北,是,有期徒刑,否",
        "(2020)豫0102刑初3号,2020-01-04,,0,1,河南,是,无期徒刑,否",
    ]
    path = write_csv(tmp_path / "案件.csv", rows, header)
    assert validate_cases(path).ok
    spec = load_feature_spec(None)
    feat = Featuriser(spec)
    batches = [feat.transform(t) for t in read_cases(path, spec)]
    b = batches[0]
    assert b.case_id.tolist() == [
        "(2020)豫0102刑初1号",
        "(2020)豫0102刑初2号",
        "(2020)豫0102刑初3号",
    ]
    assert b.sentence_type.tolist() == ["fixed_term", "detention", "life"]
    np.testing.assert_array_equal(b.y, [40.0, 4.0, np.nan])
    assert b.learn.tolist() == [True, True, False]
    assert b.tier.tolist() == ["serious", "minor", "serious"]
    np.testing.assert_array_equal(b.lower, [36.0, 1.0, 36.0])
    assert "province=河北" in feat.names
    assert "province=河南" in feat.names


# ------------------------------------------------------------------ hypothesis: valid and broken

TRUE_SPELLINGS = ["true", "1", "yes", "TRUE", "是"]
FALSE_SPELLINGS = ["false", "0", "no", "False", "否", ""]
COLUMNS = [
    "case_id", "judgment_date", "sentence_months", "victims_minor", "victims_serious",
    "province", "surrender", "sentence_type",
]  # fmt: skip


@st.composite
def tables(draw: st.DrawFn) -> list[dict[str, str]]:
    ids = draw(
        st.lists(
            st.text(alphabet="ABCxyz019-号", min_size=1, max_size=5), min_size=1, max_size=25,
            unique=True,
        )
    )  # fmt: skip
    rows = []
    for cid in ids:
        kind = draw(st.sampled_from(["fixed_term", "detention", "life", "exempt", ""]))
        months = "" if kind in ("life", "exempt") else str(draw(st.integers(1, 36)))
        rows.append(
            {
                "case_id": cid,
                "judgment_date": str(date(2019, 1, 1) + timedelta(days=draw(st.integers(0, 2190)))),
                "sentence_months": months,
                "victims_minor": str(draw(st.integers(0, 4))),
                "victims_serious": "0",
                "province": draw(st.sampled_from(["Henan", "Hebei", "四川", ""])),
                "surrender": draw(st.sampled_from(TRUE_SPELLINGS + FALSE_SPELLINGS)),
                "sentence_type": kind,
            }
        )
    return rows


def _write(path: Path, rows: list[dict[str, str]]) -> Path:
    with path.open("w", encoding="utf-8", newline="") as fh:
        w = csv.DictWriter(fh, COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return path


SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@SETTINGS
@given(rows=tables())
def test_valid_tables_validate_and_replay_in_order(
    tmp_path: Path, rows: list[dict[str, str]]
) -> None:
    path = _write(tmp_path / "h.csv", rows)
    report = validate_cases(path)
    assert report.ok, [str(p) for p in report.problems]
    assert report.n_rows == len(rows)
    no_term = sum(r["sentence_type"] in ("life", "exempt") for r in rows)
    assert report.n_no_term == no_term
    table = read_cases(path, batch_size=7).read_all()
    keys = list(
        zip(
            table.column("judgment_date").to_pylist(),
            table.column("case_id").to_pylist(),
            strict=True,
        )
    )
    assert keys == sorted((date.fromisoformat(r["judgment_date"]), r["case_id"]) for r in rows)


YMD = "year-month-day: 2021-03-05, 2021/03/05, 2021.03.05 or 2021年3月5日"
CORRUPTIONS = [
    ("victims_minor", "-2", "must be >= 0, got -2"),
    ("victims_minor", "two", "expected an integer, got 'two'"),
    ("judgment_date", "2021-02-30", "impossible date '2021-02-30'"),
    ("judgment_date", "30.01.2021", "unparseable date '30.01.2021'; expected " + YMD),
    ("surrender", "perhaps", "expected a boolean (true|false/1|0/yes|no), got 'perhaps'"),
    ("sentence_months", "-1", "must be >= 0, got -1"),
]  # fmt: skip


@SETTINGS
@given(rows=tables(), data=st.data())
def test_broken_tables_report_the_exact_cell(
    tmp_path: Path, rows: list[dict[str, str]], data: st.DataObject
) -> None:
    i = data.draw(st.integers(0, len(rows) - 1))
    column, value, message = data.draw(st.sampled_from(CORRUPTIONS))
    rows[i][column] = value
    if column == "sentence_months":
        rows[i]["sentence_type"] = "fixed_term"
    report = validate_cases(_write(tmp_path / "h.csv", rows))
    errors = [str(p) for p in report.problems if p.severity == "error"]
    # data row i + 1 is line i + 2 of the file (after the header)
    assert errors == [f"{tmp_path / 'h.csv'}:{i + 2}:{column}: {message}"]
    with pytest.raises(DataError, match=r"h\.csv:"):
        list(read_cases(tmp_path / "h.csv"))


@SETTINGS
@given(rows=tables())
def test_round_trip_of_generated_tables(tmp_path: Path, rows: list[dict[str, str]]) -> None:
    # rows are renumbered: the files written are in replay order, the source may not be
    original = read_cases(_write(tmp_path / "h.csv", rows)).read_all().drop(["row"])
    write_table(original, tmp_path / "h.parquet")
    back = read_cases(tmp_path / "h.parquet").read_all().drop(["row"])
    assert back.equals(original)
    write_table(back, tmp_path / "h2.csv")
    assert read_cases(tmp_path / "h2.csv").read_all().drop(["row"]).equals(original)
