"""Benchmark: a command's ``--help`` in a fresh process (issue 10: <= 0.3 s).

Each run is a fresh ``python -m sentencing_cli [COMMAND] --help`` in the checkout being measured,
under ``/usr/bin/time -v`` (wall and user + system CPU). With ``--before OLD`` an older checkout
runs interleaved with this one, run by run, so that both see the same load. A bare ``python -c
pass`` is timed the same way: the interpreter's own start, which no change of ours can remove.
``--imports`` adds, per command, the modules of ``python -X importtime`` that took longest
(cumulative), to see what a help still loads.

Usage (from the repository root)::

    python benchmarks/bench_help.py --repeat 7 --before ../before
    python benchmarks/bench_help.py --imports
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

from bench_run import timed

ROOT = Path(__file__).resolve().parent.parent
COMMANDS: tuple[tuple[str, ...], ...] = ((), ("validate",), ("replay",), ("report",))


def heaviest_imports(cwd: Path, command: tuple[str, ...], top: int = 8) -> list[tuple[str, float]]:
    """The ``top`` modules with the largest cumulative import time (ms) of one ``--help``."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "sentencing_cli", *command, "--help"],
        cwd=cwd,
        capture_output=True,
        text=True,
        check=True,
    )
    rows = []
    for line in proc.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[1].strip().isdigit():
            rows.append((parts[2].rstrip(), int(parts[1]) / 1000))
    return sorted(rows, key=lambda r: -r[1])[:top]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--before", type=Path, default=None, help="checkout of the code before")
    ap.add_argument("--imports", action="store_true", help="the heaviest imports of each help")
    args = ap.parse_args()
    sides = [("after", ROOT)] + ([("before", args.before.resolve())] if args.before else [])
    if args.imports:
        for command in COMMANDS:
            print(f"\n`sentencing {' '.join((*command, '--help'))}`, heaviest imports (ms):")
            for name, ms in heaviest_imports(ROOT, command):
                print(f"  {ms:7.1f}  {name.strip()}")
        return
    bare = [timed([sys.executable, "-c", "pass"], ROOT) for _ in range(args.repeat)]
    print(f"{args.repeat} runs each, interleaved; medians (wall s / CPU s)")
    print(
        f"python -c pass: {statistics.median(b[0] for b in bare):.3f} / "
        f"{statistics.median(b[1] for b in bare):.3f}\n"
    )
    print("| command | " + " | ".join(f"{s} wall | {s} CPU" for s, _ in sides) + " |")
    print("|---|" + "---:|---:|" * len(sides))
    for command in COMMANDS:
        runs: dict[str, list[tuple[float, float, float]]] = {s: [] for s, _ in sides}
        for _ in range(args.repeat):
            for side, cwd in sides:
                argv = [sys.executable, "-m", "sentencing_cli", *command, "--help"]
                runs[side].append(timed(argv, cwd))
        cells = []
        for side, _ in sides:
            cells.append(f"{statistics.median(r[0] for r in runs[side]):.3f}")
            cells.append(f"{statistics.median(r[1] for r in runs[side]):.3f}")
        print(f"| `sentencing {' '.join((*command, '--help'))}` | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
