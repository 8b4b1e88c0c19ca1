"""Sweeps: grid parsing, orders, metrics equal to a replay's report, summaries computed by hand,
resuming, the executors giving the same bytes (in-process, process pool, Dask LocalCluster), the
simulation sweeps and the command line."""

from __future__ import annotations

import builtins
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data.generator import write_sample
from sentencing_cli.data.stream import read_cases
from sentencing_cli.data.writer import write_table
from sentencing_cli.errors import ConfigError, OutputExistsError
from sentencing_cli.io.jsonio import clean_float
from sentencing_cli.pipeline import executors
from sentencing_cli.pipeline.executors import InProcess, Task
from sentencing_cli.pipeline.sweep import (
    SweepPlan,
    Unit,
    order_permutation,
    parse_grid,
    summarise,
    sweep_cases,
    sweep_simulation,
    sweepable,
)

runner = CliRunner()


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sweep") / "cases.parquet"
    write_sample(path, 600, seed=5)
    return path


def _dask() -> Any:
    """``distributed``, or a skip that says why it could not be imported (in [test]: CI runs
    the Dask tests; a skip there is worth reading)."""
    try:
        import distributed
    except ImportError as exc:
        pytest.skip(f"the [dask] extra is not installed: {exc}")
    return distributed


def cells(folder: Path) -> list[dict[str, Any]]:
    return pq.read_table(folder / "cells.parquet").to_pylist()


# ------------------------------------------------------------------------------ grid
def test_every_engine_field_but_rule_is_sweepable() -> None:
    from dataclasses import fields

    from sentencing_cli.engine.config import EngineConfig

    names = sweepable("cases")
    assert set(names) == {f.name for f in fields(EngineConfig)} - {"rule"} | {"algorithms"}


def test_parse_grid_types_and_names() -> None:
    grid = parse_grid(
        ["noise-sd=2,5", "model=linear,saturated", "algorithms=classical"], sweepable("cases")
    )
    assert grid == {
        "noise_sd": [2.0, 5.0],
        "model": ["linear", "saturated"],
        "algorithms": [("classical",)],
    }


@pytest.mark.parametrize(
    ("items", "fragment"),
    [
        (["mu"], "expected NAME=V1,V2"),
        (["mu=0.1", "mu=0.2"], "given twice"),
        (["mu=0.1,0.1"], "listed twice"),
        (["mu=fast"], "'fast' is not a float"),
        (["mu=0.1,"], "empty value"),
        (["rule=classical"], "unknown parameter 'rule'"),
        (["algorithms=adam"], "unknown algorithm 'adam'"),
    ],
)
def test_parse_grid_refuses(items: list[str], fragment: str) -> None:
    with pytest.raises(ConfigError, match=fragment):
        parse_grid(items, sweepable("cases"))


@given(
    st.lists(
        st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=6, unique=True
    ).filter(lambda xs: len({float(x) for x in xs}) == len(xs))
)
def test_parse_grid_round_trips_floats(values: list[float]) -> None:
    item = "beta2=" + ",".join(repr(v) for v in values)
    assert parse_grid([item], sweepable("cases")) == {"beta2": values}


# ------------------------------------------------------------------------------ orders
def test_order_zero_is_the_table_order_and_orders_are_reproducible() -> None:
    dates = np.repeat(np.arange(6), 5)
    assert order_permutation(dates, 0, 3, "shuffle").tolist() == list(range(30))
    a = order_permutation(dates, 2, 3, "shuffle")
    assert np.array_equal(a, order_permutation(dates, 2, 3, "shuffle"))
    assert not np.array_equal(a, order_permutation(dates, 1, 3, "shuffle"))
    assert not np.array_equal(a, order_permutation(dates, 2, 4, "shuffle"))
    assert sorted(a.tolist()) == list(range(30))
    assert np.any(np.diff(dates[a]) < 0)  # a full shuffle mixes the dates


def test_within_date_orders_keep_each_date_together() -> None:
    dates = np.repeat(np.arange(6), 5)
    p = order_permutation(dates, 1, 0, "within-date")
    assert sorted(p.tolist()) == list(range(30))
    # the dates stay in order: positions 5k..5k+4 hold exactly the cases of date k
    for k in range(6):
        assert sorted(p[5 * k : 5 * k + 5].tolist()) == list(range(5 * k, 5 * k + 5))
    assert not np.array_equal(p, np.arange(30))


