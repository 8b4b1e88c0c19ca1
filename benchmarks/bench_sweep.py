"""Benchmark: a 100-cell `sentencing sweep` over 87,588 and over 200,000 cases on each executor.

The issue's target (an executor's overhead under 10% of a cell's replay time) applies to cells of
100,000 cases or more, hence the second size; every section below is printed once per size.

Grid: ``mu`` (10 values) x ``noise_sd`` (10 values), the table's own order, both algorithms in
every cell (so 200 replays of 87,588 cases). Everything is measured in one run, interleaved, so
that the ratios share the machine's load:

* the floor: one *bare* cell, i.e. the cell function called in this process on in-memory arrays
  (both replays and their metrics), and the two bare ``replay()`` calls alone (median of
  ``--repeat`` cells);
* the cell phase of each executor (``--rounds`` runs each, interleaved; medians): every cell
  submitted and its result written to the cache the
  way ``sentencing sweep`` does (JSON, atomic rename), executor start-up excluded and reported
  apart; per-cell cost = wall time x workers / cells, overhead = per-cell cost / bare cell - 1;
* CPU time of the cell phase, this process and its finished worker processes together
  (``getrusage``), less that of starting and stopping the same executor without tasks: unlike
  wall time it hardly depends on what else runs on the machine;
* the steady state: ``STEADY`` more cells on the warm executor, each timing its own CPU
  inside the worker, while this process's CPU (client, a LocalCluster's scheduler, result
  handling) is timed around them: overhead per cell = worker CPU - bare cell CPU + this
  process's CPU. One-time costs (a worker's first touch of the memory map, its first oracle
  metrics) are in the CPU row above but not here;
* end to end: ``sweep_cases`` into a fresh folder (reading, validation, featurising, cells,
  summary, report).

The executors: in-process, a local pool of 1 and of 2 processes, a 2-worker Dask
``LocalCluster`` on 127.0.0.1 (skipped if the [dask] extra is absent), and, for comparison, a
1-worker pool and the LocalCluster with the allocator and profiler left at their defaults
(``tune=False``: what the executors did before they kept a worker's freed memory, see
``executors.tune_allocator``). Results of every executor are checked to be identical. The
wall-time speed-up of 2 workers (pool of 2 against pool of 1 and against in-process) needs an
idle core to mean anything: read it beside the load printed with it.

Usage (from the repository root)::

    python benchmarks/bench_sweep.py [--n 87588,200000] [--repeat 3] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sentencing_cli.data.generator import write_sample
from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.online import replay
from sentencing_cli.engine.state import EngineState
from sentencing_cli.io.atomic import write_bytes
from sentencing_cli.pipeline import executors as ex
from sentencing_cli.pipeline import sweep as sw

MU = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5]
STEADY = 20  # cells of the steady-state measurement
NOISE = [2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 6.5]


def _timed_cell(ds: ex.Dataset, engine: dict) -> float:
    """A cell that returns the CPU seconds it took in the worker."""
    t = time.process_time()
    sw.run_case_cell(ds, engine)
    return time.process_time() - t


def _steady_only(tasks: list[ex.Task], datasets: dict, rounds: int) -> None:
    """Cells on a warm executor, each timing its own CPU; this process's CPU around them."""
    picked = [ex.Task(_timed_cell, tasks[i].args, tasks[i].dataset) for i in range(0, 100, 10)]
    picked = picked * 2
    for rnd in range(rounds):
        for make in (ex.InProcess, lambda: ex.ProcessPool(1)):
            e = make()
            e.start()
            list(e.run(picked[:2], datasets))  # first touch of the map, the oracle's metrics
            t = time.process_time()
            inside = [r for _, r in e.run(picked, datasets)]
            parent = (time.process_time() - t) / len(picked)
            e.close()
            print(
                f"round {rnd + 1}, {e.name}: cell CPU median {statistics.median(inside) * 1e3:.1f}"
                f" ms; this process {parent * 1e3:.2f} ms per cell;"
                f" load {_load().split('load average: ')[-1]}"
            )


def _load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--n", default="87588,200000", help="cases per cell, comma-separated (one run each)"
    )
    ap.add_argument("--repeat", type=int, default=3, help="bare cells timed before each run")
    ap.add_argument("--rounds", type=int, default=3, help="runs of each executor (medians)")
    ap.add_argument(
        "--steady-only",
        action="store_true",
        help="only the steady state of the in-process and 1-worker pool executors, on 10"
        " configurations run twice (a short check, less exposed to a changing load)",
    )
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    t0, c0 = time.perf_counter(), _cpu()
    for n in [int(v) for v in args.n.split(",")]:
        print(f"\n## {n:,} cases per cell\n")
        bench(n, args)
    print(
        f"\nwhole benchmark: {time.perf_counter() - t0:.0f} s wall, {_cpu() - c0:.0f} s CPU"
        " (this process and its finished workers)"
    )


def _cpu() -> float:
    """CPU seconds of this process and of its finished (waited-for) descendants."""
    own = time.process_time()
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own + kids.ru_utime + kids.ru_stime


