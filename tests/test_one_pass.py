"""One reading pass: a streamed table's error is raised when the stream reaches it.

Batches before the bad row are already featurised and replayed by then; the error still names
file, row and column, and the staged replay folder is discarded (nothing is left).
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.stream import read_cases
from sentencing_cli.engine.config import engine_configs
from sentencing_cli.errors import DataError
from sentencing_cli.pipeline.replay import replay_to_dir

N_ROWS = 30


def _csv(path: Path, n: int = N_ROWS, **changes: tuple[int, str]) -> Path:
    with (sample_dir() / "cases.csv").open(encoding="utf-8") as fh:
        records = [r for _, r in zip(range(n), csv.DictReader(fh), strict=False)]
    for column, (i, value) in changes.items():
        records[i] = {**records[i], column: value}
    with path.open("w", encoding="utf-8", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(records[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(records)
    return path


def test_an_error_late_in_a_streamed_table_leaves_nothing(tmp_path: Path) -> None:
    src = _csv(tmp_path / "cases.csv", victims_minor=(25, "-4"))
    assert read_cases(src, batch_size=4).sorted_on_disk  # streamed: 6 batches before row 26
    with pytest.raises(DataError) as info:
        replay_to_dir(src, tmp_path / "run", engine_configs(), batch_size=4)
    # data row 26 is line 27 (the header is line 1); the path as given
    assert str(info.value) == f"{src}:27:victims_minor: must be >= 0, got -4"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases.csv"]


def test_the_first_error_is_named_with_the_count_of_the_others(tmp_path: Path) -> None:
    src = _csv(tmp_path / "cases.csv", victims_minor=(9, "-1"), sentence_months=(20, "x"))
    seen: list[int] = []

    def consume() -> None:
        for table in read_cases(src, batch_size=4):
            seen.append(table.num_rows)

    with pytest.raises(DataError) as info:
        consume()
    assert seen == [4, 4]  # rows 1-8 were handed out before the batch holding row 10
    assert str(info.value) == (
        f"{src}:11:victims_minor: must be >= 0, got -1"  # data row 10, line 11
        " (and 1 more errors; run `sentencing validate`)"
    )


# ------------------------------------------------------------------------------ keys later
def test_a_clean_table_is_not_key_scanned_when_the_fit_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The hindsight fit's pass follows the keys as it reads: no separate key scan first
    from sentencing_cli.data.validate import TableCheck

    def no_scan(self: TableCheck) -> None:
        raise AssertionError("the key columns were read first")

    monkeypatch.setattr(TableCheck, "scan_keys", no_scan)
    manifest = replay_to_dir(sample_dir() / "cases.csv", tmp_path / "run", engine_configs())
    assert manifest["rows"]["read"] == 5000
    assert "hindsight_ols" in manifest["config"]["references"]


def test_an_unsorted_table_is_replayed_in_replay_order_when_the_fit_runs(tmp_path: Path) -> None:
    # out of order on disk: the fit's pass finds it at its end and the table is read again the
    # ordinary way (sorted); the outputs are those of the same rows sorted beforehand
    import pyarrow.parquet as pq

    with (sample_dir() / "cases.csv").open(encoding="utf-8") as fh:
        records = list(csv.DictReader(fh))[:600]

    def write(path: Path, rows: list[dict[str, str]]) -> Path:
        with path.open("w", encoding="utf-8", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
            w.writeheader()
            w.writerows(rows)
        return path

    shuffled = records[300:] + records[:300]
    src = write(tmp_path / "shuffled.csv", shuffled)
    assert not read_cases(src, batch_size=100).sorted_on_disk
    ref = write(tmp_path / "sorted.csv", records)
    replay_to_dir(src, tmp_path / "a", engine_configs(), batch_size=100)
    replay_to_dir(ref, tmp_path / "b", engine_configs(), batch_size=100)
    for name in ("references.parquet",):
        assert pq.read_table(tmp_path / "a" / name).equals(pq.read_table(tmp_path / "b" / name))
    a = pq.read_table(tmp_path / "a" / "predictions.parquet").drop_columns(["row"])
    b = pq.read_table(tmp_path / "b" / "predictions.parquet").drop_columns(["row"])
    assert a.equals(b)  # the same cases in the same order (their source rows differ)
    assert [p.name for p in (tmp_path / "a").iterdir() if p.name.startswith(".")] == []


def test_a_repeated_id_is_reported_as_the_key_scan_reports_it(tmp_path: Path) -> None:
    src = _csv(tmp_path / "cases.csv")
    with src.open(encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    first_id = lines[1].split(",")[0]
    lines[20] = ",".join([first_id, *lines[20].split(",")[1:]])
    src.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(DataError) as scan:
        list(read_cases(src, batch_size=4))  # the ordinary stream: the keys scanned first
    with pytest.raises(DataError) as info:
        replay_to_dir(src, tmp_path / "run", engine_configs(), batch_size=4)
    assert "duplicate case_id" in str(scan.value)
    assert str(info.value) == str(scan.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases.csv"]