def test_unknown_order_scheme() -> None:
    with pytest.raises(ConfigError, match="unknown order scheme"):
        order_permutation(np.zeros(3), 1, 0, "reverse")


# ------------------------------------------------------------------------------ cells
def test_table_order_cell_equals_the_report_of_a_replay(cases: Path, tmp_path: Path) -> None:
    """The sweep's default cell on order 0 scores exactly what `replay` + `report` score."""
    res = runner.invoke(app, ["replay", str(cases), "--out", str(tmp_path / "r"), "-q"])
    assert res.exit_code == 0, res.stderr
    res = runner.invoke(app, ["report", str(tmp_path / "r"), "-q"])
    assert res.exit_code == 0, res.stderr
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())["algorithms"]
    sweep_cases(cases, tmp_path / "s", executor=InProcess())
    (row,) = cells(tmp_path / "s")
    assert row["order"] == 0
    assert row["subset"] == "all"
    for series, values in metrics.items():
        for key, value in values.items():
            assert clean_float(row[f"{series}_{key}"]) == value, (series, key)
    assert row["theorem1_ok"] is True
    assert row["proposed_diverged_at"] is None


def test_group_median_groups_by_tier_as_in_a_replay(cases: Path, tmp_path: Path) -> None:
    algs = "proposed,group_median"
    res = runner.invoke(app, ["run", str(cases), "--out", str(tmp_path / "r"), "-q",
                              "--algorithms", algs])  # fmt: skip
    assert res.exit_code == 0, res.stderr
    want = json.loads((tmp_path / "r" / "metrics.json").read_text())["algorithms"]["group_median"]
    sweep_cases(cases, tmp_path / "s", algorithms=algs, executor=InProcess())
    (row,) = cells(tmp_path / "s")
    for key, value in want.items():
        assert clean_float(row[f"group_median_{key}"]) == value, key


def test_subsets_are_the_cases_of_each_value(cases: Path, tmp_path: Path) -> None:
    sweep_cases(cases, tmp_path / "s", subsets="tier", executor=InProcess())
    rows = {r["subset"]: r for r in cells(tmp_path / "s")}
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    sizes = summary["study"]["subsets"]["values"]
    assert sum(sizes.values()) == 600
    assert set(rows) == set(sizes)
    # one subset replayed on its own, through the CLI, gives the same criterion
    from sentencing_cli.data.features import case_tiers

    table = read_cases(cases).read_all()
    minor = table.filter(pc.equal(case_tiers(table).astype(str), "minor"))
    write_table(minor, tmp_path / "minor.parquet")
    out = tmp_path / "minor_run"
    res = runner.invoke(app, ["run", str(tmp_path / "minor.parquet"), "--out", str(out), "-q"])
    assert res.exit_code == 0, res.stderr
    want = json.loads((out / "metrics.json").read_text())["algorithms"]["proposed"]["criterion"]
    assert clean_float(rows["minor"]["proposed_criterion"]) == want
    assert rows["minor"]["proposed_n_cases"] == sizes["minor"]


def test_divergent_cells_are_recorded_not_fatal(cases: Path, tmp_path: Path) -> None:
    summary = sweep_cases(
        cases,
        tmp_path / "s",
        grid={"mu": [0.3, 1e6]},
        base={"model": "linear"},
        executor=InProcess(),
    )
    rows = cells(tmp_path / "s")
    ok, bad = rows
    assert ok["proposed_diverged_at"] is None
    assert math.isfinite(ok["proposed_criterion"])
    assert bad["proposed_diverged_at"] is not None
    assert bad["proposed_criterion"] is None
    assert bad["theorem1_ok"] is False
    assert "mu must be in (0, 1)" in bad["theorem1_violations"]
    conf = summary["subsets"]["all"]["configurations"][1]["algorithms"]["proposed"]
    assert conf["diverged"] == 1
    assert conf["criterion"]["median"] is None
    assert summary["subsets"]["all"]["best"]["proposed"]["cell"] == 0


