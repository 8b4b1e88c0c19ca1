"""Throughput of the engine's replay: compiled kernel vs plain-Python reference vs River.

Run by hand from the repository root (not a test; machines are noisy)::

    python benchmarks/bench_engine.py [--n 1000000] [--repeats 5]

A synthetic stream of ``n`` cases, ``phi ~ N(0, I_d)``, at ``d = 20`` and ``d = 200``, is replayed
case by case (prediction before update) with the linear and the saturated model (Liu, Zheng, Liu
and Guo, Example 2; per-case bounds ``L_k < U_k``, ``sigma = 1``) under both step-size rules
(proposed ``mu / (r_k^b1 log^b2 r_k + |g_k|^2)`` and classical ``mu / r_k``), squared loss, the
paper's default parameters.

Measured, each as cases per second (median over ``--repeats`` runs after a warm-up, so numba's
compilation or cache load is excluded) and as a ratio to the compiled kernel measured in the same
run:

(a) ``sentencing_cli.replay`` (the public API: validation, allocation and the compiled kernel);
(b) ``sentencing_cli.engine.reference.reference_replay``, the plain-Python recursion, on
``--slow-n``
    cases (a rate is a rate);
(c) River's ``linear_model.LinearRegression`` (``predict_one`` then ``learn_one``) on the linear
    stream, if River is installed (the optional ``bench`` extra); again on ``--slow-n`` cases.
    Rows are converted to River's ``dict`` input before the clock starts, to give River its best.

The markdown table is printed and written as the "Engine kernel" section of
``benchmarks/RESULTS.md`` (other sections of that file are kept), with the machine, versions,
the exact command and the date.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import re
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Import the package from the working tree (the script is run from the repository root).
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import llvmlite
import numba

from sentencing_cli import EngineConfig, replay
from sentencing_cli.engine import kernel
from sentencing_cli.engine.reference import reference_replay
from sentencing_cli.engine.stepsize import gains as stepsize_gains

SECTION = "## Engine kernel"

#: Targets of issue 2 on a 2-core machine: (d, model, rule) -> minimum cases per second.
TARGETS: dict[tuple[int, str, str], float] = {
    (20, "linear", "proposed"): 10e6,
    (20, "saturated", "proposed"): 3e6,
    (20, "saturated", "classical"): 3e6,
    (200, "linear", "proposed"): 2e6,
    (200, "linear", "classical"): 2e6,
}
#: River must be at least this many times slower than the compiled kernel.
RIVER_TARGET = 50.0


@dataclass
class Stream:
    """One synthetic stream: regressors, observations and per-case saturation bounds."""

    d: int
    phi: np.ndarray
    y_linear: np.ndarray
    y_saturated: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


@dataclass
class Row:
    """One line of the results table."""

    d: int
    model: str
    rule: str
    impl: str
    n: int
    rate: float
    ratio: float
    note: str = ""


def make_stream(n: int, d: int, seed: int) -> Stream:
    """``phi ~ N(0, I_d)``, ``theta* ~ N(0, I_d / d)`` (so ``phi' theta* ~ N(0, 1)``), and
    ``y = phi' theta* + 0.5 e`` (linear) or ``y = clip(phi' theta* + Z, L_k, U_k)`` (saturated,
    ``L_k = c_k - 1``, ``U_k = c_k + 1``, ``c_k ~ U(-1/2, 1/2)``)."""
    rng = np.random.default_rng([seed, d])
    phi = rng.standard_normal((n, d))
    theta_star = rng.standard_normal(d) / np.sqrt(d)
    index = phi @ theta_star
    centre = rng.uniform(-0.5, 0.5, n)
    lower, upper = centre - 1.0, centre + 1.0
    y_linear = index + 0.5 * rng.standard_normal(n)
    y_saturated = np.clip(index + rng.standard_normal(n), lower, upper)
    return Stream(d, phi, y_linear, y_saturated, lower, upper)


def median_rate(run: Callable[[], object], n: int, repeats: int) -> float:
    """Cases per second: ``n`` over the median wall time of ``repeats`` runs of ``run``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return n / statistics.median(times)


