"""The generic reader streams (issue #10): checked a batch at a time, never held whole in order.

Every expected message and order here is written out by hand from the table the test makes
(data row ``r`` of a CSV file is its line ``r + 1``; of a Parquet file, its row ``r``).
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data import generic
from sentencing_cli.data.generic import check_generic, read_generic, validate_generic
from sentencing_cli.data.spec import parse_generic_spec
from sentencing_cli.errors import DataError

runner = CliRunner()


def spec_of(**table: object) -> Any:
    extra = table.pop("extra", {})
    return parse_generic_spec(
        {"spec_version": 2, "profile": "generic", "table": dict(table), **extra}  # type: ignore[dict-item]
    )


def write_csv(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text("\n".join([header, *rows]) + "\n", encoding="utf-8")
    return path


def test_a_table_in_order_is_never_held_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # 40 rows in replay order, read 4 at a time: each batch must be yielded before the reader
    # is more than a couple of batches ahead (the parse thread reads one ahead)
    rows = [f"c{i:03d},2020-01-{1 + i // 2:02d},{i}" for i in range(40)]
    path = write_csv(tmp_path / "t.csv", "id,day,y", rows)
    spec = spec_of(id="id", date="day", target="y")
    read = {"full": 0}
    real = generic.raw_batches

    def counting(p: Any, batch_size: int, columns: list[str] | None = None, **kw: Any) -> Any:
        for item in real(p, batch_size, columns=columns, **kw):
            if columns is not None and len(columns) == 3:  # a batch of every used column
                read["full"] += 1
            yield item

    def never(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("a table in replay order was gathered whole")

    monkeypatch.setattr(generic, "raw_batches", counting)
    monkeypatch.setattr(generic, "_gathered", never)
    monkeypatch.setattr(generic, "_bucketed", never)
    stream = read_generic(path, spec, batch_size=4)
    assert stream.sorted_on_disk
    assert not hasattr(stream, "table")
    assert read["full"] == 0  # before the first batch, only the key columns were read
    seen = []
    for i, table in enumerate(stream):
        assert table.num_rows == 4
        assert read["full"] <= i + 3
        seen += table.column("y").to_pylist()
    assert seen == [float(i) for i in range(40)]
    assert read["full"] == 10


def test_duplicate_string_ids_across_batches_name_the_first(tmp_path: Path) -> None:
    rows = ["a,2020-01-01,1", "b,2020-01-02,2", "c,2020-01-03,3", "a,2020-01-04,4"]
    rows += ["d,2020-01-05,5", "b,2020-01-06,6", "a,2020-01-07,7"]
    path = write_csv(tmp_path / "t.csv", "id,day,y", rows)
    spec = spec_of(id="id", date="day", target="y")
    expected = [
        f"{path}:5:id: duplicate id 'a' (first at line 2)",
        f"{path}:7:id: duplicate id 'b' (first at line 3)",
        f"{path}:8:id: duplicate id 'a' (first at line 2)",
    ]
    for size in (1, 2, 3, 100):
        assert [str(p) for p in validate_generic(path, spec, batch_size=size).problems] == expected
        with pytest.raises(DataError) as info:
            read_generic(path, spec, batch_size=size)  # (known from the key columns: at once)
        assert str(info.value) == f"{expected[0]} (and 2 more errors; run `sentencing validate`)"


def test_duplicate_integer_ids_across_batches(tmp_path: Path) -> None:
    path = tmp_path / "t.parquet"
    days = pa.array(np.arange(6, dtype=np.int32) + 18000, pa.date32())
    ids = pa.array([4, 5, 6, 7, 5, 8])
    pq.write_table(pa.table({"n": ids, "day": days, "y": [1.0] * 6}), path)
    spec = spec_of(id="n", date="day", target="y", extra={"columns": {"n": {"type": "integer"}}})
    for size in (1, 2, 4):
        _s, found, _ = check_generic(path, spec, batch_size=size)
        assert [str(p) for p in found] == [f"{path}:5:n: duplicate id 5 (first at row 2)"]
        with pytest.raises(DataError) as info:
            read_generic(path, spec, batch_size=size)
        assert str(info.value) == f"{path}:5:n: duplicate id 5 (first at row 2)"
    ok = pa.array([4, 5, 6, 7, 9, 8])
    pq.write_table(pa.table({"n": ok, "day": days, "y": [1.0] * 6}), path)
    assert (
        read_generic(path, spec, batch_size=2).read_all().column("n").to_pylist() == ok.to_pylist()
    )


@pytest.mark.parametrize(
    ("rows", "order"),
    [
        # each batch of two in order, the boundary not: a date going back
        (["a,2020-01-01", "b,2020-01-02", "c,2020-01-01", "d,2020-01-03"], ["a", "c", "b", "d"]),
        # a tie on the date across the boundary, the id going back
        (["b,2020-01-01", "c,2020-01-02", "a,2020-01-02", "d,2020-01-03"], ["b", "a", "c", "d"]),
    ],
)
def test_an_order_violation_across_a_batch_boundary_is_sorted(
    tmp_path: Path, rows: list[str], order: list[str]
) -> None:
    path = write_csv(tmp_path / "t.csv", "id,day,y", [f"{r},{i}" for i, r in enumerate(rows)])
    spec = spec_of(id="id", date="day", target="y")
    stream = read_generic(path, spec, batch_size=2)
    assert not stream.sorted_on_disk
    tables = list(stream)
    assert [t.num_rows for t in tables] == [2, 2]
    assert pa.concat_tables(tables).column("id").to_pylist() == order
    assert validate_generic(path, spec, batch_size=2).sorted is False


def test_ties_without_an_id_keep_the_row_order(tmp_path: Path) -> None:
    rows = ["2020-01-02,1", "2020-01-01,2", "2020-01-02,3", "2020-01-01,4", "2020-01-01,5"]
    path = write_csv(tmp_path / "t.csv", "day,y", rows)
    stream = read_generic(path, spec_of(date="day", target="y"), batch_size=2)
    assert not stream.sorted_on_disk
    assert stream.read_all().column("y").to_pylist() == [2.0, 4.0, 5.0, 1.0, 3.0]


def test_problems_keep_their_order_within_a_row_and_across_batches(tmp_path: Path) -> None:
    # row 3 (line 4): a bad cell, a repeated id, then the bounds and the target below its lower
    # bound (cells, ids, rows: that order);
    # row 5: predict_at after the date; row 6: a target above its bound (a warning)
    rows = [
        "a,2020-01-01,2020-01-01,1,0,9,1",
        "b,2020-01-02,2020-01-01,2,0,9,1",
        "a,2020-01-03,2020-01-02,3,9,2,x",
        "c,2020-01-04,2020-01-04,4,0,9,1",
        "d,2020-01-05,2020-01-06,5,0,9,1",
        "e,2020-01-06,2020-01-06,12,0,9,1",
    ]
    path = write_csv(tmp_path / "t.csv", "id,day,at,y,lo,hi,x", rows)
    spec = spec_of(
        id="id",
        date="day",
        predict_at="at",
        target="y",
        extra={"features": {"numeric": ["x"]}, "bounds": {"lower": "lo", "upper": "hi"}},
    )
    expected = [
        f"{path}:4:x: expected a number, got 'x'",
        f"{path}:4:id: duplicate id 'a' (first at line 2)",
        f"{path}:4:lo: lower bound 9 is not below the upper bound 2",
        f"{path}:4:y: warning: 3 months is below the lower bound 9",
        f"{path}:6:at: predict_at 2020-01-06 is after the case's date 2020-01-05"
        " (its label would be known)",
        f"{path}:7:y: warning: 12 months is above the upper bound 9",
    ]
    for size in (1, 2, 4, 10):
        report = validate_generic(path, spec, batch_size=size)
        assert [str(p) for p in report.problems] == expected
        assert (report.n_errors, report.n_warnings) == (4, 2)
        with pytest.raises(DataError) as info:
            read_generic(path, spec, batch_size=size).read_all()
        assert str(info.value) == f"{expected[0]} (and 3 more errors; run `sentencing validate`)"


def test_a_fatal_problem_leaves_out_the_checks_across_rows(tmp_path: Path) -> None:
    # as before the reader streamed: a record that cannot be read ends the check, and the
    # duplicate ids and bounds are then not reported (only the cells read before it)
    recs = [
        {"id": f"j{k}", "day": "2020-01-01", "y": str(k), "lo": "1", "hi": "9"} for k in range(8)
    ]
    recs[2]["id"] = "j0"
    recs[3]["lo"] = "10"
    recs[4]["y"] = "bad"
    recs[7]["new"] = "1"
    path = tmp_path / "t.jsonl"
    path.write_text("\n".join(json.dumps(r) for r in recs) + "\n", encoding="utf-8")
    spec = spec_of(
        id="id", date="day", target="y", extra={"bounds": {"lower": "lo", "upper": "hi"}}
    )
    for size in (1, 3):
        found = [str(p) for p in check_generic(path, spec, batch_size=size)[1]]
        assert found[0] == f"{path}:5:y: expected a number, got 'bad'"  # (both: the path given)
        assert f"{path}:8:new: key 'new' is not in the first record" in found[1]
        assert len(found) == 2
    # one batch of 100: the record fails before any batch is coerced
    found = [str(p) for p in check_generic(path, spec, batch_size=100)[1]]
    assert len(found) == 1
    assert f"{path}:8:new: key 'new' is not in the first record" in found[0]


def test_a_replay_that_meets_an_error_late_leaves_nothing(tmp_path: Path) -> None:
    rows = [f"c{i:03d},2020-01-{1 + i // 4:02d},{i},1" for i in range(40)]
    rows[33] = "c033,2020-01-09,33,oops"
    path = write_csv(tmp_path / "t.csv", "id,day,y,x", rows)
    spec = tmp_path / "s.toml"
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "id"\ndate = "day"\ntarget = "y"\n'
        '[features]\nnumeric = ["x"]\n',
        encoding="utf-8",
    )
    out = tmp_path / "run"
    result = runner.invoke(
        app, ["replay", str(path), "--features", str(spec), "--out", str(out), "--batch-size", "4"]
    )
    assert result.exit_code != 0
    assert "t.csv:35:x: expected a number, got 'oops'" in result.output
    assert not out.exists() or not any(out.iterdir())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


def test_predict_times_are_every_distinct_day(tmp_path: Path) -> None:
    rows = ["a,2020-01-05,2020-01-03,1", "b,2020-01-06,2020-01-01,2", "c,2020-01-07,2020-01-03,3"]
    path = write_csv(tmp_path / "t.csv", "id,day,at,y", rows)
    stream = read_generic(path, spec_of(id="id", date="day", predict_at="at", target="y"), 2)
    assert stream.predict_times().tolist() == [
        np.datetime64("2020-01-01", "D").astype(object),
        np.datetime64("2020-01-03", "D").astype(object),
    ]


@pytest.mark.parametrize(
    ("bucket_rows", "max_buckets", "files"), [(6, 100, 8), (6, 3, 3), (1, 2, 2)]
)
def test_buckets_grow_instead_of_opening_more_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, bucket_rows: int, max_buckets: int, files: int
) -> None:
    # 47 rows out of order in batches of 3: buckets of 6 rows need 8 files; at most 3 (or 2)
    # files, the buckets hold 18 (or 24) rows, and the slices are the same
    from sentencing_cli.data import spill

    made: list[int] = []

    class Counted(spill.BatchSpill):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            made.append(1)

    monkeypatch.setattr(spill, "BatchSpill", Counted)
    order = np.random.default_rng(11).permutation(47)
    t = pa.table({"x": np.arange(47)})
    with contextlib.ExitStack() as stack:
        parts = (t.slice(i, 5) for i in range(0, 47, 5))
        slices = generic._bucketed(parts, order, 3, tmp_path, stack, bucket_rows, max_buckets)
        got = [s.column("x").to_pylist() for s in slices]
    assert got == [order[i : i + 3].tolist() for i in range(0, 47, 3)]
    assert len(made) == files
