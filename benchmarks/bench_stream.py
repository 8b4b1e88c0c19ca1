"""Benchmark: the data path end to end (`sentencing sample`, `replay`, `report`) against a floor.

Every step runs as a fresh ``python -m sentencing_cli ...`` process under ``/usr/bin/time -v``
(wall time and peak resident memory), in this order, all in one run so that the machine's load
is shared alike:

1. the **floor**: a fresh process that only reads the input with ``pyarrow.parquet.read_table``
   and writes a Parquet file shaped like ``predictions.parquet`` (same columns, types, writer
   options and row groups), i.e. what no replay can avoid;
2. ``sentencing sample --n N`` (Parquet), ``sentencing replay`` (both algorithms, defaults) and
   ``sentencing report``; with ``--csv`` also ``sentencing replay`` of the same table as CSV;
3. with ``--before DIR`` the same steps (with ``--csv``, the CSV replay too) with the code
   checked out in ``DIR`` (``PYTHONPATH``), for a before/after table measured in the same run;
   ``--only-replay`` leaves ``sentencing report`` out on both sides;
4. with ``--stages``, the replay and the report once more *in process*, timed stage by stage:
   the replay's two passes in CPU seconds (read, key scan, coerce and check, spill, featurise,
   hindsight fit; read the spill, featurise, the algorithms' and the references' kernels, the
   two writes), the report's compute and render.

5. with ``--threads``, one more replay (of the Parquet table, and of the CSV with ``--csv``) in
   a fresh process whose threads' CPU clocks are sampled: each stage's CPU seconds, to tell on
   a busy machine what an idle one would take (the busiest thread of each pass).

``--quick`` is the check anyone can run: 2 million cases; ``replay`` should take at most 2x and
``sample`` at most 1.5x the floor. Output: Markdown tables on standard output.

Usage (from the repository root; the 10 M run needs a few GB of disk and several minutes)::

    python benchmarks/bench_stream.py --quick
    python benchmarks/bench_stream.py --n 10000000 --csv --stages --before ../old-checkout
    python benchmarks/bench_stream.py --quick --only-sample --before ../old-checkout  # sample alone
    python benchmarks/bench_stream.py --n 10000000 --csv --only-replay --before ../old-checkout
    python benchmarks/bench_stream.py --cases big.parquet --only-replay --before ../old-checkout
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


#: ``--threads``: a replay in a fresh process with every Python thread's CPU clock sampled every
#: 20 ms (each stage of the data path runs in a thread of its own: io/background.py). On an idle
#: 2-core machine a pass takes about max(its busiest thread's CPU, its CPU over all threads / 2)
#: (Arrow's own pool threads are counted in the process total only).
THREADS = """
import sys, threading, time
samples = {}
stop = threading.Event()
def monitor():
    me = threading.get_ident()
    while not stop.is_set():
        now = time.perf_counter()
        for th in threading.enumerate():
            if th.ident in (me, None):
                continue
            try:
                cpu = time.clock_gettime(time.pthread_getcpuclockid(th.ident))
            except (OSError, ValueError):
                continue
            first = samples.get(th, (now,))[0]
            samples[th] = (first, now, cpu)
        time.sleep(0.02)
threading.Thread(target=monitor, daemon=True).start()
t0, c0 = time.perf_counter(), time.process_time()
sys.argv = ["sentencing", "replay", *sys.argv[1:]]
from sentencing_cli.cli import main
try:
    main()
except SystemExit:
    pass
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
stop.set()
time.sleep(0.05)
print(f"| whole process | 0.00 | {wall:.2f} | {cpu:.2f} |")
for th, (first, last, c) in sorted(samples.items(), key=lambda kv: kv[1][0]):
    print(f"| {th.name} | {first - t0:.2f} | {last - t0:.2f} | {c:.2f} |")
