"""Fresh ``sentencing replay`` processes of one table, alternating with an older checkout and the
floor, round after round: medians of wall time, CPU seconds and peak RSS, and the sha256 of the
outputs compared (issue 10's replay targets, measured so that the machine's drift falls on both).

Each round runs, in this order: the floor (``bench_stream.FLOOR``: ``pyarrow.parquet.read_table``
of the input and a Parquet file shaped like ``predictions.parquet`` written), the replay with the
code of ``--before`` (on ``PYTHONPATH``), and the replay with this checkout's code.

Usage (from the repository root)::

    sentencing sample --n 10000000 --out s10m.parquet
    python benchmarks/bench_alternate.py s10m.parquet --repeat 3 --before ../old-checkout
    python benchmarks/bench_alternate.py s10m.parquet --repeat 3 --also=--no-references

Export ``NUMBA_CPU_NAME=x86-64-v3 NUMBA_CPU_FEATURES=`` when ``--before`` predates the package's
own pin (``engine/codegen.py``), so that both sides compile the same machine code.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_run import timed
from bench_stream import FLOOR

ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = (
    "predictions.parquet",
    "references.parquet",
    "state_proposed.json",
    "state_classical.json",
)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", type=Path, help="a Parquet table (e.g. from `sentencing sample`)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--before", type=Path, default=None, help="checkout of the code before")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument(
        "--also",
        action="append",
        default=[],
        metavar="OPTION",
        help="one more side: this checkout's replay with OPTION added (repeatable, one side each; "
        "e.g. --also=--no-references, the two algorithms without the four references)",
    )
    args = ap.parse_args()
    src = str(args.cases.resolve())
    work = Path(tempfile.mkdtemp(prefix="bench_alternate_", dir=args.workdir))
    py = sys.executable
    replay = [py, "-m", "sentencing_cli", "replay", src, "--quiet", "--force", "--out"]
    sides = {"floor": ([py, "-c", FLOOR, src, str(work / "floor.parquet")], None)}
    if args.before is not None:
        sides["before"] = ([*replay, str(work / "before")], str(args.before.resolve()))
    sides["after"] = ([*replay, str(work / "after")], str(ROOT))
    for i, option in enumerate(args.also):
        sides[f"after {option}"] = ([*replay, str(work / f"also{i}"), option], str(ROOT))
    runs: dict[str, list[tuple[float, float, float]]] = {k: [] for k in sides}
    print(f"{args.cases.name}: {args.repeat} rounds; load at start {os.getloadavg()}")
    for i in range(args.repeat):
        for name, (argv, path) in sides.items():
            if path is None:  # (bench_run.timed runs its command in this environment)
                os.environ.pop("PYTHONPATH", None)
            else:
                os.environ["PYTHONPATH"] = path
            r = timed(argv, work)
            runs[name].append(r)
            print(
                f"round {i} {name}: {r[0]:.2f} s wall, {r[1]:.2f} s CPU, {r[2]:.0f} MB", flush=True
            )
    print(f"load at end {os.getloadavg()}\n")
    fw = statistics.median(r[0] for r in runs["floor"])
    print("| process | wall s | CPU s | peak MB | / floor (wall) | walls |")
    print("|---|---:|---:|---:|---:|---|")
    for name, v in runs.items():
        w, c = statistics.median(r[0] for r in v), statistics.median(r[1] for r in v)
        walls = ", ".join(f"{r[0]:.1f}" for r in v)
        print(
            f"| {name} | {w:.1f} | {c:.1f} | {max(r[2] for r in v):.0f} | {w / fw:.2f} | {walls} |"
        )
    if args.before is not None:
        print()
        for f in OUTPUTS:
            a, b = _sha(work / "after" / f), _sha(work / "before" / f)
            print(f"{f}: {'identical' if a == b else 'DIFFERENT'} ({a[:12]})")


if __name__ == "__main__":
    main()
