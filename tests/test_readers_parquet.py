"""A Parquet file whose data pages are corrupt: a clean error naming the file (Arrow raises its
decoding errors as ``OSError``), for both profiles."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.readers import raw_batches
from sentencing_cli.errors import DataError

runner = CliRunner()


def _corrupt(table: pa.Table, path: Path) -> Path:
    """``table`` as Parquet (snappy pages), 64 bytes in the middle of the file overwritten."""
    pq.write_table(table, path)
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = b"\xff" * 64
    path.write_bytes(bytes(data))
    return path


def _sample_x40() -> pa.Table:
    """The bundled sample 40 times over (200,000 rows: pages large enough for the middle of the
    file to be data)."""
    return pa.concat_tables([pacsv.read_csv(sample_dir() / "cases.csv")] * 40)


MESSAGE = "c.parquet:header:-: cannot read the parquet file: Corrupt snappy compressed data."


def test_a_corrupt_page_is_an_error_naming_the_file(tmp_path: Path) -> None:
    path = _corrupt(_sample_x40(), tmp_path / "c.parquet")
    with pytest.raises(DataError) as err:
        for _ in raw_batches(path):
            pass
    assert str(err.value) == f"{tmp_path}/{MESSAGE}"
    # the generic profile's `init` reads every column (its `validate` only the spec's)
    new = tmp_path / "new.toml"
    result = runner.invoke(
        app, ["init", str(path), "--target", "sentence_months", "--out", str(new)]
    )
    assert result.exit_code == 1, result.output
    assert f"{tmp_path}/{MESSAGE}" in result.output
    assert "error: Corrupt" not in result.output
    assert not new.exists()


def test_the_built_in_profile_names_the_file_of_a_corrupt_page(tmp_path: Path) -> None:
    path = _corrupt(_sample_x40(), tmp_path / "c.parquet")
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 1, result.output
    assert f"{tmp_path}/{MESSAGE}" in result.output
