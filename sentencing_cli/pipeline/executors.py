"""Where the cells of a sweep run: in this process, in a local process pool, or on Dask.

Scheduling is kept apart from computing. A sweep hands an executor a list of :class:`Task`
(a picklable top-level function, its small arguments and the key of the data set it reads) and a
mapping from data-set keys to folders written by
:func:`sentencing_cli.pipeline.sweep.write_dataset`; the executor yields ``(task index, result)``
as results arrive, in any order. Each cell is a pure function of its data set and arguments, so
the results are the same bytes whatever the executor and the number of workers.

How the arrays reach the workers, once per worker and never per task:

* :class:`InProcess` and :class:`ProcessPool` memory-map the ``.npy`` files of the run folder
  (:func:`load_dataset`); each worker process keeps the maps it has opened, so the pages are shared
  through the operating system's cache;
* :class:`DaskCluster` with a ``LocalCluster`` (``dask-local``) does the same: its workers run on
  this machine, so a task carries the data set's folder and the worker maps its files;
* :class:`DaskCluster` with an existing scheduler reads each data set on the client and sends it to
  the cluster once with ``Client.scatter``; every task gets the future, and Dask copies the arrays
  to a worker the first time a task there needs them. Only the futures' keys (or the folder's
  path) and each cell's few numbers travel per task.

>>> import operator
>>> tasks = [Task(fn=operator.add, args=(i, 1)) for i in range(3)]
>>> sorted(InProcess().run(tasks, {}))
[(0, 1), (1, 2), (2, 3)]
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sentencing_cli.errors import ConfigError

__all__ = [
    "DASK_EXTRA_HINT",
    "DaskCluster",
    "Dataset",
    "Executor",
    "InProcess",
    "ProcessPool",
    "Task",
    "check_executor",
    "load_dataset",
    "make_executor",
]

#: What to install for ``--scheduler``.
DASK_EXTRA_HINT = "pip install 'sentencing-cli[dask]'"
#: Address schemes of a Dask scheduler.
_SCHEMES = ("tcp://", "tls://", "inproc://", "ucx://")
#: File holding a data set's description beside its arrays.
DATASET_META = "dataset.json"
#: glibc's allocator in a worker process: freed memory up to this much is kept for the next cell
#: instead of being returned to the system (``M_TRIM_THRESHOLD``), and allocations up to
#: ``MMAP_THRESHOLD`` come from that heap (``M_MMAP_THRESHOLD``, glibc's maximum). A cell
#: allocates its temporaries afresh (tens of MB for 200,000 cases); returned and re-requested,
#: every page of them is a page fault, and zeroed again, in every cell (see :func:`tune_allocator`).
TRIM_THRESHOLD = 256 * 2**20
MMAP_THRESHOLD = 32 * 2**20
#: Cells per Dask task at most: Dask's per-task cost (scheduler, client, messages) is shared by
#: the cells of one task (see :meth:`DaskCluster.run`).
DASK_CELLS_PER_TASK = 8


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(dataset, *args)`` if ``dataset`` is a key, else ``fn(*args)``."""

    fn: Callable[..., Any]
    args: tuple[Any, ...]
    dataset: str | None = None


@dataclass
class Dataset:
    """The featurised cases of one order (arrays of length ``n``; ``phi`` is ``(n, dim)``).

    ``sentence_type`` holds integer codes into ``sentence_types``; ``offset`` and ``oracle`` are
    None when the spec or the table has none. A generic table adds ``y_original`` (the target on
    its own scale, ``y`` being on the model's scale after ``target_transform``) and, with delayed
    labels, ``judgment_day`` and ``predict_day`` (day numbers since 1970-01-01). ``group`` holds
    codes into ``group_labels``: what ``group_median`` groups by (the tier, or a generic table's
    ``[report] group`` column).
    """

    phi: np.ndarray
    y: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    learn: np.ndarray
    sentence_type: np.ndarray
    sentence_types: list[str | None]
    offset: np.ndarray | None = None
    oracle: np.ndarray | None = None
    y_original: np.ndarray | None = None
    judgment_day: np.ndarray | None = None
    predict_day: np.ndarray | None = None
    target_transform: str = "none"
    group: np.ndarray | None = None
    group_labels: list[str | None] = field(default_factory=list)
    #: Results that depend on the data set only (the oracle's metrics), kept by each worker.
    cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def n(self) -> int:
        """Number of cases."""
        return int(self.y.shape[0])

    def materialised(self) -> Dataset:
        """A copy held in memory (what Dask pickles), from memory-mapped arrays."""
        arrays = {
            k: None if getattr(self, k) is None else np.array(getattr(self, k)) for k in ARRAYS
        }
        return Dataset(
            sentence_types=list(self.sentence_types),
            target_transform=self.target_transform,
            group_labels=list(self.group_labels),
            **arrays,
        )


