"""Throughput of every algorithm of the engine, next to the proposed rule measured in the same run.

Run by hand from the repository root (not a test; machines are noisy)::

    python benchmarks/bench_algorithms.py [--n 500000] [--repeats 5]

A synthetic stream (the one of ``bench_engine.py``: ``phi ~ N(0, I_d)``, linear or saturated
targets) at ``d = 20`` and ``d = 200`` is replayed through ``sentencing_cli.replay`` (validation,
allocation and the compiled kernel) with each learner (``proposed``, ``classical``, ``nlms``,
``adagrad``, ``rls``) under both models, and through each reference (``mean``, ``median``,
``group_median`` with three groups, ``hindsight_ols`` fit and predictions); targets rounded to
whole months' worth (``y`` times 12, rounded) for the references, as sentences are. All
measurements of one ``d`` are interleaved repeat by repeat, so machine load hits them alike;
the rate is ``n`` over the median *CPU time of this process* (``time.process_time``: on a
shared machine the wall time measures the other sessions' load too; all code here is
single-threaded except the BLAS call of ``hindsight_ols``'s fit, whose threads are summed), and
the ratio is to ``proposed`` on the same model.
``rls`` at ``d = 200`` is ``O(d^2)`` per case and timed on ``--rls-n`` cases. The wall-clock
rate (median of the same repeats) is printed beside it.

``hindsight_ols`` forms ``phi'phi``, ``d (d + 1) / 2`` multiply-adds per case (BLAS syrk): a row
"BLAS floor" times a bare ``x.T @ x`` on the same chunks of ``NormalEquations.CHUNK`` rows with
one BLAS thread (as the fit runs), the most the fit could reach on this machine; its ratio column
is ``hindsight_ols`` over that floor.

Targets (issue 9): ``nlms`` and ``adagrad`` within 2x of ``proposed`` (ratio >= 0.5); ``rls``
>= 1 M cases/s at ``d = 20``; the references >= 5 M cases/s. The table is written as the
"Algorithms" section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import resource
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_engine import fmt_rate, machine_info, make_stream, write_section

from sentencing_cli import EngineConfig, replay
from sentencing_cli.engine.references import NormalEquations

SECTION = "## Algorithms"
LEARNERS = ("proposed", "classical", "nlms", "adagrad", "rls")
REFERENCES = ("mean", "median", "group_median", "hindsight_ols")
#: The row timing a bare ``phi'phi`` (see the module docstring).
FLOOR = "BLAS floor"


def main(argv: list[str] | None = None) -> int:
    """Run; print the table; write the section of RESULTS.md unless ``--no-write``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=500_000)
    ap.add_argument("--rls-n", type=int, default=20_000, help="cases for rls at d = 200")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--dims", type=int, nargs="+", default=[20, 200])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "RESULTS.md")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    command = " ".join(["python", "benchmarks/bench_algorithms.py", *sys.argv[1:]])
    date = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    info = machine_info()
    started = time.perf_counter()
    lines = []
    for d in args.dims:
        n = args.n if d <= 20 else max(1, args.n // 5)
        s = make_stream(n, d, args.seed)
        groups = np.array(["minor", "serious", "grave"], dtype=object)[np.arange(n) % 3]
        months = np.round(12 * np.abs(s.y_linear))
        runs: dict[tuple[str, str], tuple[Callable[[], object], int]] = {}
        for model in ("linear", "saturated"):
            y = s.y_saturated if model == "saturated" else s.y_linear
            bounds = {"lower": s.lower, "upper": s.upper} if model == "saturated" else {}
            for rule in LEARNERS:
                m = args.rls_n if rule == "rls" and d > 20 else n
                cfg = EngineConfig(model=model, rule=rule)
                part = {k: v[:m] for k, v in bounds.items()}

                def run(cfg=cfg, m=m, y=y, part=part, phi=s.phi) -> object:
                    return replay(phi[:m], y[:m], config=cfg, **part)

                runs[model, rule] = (run, m)
        for rule in REFERENCES:
            cfg = EngineConfig(model="linear", rule=rule)

            def run_ref(cfg=cfg, phi=s.phi, months=months, groups=groups) -> object:
                return replay(phi, months, config=cfg, groups=groups)

            runs["(any)", rule] = (run_ref, n)
        runs["(any)", FLOOR] = (lambda phi=s.phi: blas_floor(phi), n)
        for f, _ in runs.values():  # warm-up: compilation or numba's cache load
            f()
        times: dict[tuple[str, str], list[float]] = {k: [] for k in runs}
        walls: dict[tuple[str, str], list[float]] = {k: [] for k in runs}
        for _ in range(args.repeats):
            for key, (f, _) in runs.items():
                t0, w0 = time.process_time(), time.perf_counter()
                f()
                times[key].append(time.process_time() - t0)
                walls[key].append(time.perf_counter() - w0)
        rate = {k: runs[k][1] / statistics.median(v) for k, v in times.items()}
        wall = {k: runs[k][1] / statistics.median(v) for k, v in walls.items()}
        for (model, rule), r in rate.items():
            base = rate["linear" if model == "(any)" else model, "proposed"]
            if rule == "hindsight_ols":
                base = rate["(any)", FLOOR]
            ratio = r / base
            note = ""
            if rule in ("nlms", "adagrad"):
                note = f"ratio >= 0.5: {'met' if ratio >= 0.5 else 'MISSED'}"
            elif rule == "rls" and d == 20:
                note = f">= 1 M/s: {'met' if r >= 1e6 else 'MISSED'}"
            elif rule in REFERENCES:
                note = f">= 5 M/s: {'met' if r >= 5e6 else 'MISSED'}"
                if rule == "hindsight_ols":
                    note += " (ratio: to the BLAS floor)"
            elif rule == FLOOR:
                note = f"{d * (d + 1) // 2:,} multiply-adds per case"
            line = (
                f"| {d} | {model} | {rule} | {runs[model, rule][1]:,} | {fmt_rate(r)} |"
                f" {fmt_rate(wall[model, rule])} | {ratio:.2f} | {note} |"
            )
            lines.append(line)
            print(line, flush=True)
        del s
    section = "\n".join(
        [
            SECTION,
            "",
            f"Measured {date} with `{command}`.",
            "",
            "Cases per second through `replay()` (validation, allocation, compiled kernel): n over"
            " the median",
            "CPU time of the process (`time.process_time`, so that the other sessions' load on"
            " this shared",
            "machine does not count) over repeats after a warm-up, every row of one d timed"
            " interleaved; the ratio is",
            "to `proposed` on the same model (references: to `proposed`, linear) in the same run."
            " References",
            "replay whole-month targets with three groups; `hindsight_ols` includes its fit.",
            f"`{FLOOR}`: a bare `x.T @ x` on the same chunks, one BLAS thread (the ratio of",
            "`hindsight_ols` is to it). Wall-clock rates (median of the same repeats) beside.",
            "",
            "| d | model | algorithm | cases timed | cases/s (CPU) | cases/s (wall) |"
            " ratio to proposed | target |",
            "|---:|---|---|---:|---:|---:|---:|---|",
            *lines,
            "",
            "Machine:",
            "",
            *(f"- {k}: {v}" for k, v in info.items()),
            f"- load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}",
            f"- CPU seconds of the process (user + sys): {cpu_seconds():.1f}, wall seconds:"
            f" {time.perf_counter() - started:.1f}",
            "",
        ]
    )
    print(section)
    if not args.no_write:
        write_section_named(args.out, section)
        print(f"wrote {args.out}")
    return 0


def blas_floor(phi: np.ndarray) -> None:
    """A bare ``x.T @ x`` on ``phi``'s chunks of ``NormalEquations.CHUNK`` rows, one BLAS thread:
    the floor of the hindsight fit's ``phi'phi``."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        for start in range(0, phi.shape[0], NormalEquations.CHUNK):
            x = phi[start : start + NormalEquations.CHUNK]
            x.T @ x


def cpu_seconds() -> float:
    """User + system CPU seconds of this process so far (all threads)."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def write_section_named(path: Path, section: str) -> None:
    """:func:`bench_engine.write_section` for this file's section."""
    import bench_engine

    old = bench_engine.SECTION
    bench_engine.SECTION = SECTION
    try:
        write_section(path, section)
    finally:
        bench_engine.SECTION = old


if __name__ == "__main__":
    raise SystemExit(main())
