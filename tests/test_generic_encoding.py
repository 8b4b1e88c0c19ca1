"""A generic table in a legacy encoding (GB18030, what many Chinese court exports use).

`init` said "pass --encoding gb18030" but had no such option, and every other command refused
`--encoding` for a generic spec: such a table could not be read at all.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app

COURTS = ["北京市第一中级人民法院", "上海市浦东新区人民法院", "广州市天河区人民法院"]


def cli(*args: object) -> object:
    return CliRunner().invoke(app, [str(a) for a in args])


def _gb_table(tmp_path: Path) -> Path:
    rows = ["案号,判决日期,刑期,前科,法院"]
    for i in range(60):
        rows.append(f"A{i:03d},2021-01-{i % 28 + 1:02d},{i % 9 + 6},{i % 3},{COURTS[i % 3]}")
    table = tmp_path / "案件.csv"
    table.write_bytes(("\n".join(rows) + "\n").encode("gb18030"))
    return table


def test_init_reads_a_gb18030_table_and_writes_its_encoding_into_the_spec(
    tmp_path: Path,
) -> None:
    table = _gb_table(tmp_path)
    refused = cli("init", table, "--target", "刑期")
    assert refused.exit_code == 1
    assert "--encoding gb18030" in refused.output  # the hint names an option that exists
    spec = tmp_path / "spec.toml"
    res = cli("init", table, "--target", "刑期", "--encoding", "gb18030", "--out", spec, "-q")
    assert res.exit_code == 0, res.output
    raw = tomllib.loads(spec.read_text(encoding="utf-8"))
    assert raw["source"] == {"encoding": "gb18030"}
    assert raw["table"]["id"] == "案号"
    assert raw["table"]["date"] == "判决日期"
    assert raw["features"]["categorical"] == ["法院"]


@pytest.mark.parametrize("how", ["spec", "option"])
def test_a_gb18030_table_replays_with_its_encoding_in_the_spec_or_given(
    how: str, tmp_path: Path
) -> None:
    table = _gb_table(tmp_path)
    spec = tmp_path / "spec.toml"
    source = '[source]\nencoding = "gb18030"\n' if how == "spec" else ""
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "案号"\ndate = "判决日期"\n'
        'target = "刑期"\n[features]\nnumeric = ["前科"]\ncategorical = ["法院"]\n'
        '[report]\nby = ["法院"]\n' + source,
        encoding="utf-8",
    )
    extra = ["--encoding", "gb18030"] if how == "option" else []
    checked = cli("validate", table, "--features", spec, *extra)
    assert checked.exit_code == 0, checked.output
    out = tmp_path / "run"
    res = cli("replay", table, "--features", spec, "--out", out, "-q", *extra)
    assert res.exit_code == 0, res.output
    preds = pq.read_table(out / "predictions.parquet")
    assert preds.num_rows == 60
    assert sorted(set(preds.column("by:法院").to_pylist())) == sorted(COURTS)


def test_a_gb18030_table_read_as_utf8_is_one_line_naming_the_option(tmp_path: Path) -> None:
    table = _gb_table(tmp_path)
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "案号"\ndate = "判决日期"\n'
        'target = "刑期"\n',
        encoding="utf-8",
    )
    res = cli("validate", table, "--features", spec)
    assert res.exit_code != 0
    assert "gb18030" in res.output
    assert "Traceback" not in res.output


def test_an_unknown_encoding_in_a_generic_spec_is_refused(tmp_path: Path) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\ntarget = "y"\norder = "row"\n'
        '[source]\nencoding = "gb2312x"\n',
        encoding="utf-8",
    )
    table = tmp_path / "t.csv"
    table.write_text("y\n1\n2\n", encoding="utf-8")
    res = cli("validate", table, "--features", spec)
    assert res.exit_code != 0
    assert "source.encoding: unknown text encoding 'gb2312x'" in res.output
