"""Benchmark: `sentencing run` on the bundled sample, and the report's stages, against floors.

Three parts, each printing a Markdown table (with the load average, ``os.getloadavg``):

1. ``--run`` (default): ``sentencing run`` on the bundled 5,000-case sample as fresh processes
   under ``/usr/bin/time -v`` (wall, CPU = user + system, peak RSS), ``--repeat`` times, medians;
   beside it the **floor**, a fresh Python process that imports numpy and pyarrow and reads the
   sample (what no command can avoid), and with ``--before DIR`` the same command with the code
   checked out in ``DIR`` (``PYTHONPATH``), interleaved run by run so that both see the same load.
2. ``--breakdown``: where the time of one ``sentencing run`` on the sample goes, in one fresh
   process: the imports (the CLI, the pipeline with the compiled engine, the report, matplotlib),
   the replay, the report's metrics, the league table (reading, metrics, paired tests), each
   figure (drawing the Figure, saving the PNG, saving the SVG) and the tables, Markdown and HTML.
3. ``--report DIR``: the report of an existing replay folder (for example a 2- or 10-million-case
   ``sentencing replay`` from ``benchmarks/bench_stream.py --keep``), as fresh ``sentencing
   report`` processes (with ``--before``, the old code too, interleaved, and the sha256 of every
   output file compared: the byte-identity check) and by stage in process (wall, CPU, peak RSS).

Usage (from the repository root)::

    python benchmarks/bench_report.py --repeat 5 --breakdown
    python benchmarks/bench_report.py --repeat 5 --before ../old-checkout
    python benchmarks/bench_report.py --no-run --report /tmp/run-2m
    python benchmarks/bench_report.py --no-run --report /tmp/run-10m --before ../old \\
        --report-repeat 3
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "data" / "sample" / "cases.csv"

FLOOR = """
import sys
import numpy, pyarrow.csv
pyarrow.csv.read_csv(sys.argv[1])
"""

Result = tuple[float, float, float]  # wall seconds, CPU seconds (user + system), peak RSS MB


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


def _timed(cmd: list[str], cwd: Path, env: dict[str, str]) -> Result:
    timer = shutil.which("time") or "/usr/bin/time"
    t = time.perf_counter()
    res = subprocess.run([timer, "-v", *cmd], cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{res.stderr[-3000:]}")

    def grab(pattern: str) -> float:
        m = re.search(pattern, res.stderr)
        return float(m.group(1)) if m else float("nan")

    cpu = grab(r"User time \(seconds\): ([\d.]+)") + grab(r"System time \(seconds\): ([\d.]+)")
    return wall, cpu, grab(r"Maximum resident set size \(kbytes\): (\d+)") / 1024


def _env(code: Path | None) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    if code is not None:
        env["PYTHONPATH"] = str(code)
    return env


def _median(results: list[Result]) -> Result:
    return tuple(statistics.median(r[i] for r in results) for i in range(3))  # type: ignore[return-value]


def bench_run(work: Path, repeat: int, before: Path | None) -> None:
    """Fresh ``sentencing run`` processes on the sample, with the floor, medians."""
    py = sys.executable
    variants = {"after": (ROOT, _env(None))}
    if before is not None:
        variants["before"] = (before, _env(before))
    got: dict[str, list[Result]] = {k: [] for k in ["floor", *variants]}
    print(f"`sentencing run` on the bundled sample, {repeat} runs each, load at start {_load()}")
    for name, (code, env) in variants.items():  # warm the page cache and numba's cache once
        subprocess.run([py, "-m", "sentencing_cli", "run", str(SAMPLE), "--out",
                        str(work / f"warm-{name}"), "--quiet", "--force"],
                       cwd=code, env=env, check=True)  # fmt: skip
    for i in range(repeat):
        got["floor"].append(_timed([py, "-c", FLOOR, str(SAMPLE)], ROOT, _env(None)))
        for name, (code, env) in variants.items():
            out = work / f"{name}-{i}"
            cmd = [py, "-m", "sentencing_cli", "run", str(SAMPLE), "--out", str(out), "--quiet"]
            got[name].append(_timed(cmd, code, env))
    floor = _median(got["floor"])
    print(f"load at end {_load()}\n")
    print("| process | wall s (median) | CPU s (median) | peak RSS MB | wall / floor |")
    print("|---|---:|---:|---:|---:|")
    labels = {"floor": "floor (python: import numpy, pyarrow; read the sample)",
              "before": "`sentencing run`, before", "after": "`sentencing run`, after"}  # fmt: skip
    for name in ["floor", *(["before"] if before else []), "after"]:
        w, c, m = _median(got[name])
        print(f"| {labels[name]} | {w:.2f} | {c:.2f} | {m:.0f} | {w / floor[0]:.2f} |")
    walls = {k: " ".join(f"{r[0]:.2f}" for r in v) for k, v in got.items()}
    print(f"\nall wall times: {json.dumps(walls)}")


BREAKDOWN = r"""
import sys, time, json
T = {}
t0 = time.perf_counter()
import numpy, pyarrow, pyarrow.parquet
T["import numpy, pyarrow"] = time.perf_counter() - t0
t = time.perf_counter(); import sentencing_cli.cli._app
T["import the CLI (typer, rich)"] = time.perf_counter() - t
t = time.perf_counter(); import sentencing_cli.pipeline.run, sentencing_cli.pipeline.replay
T["import the pipeline (engine, numba)"] = time.perf_counter() - t
t = time.perf_counter(); import sentencing_cli.report.render, sentencing_cli.report.league
T["import the report (no matplotlib)"] = time.perf_counter() - t
t = time.perf_counter(); import sentencing_cli.report.figures
T["import matplotlib, register the CJK font"] = time.perf_counter() - t
from pathlib import Path
from sentencing_cli.engine.config import engine_configs
from sentencing_cli.pipeline.replay import replay_to_dir
from sentencing_cli.report import figures, league, render, significance
out = Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
t = time.perf_counter()
replay_to_dir(sys.argv[1], out, engine_configs(), staged=False)
T["replay (read, featurise, 2 algorithms + 4 references, write)"] = time.perf_counter() - t
def timer(mod, name, key):
    f = getattr(mod, name)
    def g(*a, **k):
        s = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            T[key] = T.get(key, 0.0) + time.perf_counter() - s
    setattr(mod, name, g)
