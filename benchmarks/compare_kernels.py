"""The replay's speed against an older checkout, both timed interleaved in one process.

Run by hand from the repository root, with an older checkout of the repository (not a test)::

    git worktree add /tmp/base 548432c          # the commit before the kernel's typed records
    python benchmarks/compare_kernels.py /tmp/base [--repeats 11]

The older ``sentencing_cli`` is copied into a temporary folder under another package name, so
that both versions are imported side by side; ``replay()`` of each (the public API, compiled
kernels included) replays the same streams (``bench_engine.py``'s), and each is timed as the
median CPU time of this process (``time.process_time``: the other sessions' load on a shared
machine does not count), repeat by repeat interleaved. The table is written as the "Kernel
against an older checkout" section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_engine
from bench_engine import fmt_rate, machine_info, make_stream

import sentencing_cli as new

SECTION = "## Kernel against an older checkout"


def load_old(checkout: Path, tmp: Path) -> object:
    """Import ``checkout/sentencing_cli`` as the package ``sentencing_old``."""
    dest = tmp / "sentencing_old"
    shutil.copytree(checkout / "sentencing_cli", dest)
    for f in dest.rglob("*.py"):
        f.write_text(f.read_text(encoding="utf-8").replace("sentencing_cli", "sentencing_old"))
    sys.path.insert(0, str(tmp))
    return importlib.import_module("sentencing_old")


def main(argv: list[str] | None = None) -> int:
    """Time both; print the table; write the section unless ``--no-write``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkout", type=Path)
    ap.add_argument("--n", type=int, default=500_000)
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "RESULTS.md")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    command = " ".join(["python", "benchmarks/compare_kernels.py", *sys.argv[1:]])
    date = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    info = machine_info()
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        old = load_old(args.checkout, Path(tmp))
        for d in (20, 200):
            n = args.n if d == 20 else args.n // 5
            s = make_stream(n, d, 0)
            runs = {}
            for model in ("linear", "saturated"):
                y = s.y_saturated if model == "saturated" else s.y_linear
                b = {"lower": s.lower, "upper": s.upper} if model == "saturated" else {}
                for rule in ("proposed", "classical"):
                    for tag, pkg in (("old", old), ("new", new)):
                        cfg = pkg.EngineConfig(model=model, rule=rule)

                        def run(pkg=pkg, cfg=cfg, y=y, b=b, phi=s.phi) -> object:
                            return pkg.replay(phi, y, config=cfg, **b)

                        runs[model, rule, tag] = run
            for f in runs.values():
                f()
            times: dict[tuple[str, str, str], list[float]] = {k: [] for k in runs}
            for _ in range(args.repeats):
                for k, f in runs.items():
                    t0 = time.process_time()
                    f()
                    times[k].append(time.process_time() - t0)
            for model in ("linear", "saturated"):
                for rule in ("proposed", "classical"):
                    o = n / statistics.median(times[model, rule, "old"])
                    w = n / statistics.median(times[model, rule, "new"])
                    line = (
                        f"| {d} | {model} | {rule} | {fmt_rate(o)} | {fmt_rate(w)} | {w / o:.2f} |"
                    )
                    lines.append(line)
                    print(line, flush=True)
    section = "\n".join(
        [
            SECTION,
            "",
            f"Measured {date} with `{command}`.",
            "",
            "`replay()` of the older checkout against this one on the same streams (n cases at"
            " d = 20, n / 5 at",
            "d = 200), cases per second of CPU time (median over repeats, interleaved).",
            "",
            "| d | model | rule | older checkout | this checkout | ratio |",
            "|---:|---|---|---:|---:|---:|",
            *lines,
            "",
            "Machine:",
            "",
            *(f"- {k}: {v}" for k, v in info.items()),
            "",
        ]
    )
    print(section)
    if not args.no_write:
        saved = bench_engine.SECTION
        bench_engine.SECTION = SECTION
        try:
            bench_engine.write_section(args.out, section)
        finally:
            bench_engine.SECTION = saved
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
