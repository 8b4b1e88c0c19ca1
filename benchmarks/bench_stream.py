"""Benchmark: the data path end to end (`sentencing sample`, `replay`, `report`) against a floor.

Every step runs as a fresh ``python -m sentencing_cli ...`` process under ``/usr/bin/time -v``
(wall time and peak resident memory), in this order, all in one run so that the machine's load
is shared alike:

1. the **floor**: a fresh process that only reads the input with ``pyarrow.parquet.read_table``
   and writes a Parquet file shaped like ``predictions.parquet`` (same columns, types, writer
   options and row groups), i.e. what no replay can avoid;
2. ``sentencing sample --n N`` (Parquet), ``sentencing replay`` (both algorithms, defaults) and
   ``sentencing report``; with ``--csv`` also ``sentencing replay`` of the same table as CSV;
3. with ``--before DIR`` the same steps (without the CSV replay) with the code checked out in
   ``DIR`` (``PYTHONPATH``), for a before/after table measured in the same run;
4. with ``--stages``, the replay and the report once more *in process*, timed stage by stage
   (read, coerce and check, featurise, replay, write; report compute and render).

``--quick`` is the check anyone can run: 2 million cases; ``replay`` should take at most 2x and
``sample`` at most 1.5x the floor. Output: Markdown tables on standard output.

Usage (from the repository root; the 10 M run needs a few GB of disk and several minutes)::

    python benchmarks/bench_stream.py --quick
    python benchmarks/bench_stream.py --n 10000000 --csv --stages --before ../old-checkout
    python benchmarks/bench_stream.py --quick --only-sample --before ../old-checkout  # sample alone
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

FLOOR = """
import sys, time
import numpy as np, pyarrow as pa, pyarrow.compute, pyarrow.parquet as pq
src, out = sys.argv[1], sys.argv[2]
# the 16 flag columns of the default spec (#13); the two derived ones stand in as copies
FLAGS = ["surrender", "confession", "court_plea", "plea_leniency", "compensation", "forgiveness",
         "reconciliation", "victim_fault", "accessory", "attempted", "recidivist", "prior_record",
         "weapon", "cruel_means", "minor_offender", "elderly_offender"]
SOURCE = {"minor_offender": "accessory", "elderly_offender": "attempted"}
t = pq.read_table(src)
n = t.num_rows
schema = pa.schema([
    pa.field("case_id", pa.string(), nullable=False),
    pa.field("judgment_date", pa.date32(), nullable=False),
    pa.field("year", pa.int32(), nullable=False),
    pa.field("row", pa.int64()),
    pa.field("y", pa.float64()),
    pa.field("sentence_type", pa.string()),
    pa.field("tier", pa.string()),
    pa.field("province", pa.string()),
    pa.field("learned", pa.bool_(), nullable=False),
    *(pa.field("flag:" + f, pa.bool_(), nullable=False) for f in FLAGS),
    pa.field("pred_proposed", pa.float64(), nullable=False),
    pa.field("pred_classical", pa.float64(), nullable=False),
    pa.field("pred_oracle", pa.float64()),
])
w = pq.ParquetWriter(out, schema, compression="zstd", compression_level=3,
                     use_dictionary=["sentence_type", "tier", "province"],
                     write_statistics=True, version="2.6")
rng = np.random.default_rng(0)
for start in range(0, n, 65536):
    s = t.slice(start, 65536)
    k = s.num_rows
    cols = [s.column("case_id"), s.column("judgment_date"),
            pa.array(np.full(k, 2020, np.int32)), pa.array(np.arange(start, start + k)),
            s.column("sentence_months"), s.column("sentence_type"),
            s.column("sentence_type"), s.column("province"),
            pa.array(np.ones(k, bool)),
            *(pa.compute.fill_null(s.column(SOURCE.get(f, f)), False) for f in FLAGS),
            pa.array(rng.random(k) * 40),
            pa.array(rng.random(k) * 40), s.column("true_mean_months")]
    w.write_table(pa.Table.from_arrays(cols, schema=schema), row_group_size=k)
