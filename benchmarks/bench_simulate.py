"""Timing of `sentencing simulate`: the compiled closed loop, Monte Carlo and the full commands.

Run from the repository root:  python benchmarks/bench_simulate.py [--repeat 5]
Prints a Markdown table (medians of --repeat runs, wall-clock seconds) for benchmarks/RESULTS.md.
Compilation is excluded (the numba on-disk cache is warmed first); CLI rows include start-up
and imports, since that is what a user waits for.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

# Import the package from the working tree (the script is run from the repository root).
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.simulate.control import THETA_STAR, ControlConfig, control_loop, control_noise
from sentencing_cli.simulate.examples import ExampleSettings
from sentencing_cli.simulate.runner import (
    run_control_experiment,
    run_examples_experiment,
    write_control,
    write_examples,
)


def median_time(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def reference_loop(n: int) -> None:
    """The same loop run as plain Python (numba's py_func), for the speed ratio."""
    out = [np.empty(n) for _ in range(3)]
    rest = [np.empty(n) for _ in range(4)]
    control_loop.py_func(
        np.array(THETA_STAR),
        np.full(5, 0.01),
        control_noise(ControlConfig(n=n), 0),
        0.5,
        EngineConfig(model="tanh", mu=0.3, beta1=0.5, beta2=2 / 3).hyper,
        1e-3,
        2.0,
        *out,
        np.empty((n, 5)),
        *rest,
        np.zeros(n, dtype=np.bool_),
    )


def cli(args: list[str]) -> None:
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "sentencing_cli", "simulate", *args, "-q", "--out", d + "/o"]
        subprocess.run(cmd, check=True, cwd=Path(__file__).resolve().parents[1])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=5)
    repeat = parser.parse_args().repeat
    cfg = ControlConfig()
    settings = ExampleSettings()
    run_control_experiment(ControlConfig(n=10), [0])  # warm the numba cache
    rows: list[tuple[str, float]] = []

    rows.append(
        (
            "control, n=5000, both algorithms, 1 seed (compiled loop)",
            median_time(lambda: run_control_experiment(cfg, [0]), repeat),
        )
    )
    rows.append(
        (
            "control, same loop in plain Python (py_func), proposed only",
            median_time(lambda: reference_loop(5000), 1),
        )
    )
    rows.append(
        (
            "control, n=5000, 100 seeds x 2 algorithms (simulation only)",
            median_time(lambda: run_control_experiment(cfg, list(range(100))), repeat),
        )
    )

    def control_with_outputs(seeds: int) -> None:
        with tempfile.TemporaryDirectory() as d:
            write_control(run_control_experiment(cfg, list(range(seeds))), Path(d) / "o")

    rows.append(
        (
            "control, n=5000, 1 seed + parquet + summary + 8 figures (in process)",
            median_time(lambda: control_with_outputs(1), repeat),
        )
    )
    rows.append(
        (
            "control, n=5000, 100 seeds + outputs (in process)",
            median_time(lambda: control_with_outputs(100), max(1, repeat // 2)),
        )
    )
    rows.append(
        (
            "`sentencing simulate control` (CLI, n=5000, end to end)",
            median_time(lambda: cli(["control"]), max(1, repeat // 2)),
        )
    )
    rows.append(
        (
            "`sentencing simulate control --seeds 100` (CLI, end to end)",
            median_time(lambda: cli(["control", "--seeds", "100"]), max(1, repeat // 2)),
        )
    )
    rows.append(
        (
            "examples, 5 streams x n=5000 x 2 rules, 1 seed (simulation only)",
            median_time(lambda: run_examples_experiment(5000, [0], settings), repeat),
        )
    )

    def examples_with_outputs() -> None:
        with tempfile.TemporaryDirectory() as d:
            write_examples(run_examples_experiment(5000, [0], settings), Path(d) / "o")

    rows.append(
        (
            "examples, 1 seed + outputs + 6 figures (in process)",
            median_time(examples_with_outputs, max(1, repeat // 2)),
        )
    )
    rows.append(
        (
            "`sentencing simulate examples` (CLI, n=5000, end to end)",
            median_time(lambda: cli(["examples"]), max(1, repeat // 2)),
        )
    )
    print("| what | median wall time (s) |")
    print("|---|---:|")
    for name, t in rows:
        print(f"| {name} | {t:.3f} |")


if __name__ == "__main__":
    main()