ARRAYS = (
    "phi",
    "y",
    "lower",
    "upper",
    "learn",
    "sentence_type",
    "offset",
    "oracle",
    "y_original",
    "judgment_day",
    "predict_day",
    "group",
)


def load_dataset(folder: str | Path, mmap: bool = True) -> Dataset:
    """Open a data-set folder (``<name>.npy`` per array and ``dataset.json``), memory-mapped."""
    folder = Path(folder)
    meta = json.loads((folder / DATASET_META).read_text(encoding="utf-8"))
    arrays: dict[str, Any] = {}
    for name in ARRAYS:
        path = folder / f"{name}.npy"
        # copy-on-write maps: writeable arrays (the kernel's usual signature, no recompilation
        # for read-only ones), pages shared between processes as long as nobody writes
        arrays[name] = np.load(path, mmap_mode="c" if mmap else None) if path.exists() else None
    return Dataset(
        sentence_types=meta["sentence_types"],
        target_transform=meta.get("target_transform", "none"),
        group_labels=meta.get("group_labels", []),
        **arrays,
    )


# ---------------------------------------------------------------------------------------------
class Executor:
    """Runs tasks; yields ``(index in tasks, result)`` as each finishes."""

    name = "executor"
    workers = 1

    def run(self, tasks: list[Task], datasets: Mapping[str, Path]) -> Iterator[tuple[int, Any]]:
        raise NotImplementedError  # pragma: no cover

    def start(self) -> None:
        """Start the workers now rather than with the first task (a no-op where there are
        none); used by the benchmark to time start-up apart from the cells."""

    def close(self) -> None:
        """Release the workers (a no-op where there are none)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class InProcess(Executor):
    """Every task in this process, one after the other (debugging, tests, tiny sweeps)."""

    name = "in-process"

    def run(self, tasks: list[Task], datasets: Mapping[str, Path]) -> Iterator[tuple[int, Any]]:
        for i, task in enumerate(tasks):
            yield i, _call(task.fn, task.args, _dataset_path(task, datasets))


# worker-side cache of opened data sets (one per process: the pool's workers keep theirs)
_OPEN: dict[str, Dataset] = {}


def _call(fn: Callable[..., Any], args: tuple[Any, ...], path: str | None) -> Any:
    if path is None:
        return fn(*args)
    ds = _OPEN.get(path)
    if ds is None:
        if len(_OPEN) >= 8:  # bounded: a sweep visits its orders roughly one after another
            _OPEN.pop(next(iter(_OPEN)))
        ds = _OPEN[path] = load_dataset(path)
    return fn(ds, *args)


def tune_allocator() -> bool:
    """Keep a worker's freed memory for its next cell (glibc only); True if applied.

    glibc returns freed memory at the top of the heap to the system once more than
    ``M_TRIM_THRESHOLD`` (128 kB, or Dask's 64 kB) is free, and serves large allocations with
    fresh ``mmap`` s. A cell allocates its temporaries afresh, so in a worker process each of
    their pages was a page fault, every cell: 5,500-6,400 faults and +8 ms of CPU per cell of
    200,000 cases (+25% of the cell's scoring) in ``benchmarks/bench_sweep.py``. The command's own
    process hardly faults, because its earlier large frees had raised glibc's adaptive
    thresholds. Setting both thresholds fixes the worker at that state; the memory it keeps is
    what its cells use anyway. Elsewhere than glibc this does nothing.

    >>> isinstance(tune_allocator(), bool)
    True
    """
    import ctypes
    import ctypes.util
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
    return bool(mallopt(m_mmap_threshold, MMAP_THRESHOLD)) and bool(
        mallopt(m_trim_threshold, TRIM_THRESHOLD)
    )


def _worker_init(tune: bool = True) -> None:
    """A pool worker ignores Ctrl-C: the command's own process handles it and stops the pool
    (otherwise every worker would print its own traceback); and keeps its freed memory for the
    next cell (:func:`tune_allocator`)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if tune:
        tune_allocator()


def _warm(_: int) -> int:
    """Import the sweep's cell functions and load the compiled kernel (benchmark start-up)."""
    import importlib
    import time

    from sentencing_cli.engine.online import replay

    importlib.import_module("sentencing_cli.pipeline.sweep")  # what unpickling a cell imports

    replay(np.ones((2, 1)), np.ones(2))
    time.sleep(0.05)  # so that each worker of the pool gets one of these tasks
    return os.getpid()


def _dataset_path(task: Task, datasets: Mapping[str, Path]) -> str | None:
    return None if task.dataset is None else str(datasets[task.dataset])


class ProcessPool(Executor):
    """A pool of ``workers`` local processes (default: the number of cores).

    Processes start with the ``spawn`` method (no state inherited from the parent, the same on
    every platform); a worker opens each data set's memory maps the first time one of its tasks
    needs them and keeps them. ``tune=False`` leaves the workers' allocator at glibc's defaults
    (for the benchmark's comparison; see :func:`tune_allocator`).
    """

    name = "process pool"

    def __init__(self, workers: int | None = None, *, tune: bool = True) -> None:
        import multiprocessing

        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {self.workers}")
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init,
            initargs=(tune,),
        )

    def start(self) -> None:
        list(self._pool.map(_warm, range(self.workers)))

    def run(self, tasks: list[Task], datasets: Mapping[str, Path]) -> Iterator[tuple[int, Any]]:
        # keep a bounded number of tasks in flight, so that an interrupted sweep stops soon
        pending: dict[Future[Any], int] = {}
        queue = iter(enumerate(tasks))
        limit = 4 * self.workers
        try:
            while True:
                while len(pending) < limit:
                    nxt = next(queue, None)
                    if nxt is None:
                        break
                    i, task = nxt
                    fut = self._pool.submit(
                        _call, task.fn, task.args, _dataset_path(task, datasets)
                    )
                    pending[fut] = i
                if not pending:
                    return
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield pending.pop(fut), fut.result()
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskCluster(Executor):
    """Dask distributed: an existing scheduler (``tcp://HOST:PORT``) or ``"dask-local"``, a
    ``LocalCluster`` of ``workers`` single-threaded processes on the loopback interface, started
    and stopped here.

    A ``LocalCluster``'s workers map the data sets' files from the run folder, as a pool's do,
    instead of receiving them by ``scatter`` (a copy of the arrays in this process, then one or
    two over the loopback: about 10 ms of CPU per cell of 200,000 cases in a 100-cell sweep, in
    ``benchmarks/bench_sweep.py``), keep their freed memory for the next cell (as
    :func:`tune_allocator` does) and run their periodic work less often (``tune=False``: Dask's
    defaults, for the benchmark's comparison); the workers of an existing cluster are left as
    they were started (``docs/sweep.md`` says how to start them).

    Raises:
        ConfigError: Dask is not installed (the message names the extra), or the scheduler cannot
            be reached.
    """

    name = "dask"

    def __init__(self, scheduler: str, workers: int | None = None, *, tune: bool = True) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError(
                f"--scheduler needs Dask distributed, which is not installed: {DASK_EXTRA_HINT}"
            ) from None
        self._cluster = None
        self._checked = False  # (check_machine_code)
        if scheduler == "dask-local":
            self.workers = workers or os.cpu_count() or 1
            with _local_cluster_settings(tune):
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=50,  # CRITICAL only: the command's own lines stay readable
                )
            self._client = Client(self._cluster)
            self.name = "dask LocalCluster"
        else:
            if not scheduler.startswith(_SCHEMES):
                raise ConfigError(
                    f"--scheduler must be tcp://HOST:PORT or dask-local, got {scheduler!r}"
                )
            try:
                self._client = Client(scheduler, timeout="10s")
            except OSError as exc:
                raise ConfigError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
            self.workers = len(self._client.scheduler_info().get("workers", {})) or 1
            self.name = f"dask {scheduler}"

    def start(self) -> None:
        self._client.run(_warm, 0)

    def check_machine_code(self) -> str | None:
        """Say so (a ``note:`` line, returned too) when some worker runs other machine code than
        this process (numba's target CPU, numpy's OpenBLAS kernels: ``engine/codegen.py``): a
        worker started elsewhere may have imported numba or numpy before the package could pin
        them, and its cells may then differ from a local sweep's in the last bits. Once per
        cluster, before its first cells."""
        from sentencing_cli.engine.codegen import machine_code, machine_code_note
        from sentencing_cli.io.atomic import notify

        if self._checked:
            return None
        self._checked = True
        note = machine_code_note(machine_code(), self._client.run(machine_code))
        if note is not None:
            notify(note)
        return note

    def run(self, tasks: list[Task], datasets: Mapping[str, Path]) -> Iterator[tuple[int, Any]]:
        """Submit the cells in chunks of up to :data:`DASK_CELLS_PER_TASK` cells of one data
        set (at least four chunks per worker when there are enough cells): Dask costs a few
        milliseconds per task in the client, the scheduler and the worker, which a chunk shares
        among its cells. Results are yielded per cell as each chunk finishes."""
        from distributed import as_completed

        self.check_machine_code()
        client = self._client
        chunks = _chunks(tasks, self.workers)
        remaining: dict[str, int] = {}
        for chunk in chunks:
            key = tasks[chunk[0]].dataset
            if key is not None:
                remaining[key] = remaining.get(key, 0) + 1
        scattered: dict[str, Any] = {}
        futures: dict[Any, list[int]] = {}
        try:
            for chunk in chunks:
                items = [(tasks[i].fn, tasks[i].args) for i in chunk]
                key = tasks[chunk[0]].dataset
                if key is None:
                    fut = client.submit(_cells, items, pure=False)
                elif self._cluster is not None:  # same machine: map the run folder's files
                    fut = client.submit(_cells_at, items, str(datasets[key]), pure=False)
                else:
                    if key not in scattered:  # once per data set, never per task
                        data = load_dataset(datasets[key]).materialised()
                        scattered[key] = client.scatter(data, hash=False)
                    fut = client.submit(_cells, items, scattered[key], pure=False)
                futures[fut] = chunk
            for fut in as_completed(futures):
                chunk = futures.pop(fut)
                results = fut.result()
                key = tasks[chunk[0]].dataset
                if key is not None:
                    remaining[key] -= 1
                    if remaining[key] == 0:  # no task needs it any more: let the cluster free it
                        scattered.pop(key, None)
                yield from zip(chunk, results, strict=True)
        finally:
            for fut in futures:
                fut.cancel()
            scattered.clear()

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