"""


def _threads(work: Path, table: Path, env: dict[str, str]) -> None:
    """Print the CPU seconds of each thread of one replay of ``table`` (see :data:`THREADS`)."""
    res = subprocess.run(
        [sys.executable, "-c", THREADS, str(table), "--out", str(work / "threads-run"),
         "--quiet", "--force"],
        cwd=ROOT, env=env, capture_output=True, text=True,
    )  # fmt: skip
    if res.returncode != 0:
        sys.exit(f"failed: the threads replay\n{res.stderr[-2000:]}")
    print(f"\nThreads of one replay of {table.name} (load {_load()}):\n")
    print("| thread | from s | to s | CPU s |")
    print("|---|---:|---:|---:|")
    print(res.stdout.strip())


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
    only_replay: bool = False,
    given: Path | None = None,
) -> dict[str, Result]:
    """Run the steps with the code in ``root`` (``python -m`` imports from the working folder);
    ``given``: replay this table instead of one generated by ``sentencing sample``."""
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
    if given is not None:  # --cases: an existing table, linked in (not generated, not timed)
        cases.unlink(missing_ok=True)
        cases.symlink_to(given.resolve())
    else:
        out["sentencing sample"] = _run(
            [*py, "sample", "--n", str(n), "--seed", "0", "--out", str(cases), "--force"],
            root,
            env,
        )
    if only_sample:
        return out
    out["sentencing replay"] = _run(
        [*py, "replay", str(cases), "--out", str(work / f"run-{tag}"), "--quiet", "--force"],
        root,
        env,
    )
    if not only_replay:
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
    """The replay and the report in process, by stage (seconds and share of their sum).

    The replay's stages are timed one after the other in this thread, in the order the replay
    runs them (the real replay overlaps reading with featurising and writing with replaying, on
    two threads, so its wall time is less than the sum), in CPU seconds of this process (less
    sensitive than wall time to the other processes of a busy machine): first pass (read and
    check each batch, keep it in the spill, featurise it, add it to the hindsight fit), second
    pass (read the batch back, featurise it, replay the algorithms and the references, write the
    two files).
    """
    sys.path.insert(0, str(ROOT))
    clock = time.process_time  # CPU seconds (the replay's BLAS is limited to one thread here)
    import numpy as np

    from sentencing_cli.data.features import Featuriser, load_feature_spec
    from sentencing_cli.data.readers import raw_batches
    from sentencing_cli.data.spill import BatchSpill
    from sentencing_cli.data.stream import read_cases
    from sentencing_cli.engine.config import engine_configs, reference_configs
    from sentencing_cli.engine.references import NormalEquations
    from sentencing_cli.pipeline import replay as rp

    cases = work / "cases-after.parquet"
    spec = load_feature_spec(None)
    configs = engine_configs()
    refs = reference_configs(configs)
    # warm-up: the file in the page cache, the compiled functions loaded from numba's cache
    for _ in raw_batches(cases):
        pass
    small = next(iter(read_cases(cases, spec, batch_size=100)))
    warm = Featuriser(spec).transform(small)
    warm_states = rp.fit_hindsight(
        [warm], rp.initial_states({**configs, **refs}, warm.phi.shape[1])
    )
    rp.replay_batches([warm], warm_states)
    stage = dict.fromkeys(
        ("read", "keys", "check", "spill", "feat1", "fit", "unspill", "feat2", "algos", "refs",
         "write", "write_refs"),
        0.0,
    )  # fmt: skip

    def timed(name: str, it: object) -> object:
        iterator = iter(it)  # type: ignore[call-overload]
        while True:
            t = clock()
            item = next(iterator, None)
            stage[name] += clock() - t
            if item is None:
                return
            yield item

    t = clock()
    for _ in raw_batches(cases):
        pass
    stage["read"] = clock() - t
    t = clock()
    stream = read_cases(cases, spec)  # the key scan
    stage["keys"] = clock() - t
    feat = Featuriser(spec)
    states = rp.initial_states({**configs, **refs}, feat.dim, list(feat.names))
    ne = NormalEquations(feat.dim)
    with BatchSpill(work) as spill:
        kept = spill.keep(timed("check", stream))
        for table in timed("spill", kept):
            t = clock()
            b = feat.transform(table)
            stage["feat1"] += clock() - t
            t = clock()
            ne.add(b.phi, b.y, b.learn, b.offset)
            stage["fit"] += clock() - t
        t = clock()
        theta = ne.solve()
        from sentencing_cli.engine.online import fitted_ols_state

        states["hindsight_ols"] = fitted_ols_state(states["hindsight_ols"], theta)
        stage["fit"] += clock() - t
        stage["spill"] -= stage["check"]
        feat = Featuriser(spec)
        flags = rp.carried_flags(spec, list(feat.names))
        writer = rp.PredictionWriter(work / "stages-predictions.parquet", configs, flags)
        # the same file without the circumstance flags (#13), to price them in the same run
        bare = rp.PredictionWriter(work / "stages-predictions-bare.parquet", configs)
        bare_cpu = 0.0
        ref_writer = rp.ReferenceWriter(work / "stages-references.parquet", refs)
        buffer = None
        for table in timed("unspill", spill):
            t = clock()
            batch = feat.transform(table, out=buffer)
            buffer = batch.phi if buffer is None else buffer
            stage["feat2"] += clock() - t
            preds = {}
            for name, st in states.items():
                t = clock()
                res = rp._replay_one(batch, st)
                preds[name], states[name] = res.predictions, res.state
                stage["algos" if name in configs else "refs"] += clock() - t
            t = clock()
            writer.write(batch, {k: np.asarray(v) for k, v in preds.items()})
            stage["write"] += clock() - t
            t = clock()
            ref_writer.write(batch, preds)
            stage["write_refs"] += clock() - t
            t = clock()
            bare.write(batch, {k: np.asarray(v) for k, v in preds.items()})
            bare_cpu += clock() - t
        t = clock()
        writer.close()
        stage["write"] += clock() - t
        t = clock()
        ref_writer.close()
        stage["write_refs"] += clock() - t
        t = clock()
        bare.close()
        bare_cpu += clock() - t
    rows = {
        "read (Parquet batches alone)": stage["read"],
        "key scan (order, duplicate ids)": stage["keys"],
        "coerce and check (stream minus read)": stage["check"] - stage["read"],
        "keep the batch in the spill": stage["spill"],
        "featurise (first pass)": stage["feat1"],
        "hindsight fit (X'X, X'y; solve)": stage["fit"],
        "read the spill back": stage["unspill"],
        "featurise (second pass)": stage["feat2"],
        "replay the two algorithms": stage["algos"],
        "replay the four references": stage["refs"],
        "write predictions.parquet": stage["write"],
        "write references.parquet": stage["write_refs"],
    }
    total = sum(rows.values())
    print(f"\nReplay by stage, in process, one thread, CPU seconds (load {_load()}):\n")
    print("| stage | CPU s | share |")
    print("|---|---:|---:|")
    for name, sec in rows.items():
        print(f"| {name} | {sec:.2f} | {sec / total:.0%} |")
    print(f"| sum | {total:.2f} | 100% |")
    sizes = [(work / f"stages-predictions{x}.parquet").stat().st_size / 1e6 for x in ("", "-bare")]
    print(
        f"\nThe {len(flags)} flag columns: write {stage['write']:.2f} s CPU with them,"
        f" {bare_cpu:.2f} s without (ratio {stage['write'] / bare_cpu:.2f});"
        f" file {sizes[0]:.1f} MB with, {sizes[1]:.1f} MB without."
    )
    from sentencing_cli.report import render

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
    ap.add_argument("--threads", action="store_true", help="CPU seconds of each replay thread")
    ap.add_argument(
        "--only-replay", action="store_true", help="leave out `sentencing report` (both sides)"
    )
    ap.add_argument(
        "--cases",
        type=Path,
        default=None,
        help="replay this Parquet table (e.g. an earlier `sentencing sample`) instead of"
        " generating one; `sentencing sample` is then not timed",
    )
    args = ap.parse_args()
    if args.cases is not None and args.only_sample:
        ap.error("--cases leaves nothing to time with --only-sample")
    n = 2_000_000 if args.quick else args.n
    if args.cases is not None:
        import pyarrow.parquet as pq

        n = pq.ParquetFile(args.cases).metadata.num_rows
    work = args.workdir or Path(tempfile.mkdtemp(prefix="bench-stream-"))
    work.mkdir(parents=True, exist_ok=True)
    env_after = dict(os.environ)
    env_after.pop("PYTHONPATH", None)
    print(f"n = {n:,} cases; load average at start {_load()}; {os.cpu_count()} CPUs")
    try:
        after = _steps(
            work, n, "after", env_after, args.csv, only_sample=args.only_sample,
            only_replay=args.only_replay, given=args.cases,
        )  # fmt: skip
        floor = _run(
            [sys.executable, "-c", FLOOR, str(work / "cases-after.parquet"), str(work / "f.pq")],
            ROOT,
            env_after,
        )
        before = None
        if args.before is not None:
            old = args.before.resolve()
            env_before = dict(env_after, PYTHONPATH=str(old))
            before = _steps(
                work, n, "before", env_before, args.csv, old, only_sample=args.only_sample,
                only_replay=args.only_replay, given=args.cases,
            )  # fmt: skip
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
            print(f"\nquick check: replay <= 2x floor: {'met' if ok_r else 'missed'}", end="")
            if "sentencing sample" in after:
                ok_s = after["sentencing sample"][0] <= 1.5 * floor[0]  # wall, as the issue says
                print(f"; sample <= 1.5x floor: {'met' if ok_s else 'missed'}", end="")
            print()
        if args.threads and not args.only_sample:
            _threads(work, work / "cases-after.parquet", env_after)
            if args.csv:
                _threads(work, work / "cases.csv", env_after)
        if args.stages and not args.only_sample:
            _stages(work)
    finally:
        if not args.keep and args.workdir is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