# ------------------------------------------------------------------------------ summaries
def _plan(results: dict[str, dict[str, Any]], cells: int, reps: int) -> SweepPlan:
    units = [
        Unit("all", r, c, f"c{c}r{r}", Task(print, ()), ("proposed", "classical"), [])
        for c in range(cells)
        for r in range(reps)
    ]
    grid = {"mu": [0.1, 0.2][:cells]}
    return SweepPlan(
        kind="cases",
        grid=grid,
        cells=[{"mu": v} for v in grid["mu"]],
        params=[{"mu": v} for v in grid["mu"]],
        replicate_name="order",
        primary="criterion",
        secondary="mae_months",
        describe={},
        units=units,
        subset_sizes={"all": 10},
    )


def _res(p: float | None, c: float, mae_p: float = 1.0, mae_c: float = 1.0) -> dict[str, Any]:
    return {
        "metrics": {
            "proposed": {} if p is None else {"criterion": p, "mae_months": mae_p},
            "classical": {"criterion": c, "mae_months": mae_c},
        },
        "diverged_at": {"proposed": 7 if p is None else None, "classical": None},
    }


def test_summary_quantiles_wins_and_best_by_hand() -> None:
    results = {
        "c0r0": _res(0.1, 0.3, mae_p=2.0, mae_c=2.0),  # MAE tie: half a win each
        "c0r1": _res(0.2, 0.1),
        "c0r2": _res(0.4, 0.5),
        "c1r0": _res(0.05, 0.3),
        "c1r1": _res(None, 0.3),  # proposed diverged: classical wins
        "c1r2": _res(0.07, 0.3),
    }
    s = summarise(_plan(results, 2, 3), results)["subsets"]["all"]
    prop0 = s["configurations"][0]["algorithms"]["proposed"]
    # numpy's linear interpolation on [0.1, 0.2, 0.4]: p5 at position 0.1, p95 at 1.9
    assert prop0["criterion"] == {"median": 0.2, "p5": 0.11, "p95": 0.38}
    assert prop0["win_share"]["criterion"] == clean_float(2 / 3)
    assert prop0["win_share"]["mae_months"] == clean_float(0.5)  # tie, tie, tie -> 1.5 / 3
    prop1 = s["configurations"][1]["algorithms"]["proposed"]
    assert prop1["diverged"] == 1
    assert prop1["criterion"]["median"] == 0.06
    assert prop1["win_share"]["criterion"] == clean_float(2 / 3)
    assert s["best"]["proposed"]["cell"] == 1
    assert s["best"]["proposed"]["params"] == {"mu": 0.2}
    assert s["best"]["classical"]["cell"] == 0  # median 0.3 in both: the first cell
    assert s["heatmap"] is None


def test_heatmap_over_two_parameters(cases: Path, tmp_path: Path) -> None:
    summary = sweep_cases(
        cases,
        tmp_path / "s",
        grid=["mu=0.2,0.4", "beta1=0.5,0.75", "noise-sd=4,6"],
        heatmap=["beta1", "mu"],
        executor=InProcess(),
    )
    hm = summary["subsets"]["all"]["heatmap"]
    assert (hm["x"], hm["y"]) == ("beta1", "mu")
    assert hm["y_values"] == [0.2, 0.4]
    rows = cells(tmp_path / "s")
    # the square (beta1 = 0.75, mu = 0.2): median over the two noise_sd cells
    pool = [r["proposed_criterion"] for r in rows if r["beta1"] == 0.75 and r["mu"] == 0.2]
    assert len(pool) == 2
    assert hm["median"]["proposed"][0][1] == clean_float(float(np.median(pool)))
    assert (tmp_path / "s" / "figures" / "heatmap_1.png").exists()
    html = (tmp_path / "s" / "report.html").read_text()
    assert "data:image/png;base64," in html
    assert "optimistic" in html
    with pytest.raises(ConfigError, match="not a swept parameter"):
        sweep_cases(cases, tmp_path / "t", grid=["mu=0.2,0.4"], heatmap=["mu", "r0"])


