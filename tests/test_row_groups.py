"""``predictions.parquet`` and ``references.parquet`` do not depend on ``--batch-size``: fixed
row groups (#15; a generic table's too)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from sentencing_cli.data.paths import sample_dir
from sentencing_cli.engine.config import engine_configs
from sentencing_cli.pipeline import replay as rp
from sentencing_cli.pipeline import rowgroups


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
    monkeypatch.setattr(rowgroups, "PREDICTION_ROW_GROUP", 64)  # several groups in 300 rows
    results = {b: _replay(cases, tmp_path / f"b{b}", b) for b in (7, 64, 100, 1000)}
    assert {groups == [64, 64, 64, 64, 44] for _, groups in results.values()} == {True}
    assert len({digest for digest, _ in results.values()}) == 1


def test_the_default_batch_size_writes_one_row_group_per_batch_as_before(
    cases: Path, tmp_path: Path
) -> None:
    # the row group equals the default batch size, so a default replay keeps its old layout
    assert rowgroups.PREDICTION_ROW_GROUP == rp.DEFAULT_BATCH_SIZE
    digest, groups = _replay(cases, tmp_path / "default", rp.DEFAULT_BATCH_SIZE)
    assert groups == [300]
    assert digest == _replay(cases, tmp_path / "small", 17)[0]


def test_a_generic_tables_files_do_not_depend_on_the_batch_size(tmp_path: Path) -> None:
    # the generic writer wrote one row group per batch: 9 groups at --batch-size 1000, 2 at 7000,
    # 1 at the default; the tables were equal, the bytes not. Dates out of order (the gathered
    # path), a report column, a flag and a group (the group_median reference) on the way.
    n = 9000
    lines = ["id,when,months,x,court,armed"]
    for i in range(n):
        day = (i * 7919) % 3000  # every day of 3000 three times, out of order
        lines.append(
            f"R{i:05d},{2010 + day // 300}-{1 + day % 12:02d}-{1 + day % 28:02d},"
            f"{1 + i % 37},{(i % 13) / 4},{'NSEW'[i % 4]},{'yes' if i % 3 == 0 else 'no'}"
        )
    cases = tmp_path / "t.csv"
    cases.write_text("\n".join(lines) + "\n", encoding="utf-8")
    spec = tmp_path / "t.toml"
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n'
        '[table]\nid = "id"\ndate = "when"\ntarget = "months"\n'
        '[features]\nnumeric = ["x"]\nflags = ["armed"]\ncategorical = ["court"]\n'
        'scale = "standardize"\n[report]\nby = ["court"]\ngroup = "court"\n',
        encoding="utf-8",
    )
    files = {}
    for b in (1000, 7000, rp.DEFAULT_BATCH_SIZE):
        out = tmp_path / f"b{b}"
        rp.replay_to_dir(cases, out, engine_configs(), features=spec, batch_size=b)
        files[b] = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "manifest.json"}
    assert set(files[1000]) >= {"predictions.parquet", "references.parquet"}
    for name in ("predictions.parquet", "references.parquet"):
        meta = pq.ParquetFile(tmp_path / "b1000" / name).metadata
        assert [meta.row_group(i).num_rows for i in range(meta.num_row_groups)] == [n]
    assert files[1000] == files[7000] == files[rp.DEFAULT_BATCH_SIZE]
