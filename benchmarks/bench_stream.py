"""Benchmark: stream a 10-million-case table through `sentencing replay` (both algorithms).

Generates the table with ``sentencing sample`` (Parquet), then runs ``sentencing replay`` and
``sentencing report`` in fresh subprocesses under ``/usr/bin/time -v`` (falling back to
``resource.getrusage(RUSAGE_CHILDREN)``) and reports wall time and peak resident memory.
Target: peak RSS under 1 GB, i.e. memory that does not grow with the number of cases.

Usage (from the repository root; needs a few GB of disk and several minutes)::

    python benchmarks/bench_stream.py [--n 10000000] [--workdir DIR] [--keep]
"""

from __future__ import annotations

import argparse
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(cmd: list[str], cwd: Path) -> tuple[float, float]:
    """Run ``cmd``; return (wall seconds, peak RSS in MB)."""
    timer = shutil.which("time") or ("/usr/bin/time" if Path("/usr/bin/time").exists() else None)
    t = time.perf_counter()
    if timer:
        res = subprocess.run([timer, "-v", *cmd], cwd=cwd, capture_output=True, text=True)
        wall = time.perf_counter() - t
        if res.returncode != 0:
            sys.exit(f"failed: {' '.join(cmd)}\n{res.stderr[-2000:]}")
        m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", res.stderr)
        return wall, int(m.group(1)) / 1024 if m else float("nan")
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    subprocess.run(cmd, cwd=cwd, check=True)
    wall = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return wall, max(peak, before) / 1024


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000_000)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--keep", action="store_true", help="keep the generated files")
    args = ap.parse_args()
    root = Path(__file__).resolve().parent.parent
    work = args.workdir or Path(tempfile.mkdtemp(prefix="bench-stream-"))
    work.mkdir(parents=True, exist_ok=True)
    cases = work / "cases.parquet"
    py = [sys.executable, "-m", "sentencing_cli"]
    try:
        gen = _run(
            [*py, "sample", "--n", str(args.n), "--seed", "0", "--out", str(cases), "--force"], root
        )
        rep = _run(
            [*py, "replay", str(cases), "--out", str(work / "run"), "--quiet", "--force"], root
        )
        rpt = _run([*py, "report", str(work / "run"), "--quiet", "--force"], root)
        size = (work / "run" / "predictions.parquet").stat().st_size / 2**20
        print(f"n = {args.n:,} cases ({cases.stat().st_size / 2**20:.0f} MB Parquet input)")
        print("| step | wall s | peak RSS MB | cases/s |")
        print("|---|---:|---:|---:|")
        for name, (wall, rss) in (
            ("sentencing sample", gen),
            ("sentencing replay (proposed + classical)", rep),
            ("sentencing report", rpt),
        ):
            print(f"| {name} | {wall:.1f} | {rss:.0f} | {args.n / wall:,.0f} |")
        print(f"predictions.parquet: {size:.0f} MB")
    finally:
        if not args.keep and args.workdir is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