# ------------------------------------------------------------------------------ resuming
class _Interrupting(InProcess):
    def __init__(self, after: int) -> None:
        self.after = after
        self.ran = 0

    def run(self, tasks, datasets):  # type: ignore[no-untyped-def]
        for item in super().run(tasks, datasets):
            if self.ran == self.after:
                raise KeyboardInterrupt
            self.ran += 1
            yield item


def test_interrupted_sweep_resumes_and_gives_the_same_bytes(cases: Path, tmp_path: Path) -> None:
    args: dict[str, Any] = {"grid": ["mu=0.1,0.3"], "orders": 2}
    sweep_cases(cases, tmp_path / "whole", executor=InProcess(), **args)
    with pytest.raises(KeyboardInterrupt):
        sweep_cases(cases, tmp_path / "s", executor=_Interrupting(4), **args)
    assert len(list((tmp_path / "s" / "cells").glob("*.json"))) == 4
    assert not (tmp_path / "s" / "cells.parquet").exists()
    notes: list[str] = []
    second = _Interrupting(100)
    sweep_cases(cases, tmp_path / "s", executor=second, notify=notes.append, **args)
    assert second.ran == 2  # only the 6 - 4 missing cells ran
    assert "resuming: 4 of 6 cells already done" in notes
    for name in ("cells.parquet", "summary.json", "report.md"):
        assert (tmp_path / "s" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes()
    # a rerun of a finished sweep runs nothing and keeps the identical outputs
    third = _Interrupting(100)
    sweep_cases(cases, tmp_path / "s", executor=third, **args)
    assert third.ran == 0


def test_a_different_sweep_into_the_same_folder_is_refused(cases: Path, tmp_path: Path) -> None:
    sweep_cases(cases, tmp_path / "s", grid=["mu=0.1,0.3"], executor=InProcess())
    with pytest.raises(OutputExistsError, match="holds a different sweep"):
        sweep_cases(cases, tmp_path / "s", grid=["mu=0.2"], executor=InProcess())
    sweep_cases(cases, tmp_path / "s", grid=["mu=0.2"], executor=InProcess(), force=True)
    assert [r["mu"] for r in cells(tmp_path / "s")] == [0.2]


def test_a_second_sweep_into_a_busy_folder_is_refused(cases: Path, tmp_path: Path) -> None:
    from sentencing_cli.errors import OutputLockedError
    from sentencing_cli.io.atomic import output_lock

    (tmp_path / "s").mkdir()
    with (
        output_lock(tmp_path / "s" / "cells"),
        pytest.raises(OutputLockedError, match="being written by another command"),
    ):
        sweep_cases(cases, tmp_path / "s", executor=InProcess())
    sweep_cases(cases, tmp_path / "s", executor=InProcess())  # free again
    assert not list((tmp_path / "s").glob(".*lock"))


# ------------------------------------------------------------------------------ executors
GENERIC_SPEC = """spec_version = 2
profile = "generic"
[table]
order = "row"
target = "tage"
target_transform = "log"
[features]
numeric = ["vorstrafen"]
categorical = ["kanton"]
scale = "standardize"
"""


def _generic_table(folder: Path) -> tuple[Path, Path]:
    """An undated table with other column names and non-ASCII levels (see test_sweep_generic)."""
    rng = np.random.default_rng(2)
    lines = ["kanton,vorstrafen,tage"]
    for _ in range(300):
        k = int(rng.integers(3))
        v = int(rng.integers(0, 4))
        lines.append(
            f"{('Zürich', 'Genève', 'Bern')[k]},{v},{10 + 7 * v + 4 * k + rng.integers(5)}"
        )
    (folder / "t.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (folder / "t.toml").write_text(GENERIC_SPEC, encoding="utf-8")
    return folder / "t.csv", folder / "t.toml"


def test_same_bytes_in_process_in_a_pool_and_on_dask(cases: Path, tmp_path: Path) -> None:
    """One small sweep three ways, of a sentencing table and of an undated generic table
    (subsets and random orders); cells.parquet, summary.json and report.md are the same bytes."""
    _dask()
    table, spec = _generic_table(tmp_path)
    args: dict[str, Any] = {"grid": ["mu=0.1,0.3", "beta1=0.5,0.75"], "orders": 2}
    gen: dict[str, Any] = {
        "features": spec,
        "subsets": "kanton",
        "orders": 2,
        "grid": ["mu=0.1,0.3"],
    }
    sweep_cases(cases, tmp_path / "a", workers=0, **args)
    sweep_cases(table, tmp_path / "ga", workers=0, **gen)
    with executors.ProcessPool(2) as pool:
        sweep_cases(cases, tmp_path / "b", executor=pool, **args)
        sweep_cases(table, tmp_path / "gb", executor=pool, **gen)
    with executors.DaskCluster("dask-local", 2) as dask:
        sweep_cases(cases, tmp_path / "c", executor=dask, **args)
        sweep_cases(table, tmp_path / "gc", executor=dask, **gen)
    for x in ("", "g"):
        for name in ("cells.parquet", "summary.json", "report.md"):
            a = (tmp_path / f"{x}a" / name).read_bytes()
            assert a == (tmp_path / f"{x}b" / name).read_bytes(), name
            assert a == (tmp_path / f"{x}c" / name).read_bytes(), name
    assert len(cells(tmp_path / "a")) == 12
    assert len(cells(tmp_path / "ga")) == 3 * 3 * 2


def test_a_local_cluster_maps_the_files_and_runs_quietly(
    cases: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``dask-local``: the workers map the run folder's arrays (nothing is scattered) and were
    started with the quieter settings of ``executors._QUIET_CLUSTER`` and the allocator's
    thresholds; the cells are the same bytes as in-process."""
    _dask()
    args: dict[str, Any] = {"grid": ["mu=0.1,0.3"], "orders": 1}
    sweep_cases(cases, tmp_path / "a", workers=0, **args)
    with executors.DaskCluster("dask-local", 1) as dask:

        def refuse(*_a: Any, **_k: Any) -> Any:
            raise AssertionError("a LocalCluster's data sets are mapped, not scattered")

        monkeypatch.setattr(dask._client, "scatter", refuse)
        sweep_cases(cases, tmp_path / "b", executor=dask, **args)

        def settings() -> list[Any]:
            import os

            import dask.config

            keys = ["distributed.worker.profile.enabled", "distributed.admin.tick.interval"]
            return [dask.config.get(k) for k in keys] + [os.environ.get("MALLOC_TRIM_THRESHOLD_")]

        seen = list(dask._client.run(settings).values())
    assert seen == [[False, "500ms", str(executors.TRIM_THRESHOLD)]]
    a, b = (tmp_path / "a" / "cells.parquet"), (tmp_path / "b" / "cells.parquet")
    assert a.read_bytes() == b.read_bytes()


def test_an_existing_scheduler_by_address(
    cases: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--scheduler tcp://HOST:PORT``: a cluster started outside the sweep (on loopback); its
    workers inherited this process's pins, so no note about their machine code."""
    distributed = _dask()
    args: dict[str, Any] = {"grid": ["mu=0.1,0.3"], "orders": 1}
    sweep_cases(cases, tmp_path / "a", workers=0, **args)
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=50,
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        sweep_cases(cases, tmp_path / "b", scheduler=address, **args)
    a, b = (tmp_path / "a" / "cells.parquet"), (tmp_path / "b" / "cells.parquet")
    assert a.read_bytes() == b.read_bytes()
    assert "machine code" not in capsys.readouterr().err


def test_workers_on_other_machine_code_are_named_once(
    cases: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A worker whose OpenBLAS runs other kernels than this process's (started with another
    ``OPENBLAS_CORETYPE``): the sweep says so in one note, before its first cells, and runs."""
    distributed = _dask()
    from sentencing_cli.engine.codegen import machine_code

    here = machine_code()
    if here["blas"] in ("-", "sandybridge"):
        pytest.skip(f"numpy's BLAS here is {here['blas']!r}: no other OpenBLAS kernels to ask for")
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Sandybridge")  # (the workers inherit it)
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
            silence_logs=50,
        ) as cluster,
        executors.DaskCluster(cluster.scheduler_address) as dask,
    ):  # fmt: skip
        sweep_cases(cases, tmp_path / "b", executor=dask, grid=["mu=0.1"], orders=1)
        assert dask.check_machine_code() is None  # (once per cluster)
    err = capsys.readouterr().err
    notes = [line for line in err.splitlines() if "machine code" in line]
    assert len(notes) == 1, err
    assert notes[0].startswith("note: 1 of 1 Dask workers run other machine code than this")
    assert "OpenBLAS sandybridge" in notes[0]
    assert f"here: numba {here['numba']}, OpenBLAS {here['blas']}" in notes[0]
    sweep_cases(cases, tmp_path / "a", workers=0, grid=["mu=0.1"], orders=1)
    assert len(cells(tmp_path / "b")) == len(cells(tmp_path / "a")) > 0  # (and it ran)


def test_the_machine_code_note_counts_and_names_the_first_other_worker() -> None:
    from sentencing_cli.engine.codegen import machine_code_note

    here = {"numba": "x86-64-v3", "blas": "haswell"}
    workers = {
        "tcp://c:1": {"numba": "host znver4", "blas": "skylakex"},
        "tcp://a:1": here,
        "tcp://b:1": {"numba": "host icelake-server", "blas": "haswell"},
    }
    note = machine_code_note(here, workers)
    assert note is not None
    assert note.startswith(
        "2 of 3 Dask workers run other machine code than this process (tcp://b:1: numba host"
        " icelake-server, OpenBLAS haswell and 1 more; here: numba x86-64-v3, OpenBLAS haswell)"
    )
    assert note.endswith(
        "start the workers with NUMBA_CPU_NAME=x86-64-v3 NUMBA_CPU_FEATURES="
        " OPENBLAS_CORETYPE=Haswell (docs/sweep.md)"
    )
    assert machine_code_note(here, {}) is None


def test_without_dask_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    real = builtins.__import__

    def no_dask(name: str, *a: Any, **k: Any) -> Any:
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(ConfigError, match=r"pip install 'sentencing-cli\[dask\]'"):
        executors.make_executor(scheduler="dask-local")


def test_bad_scheduler_address() -> None:
    _dask()
    with pytest.raises(ConfigError, match="tcp://HOST:PORT or dask-local"):
        executors.make_executor(scheduler="localhost:8786")


# ------------------------------------------------------------------------------ simulations
def test_control_sweep_equals_the_simulation(tmp_path: Path) -> None:
    from sentencing_cli.simulate.control import ControlConfig
    from sentencing_cli.simulate.runner import control_summary, run_control_experiment

    summary = sweep_simulation(
        "control",
        tmp_path / "s",
        grid=["mu=0.1,0.3"],
        n=300,
        seed=4,
        seeds=2,
        executor=InProcess(),
    )
    rows = cells(tmp_path / "s")
    assert [(r["mu"], r["seed"]) for r in rows] == [(0.1, 4), (0.1, 5), (0.3, 4), (0.3, 5)]
    exp = run_control_experiment(ControlConfig(n=300, mu=0.1), [4, 5])
    per_seed = control_summary(exp)["algorithms"]["classical"]["per_seed"]
    assert [r["classical_average_regret_final"] for r in rows[:2]] == (
        per_seed["average_regret_final"]
    )
    assert summary["study"]["metrics"]["primary"] == "average_regret_final"


def test_examples_sweep_has_one_subset_per_example(tmp_path: Path) -> None:
    summary = sweep_simulation(
        "examples",
        tmp_path / "s",
        grid=["beta1=0.5,0.75"],
        n=200,
        seeds=2,
        examples=["feedback", "saturated"],
        executor=InProcess(),
    )
    assert list(summary["subsets"]) == ["feedback", "saturated"]
    assert summary["theorem1"]["cells_outside"] == 1  # beta1 = 0.75 with beta2 = 2/3
    assert len(cells(tmp_path / "s")) == 2 * 2 * 2


# ------------------------------------------------------------------------------ CLI
@pytest.mark.parametrize(
    "command",
    [
        ["sweep"],
        ["sweep", "cases"],
        ["sweep", "simulate", "control"],
        ["sweep", "simulate", "examples"],
    ],
)
def test_help_has_an_example(command: list[str]) -> None:
    res = runner.invoke(app, [*command, "--help"])
    assert res.exit_code == 0
    assert "Example: sentencing sweep" in res.stdout


def test_cli_sweep_prints_best_and_json(cases: Path, tmp_path: Path) -> None:
    res = runner.invoke(
        app,
        [
            "sweep",
            str(cases),
            "--out",
            str(tmp_path / "s"),
            "--grid",
            "mu=0.1,1.5",
            "--workers",
            "0",
        ],
    )
    assert res.exit_code == 0, res.stderr
    assert "best proposed: mu = " in res.stdout
    assert res.stderr.count("warning: 1 of 2 cells are outside Theorem 1") == 1
    res = runner.invoke(
        app,
        [
            "sweep",
            str(cases),
            "--out",
            str(tmp_path / "s"),
            "--grid",
            "mu=0.1,1.5",
            "--workers",
            "0",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.stderr
    assert json.loads(res.stdout)["n_rows"] == 2


def test_cli_simulate_control_sweep(tmp_path: Path) -> None:
    out = tmp_path / "c"
    args = ["sweep", "simulate", "control", "--out", str(out), "--grid", "mu=0.1,0.3"]
    res = runner.invoke(app, [*args, "--grid", "beta3=2,3", "--n", "200", "--seeds", "2"])
    assert res.exit_code == 0, res.stderr
    assert "best proposed: mu = " in res.stdout
    assert len(cells(out)) == 8
    assert (out / "figures" / "heatmap_1.png").exists()
    res = runner.invoke(app, [*args, "--n", "200", "--grid", "n=300"])
    assert res.exit_code == 2
    assert "n is both swept" in res.stderr


@pytest.mark.parametrize(
    ("args", "code", "fragment"),
    [
        (["--grid", "speed=1"], 2, "unknown parameter 'speed'"),
        (["--grid", "mu=-1"], 2, "mu must be > 0"),
        (["--grid", "mu=0.1", "--mu", "0.2"], 2, "mu is both swept"),
        (["--orders", "-1"], 2, "--orders must be >= 0"),
        (["--order-scheme", "reverse"], 2, "unknown scheme 'reverse'"),
        (["--subsets", "crime"], 1, "--subsets crime: no such column"),
        (["--workers", "-2"], 2, "--workers must be >= 0"),
        (["--scheduler", "localhost:8786"], 2, "tcp://HOST:PORT or dask-local"),
    ],
)
def test_cli_errors_are_one_line(
    cases: Path, tmp_path: Path, args: list[str], code: int, fragment: str
) -> None:
    res = runner.invoke(app, ["sweep", str(cases), "--out", str(tmp_path / "s"), *args])
    assert res.exit_code == code, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert lines[-1].startswith("error: "), res.stderr
    assert fragment in lines[-1], res.stderr
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "s" / "cells.parquet").exists()
    if "--subsets" not in args:  # refused before the table is read: nothing written at all
        assert not (tmp_path / "s").exists()


@given(
    keys=st.lists(st.sampled_from(["a", "b", None]), min_size=1, max_size=120),
    workers=st.integers(1, 5),
)
def test_dask_chunks_cover_every_task_once_in_order(keys: list[str | None], workers: int) -> None:
    """Every task in exactly one chunk, in order; a chunk holds consecutive tasks of one data set,
    at most DASK_CELLS_PER_TASK of them; the chunks of one run of tasks differ in size by one at
    most and come in a multiple of the workers unless there are too few tasks for that."""
    tasks = [executors.Task(len, (), k) for k in keys]
    chunks = executors._chunks(tasks, workers)
    assert [i for c in chunks for i in c] == list(range(len(tasks)))
    for c in chunks:
        assert 1 <= len(c) <= executors.DASK_CELLS_PER_TASK
        assert c == list(range(c[0], c[0] + len(c)))
        assert len({keys[i] for i in c}) == 1
    runs: list[list[list[int]]] = []
    for c in chunks:  # group the chunks back into runs of the same key
        if runs and keys[runs[-1][-1][-1]] == keys[c[0]] and runs[-1][-1][-1] + 1 == c[0]:
            runs[-1].append(c)
        else:
            runs.append([c])
    for run in runs:
        sizes = [len(c) for c in run]
        assert max(sizes) - min(sizes) <= 1
        if workers > 1:  # a multiple of the workers, unless one task per chunk is all there is
            assert len(run) % workers == 0 or len(run) == sum(sizes)
