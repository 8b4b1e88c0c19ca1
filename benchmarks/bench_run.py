"""Benchmark: `sentencing run` on the bundled 5,000-case sample, fresh processes (issue 10).

Each run is a fresh ``python -m sentencing_cli run data/sample/cases.csv --out DIR --quiet`` in
the checkout being measured, under ``/usr/bin/time -v`` (wall, user + system CPU, peak RSS of
the largest process). With ``--before OLD`` an older checkout runs interleaved with this one,
run by run, so that both see the same load; ``--floor`` adds a process that only starts Python
and imports numpy and pyarrow. Every output of this checkout is compared, byte for byte, with
the committed ``reports/sample/`` (PNG and SVG figures included).

``--stages`` prints where one run's time goes instead: wall and CPU seconds per stage of one
process (imports, replay, report numbers, figures), from timers put around the functions.

Usage (from the repository root; one warm-up run of each checkout first, which also compiles
its numba cache)::

    python benchmarks/bench_run.py --repeat 5 --before ../before --floor
    python benchmarks/bench_run.py --stages
    SENTENCING_FIGURE_WORKERS=0 python benchmarks/bench_run.py --stages   # all in one process
"""

from __future__ import annotations

import argparse
import filecmp
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = "data/sample/cases.csv"
_TIME = re.compile(
    r"User time \(seconds\): ([\d.]+).*?System time \(seconds\): ([\d.]+).*?"
    r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+).*?"
    r"Maximum resident set size \(kbytes\): (\d+)",
    re.S,
)


def _seconds(clock: str) -> float:
    parts = [float(p) for p in clock.split(":")]
    return sum(p * 60**i for i, p in enumerate(reversed(parts)))


def timed(argv: list[str], cwd: Path) -> tuple[float, float, float]:
    """``(wall s, CPU s, peak RSS MB)`` of one fresh process (children included in CPU)."""
    proc = subprocess.run(
        ["/usr/bin/time", "-v", *argv], cwd=cwd, capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(argv)}\n{proc.stderr[-2000:]}")
    m = _TIME.search(proc.stderr)
    if m is None:
        raise SystemExit(f"no /usr/bin/time -v output:\n{proc.stderr[-2000:]}")
    user, system, clock, rss = m.groups()
    return _seconds(clock), float(user) + float(system), int(rss) / 1024


def run_argv(out: Path) -> list[str]:
    return [sys.executable, "-m", "sentencing_cli", "run", SAMPLE, "--out", str(out), "--quiet"]


def same_as_committed(out: Path) -> list[str]:
    """The committed files of ``reports/sample/`` that ``out`` does not reproduce exactly."""
    ref = ROOT / "reports" / "sample"
    # the committed files only: a run leaves the untracked ones (manifest.json, report.html,
    # predictions.parquet, ...; see reports/sample/.gitignore) beside them, with timestamps
    tracked = subprocess.run(
        ["git", "ls-files", "-z", "."], cwd=ref, capture_output=True, text=True, check=True
    ).stdout.split("\0")
    bad = []
    for name in sorted(t for t in tracked if t):
        path, rel = ref / name, Path(name)
        if path.name != ".gitignore":
            other = out / rel
            if not other.is_file() or not filecmp.cmp(path, other, shallow=False):
                bad.append(str(rel))
    return bad


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def compare(repeat: int, before: Path | None, floor: bool) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench-run-"))
    floor_argv = [sys.executable, "-c", "import numpy, pyarrow.csv; pyarrow.csv.read_csv("
                  f"{SAMPLE!r})"]  # fmt: skip
    ways: dict[str, tuple[list[str], Path]] = {}
    if floor:
        ways["floor: python importing numpy + pyarrow, reading the sample"] = (floor_argv, ROOT)
    if before is not None:
        ways["before"] = (run_argv(tmp / "before"), before.resolve())
    ways["after (this checkout)"] = (run_argv(tmp / "after"), ROOT)
    results: dict[str, list[tuple[float, float, float]]] = {k: [] for k in ways}
    print(f"load average at the start: {load()}")
    for argv, cwd in ways.values():  # warm-up (numba caches, page cache)
        timed(argv, cwd)
    for i in range(repeat):
        for name, (argv, cwd) in ways.items():
            for d in ("before", "after"):
                shutil.rmtree(tmp / d, ignore_errors=True)
            results[name].append(timed(argv, cwd))
            if name.startswith("after"):
                bad = same_as_committed(tmp / "after")
                if bad:
                    raise SystemExit(f"run {i}: differs from reports/sample/: {bad}")
    print(f"load average at the end: {load()}")
    base = statistics.median(w for w, _, _ in results["before"]) if before else None
    print("\n| process | wall s (median) | CPU s (median) | peak RSS MB | wall / before |")
    print("|---|---:|---:|---:|---:|")
    for name, rows in results.items():
        wall = statistics.median(r[0] for r in rows)
        cpu = statistics.median(r[1] for r in rows)
        rss = statistics.median(r[2] for r in rows)
        ratio = f"{wall / base:.2f}" if base else ""
        print(f"| {name} | {wall:.2f} | {cpu:.2f} | {rss:.0f} | {ratio} |")
    print(f"\nall {repeat} runs of this checkout reproduce reports/sample/ byte for byte")
    shutil.rmtree(tmp, ignore_errors=True)


