"""Hostile case tables: each fails with one line naming file, row and column, writes nothing.

The data-layer cases of the hostile-input suite of issues #14 and #15 (JSON Lines nested too
deeply, numbers of thousands of digits, lone surrogates; Parquet list and struct columns; CSV rows
larger than Arrow's read block; implausible dates), run on the split reader (data/readers.py,
data/coerce.py, data/validate.py) and the one-pass stream.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data import readers
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.readers import raw_batches
from sentencing_cli.data.validate import validate_cases

runner = CliRunner()
N_ROWS = 30
DEEP = "[" * 5000 + "]" * 5000


def _records() -> list[dict[str, str]]:
    with (sample_dir() / "cases.csv").open(encoding="utf-8") as fh:
        return [r for _, r in zip(range(N_ROWS), csv.DictReader(fh), strict=False)]


def _csv(path: Path, records: list[dict[str, str]]) -> Path:
    with path.open("w", encoding="utf-8", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(records[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(records)
    return path


def _jsonl(path: Path, first_line: str) -> Path:
    rest = [json.dumps(r) for r in _records()[1:]]
    path.write_text("\n".join([first_line, *rest]) + "\n", encoding="utf-8")
    return path


def _with(record: dict[str, str], key: str, raw_json: str) -> str:
    """``record`` as a JSON line whose ``key`` holds ``raw_json`` verbatim."""
    text = json.dumps({k: v for k, v in record.items() if k != key})
    return text[:-1] + f', "{key}": {raw_json}}}'


def _parquet(path: Path, column: str, values: pa.Array) -> Path:
    recs = _records()
    cols = {k: pa.array([r[k] for r in recs]) for k in recs[0]}
    cols[column] = values
    pq.write_table(pa.table(cols), path)
    return path


def _cells(**changes: str) -> Callable[[Path], Path]:
    def make(d: Path) -> Path:
        recs = _records()
        recs[4] = {**recs[4], **changes}
        return _csv(d / "cases.csv", recs)

    return make


CASES: list[tuple[str, Callable[[Path], Path], str]] = [
    (
        "jsonl-deep",
        lambda d: _jsonl(d / "c.jsonl", _with(_records()[0], "province", DEEP)),
        "c.jsonl:1:-: not valid JSON: values nested too deeply",
    ),
    (
        "jsonl-huge-integer",
        lambda d: _jsonl(d / "c.jsonl", _with(_records()[0], "victims_minor", "9" * 5000)),
        "c.jsonl:1:-: not valid JSON: a number with more than",
    ),
    (
        "jsonl-lone-surrogate",
        lambda d: _jsonl(d / "c.jsonl", _with(_records()[0], "province", '"\\ud800"')),
        "c.jsonl:1:province: invalid text: a lone surrogate escape (\\ud800)",
    ),
    (
        "jsonl-empty-first-record",
        lambda d: _jsonl(d / "c.jsonl", "{}"),
        "c.jsonl:header:case_id: missing required column",
    ),
    (
        "parquet-list-column",
        lambda d: _parquet(d / "c.parquet", "province", pa.array([["a"]] * N_ROWS)),
        "c.parquet:1:province: expected a string, got a value of type list<element: string>",
    ),
    (
        "parquet-struct-months",
        lambda d: _parquet(d / "c.parquet", "sentence_months", pa.array([{"m": 1.0}] * N_ROWS)),
        "c.parquet:1:sentence_months: expected a number, got a value of type struct<m: double>",
    ),
    (
        "csv-months-1e308",
        _cells(sentence_months="1e308"),
        "cases.csv:6:sentence_months: must be <= 1200, got 1e+308",
    ),
    ("csv-bad-date", _cells(judgment_date="2023-02-30"), "impossible date '2023-02-30'"),
    ("csv-duplicate-id", _cells(case_id="SYN-000000001"), "duplicate case_id"),
]


@pytest.mark.parametrize(("name", "make", "fragment"), CASES, ids=[c[0] for c in CASES])
def test_hostile_table_fails_in_one_line_and_writes_nothing(
    tmp_path: Path, name: str, make: Callable[[Path], Path], fragment: str
) -> None:
    src = make(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    result = runner.invoke(app, ["replay", str(src), "--out", str(tmp_path / "out"), "--quiet"])
    assert result.exit_code == 1, (name, result.output)
    assert fragment in result.output, result.output
    assert "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_a_csv_row_larger_than_the_read_block_is_read(tmp_path: Path) -> None:
    """Arrow's reader fails on a row much larger than its block ("straddling object"): the block
    grows and the rows already read are skipped, without reporting a bad row twice."""
    recs = _records()
    recs[2] = {**recs[2], "province": "x" * (9 << 20)}  # more than twice the 4 MiB block
    path = _csv(tmp_path / "cases.csv", recs)
    lines = path.read_text(encoding="utf-8").splitlines()
    lines.insert(2, "only,three,fields")  # data row 2: skipped, reported once
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    report = validate_cases(path)
    errors = [str(p) for p in report.problems if p.severity == "error"]
    assert errors == [f"{path}:3:-: expected 30 fields, got 3; row skipped"]  # line 3 of the file
    rows = np.concatenate([r for _, r, _ in raw_batches(path, batch_size=7)])
    assert rows.tolist() == [1, *range(3, N_ROWS + 2)]  # true data-row numbers after the skip
    provinces = next(t.column("province").to_pylist() for t, _, _ in raw_batches(path, 1000))
    assert len(provinces[2]) == 9 << 20


def test_a_csv_row_beyond_the_largest_block_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(readers, "_CSV_BLOCK_MAX", readers._CSV_BLOCK)  # no growing
    recs = _records()
    recs[3] = {**recs[3], "province": "x" * (9 << 20)}
    path = _csv(tmp_path / "cases.csv", recs)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 1
    assert "cases.csv:5:-: a row larger than 4 MiB, the largest CSV row accepted" in result.output


def test_dates_far_outside_a_courts_range_are_warned_about(tmp_path: Path) -> None:
    recs = _records()
    recs[0] = {**recs[0], "judgment_date": "0001-01-01"}
    recs[1] = {**recs[1], "judgment_date": "9999-12-31"}
    path = _csv(tmp_path / "cases.csv", recs)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 0  # warnings do not fail
    assert (
        "cases.csv:2:judgment_date: warning: date 0001-01-01 is outside the plausible range"
        " 1900-01-01 to 2100-12-31"
    ) in result.output
    assert "cases.csv:3:judgment_date: warning: date 9999-12-31 is outside" in result.output