def bench_kernel(s: Stream, cfg: EngineConfig, n: int, repeats: int) -> float:
    """(a) The public ``replay()`` on ``n`` cases (compiled kernel plus wrapper)."""
    phi, y = s.phi[:n], (s.y_saturated if cfg.model == "saturated" else s.y_linear)[:n]
    bounds = {"lower": s.lower[:n], "upper": s.upper[:n]} if cfg.model == "saturated" else {}
    # Warm-up: compile (or load numba's on-disk cache) and touch the code paths.
    replay(phi[:1000], y[:1000], config=cfg, **{k: v[:1000] for k, v in bounds.items()})
    return median_rate(lambda: replay(phi, y, config=cfg, **bounds), n, repeats)


def bench_reference(s: Stream, cfg: EngineConfig, n: int, repeats: int) -> float:
    """(b) The plain-Python reference recursion, inputs given as Python lists."""
    phi = s.phi[:n].tolist()
    sat = cfg.model == "saturated"
    y = (s.y_saturated if sat else s.y_linear)[:n].tolist()
    lo = s.lower[:n].tolist() if sat else None
    hi = s.upper[:n].tolist() if sat else None
    theta0 = [cfg.theta0] * s.d

    def run() -> object:
        return reference_replay(phi, y, cfg, theta0, cfg.r_initial, 0, lo, hi)

    run()  # warm-up (the scalar helpers of the saturated link are numba functions)
    return median_rate(run, n, repeats)


def bench_river(s: Stream, n: int, repeats: int) -> float | None:
    """(c) River's LinearRegression (no intercept, default SGD), predict_one then learn_one."""
    try:
        from river import linear_model
    except ImportError:
        return None
    rows = [dict(enumerate(r)) for r in s.phi[:n].tolist()]
    ys = s.y_linear[:n].tolist()

    def run() -> object:
        model = linear_model.LinearRegression(intercept_lr=0.0)
        for x, yi in zip(rows, ys, strict=True):
            model.predict_one(x)
            model.learn_one(x, yi)
        return model

    run()  # warm-up
    return median_rate(run, n, repeats)


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract", "nsz"})
def _read_rows(phi: np.ndarray) -> float:
    # One read of every regressor: the memory-bandwidth floor of any replay.
    n, d = phi.shape
    t = 0.0
    for i in range(n):
        for j in range(d):
            t += phi[i, j]
    return t


