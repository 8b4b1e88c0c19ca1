"""Where one ``sentencing replay`` spends its time: CPU seconds per thread, and a timeline of its
phases (issue 10's "where the time goes").

The replay runs in this process, through the command line's own entry point, with timers put
around its phases (the hindsight fit's pass, the replay pass, the state files, the manifest, the
spills' removal, the commit) and every thread's CPU time read as it ends
(``time.thread_time``). Thread names are the pipeline's own (``sentencing-check``,
``sentencing-featurise``, ``sentencing-read``, ``sentencing-write``, ...: see
``pipeline/replay.py``). Wall-clock marks count from the start of this script; the CPU seconds
of a phase of the main thread are the main thread's only (the others run beside it).

Per thread it also prints the wall seconds the thread was alive, and those it spent blocked
putting into or getting from the queues between the stages (``queue.Queue``, what
``io/background.py`` uses): what is left of a thread's life after its CPU and its waits on the
queues is time it was runnable and not running (waiting for the GIL or for a core). The CPU of
threads Python does not know (Arrow's pool decoding the input, OpenBLAS's) is the process's
CPU less every Python thread's.

Usage (from the repository root; the output folder must not exist)::

    sentencing sample --n 10000000 --out s10m.parquet
    python benchmarks/replay_threads.py s10m.parquet /tmp/r10m
"""

from __future__ import annotations

import os
import queue
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

T0 = time.perf_counter()
os.environ.setdefault("SENTENCING_ORDINARY_EXIT", "1")  # (return here after the command)


def main() -> None:
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    cases, out, *extra = sys.argv[1:]
    import sentencing_cli.data.spill as spill
    import sentencing_cli.io.atomic as atomic
    import sentencing_cli.pipeline.replay as rp
    from sentencing_cli.cli import main as cli_main

    imported = time.perf_counter() - T0
    marks: list[tuple[float, str]] = []
    phases: dict[str, list[float]] = {}  # name -> [calls, main-thread CPU s, wall s]
    thread_cpu: dict[str, float] = {}
    thread_wall: dict[str, float] = {}
    blocked: dict[tuple[str, str], float] = {}  # (thread, "put" or "get") -> wall s
    lock = threading.Lock()

    def timed(owner: Any, name: str) -> None:
        inner: Callable[..., Any] = getattr(owner, name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            c, w = time.thread_time(), time.perf_counter()
            marks.append((w - T0, f"> {name}"))
            try:
                return inner(*args, **kwargs)
            finally:
                end = time.perf_counter()
                marks.append((end - T0, f"< {name}"))
                if threading.current_thread() is threading.main_thread():
                    p = phases.setdefault(name, [0, 0.0, 0.0])
                    p[0] += 1
                    p[1] += time.thread_time() - c
                    p[2] += end - w

        setattr(owner, name, wrapper)

    for name in ("_fit_first", "_replay_pass", "write_text", "write_json"):
        timed(rp, name)
    timed(spill.BatchSpill, "close")
    timed(atomic.StagedDir, "commit")

    run = threading.Thread.run

    def counted_run(self: threading.Thread) -> None:
        w = time.perf_counter()
        try:
            run(self)
        finally:
            thread_cpu[self.name] = thread_cpu.get(self.name, 0.0) + time.thread_time()
            thread_wall[self.name] = thread_wall.get(self.name, 0.0) + time.perf_counter() - w

    threading.Thread.run = counted_run  # type: ignore[method-assign]

    def waits(kind: str) -> None:
        inner: Callable[..., Any] = getattr(queue.Queue, kind)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            w = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                key = (threading.current_thread().name, kind)
                with lock:
                    blocked[key] = blocked.get(key, 0.0) + time.perf_counter() - w

        setattr(queue.Queue, kind, wrapper)

    waits("put")
    waits("get")
    sys.argv = ["sentencing", "replay", cases, "--out", out, "--quiet", *extra]
    w0, c0 = time.perf_counter(), time.process_time()
    try:
        cli_main()
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    print(f"imports before the command: {imported:.2f} s")
    print(f"the command: {wall:.2f} s wall, {cpu:.2f} CPU s (all threads)")
    print(f"main thread: {time.thread_time():.2f} CPU s")
    print("\n| phase (main thread) | calls | CPU s | wall s |\n|---|---:|---:|---:|")
    for name, (n, c, w) in phases.items():
        print(f"| {name} | {n} | {c:.2f} | {w:.2f} |")
    print(
        "\n| thread | alive s | CPU s | blocked putting s | blocked getting s | the rest s |"
        "\n|---|---:|---:|---:|---:|---:|"
    )
    rows = [(n, thread_wall[n], c) for n, c in thread_cpu.items()]
    rows.sort(key=lambda row: -row[2])
    rows.append((threading.main_thread().name, wall, time.thread_time()))
    for name, alive, c in rows:
        put, got = blocked.get((name, "put"), 0.0), blocked.get((name, "get"), 0.0)
        # (threads of one name are summed; a thread's timed gets may overlap another's)
        rest = alive - c - put - got
        print(f"| {name} | {alive:.2f} | {c:.2f} | {put:.2f} | {got:.2f} | {rest:.2f} |")
    others = cpu - sum(thread_cpu.values()) - time.thread_time()
    print(f"| threads Python does not know (Arrow's, OpenBLAS's) | | {others:.2f} | | | |")
    print("\ntimeline (s from the start of this script):")
    for t, what in marks:
        print(f"  {t:7.2f} {what}")


if __name__ == "__main__":
    main()