#: A ``LocalCluster``'s periodic work, made rarer (``tune``): it has no dashboard, its tasks are
#: uniform chunks of cells, and every wake-up of a worker's or the scheduler's event loop takes CPU
#: from the cells on a machine whose cores the workers already fill.
_QUIET_CLUSTER: dict[str, Any] = {
    # the statistical profiler samples every thread's stack each 10 ms for the dashboard
    "distributed.worker.profile.enabled": False,
    # the event-loop health check (default every 20 ms), in every worker and the scheduler
    "distributed.admin.tick.interval": "500ms",
    # the worker's memory monitor (default every 100 ms): a cell's memory is known and small
    "distributed.worker.memory.monitor-interval": "1s",
    # the system monitor (default every 500 ms) feeds the dashboard's CPU and network plots
    "distributed.admin.system-monitor.interval": "2s",
    # work stealing rebalances unequal tasks; the scheduler's queue already hands out equal chunks
    "distributed.scheduler.work-stealing": False,
    # the cluster's printed summary, refreshed every 500 ms in this process
    "distributed.deploy.cluster-repr-interval": "10s",
}


@contextlib.contextmanager
def _local_cluster_settings(tune: bool) -> Iterator[None]:
    """Dask settings while a ``LocalCluster`` starts its workers (they copy them at start-up).

    With ``tune``: the workers' allocator keeps freed memory for the next cell (Dask's default
    ``MALLOC_TRIM_THRESHOLD_`` of 64 kB made every page of a cell's temporaries a page fault, in
    every cell; see :func:`tune_allocator`), and the cluster's periodic work is made rarer
    (:data:`_QUIET_CLUSTER`: the profiler off, the health and memory checks less often, no work
    stealing). The nanny
    prefers the environment to its configuration and writes the variables into this process's
    environment, so both are set here and the environment is restored afterwards.
    """
    import dask

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
    settings: dict[str, Any] = {}
    if tune:
        environ.update(
            MALLOC_TRIM_THRESHOLD_=str(TRIM_THRESHOLD), MALLOC_MMAP_THRESHOLD_=str(MMAP_THRESHOLD)
        )
        settings.update(_QUIET_CLUSTER)
    names = [k for k in environ if k.startswith("MALLOC_")]
    saved = {k: os.environ.get(k) for k in names}
    os.environ.update({k: str(environ[k]) for k in names})
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ": environ, **settings}):
            yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _cells(items: list[tuple[Callable[..., Any], tuple[Any, ...]]], ds: Any = None) -> list[Any]:
    """Run the cells of one Dask task: ``fn(ds, *args)`` (or ``fn(*args)`` without a data set)."""
    return [fn(*args) if ds is None else fn(ds, *args) for fn, args in items]


