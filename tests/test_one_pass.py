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
