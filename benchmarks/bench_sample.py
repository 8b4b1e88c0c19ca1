"""Benchmark: where `sentencing sample` spends its CPU time, by stage.

One fresh process measures the imports the command needs (CPU seconds of
``python -c "import sentencing_cli.data.generator"``, minus a bare ``python -c pass``); then, in
process, :func:`sentencing_cli.data.generator.write_sample` writes ``--n`` cases to Parquet with
its default threads while the stages are timed by the CPU time of the thread that runs them
(``time.thread_time``), summed over the worker threads:

- random draws and the sentencing mechanism (``_chunk`` minus the two parts below),
- the oracle (``_clip_round_mean``, both calls of a chunk),
- the Arrow columns (case ids, columns from buffers, text columns taken by code),
- writing the Parquet file (``ParquetWriter.write_table``, in the main thread),
- the SHA-256 of the file (``scan_bytes``).

Output: a Markdown table (seconds and share of the process's CPU time) and the wall time.
Usage (from the repository root)::

    python benchmarks/bench_sample.py --n 2000000
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _cpu_of(code: str) -> float:
    """CPU seconds (user + system) of a fresh ``python -c code`` (the best of 3)."""
    best = float("inf")
    for _ in range(3):
        before = os.times()
        subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)
        after = os.times()
        cpu = (after.children_user - before.children_user) + (
            after.children_system - before.children_system
        )
        best = min(best, cpu)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2_000_000)
    args = ap.parse_args()
    imports = _cpu_of("import sentencing_cli.data.generator") - _cpu_of("pass")

    sys.path.insert(0, str(ROOT))
    import pyarrow.parquet as pq

    import sentencing_cli.data.generator as g
    import sentencing_cli.data.sniff as sniff

    acc: dict[str, float] = defaultdict(float)
    lock = threading.Lock()

    def timed(name: str, fn):
        def run(*a, **k):
            t = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                with lock:
                    acc[name] += time.thread_time() - t

        return run

    class _TimedTake:
        def __init__(self, names) -> None:
            self.names = names

        def take(self, idx):
            return timed("arrow", self.names.take)(idx)

    g._chunk = timed("chunk", g._chunk)
    g._clip_round_mean = timed("oracle", g._clip_round_mean)
    g._arrow = timed("arrow", g._arrow)
    g._case_ids = timed("arrow", g._case_ids)
    for name in ("_TYPE_NAMES", "_PROVINCE_NAMES", "_SEX_NAMES"):
        setattr(g, name, _TimedTake(getattr(g, name)))
    pq.ParquetWriter.write_table = timed("write", pq.ParquetWriter.write_table)
    sniff.scan_bytes = timed("hash", sniff.scan_bytes)

    with tempfile.TemporaryDirectory(prefix="bench-sample-") as work:
        g.write_sample(Path(work) / "cases.parquet", 1000, 0)  # warm-up: page cache, tables
        acc.clear()
        cpu0, wall0 = time.process_time(), time.perf_counter()
        g.write_sample(Path(work) / "cases.parquet", args.n, 0, force=True)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0

    # the oracle's second call (special mitigation) is inside _chunk, as are the Arrow columns
    # and the draws; the Arrow total double counts _arrow inside _case_ids (none) only
    rows = {
        "imports (fresh process, minus bare Python)": imports,
        "random draws and mechanism": acc["chunk"] - acc["oracle"] - acc["arrow"],
        "oracle (`_clip_round_mean`)": acc["oracle"],
        "Arrow columns (ids, buffers, text by code)": acc["arrow"],
        "write Parquet (`write_table`)": acc["write"],
        "SHA-256 of the file": acc["hash"],
    }
    total = imports + cpu
    print(f"n = {args.n:,}; {os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.2f}")
    print(f"in process: {wall:.2f} s wall, {cpu:.2f} s CPU; with the imports {total:.2f} s CPU\n")
    print("| stage | CPU s | share |")
    print("|---|---:|---:|")
    for name, sec in rows.items():
        print(f"| {name} | {sec:.2f} | {sec / total:.0%} |")
    rest = total - sum(rows.values())
    print(f"| other (threads, Python, page faults) | {rest:.2f} | {rest / total:.0%} |")
    print(f"| total | {total:.2f} | 100% |")


if __name__ == "__main__":
    main()