timer(render, "compute", "report: metrics, one pass (compute)")
timer(significance, "_compare_parts", "league: paired tests (DM + bootstrap)")
timer(significance, "block_bootstrap_means_many", "league: paired tests (DM + bootstrap)")
timer(league, "league_table", "league: read + metrics + paired tests")
import matplotlib.figure
orig_savefig = matplotlib.figure.Figure.savefig
def savefig(self, fname, *a, **k):
    s = time.perf_counter()
    try:
        return orig_savefig(self, fname, *a, **k)
    finally:
        key = "figures: " + ("PNG (draw + encode)" if k.get("format") == "png" else "SVG")
        T[key] = T.get(key, 0.0) + time.perf_counter() - s
matplotlib.figure.Figure.savefig = savefig
orig_make = {}
for name in dir(figures):
    if name.endswith("_figure"):
        def make(*a, _f=getattr(figures, name), **k):
            s = time.perf_counter()
            try:
                return _f(*a, **k)
            finally:
                key = "figures: build the Figure objects"
                T[key] = T.get(key, 0.0) + time.perf_counter() - s
        setattr(figures, name, make)
t = time.perf_counter()
render.write_report(out, out, staged=False, force=True)
T["report: total"] = time.perf_counter() - t
T["_start_to_end"] = time.perf_counter() - t0
print(json.dumps(T))
"""


def bench_breakdown(work: Path) -> None:
    """One fresh process (after a warm-up run), timed stage by stage."""
    out = work / "breakdown"
    out.mkdir(exist_ok=True)
    py = sys.executable
    subprocess.run([py, "-c", BREAKDOWN, str(SAMPLE), str(work / "warm")], cwd=ROOT,
                   env=_env(None), check=True, capture_output=True)  # fmt: skip
    res = subprocess.run([py, "-c", BREAKDOWN, str(SAMPLE), str(out)], cwd=ROOT, env=_env(None),
                         check=True, capture_output=True, text=True)  # fmt: skip
    T = json.loads(res.stdout.strip().splitlines()[-1])
    whole = T.pop("_start_to_end")
    pairs = T.get("league: paired tests (DM + bootstrap)", 0.0)
    if "league: read + metrics + paired tests" in T:
        T["league: read + metrics"] = T.pop("league: read + metrics + paired tests") - pairs
    figs = sum(v for k, v in T.items() if k.startswith("figures:"))
    known = sum(v for k, v in T.items() if k.startswith(("report: metrics", "league:")))
    T["report: tables, Markdown, HTML, staging (rest)"] = T["report: total"] - known - figs
    print(f"\n`sentencing run` on the sample, by stage, in one process (load {_load()}):\n")
    print("| stage | s | share |")
    print("|---|---:|---:|")
    for k, v in T.items():
        if k != "report: total":
            print(f"| {k} | {v:.3f} | {v / whole:.0%} |")
    print(f"| whole process after the interpreter started | {whole:.3f} | 100% |")


REPORT = r"""
import sys, time, json, resource
from pathlib import Path
T = {}
def mark(key, t, c):
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    T[key] = [time.perf_counter() - t, time.process_time() - c, rss]
t, c = time.perf_counter(), time.process_time()
from sentencing_cli.report import render, league, figures, significance
mark("import", t, c)
folder, out = Path(sys.argv[1]), Path(sys.argv[2])
C = []
compute = render.compute
def timed_compute(*a, **k):  # (in the main thread, beside the league's first read)
    t, c = time.perf_counter(), time.thread_time()
    try:
        return compute(*a, **k)
    finally:
        C[:] = [time.perf_counter() - t, time.thread_time() - c]