_STAGES = r"""
import sys, time, importlib
T0w, T0c = time.perf_counter(), time.process_time()
rows = []
def mark(name, w0, c0):
    rows.append((name, time.perf_counter() - w0, time.process_time() - c0))
def timed(modname, attr, label):
    mod = importlib.import_module(modname)
    f = getattr(mod, attr)
    def g(*a, **k):
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            return f(*a, **k)
        finally:
            mark(label, w0, c0)
    setattr(mod, attr, g)
def block(label, stmt):
    w0, c0 = time.perf_counter(), time.process_time()
    exec(stmt, {})
    mark(label, w0, c0)
block("import numpy, pyarrow", "import numpy, pyarrow, pyarrow.compute, pyarrow.parquet")
block("import the CLI (typer, rich)", "import sentencing_cli.cli")
block("import the pipeline (engine, numba)", "import sentencing_cli.pipeline.run")
block("import the report (no matplotlib)", "import sentencing_cli.report.render")
timed("sentencing_cli.pipeline.run", "replay_to_dir", "replay (read, featurise, replay, write)")
timed("sentencing_cli.report.render", "compute", "report numbers: metrics")
timed("sentencing_cli.report.league", "league_parts", "report numbers: league (first read)")
timed("sentencing_cli.report.circumstances", "circumstances", "report numbers: bias, learning")
timed("sentencing_cli.report.figure_pool", "figure_batch", "figures (drawn here: all)")
import contextlib
from sentencing_cli.report import figure_pool as fp
_batch = fp.figure_batch
@contextlib.contextmanager
def batch():
    w0, c0 = time.perf_counter(), time.process_time()
    with _batch():
        yield
        mark("figures: handing out / drawing here", w0, c0)
        w0, c0 = time.perf_counter(), time.process_time()
    mark("figures: waiting for the workers", w0, c0)
fp.figure_batch = batch
_close = fp.FigurePool.close
def close(self, abort=False):
    _close(self, abort)
    for stem, pid, cpu in self.timings:
        rows.append((f"  worker {pid}: {stem}", float("nan"), cpu))
fp.FigurePool.close = close
timed("sentencing_cli.report.render", "_render", "report: tables, figures, md, html")
sys.argv = ["sentencing", "run", "data/sample/cases.csv", "--out", sys.argv[1], "--quiet"]
from sentencing_cli.cli import main
try:
    main()
except SystemExit:
    pass
tw, tc = time.perf_counter() - T0w, time.process_time() - T0c
print("| stage | wall s | CPU s (this process) | share of wall |")
print("|---|---:|---:|---:|")
for n, w, c in rows:
    if w != w:  # a worker's figure: CPU only
        print(f"| {n} | | {c:.3f} | |")
    else:
        print(f"| {n} | {w:.3f} | {c:.3f} | {w / tw:.0%} |")
print(f"| whole process after the interpreter started | {tw:.3f} | {tc:.3f} | 100% |")
import resource
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
print(f"| the figure workers, whole processes (CPU) | | {ru.ru_utime + ru.ru_stime:.3f} | |")
"""


def stages() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench-run-"))
    code = _STAGES.replace('timed("sentencing_cli.report.figure_pool", "figure_batch", '
                           '"figures (drawn here: all)")\n', "")  # fmt: skip
    print(f"load average: {load()}; {os.environ.get('SENTENCING_FIGURE_WORKERS', 'default')}"
          " figure workers")  # fmt: skip
    # (an ordinary exit: the command's own quick exit would skip the table printed after it)
    env = {**os.environ, "SENTENCING_ORDINARY_EXIT": "1"}
    warm = [sys.executable, "-c", code, str(tmp / "warm")]
    subprocess.run(warm, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    subprocess.run([sys.executable, "-c", code, str(tmp / "r")], cwd=ROOT, env=env, check=True)
    shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--before", type=Path, help="an older checkout, run interleaved")
    ap.add_argument("--floor", action="store_true", help="also time the import + read floor")
    ap.add_argument("--stages", action="store_true", help="one run's stage table instead")
    args = ap.parse_args()
    if args.stages:
        stages()
    else:
        compare(args.repeat, args.before, args.floor)


if __name__ == "__main__":
    main()