def bench(n: int, args: argparse.Namespace) -> None:
    """Every measurement for cells of ``n`` cases."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    cases = tmp / "cases.parquet"
    write_sample(cases, n, seed=0)
    grid = {"mu": MU, "noise_sd": NOISE}
    print(f"load before: {_load()}")

    plan, featurise = sw.plan_cases(
        cases, tmp / "plan", grid=grid, base={}, algorithms=("proposed", "classical"), orders=0,
        order_seed=0, order_scheme="within-date", subsets=None, features=None,
        batch_size=65_536, notify=lambda _m: None,
    )  # fmt: skip
    t = time.perf_counter()
    featurise()
    t_feat = time.perf_counter() - t
    tasks = [u.task for u in plan.units]
    ds = ex.load_dataset(next(iter(plan.datasets.values()))).materialised()
    print(
        f"{len(tasks)} cells, {ds.n:,} cases, d = {ds.phi.shape[1]}; featurised in {t_feat:.2f} s"
    )

    if args.steady_only:
        _steady_only(tasks, plan.datasets, args.rounds)
        return

    def bare_cell(i: int) -> float:
        t = time.perf_counter()
        sw.run_case_cell(ds, *tasks[i].args)
        return time.perf_counter() - t

    def bare_replay_cpu(i: int) -> float:
        t = time.process_time()
        for cfg in tasks[i].args[0].values():
            c = EngineConfig.from_dict(dict(cfg))
            replay(ds.phi, ds.y, EngineState.initial(c, ds.phi.shape[1]), lower=ds.lower,
                   upper=ds.upper, learn=ds.learn, offset=ds.offset)  # fmt: skip
        return time.process_time() - t

    def bare_cell_cpu(i: int) -> float:
        t = time.process_time()
        sw.run_case_cell(ds, *tasks[i].args)
        return time.process_time() - t

    def bare_replay(i: int) -> float:
        t = time.perf_counter()
        for cfg in tasks[i].args[0].values():
            c = EngineConfig.from_dict(dict(cfg))
            replay(ds.phi, ds.y, EngineState.initial(c, ds.phi.shape[1]), lower=ds.lower,
                   upper=ds.upper, learn=ds.learn, offset=ds.offset)  # fmt: skip
        return time.perf_counter() - t

    bare_cell(0), bare_replay(0)  # warm-up: compilation cache, page cache, oracle metrics

    cpu = _cpu

    def executor_phase(make) -> tuple[float, float, float, int, list]:  # type: ignore[no-untyped-def]
        # 1. start and stop only: the CPU that start-up and shut-down cost
        c0 = cpu()
        e = make()
        e.start()
        e.close()
        c_start = cpu() - c0
        # 2. start, run every cell, stop
        c0 = cpu()
        t = time.perf_counter()
        e = make()
        e.start()
        startup = time.perf_counter() - t
        cache = Path(tempfile.mkdtemp(dir=tmp))
        results = [None] * len(tasks)
        t = time.perf_counter()
        for i, res in e.run(tasks, plan.datasets):
            text = sw._encode(res)
            write_bytes(cache / f"{i}.json", text.encode(), force=True)
            results[i] = text
        wall = time.perf_counter() - t
        workers = e.workers
        # 3. steady state, workers warm: CPU inside the worker per cell, and in this process
        # (client, scheduler of a LocalCluster, result handling) per cell
        key = next(iter(plan.datasets))
        timed = [ex.Task(_timed_cell, tasks[i % len(tasks)].args, key) for i in range(STEADY)]
        p0 = time.process_time()
        inside = [r for _, r in e.run(timed, plan.datasets)]
        parent = (time.process_time() - p0) / STEADY
        e.close()
        cpu_cells = cpu() - c0 - c_start  # all len(tasks) + STEADY cells
        return startup, wall, cpu_cells, workers, results, statistics.median(inside), parent

    makers = {
        "in-process": ex.InProcess,
        "process pool, 1 worker": lambda: ex.ProcessPool(1),
        "process pool, 2 workers": lambda: ex.ProcessPool(2),
        "process pool, 1 worker, untuned": lambda: ex.ProcessPool(1, tune=False),
    }
    try:
        import distributed  # noqa: F401

        makers["Dask LocalCluster, 2 workers"] = lambda: ex.DaskCluster("dask-local", 2)
        makers["Dask LocalCluster, 2 workers, untuned"] = lambda: ex.DaskCluster(
            "dask-local", 2, tune=False
        )
    except ImportError:
        print("Dask not installed: LocalCluster skipped")

    measured: dict[str, list[tuple[float, float, float, int, bool]]] = {n: [] for n in makers}
    steady: dict[str, list[tuple[float, float]]] = {n: [] for n in makers}
    floors_cell, floors_replay, floors_cpu, floors_rep_cpu = [], [], [], []
    reference = None
    for rnd in range(args.rounds):
        for name, make in makers.items():
            # a floor measured right before each executor, so both see the same load
            floors_cell += [bare_cell(i) for i in range(args.repeat)]
            floors_replay += [bare_replay(i) for i in range(args.repeat)]
            floors_cpu += [bare_cell_cpu(i) for i in range(args.repeat)]
            floors_rep_cpu += [bare_replay_cpu(i) for i in range(args.repeat)]
            startup, wall, cpu_cells, workers, results, inside, parent = executor_phase(make)
            if reference is None:
                reference = results
            same = results == reference
            measured[name].append((startup, wall, cpu_cells, workers, same))
            steady[name].append((inside, parent))
            print(f"round {rnd + 1}, {name}: start-up {startup:.2f} s, cells {wall:.2f} s"
                  f" (CPU {cpu_cells:.2f} s), identical {same};"
                  f" load {_load().split('load average: ')[-1]}")  # fmt: skip
    rows = []
    for name, ms in measured.items():
        rows.append(
            (
                name,
                ms[0][3],
                statistics.median(m[0] for m in ms),
                statistics.median(m[1] for m in ms),
                statistics.median(m[2] for m in ms),
                all(m[4] for m in ms),
            )
        )
    cell = statistics.median(floors_cell)
    rep = statistics.median(floors_replay)
    cell_cpu = statistics.median(floors_cpu)
    rep_cpu = statistics.median(floors_rep_cpu)
    print(f"bare cell (2 replays + metrics): median {cell * 1e3:.1f} ms;"
          f" bare replays alone {rep * 1e3:.1f} ms")  # fmt: skip

    print()
    print("| executor | workers | start-up (s) | cells wall (s) | wall x workers / cell (ms) |"
          " overhead per cell (ms) | % of bare cell | % of bare replays | identical |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for name, workers, startup, wall, _, same in rows:
        per = wall * workers / len(tasks)
        over = per - cell
        print(
            f"| {name} | {workers} | {startup:.2f} | {wall:.2f} | {per * 1e3:.1f} |"
            f" {over * 1e3:+.1f} | {over / cell:+.1%} | {over / rep:+.1%} |"
            f" {'yes' if same else 'NO'} |"
        )
    print()
    print(f"CPU time (robust to the machine's load): bare cell {cell_cpu * 1e3:.1f} ms,"
          f" its two bare replays {rep_cpu * 1e3:.1f} ms")  # fmt: skip
    print("| executor | CPU per cell (ms) | CPU overhead per cell (ms) | % of bare cell CPU |")
    print("|---|---:|---:|---:|")
    for name, _, _, _, cpu_cells, _ in rows:
        per = cpu_cells / (len(tasks) + STEADY)  # the steady-state cells ran in the same window
        print(
            f"| {name} | {per * 1e3:.1f} | {(per - cell_cpu) * 1e3:+.1f} |"
            f" {(per - cell_cpu) / cell_cpu:+.1%} |"
        )
    walls = {name: wall for name, _, _, wall, _, _ in rows}
    print()
    print(f"Wall-time speed-up of 2 workers (load now: {_load().split('load average: ')[-1]}):")
    one, two = walls["process pool, 1 worker"], walls["process pool, 2 workers"]
    print(f"- pool of 2 against pool of 1: {one / two:.2f}x ({one:.2f} s -> {two:.2f} s)")
    print(f"- pool of 2 against in-process: {walls['in-process'] / two:.2f}x")
    if "Dask LocalCluster, 2 workers" in walls:
        dask2 = walls["Dask LocalCluster, 2 workers"]
        print(f"- LocalCluster of 2 against pool of 1: {one / dask2:.2f}x")
    print()
    print(f"Steady state ({STEADY} cells on warm workers; medians over the rounds):")
    print(
        "| executor | worker CPU per cell (ms) | this process's CPU per cell (ms) |"
        " overhead per cell (ms) | % of bare cell CPU | % of bare replays CPU |"
        " target < 10% (>= 100 k cases) |"
    )
    print("|---|---:|---:|---:|---:|---:|---|")
    for name, ms in steady.items():
        inside = statistics.median(m[0] for m in ms)
        parent = statistics.median(m[1] for m in ms)
        # in-process, the cell runs in this process: its CPU is counted once, inside
        over = inside - cell_cpu + (parent - inside if name == "in-process" else parent)
        verdict = ("met" if over < 0.1 * cell_cpu else "MISSED") if n >= 100_000 else "n/a"
        print(f"| {name} | {inside * 1e3:.1f} | {parent * 1e3:.1f} | {over * 1e3:+.2f} |"
              f" {over / cell_cpu:+.1%} | {over / rep_cpu:+.1%} | {verdict} |")  # fmt: skip

    print()
    print("| end to end `sweep_cases` | wall (s) |")
    print("|---|---:|")
    for name, kwargs in {
        "in-process (--workers 0)": {"workers": 0},
        "--workers 1": {"workers": 1},
        "--workers 2": {"workers": 2},
        "--scheduler dask-local --workers 2": {"workers": 2, "scheduler": "dask-local"},
    }.items():
        if "scheduler" in kwargs and "Dask LocalCluster, 2 workers" not in makers:
            continue
        t = time.perf_counter()
        sw.sweep_cases(cases, tmp / name.replace(" ", "_"), grid=grid, **kwargs)
        print(f"| {name} | {time.perf_counter() - t:.2f} |")
    print(f"\nload after: {_load()}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