render.compute = timed_compute
P = [0.0, 0.0]
def timed(name):
    f = getattr(significance, name)
    def g(*a, **k):
        s, sc = time.perf_counter(), time.process_time()
        try:
            return f(*a, **k)
        finally:
            P[0] += time.perf_counter() - s
            P[1] += time.process_time() - sc
    setattr(significance, name, g)
timed("block_bootstrap_means_many")  # (the DM's HAC sums run beside it, in a second thread)
t, c = time.perf_counter(), time.process_time()
data, lg, league_figures = render._numbers(folder)
key = "compute (one pass, metrics) beside the league's first read (metrics, paired tests)"
mark(key, t, c)
T["  of which compute, in the main thread (wall; its own CPU)"] = [*C, T[key][2]]
T["  of which the bootstrap (wall; CPU of all threads meanwhile)"] = [*P, T[key][2]]
from sentencing_cli.report.circumstances import circumstances
t, c = time.perf_counter(), time.process_time()
render._beside(lambda: circumstances(folder, data, lg), league_figures)
mark("bias by circumstance and group, beside the league's second read (figure counts)", t, c)
out.mkdir(parents=True, exist_ok=True)
t, c = time.perf_counter(), time.process_time(); render._figures(data, out)
mark("report figures", t, c)
t, c = time.perf_counter(), time.process_time(); league.write_league(lg, out)
mark("league figures + CSV", t, c)
print(json.dumps(T))
"""


def _digest(folder: Path) -> dict[str, str]:
    import hashlib

    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def bench_report(work: Path, folder: Path, before: Path | None, repeat: int) -> None:
    """``sentencing report`` of ``folder`` as fresh processes (after, and before when given,
    interleaved; medians of ``repeat``), the outputs' sha256 compared file by file, and the
    after code by stage in process (wall, CPU, peak RSS so far)."""
    py = sys.executable
    variants = {"after": (ROOT, _env(None))}
    if before is not None:
        variants["before"] = (before, _env(before))
    got: dict[str, list[Result]] = {k: [] for k in variants}
    digests: dict[str, dict[str, str]] = {}
    print(f"\n`sentencing report` of {folder}, {repeat} run(s) each, load at start {_load()}")
    for i in range(repeat):
        for name, (code, env) in variants.items():
            dest = work / f"report-{name}-{i}"
            cmd = [py, "-m", "sentencing_cli", "report", str(folder), "--out", str(dest)]
            got[name].append(_timed([*cmd, "--quiet"], code, env))
            digests[name] = _digest(dest)
            shutil.rmtree(dest, ignore_errors=True)
    print(f"load at end {_load()}\n")
    print("| process | wall s (median) | CPU s (median) | peak RSS MB (median) |")
    print("|---|---:|---:|---:|")
    for name in [*(["before"] if before else []), "after"]:
        w, c, m = _median(got[name])
        print(f"| `sentencing report`, {name} | {w:.2f} | {c:.2f} | {m:.0f} |")
    if before is not None:
        a, b = digests["after"], digests["before"]
        same = a == b
        print(f"\noutputs byte-identical (sha256 of all {len(a)} files): {'yes' if same else 'NO'}")
        if not same:
            for k in sorted(set(a) | set(b)):
                if a.get(k) != b.get(k):
                    print(f"  differs: {k}")
    res = subprocess.run([py, "-c", REPORT, str(folder), str(work / "stages")], cwd=ROOT,
                         env=_env(None), check=True, capture_output=True, text=True)  # fmt: skip
    T = json.loads(res.stdout.strip().splitlines()[-1])
    stages = {k: v for k, v in T.items() if not k.startswith(" ")}  # (not the "of which")
    total = sum(v[0] for v in stages.values())
    print(f"\nThe after code by stage, in one process (load {_load()}):\n")
    print("| stage (in process) | wall s | CPU s | share of wall | peak RSS MB so far |")
    print("|---|---:|---:|---:|---:|")
    for k, (w, c, m) in T.items():
        print(f"| {k} | {w:.2f} | {c:.2f} | {w / total:.0%} | {m:.0f} |")
    cpu = sum(v[1] for v in stages.values())
    print(f"| sum of the stages | {total:.2f} | {cpu:.2f} | 100% | |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-run", action="store_true", help="skip the fresh-process runs")
    ap.add_argument("--before", type=Path, default=None, help="checkout of the code before")
    ap.add_argument("--breakdown", action="store_true", help="`run` by stage, in process")
    ap.add_argument("--report", type=Path, default=None, help="a replay folder to report on")
    ap.add_argument("--report-repeat", type=int, default=1, help="fresh `report` runs each")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-report-"))
    print(f"{os.cpu_count()} CPUs")
    try:
        if not args.no_run:
            bench_run(work, args.repeat, args.before.resolve() if args.before else None)
        if args.breakdown:
            bench_breakdown(work)
        if args.report is not None:
            before = args.before.resolve() if args.before else None
            bench_report(work, args.report.resolve(), before, args.report_repeat)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
