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
* :class:`DaskCluster` reads each data set on the client and sends it to the cluster once with
  ``Client.scatter``; every task gets the future, and Dask copies the arrays to a worker the first
  time a task there needs them. Only the futures' keys and each cell's few numbers travel per task.

>>> import operator
>>> tasks = [Task(fn=operator.add, args=(i, 1)) for i in range(3)]
>>> sorted(InProcess().run(tasks, {}))
[(0, 1), (1, 2), (2, 3)]
"""

from __future__ import annotations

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
    labels, ``judgment_day`` and ``predict_day`` (day numbers since 1970-01-01).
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


def _worker_init() -> None:
    """A pool worker ignores Ctrl-C: the command's own process handles it and stops the pool
    (otherwise every worker would print its own traceback)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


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
    needs them and keeps them.
    """

    name = "process pool"

    def __init__(self, workers: int | None = None) -> None:
        import multiprocessing

        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {self.workers}")
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init,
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

    Raises:
        ConfigError: Dask is not installed (the message names the extra), or the scheduler cannot
            be reached.
    """

    name = "dask"

    def __init__(self, scheduler: str, workers: int | None = None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError(
                f"--scheduler needs Dask distributed, which is not installed: {DASK_EXTRA_HINT}"
            ) from None
        self._cluster = None
        if scheduler == "dask-local":
            self.workers = workers or os.cpu_count() or 1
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

    def run(self, tasks: list[Task], datasets: Mapping[str, Path]) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed

        client = self._client
        remaining: dict[str, int] = {}
        for task in tasks:
            if task.dataset is not None:
                remaining[task.dataset] = remaining.get(task.dataset, 0) + 1
        scattered: dict[str, Any] = {}
        futures: dict[Any, int] = {}
        try:
            for i, task in enumerate(tasks):
                if task.dataset is None:
                    fut = client.submit(task.fn, *task.args, pure=False)
                else:
                    key = task.dataset
                    if key not in scattered:  # once per data set, never per task
                        data = load_dataset(datasets[key]).materialised()
                        scattered[key] = client.scatter(data, hash=False)
                    fut = client.submit(task.fn, scattered[key], *task.args, pure=False)
                futures[fut] = i
            for fut in as_completed(futures):
                i = futures.pop(fut)
                result = fut.result()
                key = tasks[i].dataset
                if key is not None:
                    remaining[key] -= 1
                    if remaining[key] == 0:  # no task needs it any more: let the cluster free it
                        scattered.pop(key, None)
                yield i, result
        finally:
            for fut in futures:
                fut.cancel()
            scattered.clear()

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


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
