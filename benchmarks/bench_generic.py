"""Benchmark: a table that is not the built-in schema, end to end, against a floor (issue 10).

Issue 10 asks that the fast data path serve both profiles: the built-in one
(``benchmarks/bench_stream.py``) and the generic one, a table with its own columns and a spec
written by ``sentencing init`` (docs/tables.md). This script makes such a table, one that looks
nothing like the bundled sample: federal-style cases with a string docket number, a date,
offense levels and criminal-history points (integers), age and loss in dollars (floats, the loss
heavy-tailed), two booleans, 94 districts and a right-skewed prison term with 1% missing. Then,
each as a fresh process under ``/usr/bin/time -v`` (wall, user + system CPU, peak RSS):

1. ``sentencing init TABLE --target prison_months`` (the starter spec, used as written:
   standardised numeric features, so ``phi`` is not made of small integers);
2. the **floor**: read the table with ``pyarrow.parquet.read_table`` and write a Parquet file
   with the schema and writer options of the replay's ``predictions.parquet``;
3. ``sentencing validate TABLE --features SPEC --json``, ``sentencing replay TABLE --features
   SPEC`` and ``sentencing report``;
4. with ``--before DIR``, steps 3 with the code checked out in ``DIR`` (``PYTHONPATH``),
   interleaved run by run, and the sha256 of ``predictions.parquet``, ``references.parquet``,
   the states, every report file and the output of ``validate`` (text and ``--json``)
   compared between the two.

Usage (from the repository root)::

    python benchmarks/bench_generic.py --n 2000000 --before ../before
    python benchmarks/bench_generic.py --n 10000000 --repeat 1
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from bench_run import timed

ROOT = Path(__file__).resolve().parent.parent
DISTRICTS = 94

FLOOR = """
import sys
import numpy as np, pyarrow as pa, pyarrow.compute as pc, pyarrow.parquet as pq
src, shape, out = sys.argv[1], sys.argv[2], sys.argv[3]
schema = pq.read_schema(shape)  # the replay's predictions.parquet: names, types, metadata
t = pq.read_table(src)
n = t.num_rows
w = pq.ParquetWriter(out, schema, compression="zstd", compression_level=3,
                     write_statistics=True, version="2.6")
rng = np.random.default_rng(0)
for start in range(0, n, 65536):
    s = t.slice(start, 65536)
    k = s.num_rows
    cols = []
    for f in schema:
        if f.name == "case_id":
            cols.append(s.column("docket"))
        elif f.name == "judgment_date":
            cols.append(s.column("sentenced_on"))
        elif f.name == "y":
            cols.append(s.column("prison_months"))
        elif f.name.startswith("flag:"):
            cols.append(s.column(f.name[5:]))
        elif pa.types.is_boolean(f.type):
            cols.append(pa.array(np.ones(k, bool)))
        elif pa.types.is_floating(f.type):
            cols.append(pa.array(rng.random(k) * 40))
        elif pa.types.is_integer(f.type):
            cols.append(pc.cast(pa.array(np.arange(start, start + k)), f.type))
        else:
            cols.append(pc.cast(s.column("district"), f.type))
    w.write_table(pa.Table.from_arrays(cols, schema=schema), row_group_size=k)
