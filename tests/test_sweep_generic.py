"""Sweeps of generic tables (``profile = "generic"``): tables that look nothing like the bundled
sample (no dates, other column names, another jurisdiction, non-ASCII categories, a log target,
delayed labels). Every expected value comes from ``sentencing replay`` + ``sentencing report`` run
on a file written by hand in the order (or subset) the sweep claims to replay."""

from __future__ import annotations

import csv
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.errors import ConfigError, DataError
from sentencing_cli.io.jsonio import clean_float
from sentencing_cli.pipeline.executors import InProcess
from sentencing_cli.pipeline.sweep import order_permutation, sweep_cases

runner = CliRunner()

CANTONS = ("Zürich", "Genève", "Graubünden", "Ticino")
CUSTODY_SPEC = """spec_version = 2
profile = "generic"

[table]
order = "row"
target = "custody_days"
target_unit = "days"
target_transform = "log1p"

[columns.violent]
type = "boolean"
true_values = ["ja"]
false_values = ["nein"]

[features]
numeric = ["priors", "age"]
flags = ["violent"]
categorical = ["canton"]
scale = "standardize"

[bounds]
lower = 1
upper = 365
"""

PAROLE_SPEC = """spec_version = 2
profile = "generic"

[table]
id = "file_no"
date = "decided"
predict_at = "lodged"
target = "months_inside"

[features]
numeric = ["prior_terms"]
categorical = ["region"]

[bounds]
lower = 0
upper = 12
"""


def _custody(path: Path, n: int = 240) -> list[list[str]]:
    """An undated custody table of a made-up Swiss court (no id, no date; one empty target)."""
    rng = np.random.default_rng(11)
    header = ["canton", "priors", "age", "violent", "judge", "custody_days"]
    rows = []
    for i in range(n):
        canton = CANTONS[int(rng.integers(len(CANTONS)))]
        priors = int(rng.poisson(1.5))
        age = round(float(rng.uniform(18, 70)), 1)
        violent = bool(rng.random() < 0.3)
        days = 20 + 9 * priors + 30 * violent + 3 * CANTONS.index(canton) + rng.normal(0, 6)
        target = "" if i == 17 else str(max(1, round(days)))
        judge = f"Richterin {'ABC'[int(rng.integers(3))]}"
        rows.append([canton, str(priors), str(age), "ja" if violent else "nein", judge, target])
    _write(path, header, rows)
    return rows


def _parole(path: Path, n: int = 160) -> None:
    """A dated table with delayed labels and many judgments on the same day."""
    rng = np.random.default_rng(3)
    header = ["file_no", "lodged", "decided", "prior_terms", "region", "months_inside"]
    rows = []
    for i in range(n):
        decided = np.datetime64("2022-01-03") + int(rng.integers(0, 40))
        lodged = decided - int(rng.integers(0, 9))
        prior = int(rng.integers(0, 5))
        months = min(12, max(0, 2 + 2 * prior + int(rng.integers(-1, 3))))
        region = ("Küste", "Tal", "Höhe")[int(rng.integers(3))]
        rows.append([f"P-{i:04d}", str(lodged), str(decided), str(prior), region, str(months)])
    _write(path, header, rows)


