"""``predictions.parquet`` does not depend on ``--batch-size``: fixed row groups (#15)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from sentencing_cli.data.paths import sample_dir
from sentencing_cli.engine.config import engine_configs
from sentencing_cli.pipeline import replay as rp


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> Path:
    head = (sample_dir() / "cases.csv").read_text(encoding="utf-8").splitlines()[:301]
    path = tmp_path_factory.mktemp("rg") / "cases.csv"
    path.write_text("\n".join(head) + "\n", encoding="utf-8")
    return path


def _replay(cases: Path, out: Path, batch_size: int) -> tuple[str, list[int]]:
    rp.replay_to_dir(cases, out, engine_configs(), batch_size=batch_size)
    data = (out / "predictions.parquet").read_bytes()
    meta = pq.ParquetFile(out / "predictions.parquet").metadata
    groups = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
    return hashlib.sha256(data).hexdigest(), groups


def test_the_bytes_do_not_depend_on_the_batch_size(
    cases: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(rp, "PREDICTION_ROW_GROUP", 64)  # several groups in 300 rows
    results = {b: _replay(cases, tmp_path / f"b{b}", b) for b in (7, 64, 100, 1000)}
    assert {groups == [64, 64, 64, 64, 44] for _, groups in results.values()} == {True}
    assert len({digest for digest, _ in results.values()}) == 1


def test_the_default_batch_size_writes_one_row_group_per_batch_as_before(
    cases: Path, tmp_path: Path
) -> None:
    # the row group equals the default batch size, so a default replay keeps its old layout
    assert rp.PREDICTION_ROW_GROUP == rp.DEFAULT_BATCH_SIZE
    digest, groups = _replay(cases, tmp_path / "default", rp.DEFAULT_BATCH_SIZE)
    assert groups == [300]
    assert digest == _replay(cases, tmp_path / "small", 17)[0]