def _cells_at(items: list[tuple[Callable[..., Any], tuple[Any, ...]]], path: str) -> list[Any]:
    """Run the cells of one Dask task on the data set memory-mapped from ``path`` (a
    ``LocalCluster``'s workers share this machine's files, as a pool's workers do)."""
    return [_call(fn, args, path) for fn, args in items]


def _chunks(tasks: list[Task], workers: int) -> list[list[int]]:
    """Task indices grouped into chunks of consecutive tasks on the same data set (and cell
    function), each of at most :data:`DASK_CELLS_PER_TASK` and small enough for four chunks per
    worker; a run of tasks is cut into equal chunks (sizes differ by one at most), as many as a
    multiple of the workers where there are enough tasks, so that no worker is left with a last
    chunk to run alone while the others wait.

    >>> t = [Task(len, (), "a")] * 5 + [Task(len, (), "b")] * 2
    >>> _chunks(t, 1)
    [[0], [1], [2], [3], [4], [5], [6]]
    >>> [len(c) for c in _chunks(t * 8, 1)]
    [5, 2, 5, 2, 5, 2, 5, 2, 5, 2, 5, 2, 5, 2, 5, 2]
    >>> c = _chunks([Task(len, (), "a")] * 100, 2)
    >>> [len(x) for x in c], sum(c, []) == list(range(100))
    ([8, 8, 7, 7, 7, 7, 7, 7, 7, 7, 7, 7, 7, 7], True)
    """
    size = max(1, min(DASK_CELLS_PER_TASK, len(tasks) // (4 * max(1, workers))))
    runs: list[list[int]] = []
    for i, task in enumerate(tasks):
        last = runs[-1] if runs else None
        if (
            last is not None
            and tasks[last[0]].dataset == task.dataset
            and tasks[last[0]].fn is task.fn
        ):
            last.append(i)
        else:
            runs.append([i])
    out: list[list[int]] = []
    for run in runs:
        k = -(-len(run) // size)  # chunks of at most `size`
        if workers > 1:
            k = min(len(run), -(-k // workers) * workers)  # a multiple of the workers
        q, extra = divmod(len(run), k)
        start = 0
        for j in range(k):
            stop = start + q + (j < extra)
            out.append(run[start:stop])
            start = stop
    return out


def check_executor(workers: int | None = None, scheduler: str | None = None) -> None:
    """Refuse a bad ``--workers`` or ``--scheduler`` before any work (and before Dask starts).

    >>> check_executor(workers=-1)
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.ConfigError: --workers must be >= 0, got -1
    """
    if workers is not None and workers < 0:
        raise ConfigError(f"--workers must be >= 0, got {workers}")
    if not scheduler:
        return
    if scheduler != "dask-local" and not scheduler.startswith(_SCHEMES):
        raise ConfigError(f"--scheduler must be tcp://HOST:PORT or dask-local, got {scheduler!r}")
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ConfigError(
            f"--scheduler needs Dask distributed, which is not installed: {DASK_EXTRA_HINT}"
        ) from None


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """``scheduler`` given: :class:`DaskCluster`; ``workers == 0``: :class:`InProcess`; else a
    :class:`ProcessPool` of ``workers`` (default: the number of cores).

    >>> make_executor(workers=0).name
    'in-process'
    """
    if scheduler:
        return DaskCluster(scheduler, workers)
    if workers is not None and workers < 0:
        raise ConfigError(f"--workers must be >= 0, got {workers}")
    if workers == 0:
        return InProcess()
    return ProcessPool(workers)