def _write(path: Path, header: list[str], rows: list[list[str]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


@pytest.fixture(scope="module")
def custody(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[list[str]]]:
    d = tmp_path_factory.mktemp("custody")
    spec = d / "custody.toml"
    spec.write_text(CUSTODY_SPEC, encoding="utf-8")
    rows = _custody(d / "custody.csv")
    return d / "custody.csv", spec, rows


def _replayed(table: Path, spec: Path, out: Path) -> dict[str, Any]:
    """``metrics.json``'s algorithms of ``sentencing replay`` + ``sentencing report``."""
    cmd = ["replay", str(table), "--features", str(spec), "--out", str(out), "-q"]
    res = runner.invoke(app, cmd)
    assert res.exit_code == 0, res.stderr
    res = runner.invoke(app, ["report", str(out), "-q"])
    assert res.exit_code == 0, res.stderr
    return json.loads((out / "metrics.json").read_text(encoding="utf-8"))["algorithms"]


def _assert_row_equals(row: dict[str, Any], metrics: dict[str, Any]) -> None:
    """Every metric equal: bit for bit, or as ``metrics.json`` rounds it (``clean_float``)."""
    for series, values in metrics.items():
        for key, value in values.items():
            got = row[f"{series}_{key}"]
            assert value in (got, clean_float(got)), (series, key, got, value)


def _rows(folder: Path) -> list[dict[str, Any]]:
    return pq.read_table(folder / "cells.parquet").to_pylist()


def test_undated_table_orders_equal_replays_of_the_shuffled_files(
    custody: tuple[Path, Path, list[list[str]]], tmp_path: Path
) -> None:
    """No dates: the default scheme is the full shuffle; order 0 is the file's order and order
    i is the file's rows permuted by ``order_permutation``: each equals, bit for bit, a replay of
    a file holding the rows in that order."""
    table, spec, rows = custody
    summary = sweep_cases(table, tmp_path / "s", features=spec, orders=2, order_seed=9,
                          executor=InProcess())  # fmt: skip
    assert summary["study"]["orders"]["scheme"] == "shuffle"
    assert "no dates" in summary["study"]["orders"]["note"]
    assert summary["study"]["table"]["target_unit"] == "days"
    got = {r["order"]: r for r in _rows(tmp_path / "s")}
    assert sorted(got) == [0, 1, 2]
    header = ["canton", "priors", "age", "violent", "judge", "custody_days"]
    for order in (0, 1, 2):
        perm = order_permutation(np.zeros(len(rows)), order, 9, "shuffle")
        path = tmp_path / f"order{order}.csv"
        _write(path, header, [rows[i] for i in perm])
        _assert_row_equals(got[order], _replayed(path, spec, tmp_path / f"r{order}"))
    assert got[0]["proposed_n_cases"] == 240
    assert got[0]["proposed_n_scored"] == 239  # the empty target is predicted, not scored
    assert got[1]["proposed_criterion"] != got[0]["proposed_criterion"]  # the order matters
    report = (tmp_path / "s" / "report.md").read_text(encoding="utf-8")
    assert "scheme shuffle: every case shuffled; the table has no dates" in report
    assert "in days" in report


def test_undated_table_refuses_within_date(
    custody: tuple[Path, Path, list[list[str]]], tmp_path: Path
) -> None:
    table, spec, _ = custody
    with pytest.raises(ConfigError, match="the table has no dates"):
        sweep_cases(table, tmp_path / "s", features=spec, orders=1, order_scheme="within-date",
                    executor=InProcess())  # fmt: skip
    assert not (tmp_path / "s").exists()


def test_subsets_of_a_non_ascii_column_equal_replays_of_each_subset(
    custody: tuple[Path, Path, list[list[str]]], tmp_path: Path
) -> None:
    table, spec, rows = custody
    sweep_cases(table, tmp_path / "s", features=spec, subsets="canton", grid=["mu=0.2,0.4"],
                executor=InProcess())  # fmt: skip
    got = _rows(tmp_path / "s")
    sizes = Counter(r[0] for r in rows)
    assert {r["subset"] for r in got} == set(CANTONS)
    summary = json.loads((tmp_path / "s" / "summary.json").read_text(encoding="utf-8"))
    assert summary["study"]["subsets"]["values"] == dict(sorted(sizes.items()))
    header = ["canton", "priors", "age", "violent", "judge", "custody_days"]
    part = tmp_path / "zurich.csv"
    _write(part, header, [r for r in rows if r[0] == "Zürich"])
    spec_04 = tmp_path / "spec04.toml"  # the same spec; mu through the CLI below
    spec_04.write_text(CUSTODY_SPEC, encoding="utf-8")
    out = tmp_path / "rz"
    res = runner.invoke(
        app, ["replay", str(part), "--features", str(spec_04), "--out", str(out), "--mu", "0.4",
              "-q"],
    )  # fmt: skip
    assert res.exit_code == 0, res.stderr
    assert runner.invoke(app, ["report", str(out), "-q"]).exit_code == 0
    want = json.loads((out / "metrics.json").read_text(encoding="utf-8"))["algorithms"]
    (row,) = [r for r in got if r["subset"] == "Zürich" and r["mu"] == 0.4]
    _assert_row_equals(row, want)
    assert "Zürich" in (tmp_path / "s" / "report.html").read_text(encoding="utf-8")


def test_subsets_of_a_column_the_spec_does_not_use(
    custody: tuple[Path, Path, list[list[str]]], tmp_path: Path
) -> None:
    """``judge`` is in no feature: it is read for the subsets only, and phi is unchanged."""
    table, spec, rows = custody
    sweep_cases(table, tmp_path / "s", features=spec, subsets="judge", executor=InProcess())
    sweep_cases(table, tmp_path / "all", features=spec, executor=InProcess())
    got = {r["subset"]: r["proposed_n_cases"] for r in _rows(tmp_path / "s")}
    assert got == dict(Counter(r[4] for r in rows))
    with pytest.raises(DataError, match=r"--subsets province: no such column \(choose from"):
        sweep_cases(table, tmp_path / "x", features=spec, subsets="province",
                    executor=InProcess())  # fmt: skip
    with pytest.raises(DataError, match="no such column"):
        sweep_cases(table, tmp_path / "x", features=spec, subsets="tier", executor=InProcess())
    assert not (tmp_path / "x").exists()


def test_delayed_labels_table_order_equals_the_replay(tmp_path: Path) -> None:
    """A dated table with ``predict_at``: order 0 is scored on the delayed predictions, as
    ``replay`` does; random orders shuffle within each decision date; a full shuffle is refused
    (a case would be predicted after later decisions were learned from)."""
    table, spec = tmp_path / "parole.csv", tmp_path / "parole.toml"
    _parole(table)
    spec.write_text(PAROLE_SPEC, encoding="utf-8")
    summary = sweep_cases(table, tmp_path / "s", features=spec, orders=2, executor=InProcess())
    assert summary["study"]["orders"]["scheme"] == "within-date"
    assert summary["study"]["orders"]["replay_order"] == "decided ascending, ties by file_no"
    rows = {r["order"]: r for r in _rows(tmp_path / "s")}
    _assert_row_equals(rows[0], _replayed(table, spec, tmp_path / "r"))
    with pytest.raises(ConfigError, match="delayed labels"):
        sweep_cases(table, tmp_path / "x", features=spec, orders=1, order_scheme="shuffle",
                    executor=InProcess())  # fmt: skip


def test_cli_sweeps_a_generic_table_and_says_which_scheme_ran(
    custody: tuple[Path, Path, list[list[str]]], tmp_path: Path
) -> None:
    table, spec, _ = custody
    out = tmp_path / "s"
    res = runner.invoke(
        app,
        ["sweep", str(table), "--features", str(spec), "--out", str(out), "--grid",
         "mu=0.2,0.4", "--orders", "1", "--workers", "0"],
    )  # fmt: skip
    assert res.exit_code == 0, res.stderr
    assert "scheme shuffle" in res.stderr
    assert "best proposed: mu = " in res.stdout
    assert len(_rows(out)) == 4


def test_references_group_by_the_declared_group_column(
    custody: tuple[Path, Path, list[list[str]]], tmp_path: Path
) -> None:
    """``group_median`` groups by ``[report] group`` as in ``replay``; without one, or with
    delayed labels (where ``replay`` runs no reference), the sweep refuses before any work."""
    table, spec, _ = custody
    grouped = tmp_path / "grouped.toml"
    grouped.write_text(CUSTODY_SPEC + '\n[report]\ngroup = "canton"\n', encoding="utf-8")
    algs = "proposed,group_median,median"
    sweep_cases(table, tmp_path / "s", features=grouped, algorithms=algs, executor=InProcess())
    (row,) = _rows(tmp_path / "s")
    out = tmp_path / "r"
    cmd = ["replay", str(table), "--features", str(grouped), "--out", str(out), "-q"]
    assert runner.invoke(app, [*cmd, "--algorithms", algs]).exit_code == 0
    assert runner.invoke(app, ["report", str(out), "-q"]).exit_code == 0
    want = json.loads((out / "metrics.json").read_text(encoding="utf-8"))["algorithms"]
    assert set(want) == {"proposed", "group_median", "median"}
    _assert_row_equals(row, want)
    with pytest.raises(ConfigError, match=r"declare one as \[report\] group"):
        sweep_cases(table, tmp_path / "x", features=spec, algorithms=algs, executor=InProcess())
    parole, parole_spec = tmp_path / "parole.csv", tmp_path / "parole.toml"
    _parole(parole)
    parole_spec.write_text(PAROLE_SPEC, encoding="utf-8")
    with pytest.raises(ConfigError, match="not replayed with delayed labels"):
        sweep_cases(parole, tmp_path / "x", features=parole_spec, algorithms="proposed,median",
                    executor=InProcess())  # fmt: skip
    assert not (tmp_path / "x").exists()