def profile(s: Stream, n: int, repeats: int) -> list[tuple[str, float]]:
    """Nanoseconds per case of the pieces of a replay (kernel calls with outputs allocated once),
    all timed interleaved so that machine noise hits them alike."""
    phi, y, lo, hi = s.phi[:n], s.y_linear[:n], s.lower[:n], s.upper[:n]
    ys = s.y_saturated[:n]
    learn = np.ones(n, dtype=np.bool_)
    outs = kernel.new_outputs(n)
    shared = np.full(1, -np.inf), np.full(1, np.inf)
    zero_offset = np.zeros(1)
    cfg = EngineConfig()
    no_aux = np.empty(0)
    r_k = 2.0 + np.cumsum(np.einsum("ij,ij->i", phi, phi))
    grad_sq = np.einsum("ij,ij->i", phi, phi)
    block = max(1, kernel.LINEAR_BLOCK_BYTES // (8 * s.d))
    gain_out = np.empty(n)

    def kern(model: int, rule: int, yy: np.ndarray, b: tuple[np.ndarray, np.ndarray]) -> object:
        hyper = cfg.hyper._replace(model=model, rule=rule)
        cases = kernel.Cases(phi, yy, *b, zero_offset, learn)
        return kernel.replay_kernel(cases, hyper, np.zeros(s.d), no_aux, 2.0, 0, outs)

    def gains_only() -> None:
        for a in range(0, n, block):
            sl = slice(a, a + block)
            stepsize_gains(0, r_k[sl], grad_sq[sl], 0.3, 0.5, 0.51, gain_out[sl])

    pieces: dict[str, Callable[[], object]] = {
        "read phi once (memory floor)": lambda: _read_rows(phi),
        "linear, classical: dot + update, gain mu/r": lambda: kern(0, 1, y, shared),
        "linear, proposed, one loop (scalar sqrt, log, pow)": lambda: kern(0, 0, y, shared),
        "linear, proposed, blocks (`replay_linear`)": lambda: kernel.replay_linear(
            kernel.Cases(phi, y, *shared, zero_offset, learn),
            cfg.hyper._replace(model=0),
            np.zeros(s.d),
            no_aux,
            2.0,
            0,
            outs,
        ),
        "  of which: proposed gains, numpy SIMD, per block": gains_only,
        "saturated, classical (adds the link: 2 erfc, 2 exp)": lambda: kern(1, 1, ys, (lo, hi)),
        "saturated, proposed": lambda: kern(1, 0, ys, (lo, hi)),
        "`replay()` linear proposed (adds validation, output allocation)": lambda: replay(
            phi, y, config=cfg
        ),
    }
    for f in pieces.values():  # warm-up
        f()
    times: dict[str, list[float]] = {k: [] for k in pieces}
    for _ in range(repeats):
        for k, f in pieces.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return [(k, statistics.median(v) / n * 1e9) for k, v in times.items()]


def machine_info() -> dict[str, str]:
    """CPU model, cores, versions and the thread-related environment."""
    cpu = platform.processor() or "unknown"
    try:
        text = Path("/proc/cpuinfo").read_text()
        m = re.search(r"^model name\s*:\s*(.+)$", text, re.MULTILINE)
        if m:
            cpu = m.group(1).strip()
        flags = re.search(r"^flags\s*:\s*(.+)$", text, re.MULTILINE)
        simd = (
            " ".join(f for f in ("avx2", "fma", "avx512f") if f in flags.group(1).split())
            if flags
            else ""
        )
    except OSError:
        simd = ""
    try:
        from river import __version__ as river_version
    except ImportError:
        river_version = "not installed"
    env = {
        k: os.environ[k]
        for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
        if k in os.environ
    }
    try:
        from llvmlite import binding

        host = f"; numba targets {binding.get_host_cpu_name()}"
    except (ImportError, AttributeError):
        host = ""
    return {
        "CPU": (f"{cpu} ({simd})" if simd else cpu) + host,
        "cores": f"{os.cpu_count()} logical, {len(os.sched_getaffinity(0))} usable"
        " (the kernel is single-threaded)",
        "load average at start": " ".join(f"{v:.2f}" for v in os.getloadavg()),
        "Python": platform.python_version(),
        "numpy": np.__version__,
        "numba": f"{numba.__version__} (llvmlite {llvmlite.__version__})",
        "river": river_version,
        "thread environment": ", ".join(f"{k}={v}" for k, v in env.items()) or "none set",
    }


def fmt_rate(rate: float) -> str:
    """Cases per second, human-readable."""
    if rate >= 1e6:
        return f"{rate / 1e6:.2f} M/s"
    if rate >= 1e3:
        return f"{rate / 1e3:.1f} k/s"
    return f"{rate:.0f} /s"


def render(
    rows: list[Row],
    info: dict[str, str],
    command: str,
    date: str,
    prof: dict[int, list[tuple[str, float]]],
) -> str:
    """The "Engine kernel" section of RESULTS.md."""
    out = [
        SECTION,
        "",
        f"Measured {date} with `{command}`.",
        "",
        "Cases per second, median over repeats after a warm-up (compilation excluded); the ratio",
        "is to the compiled kernel (`replay()`) for the same d, model and rule, measured in the",
        "same run. Synthetic stream: phi ~ N(0, I_d), squared loss, paper defaults (mu = 0.3,",
        "beta1 = 0.5, beta2 = 0.51, beta3 = 2; classical r0 = 1); saturated: per-case bounds",
        "L_k < U_k, sigma = 1. River: `LinearRegression(intercept_lr=0.0)` (its default SGD),",
        "`predict_one` then `learn_one`, rows pre-converted to dicts, compared with the proposed",
        "rule's kernel.",
        "",
        "| d | model | rule | implementation | cases timed | cases/s | ratio to kernel | target |",
        "|---:|---|---|---|---:|---:|---:|---|",
    ]
    for r in rows:
        ratio = "1" if r.impl.startswith("compiled") else f"{r.ratio:.2g} (1/{1 / r.ratio:,.0f})"
        out.append(
            f"| {r.d} | {r.model} | {r.rule} | {r.impl} | {r.n:,} | {fmt_rate(r.rate)} |"
            f" {ratio} | {r.note} |"
        )
    if prof:
        dims = sorted(prof)
        out += [
            "",
            "Where the time goes (ns per case, median, all pieces timed interleaved in one loop;",
            "kernel calls with outputs allocated once; `--profile`):",
            "",
            "| piece | " + " | ".join(f"d = {d}" for d in dims) + " |",
            "|---|" + "---:|" * len(dims),
        ]
        for i, (name, _) in enumerate(prof[dims[0]]):
            out.append(f"| {name} | " + " | ".join(f"{prof[d][i][1]:.1f}" for d in dims) + " |")
    out += ["", "Machine:", ""]
    out += [f"- {k}: {v}" for k, v in info.items()]
    return "\n".join(out) + "\n"


def write_section(path: Path, section: str) -> None:
    """Replace (or append) the "Engine kernel" section of ``path``, atomically."""
    old = path.read_text(encoding="utf-8") if path.exists() else "# Benchmark results\n"
    pattern = re.compile(rf"^{re.escape(SECTION)}\n.*?(?=^## |\Z)", re.MULTILINE | re.DOTALL)
    if pattern.search(old):
        new = pattern.sub(lambda _: section + "\n", old, count=1).rstrip("\n") + "\n"
    else:
        new = old.rstrip("\n") + "\n\n" + section
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(new, encoding="utf-8")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print the table; write RESULTS.md unless ``--no-write``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1_000_000, help="cases for the compiled kernel")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per measurement")
    ap.add_argument("--slow-n", type=int, default=20_000, help="cases for reference and River")
    ap.add_argument("--slow-repeats", type=int, default=3, help="timed runs for the slow ones")
    ap.add_argument("--dims", type=int, nargs="+", default=[20, 200])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "RESULTS.md")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--profile", action="store_true", help="also time the pieces of a replay")
    args = ap.parse_args(argv)
    command = " ".join(["python", "benchmarks/bench_engine.py", *sys.argv[1:]])
    date = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    info = machine_info()
    slow_n = min(args.slow_n, args.n)

    rows: list[Row] = []
    prof: dict[int, list[tuple[str, float]]] = {}
    for d in args.dims:
        s = make_stream(args.n, d, args.seed)
        if args.profile:
            prof[d] = profile(s, args.n, args.repeats)
        kernel_rate: dict[tuple[str, str], float] = {}
        for model in ("linear", "saturated"):
            for rule in ("proposed", "classical"):
                cfg = EngineConfig(model=model, rule=rule)
                rate = bench_kernel(s, cfg, args.n, args.repeats)
                kernel_rate[model, rule] = rate
                target = TARGETS.get((d, model, rule))
                note = (
                    f">= {target / 1e6:g} M/s: {'met' if rate >= target else 'MISSED'}"
                    if target
                    else ""
                )
                impl = "compiled kernel, `replay()`"
                rows.append(Row(d, model, rule, impl, args.n, rate, 1.0, note))
                print(f"d={d} {model} {rule}: kernel {fmt_rate(rate)}", flush=True)
                ref = bench_reference(s, cfg, slow_n, args.slow_repeats)
                rows.append(Row(d, model, rule, "plain-Python reference", slow_n, ref, ref / rate))
                print(f"d={d} {model} {rule}: reference {fmt_rate(ref)}", flush=True)
        river = bench_river(s, slow_n, args.slow_repeats)
        if river is not None:
            ratio = river / kernel_rate["linear", "proposed"]
            note = f"<= 1/{RIVER_TARGET:g}: {'met' if 1 / ratio >= RIVER_TARGET else 'MISSED'}"
            impl = "River LinearRegression"
            rows.append(Row(d, "linear", "River SGD", impl, slow_n, river, ratio, note))
            print(f"d={d} River {fmt_rate(river)}", flush=True)
        del s

    section = render(rows, info, command, date, prof)
    print()
    print(section)
    if not args.no_write:
        write_section(args.out, section)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