w.close()
"""


def make_table(n: int, seed: int = 1) -> pa.Table:
    """``n`` federal-style cases in date order (vectorised; no per-case Python)."""
    rng = np.random.default_rng(seed)
    days = np.sort(rng.integers(0, 365 * 12, n)).astype(np.int32) + 14610  # 2010-2021
    offense = rng.integers(1, 44, n)
    history = rng.integers(0, 14, n)
    weapon = rng.random(n) < 0.12
    plea = rng.random(n) < 0.8
    noise = rng.normal(0.0, 0.5, n)
    months = np.exp(0.09 * offense + 0.05 * history + 0.4 * weapon - 0.3 * plea + noise) - 1
    missing = rng.random(n) < 0.01
    names = pa.array([f"D{i:02d}" for i in range(DISTRICTS)])
    district = pa.DictionaryArray.from_arrays(
        pa.array(rng.integers(0, DISTRICTS, n).astype(np.int32)), names
    )
    docket = pc.binary_join_element_wise(
        "C-", pc.cast(pa.array(np.arange(n) + 1_000_000), pa.string()), ""
    )
    return pa.table(
        {
            "docket": docket,
            "sentenced_on": pa.array(days, pa.date32()),
            "offense_level": pa.array(offense),
            "history_points": pa.array(history),
            "age_years": pa.array(np.round(rng.normal(34, 10, n).clip(16, 90), 1)),
            "loss_usd": pa.array(np.round(np.exp(rng.normal(8, 2.5, n)), 2)),
            "weapon": pa.array(weapon),
            "guilty_plea": pa.array(plea),
            "district": district.cast(pa.string()),
            "prison_months": pa.array(np.round(np.maximum(months, 0.0), 1), mask=missing),
        }
    )


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "sentencing_cli", *args]


def _run(code: Path, argv: list[str], cwd: Path) -> tuple[float, float, float]:
    """:func:`bench_run.timed` with the package imported from ``code``."""
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = str(code)
    try:
        return timed(argv, cwd)
    finally:
        if old is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = old


def _digests(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != "manifest.json"
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--before", type=Path, default=None, help="checkout of the code before")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--keep", action="store_true", help="keep the generated files")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_generic_", dir=args.workdir))
    sides = [("after", ROOT)] + ([("before", args.before.resolve())] if args.before else [])
    try:
        table, spec = work / "cases.parquet", work / "cases.toml"
        pq.write_table(make_table(args.n), table)
        load = os.getloadavg()
        print(
            f"n = {args.n:,} cases, {table.stat().st_size / 1e6:.0f} MB Parquet; "
            f"{os.cpu_count()} CPUs; load average at start {load[0]:.2f}"
        )
        rows: dict[str, list[tuple[float, float, float]]] = {}
        rows["init"] = [
            _run(
                ROOT,
                _cli("init", str(table), "--target", "prison_months", "--out", str(spec)),
                work,
            )
        ]
        # one untimed replay of each side first: numba's caches, and the shape for the floor
        for side, code in sides:
            out = work / f"warm_{side}"
            _run(
                code,
                _cli("replay", str(table), "--features", str(spec), "--out", str(out), "--quiet"),
                work,
            )
        shape = work / "warm_after" / "predictions.parquet"
        for i in range(args.repeat):
            floor = work / "floor.parquet"
            rows.setdefault("floor", []).append(
                timed([sys.executable, "-c", FLOOR, str(table), str(shape), str(floor)], work)
            )
            for side, code in sides:
                out, rep = work / f"run_{side}_{i}", work / f"rep_{side}_{i}"
                rows.setdefault(f"validate {side}", []).append(
                    _run(
                        code, _cli("validate", str(table), "--features", str(spec), "--json"), work
                    )
                )
                rows.setdefault(f"replay {side}", []).append(
                    _run(
                        code,
                        _cli(
                            "replay",
                            str(table),
                            "--features",
                            str(spec),
                            "--out",
                            str(out),
                            "--quiet",
                        ),
                        work,
                    )
                )
                rows.setdefault(f"report {side}", []).append(
                    _run(code, _cli("report", str(out), "--out", str(rep), "--quiet"), work)
                )
        floor_wall = statistics.median(r[0] for r in rows["floor"])
        floor_cpu = statistics.median(r[1] for r in rows["floor"])
        print(f"load average at end {os.getloadavg()[0]:.2f}; medians of {args.repeat}\n")
        print("| step | wall s | CPU s | peak MB | / floor (wall) | (CPU) |")
        print("|---|---:|---:|---:|---:|---:|")
        for name, runs in rows.items():
            wall = statistics.median(r[0] for r in runs)
            cpu = statistics.median(r[1] for r in runs)
            mb = max(r[2] for r in runs)
            print(
                f"| {name} | {wall:.1f} | {cpu:.1f} | {mb:.0f} | {wall / floor_wall:.2f} | "
                f"{cpu / floor_cpu:.2f} |"
            )
        if args.before:
            said = {}
            for side, code in sides:
                env = {**os.environ, "PYTHONPATH": str(code)}
                said[side] = [
                    subprocess.run(
                        _cli("validate", str(table), "--features", str(spec), *extra),
                        cwd=work, env=env, capture_output=True, check=False,
                    ).stdout
                    for extra in ((), ("--json",))
                ]  # fmt: skip
            same = said["after"] == said["before"]
            print(f"\nvalidate output (text, --json) byte-identical: {'yes' if same else 'NO'}")
            for kind in ("run", "rep"):
                a, b = _digests(work / f"{kind}_after_0"), _digests(work / f"{kind}_before_0")
                same = a == b
                what = "replay" if kind == "run" else "report"
                print(
                    f"\n{what} outputs byte-identical (sha256 of {len(a)} files, manifest "
                    f"aside): {'yes' if same else 'NO'}"
                )
                if not same:
                    print(
                        "  differ:", sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
                    )
    finally:
        if args.keep:
            print(f"\nfiles kept in {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
