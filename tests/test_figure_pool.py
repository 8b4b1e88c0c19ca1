"""The report's figures drawn in worker processes (``report/figure_pool.py``): the same bytes as
drawn in this process, errors that abort the report with nothing half-written, warnings raised
again here, no worker left behind."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from sentencing_cli.errors import ConfigError
from sentencing_cli.report import _sums
from sentencing_cli.report import figure_pool as fp
from sentencing_cli.report.figure_pool import FigureJob, draw, figure_batch, figure_pool

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "reports" / "sample"


def _jobs() -> list[FigureJob]:
    """Figures of every builder module, with mathtext, Chinese labels and many artists."""
    rng = np.random.default_rng(3)
    k = np.arange(1, 301)
    curves = {"proposed": (k, 1 / np.sqrt(k)), "classical": (k, 1.2 / np.sqrt(k))}
    y = rng.gamma(2.0, 10.0, 400)
    preds = {"proposed": y + rng.normal(0, 3, 400), "classical": y + rng.normal(1, 4, 400)}
    groups = {"tier": {g: {s: {"n": 10 + i, "bias": 0.1 * i, "se": 0.05} for s in preds}
                       for i, g in enumerate(["minor", "serious", "grave"])},
              "province": {p: {s: {"n": 5, "bias": -0.2, "se": 0.1} for s in preds}
                           for p in ["广东", "北京", "四川"]}}  # fmt: skip
    lo, hi = float(y.min()), float(y.max())
    grid = _sums.hexbin_grid((lo, hi, lo, hi), 40)
    hexbins = {s: _sums.hexbin_counts(y, p, grid) for s, p in preds.items()}
    edges = np.linspace(-10.0, 10.0, 61)
    counts = {s: _sums.histogram_counts(y, p, edges) for s, p in preds.items()}
    bars = (["2019", "2020"], {"proposed": [0.3, None], "classical": [0.4, 0.35]})
    bias = (groups, list(preds), [("tier", "tier"), ("province", "province")], "months")
    return [
        FigureJob("figures.running_criterion_figure", "running", (curves,)),
        FigureJob("figures.grouped_bar_figure", "bars", bars, {"xlabel": "y", "title": "t"}),
        FigureJob("figures.predicted_actual_figure", "hexbin", (hexbins, (lo, hi), 40)),
        FigureJob("figures.error_distribution_figure", "errors", (counts, edges)),
        FigureJob("bias_figures.bias_by_group_figure", "bias_group", bias),
    ]


def _digests(folder: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.iterdir())
        if p.is_file()
    }


def _no_workers_left() -> bool:
    out = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True, check=True).stdout
    return "figure_pool import _worker_main" not in out


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_workers_write_the_same_bytes_as_this_process(tmp_path: Path, workers: int) -> None:
    here, there = tmp_path / "here", tmp_path / "there"
    with figure_pool(workers=0), figure_batch():
        for job in _jobs():
            draw(job, here)
    with figure_pool(workers=workers) as pool, figure_batch():
        assert pool is not None
        for job in reversed(_jobs()):  # another order, spread over the workers
            paths = draw(job, there)
            assert [p.name for p in paths] == [f"{job.stem}.png", f"{job.stem}.svg"]
    assert _digests(there) == _digests(here)
    assert len(_digests(here)) == 2 * len(_jobs())
    assert _no_workers_left()


def test_run_reproduces_the_committed_sample_with_workers(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from sentencing_cli.pipeline.run import run

    out = tmp_path / "r"
    with figure_pool(workers=2) as pool:  # `run` reuses it, as it would start its own
        assert pool is not None
        run(ROOT / "data" / "sample" / "cases.csv", out)
    assert len({pid for _, pid, _ in pool.timings}) == 2  # the forked worker drew too
    assert capfd.readouterr().err == ""  # no warning, no log line of a worker
    figures = sorted((COMMITTED / "figures").iterdir())
    assert len(figures) == 20
    for ref in figures:
        assert (out / "figures" / ref.name).read_bytes() == ref.read_bytes(), ref.name
    assert (out / "report.md").read_bytes() == (COMMITTED / "report.md").read_bytes()
    assert _no_workers_left()


def _boom_figure() -> None:  # not a builder: FigureJob refuses it below
    raise AssertionError


def test_a_failing_figure_aborts_the_batch_and_stops_the_workers(tmp_path: Path) -> None:
    # a builder given arguments it cannot use raises in the worker: the error comes here,
    # with the worker's traceback as its cause, and no worker is left
    bad = FigureJob("figures.running_criterion_figure", "bad", ({"x": 5},))  # not (k, value)

    def report() -> None:
        with figure_pool(workers=2), figure_batch():
            for job in _jobs():
                draw(job, tmp_path)
            draw(bad, tmp_path)

    with pytest.raises(TypeError) as info:
        report()
    assert "Traceback" in str(info.value.__cause__)
    assert "running_criterion_figure" in str(info.value.__cause__)
    assert _no_workers_left()
    assert not (tmp_path / "bad.png").exists()


def test_an_error_of_the_report_stops_the_workers_before_it_propagates(tmp_path: Path) -> None:
    pools = []

    def report() -> None:
        with figure_pool(workers=2) as pool, figure_batch():
            pools.append(pool)
            for job in _jobs():
                draw(job, tmp_path)
            raise KeyboardInterrupt  # Ctrl-C while the workers draw

    with pytest.raises(KeyboardInterrupt):
        report()
    assert pools[0] is not None
    assert pools[0].closed
    assert _no_workers_left()
    before = _digests(tmp_path)
    # nothing is written after the pool was closed (the staged folder can be removed safely)
    subprocess.run([sys.executable, "-c", "import time; time.sleep(0.5)"], check=True)
    assert _digests(tmp_path) == before


def test_a_failed_run_leaves_nothing_and_no_worker(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("case_id,judgment_date\n1,not a date\n", encoding="utf-8")
    env = {**os.environ, fp.WORKERS_ENV: "2"}
    cmd = [sys.executable, "-m", "sentencing_cli", "run", str(bad), "--out",
           str(tmp_path / "r"), "--quiet"]  # fmt: skip
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    assert done.returncode != 0
    assert done.stderr.startswith("error: ")
    assert done.stderr.count("\n") == 1
    assert not (tmp_path / "r").exists()
    assert _no_workers_left()


def test_warnings_of_a_worker_are_raised_here(tmp_path: Path) -> None:
    # an empty extent: matplotlib warns in the worker (singular limits); the warning reaches
    # this process
    job = FigureJob("figures.predicted_actual_figure", "empty", ({"a": np.zeros(0)}, (1.0, 1.0)))
    with warnings.catch_warnings(record=True) as here:
        warnings.simplefilter("always")
        with figure_pool(workers=0), figure_batch():
            draw(job, tmp_path / "here")
    with warnings.catch_warnings(record=True) as there:
        warnings.simplefilter("always")
        with figure_pool(workers=1), figure_batch():
            draw(job, tmp_path / "there")
    assert here, "the job must warn for this test to mean anything"
    assert [(type(w.message), str(w.message)) for w in there] == [
        (type(w.message), str(w.message)) for w in here
    ]
    assert _digests(tmp_path / "there") == _digests(tmp_path / "here")


def test_large_jobs_are_drawn_here(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    job = _jobs()[2]
    monkeypatch.setattr(fp, "INLINE_BYTES", job.nbytes() - 1)
    with figure_pool(workers=1) as pool:
        assert pool is not None
        monkeypatch.setattr(pool, "submit", _boom_figure)  # a worker must not get it
        with figure_batch():
            paths = draw(job, tmp_path)
        assert all(p.is_file() for p in paths)  # written at once, in this process


def test_job_builders_are_only_report_figures() -> None:
    with pytest.raises(ValueError, match="not a report figure builder"):
        FigureJob("os.system", "x")
    with pytest.raises(ValueError, match="not a report figure builder"):
        FigureJob("figures.save", "x")


def test_worker_count_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(fp.WORKERS_ENV, "0")
    assert fp.default_workers() == 0
    monkeypatch.setenv(fp.WORKERS_ENV, "2")
    assert fp.default_workers() == 2
    monkeypatch.setenv(fp.WORKERS_ENV, "two")
    with pytest.raises(ConfigError, match=fp.WORKERS_ENV):
        fp.default_workers()
    monkeypatch.delenv(fp.WORKERS_ENV)
    cores = len(os.sched_getaffinity(0))
    assert fp.default_workers() == (0 if cores < 2 else min(cores, fp.MAX_WORKERS))


def test_a_pool_inside_a_pool_is_the_same_pool() -> None:
    with figure_pool(workers=1) as outer, figure_pool(workers=3) as inner:
        assert inner is outer
    assert outer is not None
    assert outer.closed


@pytest.mark.parametrize("workers", ["0", "2"])
def test_a_failing_figure_leaves_no_report(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, workers: str
) -> None:
    from sentencing_cli.data.generator import write_sample
    from sentencing_cli.engine import config as engine_config
    from sentencing_cli.pipeline import replay as rp
    from sentencing_cli.report import render as rep

    write_sample(tmp_path / "cases.csv", 300, seed=2)
    replay = tmp_path / "replay"
    rp.replay_to_dir(tmp_path / "cases.csv", replay, engine_config.engine_configs())
    before = sorted(p.name for p in replay.iterdir())
    figures_of = rep._figures

    def figures_and_a_bad_one(data: object, folder: Path, step: object = None) -> object:
        made = figures_of(data, folder, step)  # type: ignore[arg-type]
        draw(FigureJob("figures.running_criterion_figure", "bad", ({"x": 5},)), folder)
        return made

    monkeypatch.setattr(rep, "_figures", figures_and_a_bad_one)
    monkeypatch.setenv(fp.WORKERS_ENV, workers)
    with pytest.raises(TypeError):
        rep.write_report(replay, tmp_path / "report")
    assert not (tmp_path / "report").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases.csv", "replay"]  # no staging
    with pytest.raises(TypeError):
        rep.write_report(replay)  # into the replay folder itself: left as it was
    assert sorted(p.name for p in replay.iterdir()) == before
    assert _no_workers_left()


def test_ctrl_c_while_waiting_stops_the_workers(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    def interrupted(self: fp.FigurePool) -> None:
        raise KeyboardInterrupt

    pools = []

    def report() -> None:
        with figure_pool(workers=2) as outer, figure_pool() as inner, figure_batch():
            pools.append((outer, inner))
            for job in _jobs():
                draw(job, tmp_path)
            monkeypatch.setattr(fp.FigurePool, "wait", interrupted)

    with pytest.raises(KeyboardInterrupt):
        report()
    outer, inner = pools[0]
    assert inner is outer
    assert outer is not None
    assert outer.closed
    assert _no_workers_left()


def test_an_error_through_a_reused_pool_stops_its_workers() -> None:
    with figure_pool(workers=1) as outer:
        with pytest.raises(RuntimeError), figure_pool():
            raise RuntimeError("the replay failed")  # (the staged folder is removed next)
        assert outer is not None
        assert outer.closed
    assert _no_workers_left()


_POOL_SCRIPT = """
import sys
from sentencing_cli.report.figure_pool import FigureJob, draw, figure_batch, figure_pool
with figure_pool(workers=3) as pool, figure_batch():
    assert pool is not None
    for i in range(6):
        kwargs = {"xlabel": "g", "title": "t"}
        job = FigureJob("figures.grouped_bar_figure", f"bars{i}", (["a"], {"x": [0.5]}), kwargs)
        draw(job, sys.argv[1])
"""


def test_the_pool_under_default_warnings_prints_nothing(tmp_path: Path) -> None:
    # `-W default` shows ResourceWarnings: every worker (the first one and its two forks)
    # closes its pipes, and each fork closes only the pipes still open in it (a fork that
    # closed one twice died with a traceback on stderr, leaving its figures to the others).
    # `run` and `report` use this same pool; a script is used instead of `sentencing run`
    # so that no numba compilation (a cold cache in the test session) is waited for
    env = {**os.environ, "PYTHONWARNINGS": "default"}
    cmd = [sys.executable, "-c", _POOL_SCRIPT, str(tmp_path)]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert len(list(tmp_path.glob("bars*.png"))) == 6
    assert _no_workers_left()
