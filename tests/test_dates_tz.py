"""Judgment dates are taken at the calendar date they are written in, never converted to UTC.

The cases sit around New Year, where a shift of one day moves a case across a year of the
by-year table: local midnight of 1 January 2020 east of UTC (+08:00) is still 31 December 2019 in
UTC, and 23:00 on 31 December 2019 west of UTC (-05:00) is already 1 January 2020 in UTC. The
expected dates are written by hand, as a court's export shows them.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.stream import read_cases
from sentencing_cli.errors import DataError

# (local wall time, zone): the calendar date as written is the date of the wall time
WALL = [
    (dt.datetime(2019, 12, 31, 0, 0), "+08:00"),
    (dt.datetime(2020, 1, 1, 0, 0), "+08:00"),  # 2019-12-31T16:00Z in UTC
    (dt.datetime(2020, 1, 1, 7, 59), "+08:00"),  # 2019-12-31T23:59Z
    (dt.datetime(2019, 12, 31, 23, 0), "-05:00"),  # 2020-01-01T04:00Z
    (dt.datetime(2019, 12, 31, 20, 0), "-10:00"),  # 2020-01-01T06:00Z
    (dt.datetime(2020, 1, 1, 0, 0), "+00:00"),
]
EXPECTED = [
    dt.date(2019, 12, 31),
    dt.date(2020, 1, 1),
    dt.date(2020, 1, 1),
    dt.date(2019, 12, 31),
    dt.date(2019, 12, 31),
    dt.date(2020, 1, 1),
]


def _rows(n: int) -> list[dict[str, str]]:
    with (sample_dir() / "cases.csv").open(encoding="utf-8") as fh:
        rows = [r for _, r in zip(range(n), csv.DictReader(fh), strict=False)]
    return [{**r, "case_id": f"C{i:02d}"} for i, r in enumerate(rows)]


def _table(dates: pa.Array) -> pa.Table:
    rows = _rows(len(dates))
    cols = {k: pa.array([r[k] for r in rows], pa.string()) for k in rows[0]}
    cols["judgment_date"] = dates
    return pa.table(cols)


def _zoned(offset: str) -> list[dt.datetime]:
    sign = 1 if offset[0] == "+" else -1
    hours, minutes = int(offset[1:3]), int(offset[4:6])
    tz = dt.timezone(sign * dt.timedelta(hours=hours, minutes=minutes))
    return [wall.replace(tzinfo=tz) for wall, _ in WALL]


def _dates_read(path: Path) -> list[dt.date]:
    table = read_cases(path).read_all()
    by_id = dict(
        zip(
            table.column("case_id").to_pylist(),
            table.column("judgment_date").to_pylist(),
            strict=True,
        )
    )
    return [by_id[f"C{i:02d}"] for i in range(len(WALL))]


def _iso(wall: dt.datetime, zone: str) -> str:
    return wall.strftime("%Y-%m-%dT%H:%M") + zone


@pytest.mark.parametrize("zone", ["+08:00", "-05:00", "-10:00", "+05:45"])
def test_parquet_timestamps_with_a_zone_keep_their_local_date(zone: str, tmp_path: Path) -> None:
    # every case written in one zone (the column type carries the zone)
    sign = 1 if zone[0] == "+" else -1
    shift = sign * dt.timedelta(hours=int(zone[1:3]), minutes=int(zone[4:6]))
    utc = [(wall - shift).replace(tzinfo=dt.UTC) for wall, _ in WALL]
    stamps = pa.array(utc, pa.timestamp("s", tz="UTC")).cast(pa.timestamp("s", tz=zone))
    path = tmp_path / "cases.parquet"
    pq.write_table(_table(stamps), path)
    assert _dates_read(path) == [wall.date() for wall, _ in WALL]


@pytest.mark.parametrize("unit", ["s", "ms", "us", "ns"])
def test_naive_timestamps_and_date32_keep_their_date(unit: str, tmp_path: Path) -> None:
    path = tmp_path / "naive.parquet"
    pq.write_table(_table(pa.array([wall for wall, _ in WALL], pa.timestamp(unit))), path)
    assert _dates_read(path) == [wall.date() for wall, _ in WALL]
    path = tmp_path / "date32.parquet"
    pq.write_table(_table(pa.array(EXPECTED, pa.date32())), path)
    assert _dates_read(path) == EXPECTED


def test_strings_with_zones_in_parquet_and_json_lines(tmp_path: Path) -> None:
    texts = [_iso(wall, zone) for wall, zone in WALL]
    texts[-1] = "2020-01-01T00:00:00Z"
    path = tmp_path / "strings.parquet"
    pq.write_table(_table(pa.array(texts, pa.string())), path)
    assert _dates_read(path) == EXPECTED
    path = tmp_path / "cases.jsonl"
    rows = _rows(len(WALL))
    with path.open("w", encoding="utf-8") as fh:
        for row, text in zip(rows, texts, strict=True):
            fh.write(json.dumps({**row, "judgment_date": text}) + "\n")
    assert _dates_read(path) == EXPECTED


def test_more_spellings_of_an_iso_date_time(tmp_path: Path) -> None:
    texts = [
        "2019-12-31 23:59:59",
        "2020-01-01T00:00:00.123456+0800",
        "2020-01-01T00:00+08",
        "2019-12-31T23:00:00-05:00",
        "2019-12-31",
        "2020-01-01T12:00Z",
    ]
    path = tmp_path / "cases.jsonl"
    with path.open("w", encoding="utf-8") as fh:
        for row, text in zip(_rows(len(texts)), texts, strict=True):
            fh.write(json.dumps({**row, "judgment_date": text}) + "\n")
    assert _dates_read(path) == [
        dt.date(2019, 12, 31),
        dt.date(2020, 1, 1),
        dt.date(2020, 1, 1),
        dt.date(2019, 12, 31),
        dt.date(2019, 12, 31),
        dt.date(2020, 1, 1),
    ]


@pytest.mark.parametrize("text", ["2020-01-01T25:00+08:00", "2020-02-30T00:00Z", "2020-01-01T"])
def test_a_bad_date_time_is_an_error_with_its_row(text: str, tmp_path: Path) -> None:
    path = tmp_path / "cases.jsonl"
    rows = _rows(2)
    path.write_text(
        json.dumps(rows[0]) + "\n" + json.dumps({**rows[1], "judgment_date": text}) + "\n"
    )
    with pytest.raises(DataError, match=r"cases\.jsonl:2:judgment_date: (impossible|unparseable)"):
        read_cases(path).read_all()  # one pass: raised when the stream reaches the row


def test_the_by_year_table_counts_each_case_in_its_own_year(tmp_path: Path) -> None:
    # every wall time of WALL read at +08:00: 3 cases of 2019 and 3 of 2020 by their local
    # dates (rows 1, 4, 5 are on 31 December); in UTC all six would fall in 2019
    path = tmp_path / "east.parquet"
    stamps = pa.array(_zoned("+08:00"), pa.timestamp("s", tz="+08:00"))
    pq.write_table(_table(stamps), path)
    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["run", str(path), "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    with (out / "tables" / "by_year.csv").open(encoding="utf-8") as fh:
        counts = {r["year"]: int(r["cases"]) for r in csv.DictReader(fh)}
    assert counts == {"2019": 3, "2020": 3}
