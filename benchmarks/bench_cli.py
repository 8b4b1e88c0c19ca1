"""Benchmark: `sentencing run` on 87,588 cases (the paper's count), end to end and by stage.

Stages, each timed on its own in this process (medians of ``--repeat`` runs) after one warm-up:
start-up (a fresh interpreter importing the CLI), reading (validation + canonical batches),
featurising, replay (both algorithms, side by side), report (metrics, tables, figures, HTML).
End to end is a fresh ``python -m sentencing_cli run CASES --quiet`` subprocess.

Usage (from the repository root)::

    python benchmarks/bench_cli.py [--n 87588] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Import the package from the working tree (the script is run from the repository root).
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sentencing_cli.data.features import Featuriser, load_feature_spec
from sentencing_cli.data.generator import write_sample
from sentencing_cli.data.stream import read_cases
from sentencing_cli.engine import config as engine_config
from sentencing_cli.pipeline import replay as rp
from sentencing_cli.report import render as rep


def _median(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=87_588)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-cli-"))
    cases = tmp / "cases.parquet"
    write_sample(cases, args.n, seed=0)
    spec = load_feature_spec(None)
    cwd = Path(__file__).resolve().parent.parent

    def startup() -> None:
        subprocess.run([sys.executable, "-c", "import sentencing_cli.cli"], check=True, cwd=cwd)

    def reading() -> list:
        return list(read_cases(cases, spec))

    tables = reading()

    def featurising() -> list:
        feat = Featuriser(spec)
        return [feat.transform(t) for t in tables]

    batches = featurising()
    configs = engine_config.engine_configs()

    def replaying() -> None:
        rp.replay_batches(batches, rp.initial_states(configs, batches[0].phi.shape[1]))

    replaying()  # warm-up (compiled kernel loaded from the numba cache)
    run_dir = tmp / "run"
    rp.replay_to_dir(cases, run_dir, configs)
    counter = iter(range(10**6))

    def reporting() -> None:
        rep.write_report(run_dir, tmp / f"rep{next(counter)}")

    def end_to_end() -> None:
        out = tmp / f"e2e{next(counter)}"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "sentencing_cli",
                "run",
                str(cases),
                "--quiet",
                "--out",
                str(out),
            ],
            check=True,
            cwd=cwd,
        )

    rows = {
        "start-up (fresh interpreter, import CLI)": _median(startup, args.repeat),
        "reading (validate + canonical batches)": _median(reading, args.repeat),
        "featurising": _median(featurising, args.repeat),
        "replay (proposed + classical)": _median(replaying, args.repeat),
        "report (metrics, tables, figures, HTML)": _median(reporting, args.repeat),
    }
    total = _median(end_to_end, args.repeat)
    print(f"n = {args.n:,} cases, medians of {args.repeat} runs")
    print("| stage | seconds | share of end to end |")
    print("|---|---:|---:|")
    for name, sec in rows.items():
        print(f"| {name} | {sec:.3f} | {sec / total:.0%} |")
    print(f"| **end to end** (`sentencing run`, subprocess) | {total:.3f} | 100% |")
    print(f"replay throughput: {args.n / rows['replay (proposed + classical)']:,.0f} cases/s")


if __name__ == "__main__":
    main()