w.close()
"""


Result = tuple[float, float, float]  # wall seconds, peak RSS MB, CPU seconds (user + system)


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> Result:
    """Run ``cmd`` as a fresh process; return (wall seconds, peak RSS in MB, CPU seconds).

    CPU time (user + system) is less sensitive than wall time to other processes on the machine.
    """
    timer = shutil.which("time") or ("/usr/bin/time" if Path("/usr/bin/time").exists() else None)
    t = time.perf_counter()
    if timer:
        res = subprocess.run([timer, "-v", *cmd], cwd=cwd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t
        if res.returncode != 0:
            sys.exit(f"failed: {' '.join(cmd)}\n{res.stderr[-2000:]}")
        m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", res.stderr)
        user = re.search(r"User time \(seconds\): ([\d.]+)", res.stderr)
        system = re.search(r"System time \(seconds\): ([\d.]+)", res.stderr)
        cpu = float(user.group(1)) + float(system.group(1)) if user and system else float("nan")
        return wall, int(m.group(1)) / 1024 if m else float("nan"), cpu
    subprocess.run(cmd, cwd=cwd, check=True, env=env)
    return time.perf_counter() - t, float("nan"), float("nan")


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


def _steps(
    work: Path,
    n: int,
    tag: str,
    env: dict[str, str],
    csv: bool,
    root: Path = ROOT,
    only_sample: bool = False,
) -> dict[str, Result]:
    """Run the steps with the code in ``root`` (``python -m`` imports from the working folder)."""
    py = [sys.executable, "-m", "sentencing_cli"]
    where = subprocess.run(
        [sys.executable, "-c", "import sentencing_cli; print(sentencing_cli.__file__)"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    print(f"{tag}: code from {where}")
    cases = work / f"cases-{tag}.parquet"
    out: dict[str, Result] = {}
    out["sentencing sample"] = _run(
        [*py, "sample", "--n", str(n), "--seed", "0", "--out", str(cases), "--force"], root, env
    )
    if only_sample:
        return out
    out["sentencing replay"] = _run(
        [*py, "replay", str(cases), "--out", str(work / f"run-{tag}"), "--quiet", "--force"],
        root,
        env,
    )
    out["sentencing report"] = _run(
        [*py, "report", str(work / f"run-{tag}"), "--quiet", "--force"], root, env
    )
    if csv:
        table = work / "cases.csv"
        if not table.exists():
            import pyarrow.csv as pacsv
            import pyarrow.parquet as pq

            pacsv.write_csv(pq.read_table(cases), table)
        out["sentencing replay (CSV)"] = _run(
            [*py, "replay", str(table), "--out", str(work / f"csv-{tag}"), "--quiet", "--force"],
            root,
            env,
        )
    return out


def _stages(work: Path) -> None:
    """The replay and the report in process, by stage (seconds and share of their sum)."""
    sys.path.insert(0, str(ROOT))
    import numpy as np

    from sentencing_cli.data.features import Featuriser, load_feature_spec
    from sentencing_cli.data.readers import raw_batches
    from sentencing_cli.data.stream import read_cases
    from sentencing_cli.engine.config import engine_configs
    from sentencing_cli.engine.online import replay
    from sentencing_cli.pipeline import replay as rp
    from sentencing_cli.report import render

    cases = work / "cases-after.parquet"
    spec = load_feature_spec(None)
    configs = engine_configs()
    # warm-up: the file in the page cache, the compiled functions loaded from numba's cache
    for _ in raw_batches(cases):
        pass
    small = next(iter(read_cases(cases, spec, batch_size=100)))
    warm = Featuriser(spec).transform(small)
    warm_states = rp.initial_states(configs, warm.phi.shape[1])
    rp.replay_batches([warm], warm_states)
    t = time.perf_counter()
    for _ in raw_batches(cases):
        pass
    t_read = time.perf_counter() - t
    feat = Featuriser(spec)
    states = rp.initial_states(configs, feat.dim, list(feat.names))
    flags = rp.carried_flags(spec, list(feat.names))
    writer = rp.PredictionWriter(work / "stages-predictions.parquet", configs, flags)
    # the same file without the circumstance flags (#13), to price them in the same run
    bare = rp.PredictionWriter(work / "stages-predictions-bare.parquet", configs)
    times = dict.fromkeys(("stream", "featurise", "replay", "write", "bare"), 0.0)
    cpu = dict.fromkeys(("write", "bare"), 0.0)  # CPU seconds of the two writers
    buffer = None
    stream = read_cases(cases, spec)
    it = iter(stream)
    while True:
        t = time.perf_counter()
        table = next(it, None)
        times["stream"] += time.perf_counter() - t
        if table is None:
            break
        t = time.perf_counter()
        batch = feat.transform(table, out=buffer)
        buffer = batch.phi if buffer is None else buffer
        times["featurise"] += time.perf_counter() - t
        t = time.perf_counter()
        preds = {}
        for name, st in states.items():
            res = replay(batch.phi, batch.y, st, lower=batch.lower, upper=batch.upper,
                         learn=batch.learn, offset=batch.offset)  # fmt: skip
            preds[name], states[name] = res.predictions, res.state
        times["replay"] += time.perf_counter() - t
        for key, w in (("write", writer), ("bare", bare)):
            t, c = time.perf_counter(), time.process_time()
            w.write(batch, {k: np.asarray(v) for k, v in preds.items()})
            times[key] += time.perf_counter() - t
            cpu[key] += time.process_time() - c
    for key, w in (("write", writer), ("bare", bare)):
        t, c = time.perf_counter(), time.process_time()
        w.close()
        times[key] += time.perf_counter() - t
        cpu[key] += time.process_time() - c
    rows = {
        "read (Parquet batches alone)": t_read,
        "key scan, coerce and check (stream minus read)": times["stream"] - t_read,
        "featurise": times["featurise"],
        "replay (both algorithms)": times["replay"],
        "write predictions.parquet": times["write"],
    }
    total = sum(rows.values())
    print(f"\nReplay by stage, in process (load {_load()}):\n")
    print("| stage | s | share |")
    print("|---|---:|---:|")
    for name, sec in rows.items():
        print(f"| {name} | {sec:.2f} | {sec / total:.0%} |")
    print(f"| sum | {total:.2f} | 100% |")
    sizes = [(work / f"stages-predictions{x}.parquet").stat().st_size / 1e6 for x in ("", "-bare")]
    print(
        f"\nThe {len(flags)} flag columns: write {times['write']:.2f} s wall /"
        f" {cpu['write']:.2f} s CPU with them, {times['bare']:.2f} s / {cpu['bare']:.2f} s"
        f" without (ratio {times['write'] / times['bare']:.2f} wall,"
        f" {cpu['write'] / cpu['bare']:.2f} CPU); file {sizes[0]:.1f} MB with,"
        f" {sizes[1]:.1f} MB without."
    )
    t = time.perf_counter()
    data = render.compute(work / "run-after")
    t_compute = time.perf_counter() - t
    (work / "stages-report").mkdir(exist_ok=True)
    t = time.perf_counter()
    render._render(data, work / "stages-report")
    t_render = time.perf_counter() - t
    from sentencing_cli.report.circumstances import circumstances

    t = time.perf_counter()  # the bias sections' own pass (#13; the algorithms' two series)
    circumstances(work / "run-after", data, None)
    print(f"\nBias and learning sections (second pass over the predictions): "
          f"{time.perf_counter() - t:.2f} s")  # fmt: skip
    total = t_compute + t_render
    print("\nReport by stage, in process:\n")
    print("| stage | s | share |")
    print("|---|---:|---:|")
    print(f"| read predictions and compute metrics | {t_compute:.2f} | {t_compute / total:.0%} |")
    print(f"| render (figures, tables, Markdown, HTML) | {t_render:.2f} | {t_render / total:.0%} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000_000)
    ap.add_argument("--quick", action="store_true", help="2 M cases and the ratio checks")
    ap.add_argument("--csv", action="store_true", help="also replay the table as CSV")
    ap.add_argument("--stages", action="store_true", help="stage breakdown, in process")
    ap.add_argument("--before", type=Path, default=None, help="checkout of the code before")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--keep", action="store_true", help="keep the generated files")
    ap.add_argument(
        "--only-sample", action="store_true", help="time only the floor and `sentencing sample`"
    )
    args = ap.parse_args()
    n = 2_000_000 if args.quick else args.n
    work = args.workdir or Path(tempfile.mkdtemp(prefix="bench-stream-"))
    work.mkdir(parents=True, exist_ok=True)
    env_after = dict(os.environ)
    env_after.pop("PYTHONPATH", None)
    print(f"n = {n:,} cases; load average at start {_load()}; {os.cpu_count()} CPUs")
    try:
        after = _steps(work, n, "after", env_after, args.csv, only_sample=args.only_sample)
        floor = _run(
            [sys.executable, "-c", FLOOR, str(work / "cases-after.parquet"), str(work / "f.pq")],
            ROOT,
            env_after,
        )
        before = None
        if args.before is not None:
            old = args.before.resolve()
            env_before = dict(env_after, PYTHONPATH=str(old))
            before = _steps(work, n, "before", env_before, False, old, only_sample=args.only_sample)
        size_in = (work / "cases-after.parquet").stat().st_size / 2**20
        print(f"input {size_in:.0f} MB Parquet", end="")
        if not args.only_sample:
            size_pred = (work / "run-after" / "predictions.parquet").stat().st_size / 2**20
            print(f"; predictions.parquet {size_pred:.0f} MB", end="")
        print()
        print(f"load average at end {_load()}\n")
        head = "| step | "
        head += "before wall s | before CPU s | before MB | " if before else ""
        head += "after wall s | after CPU s | after MB | after / floor (wall) | (CPU) |"
        print(head)
        print("|---|" + "---:|" * (head.count("|") - 2))
        dash = "- | - | - | " if before else ""
        print(f"| floor (read_table + write predictions-shaped Parquet) | {dash}"
              f"{floor[0]:.1f} | {floor[2]:.1f} | {floor[1]:.0f} | 1 | 1 |")  # fmt: skip
        for step, (wall, rss, cpu) in after.items():
            b = ""
            if before:
                b = "- | - | - | "
                if step in before:
                    bw, br, bc = before[step]
                    b = f"{bw:.1f} | {bc:.1f} | {br:.0f} | "
            print(f"| {step} | {b}{wall:.1f} | {cpu:.1f} | {rss:.0f} | "
                  f"{wall / floor[0]:.2f} | {cpu / floor[2]:.2f} |")  # fmt: skip
        if args.quick and args.only_sample:
            ok_s = after["sentencing sample"][0] <= 1.5 * floor[0]
            print(f"\nquick check: sample <= 1.5x floor: {'met' if ok_s else 'missed'}")
        elif args.quick:
            ok_r = after["sentencing replay"][0] <= 2 * floor[0]
            ok_s = after["sentencing sample"][0] <= 1.5 * floor[0]  # wall time, as the issue says
            print(f"\nquick check: replay <= 2x floor: {'met' if ok_r else 'missed'}; "
                  f"sample <= 1.5x floor: {'met' if ok_s else 'missed'}")  # fmt: skip
        if args.stages and not args.only_sample:
            _stages(work)
    finally:
        if not args.keep and args.workdir is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
