"""Drawing the report's figures in worker processes while this process goes on.

Drawing and encoding the report's ten figures as PNG and SVG is most of the time of a small
report, and all of it is Python holding the GIL (Matplotlib's artists, text layout, the SVG
writer), so threads cannot share it. :func:`figure_pool` starts worker processes that import
Matplotlib and the CJK font (see :func:`_warm_up`) while this process is still replaying or
computing; :func:`draw` then hands each :class:`FigureJob` to the first free worker, and
:func:`figure_batch` waits for all of them before the HTML report embeds the PNG files. The
process that replays never imports Matplotlib at all.

A worker is a fresh interpreter (``python -c``), not a fork: no thread or lock of this process
(Arrow's thread pool, the replay's reader and writer threads) is copied into it. It draws with
the same code as this process would (:meth:`FigureJob.draw`), so the files are the same, byte
for byte (``tests/test_figure_pool.py``). The jobs and their numbers travel as pickles over the
worker's standard input and output; a job whose arrays are large (:data:`INLINE_BYTES`) is
drawn here instead, so that a ten-million-case report never holds its arrays twice.

* Errors: an exception in a worker is raised here (with the worker's traceback as its cause),
  the other workers are stopped, and the staged report folder is then removed as for any error:
  nothing half-written remains.
* Warnings a figure raises in a worker are raised again here, through this process's filters.
* Ctrl-C and SIGTERM stop the workers (they ignore SIGINT themselves and leave the clean-up to
  this process); a worker whose parent dies reads the end of its input and exits. No worker
  outlives :func:`figure_pool`.
* ``SENTENCING_FIGURE_WORKERS=0`` (or a machine with one core, or outside POSIX) draws every
  figure in this process, one after another, as before. The further workers are forked only on
  Linux, where the first one can check that it has a single thread; elsewhere one worker draws.

>>> import tempfile
>>> job = FigureJob("figures.grouped_bar_figure", "bars", (["a"], {"x": [0.5]}),
...                 {"xlabel": "g", "title": "t"})  # fmt: skip
>>> with tempfile.TemporaryDirectory() as tmp, figure_pool(workers=0), figure_batch():
...     [p.name for p in draw(job, tmp)]
['bars.png', 'bars.svg']
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "INLINE_BYTES",
    "WORKERS_ENV",
    "FigureJob",
    "FigurePool",
    "default_workers",
    "draw",
    "figure_batch",
    "figure_pool",
]

#: Environment variable: how many worker processes draw the figures (0: all in this process).
WORKERS_ENV = "SENTENCING_FIGURE_WORKERS"
#: At most this many workers by default: ten figures, the largest about a tenth of the work.
MAX_WORKERS = 3
#: A job whose numpy arrays hold more than this many bytes is drawn in this process (pickling
#: a ten-million-case league's predictions to a worker would double the report's memory).
INLINE_BYTES = 32 * 2**20
#: The modules a job's builder may come from (``<module>.<function>``).
BUILDER_MODULES = ("figures", "bias_figures")
#: Seconds a worker is given to exit after its input is closed, before it is killed.
EXIT_GRACE = 5.0

_LENGTH = struct.Struct("<Q")


@dataclass(frozen=True)
class FigureJob:
    """One figure: a builder that returns a Matplotlib ``Figure`` (``"figures.<name>"`` of
    :mod:`sentencing_cli.report.figures` or ``"bias_figures.<name>"`` of
    :mod:`sentencing_cli.report.bias_figures`, by name so that no Matplotlib is needed to make
    a job), its arguments, and the stem of the two files
    (:func:`~sentencing_cli.report.figures.save`)."""

    builder: str
    stem: str
    args: tuple[Any, ...] = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        module, _, name = self.builder.partition(".")
        if module not in BUILDER_MODULES or not name.endswith("_figure"):
            raise ValueError(f"not a report figure builder: {self.builder!r}")

    def paths(self, folder: str | Path) -> list[Path]:
        """The files the job writes into ``folder``: ``<stem>.png``, ``<stem>.svg``."""
        return [Path(folder) / f"{self.stem}.{ext}" for ext in ("png", "svg")]

    def draw(self, folder: str | Path) -> list[Path]:
        """Build the figure and save it (in this process); return the two paths."""
        module, _, name = self.builder.partition(".")
        builder = getattr(importlib.import_module(f"sentencing_cli.report.{module}"), name)
        from sentencing_cli.report.figures import save, without_glyph_warnings

        with without_glyph_warnings():  # (a builder lays out text too: see its docstring)
            return save(builder(*self.args, **dict(self.kwargs)), folder, self.stem)

    def nbytes(self) -> int:
        """Bytes of the numpy arrays among the arguments (nested in mappings and sequences).

        >>> FigureJob("figures.x_figure", "s", ({"a": (np.zeros(4), [np.ones(2)])},)).nbytes()
        48
        """
        total, stack = 0, [self.args, self.kwargs]
        while stack:
            v = stack.pop()
            if isinstance(v, np.ndarray):
                total += v.nbytes
            elif isinstance(v, Mapping):
                stack.extend(v.values())
            elif isinstance(v, list | tuple):
                stack.extend(v)
        return total


def default_workers() -> int:
    """Workers to start: :data:`WORKERS_ENV` if set, else one per usable core up to
    :data:`MAX_WORKERS`, and none on a single core (a worker would only take turns with this
    process), outside POSIX or without a Python executable to start."""
    value = os.environ.get(WORKERS_ENV, "").strip()
    if os.name != "posix" or not sys.executable:  # (pipes passed to a child: POSIX only)
        return 0
    if value:
        try:
            return max(0, int(value))
        except ValueError:
            from sentencing_cli.errors import ConfigError

            raise ConfigError(f"{WORKERS_ENV}={value!r}: expected a whole number") from None
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover (macOS, Windows)
        cores = os.cpu_count() or 1
    return 0 if cores < 2 else min(cores, MAX_WORKERS)


# ------------------------------------------------------------------------------ framing
def _send(stream: IO[bytes], payload: bytes) -> None:
    stream.write(_LENGTH.pack(len(payload)))
    stream.write(payload)
    stream.flush()


def _receive(stream: IO[bytes]) -> bytes | None:
    """One frame, or None at the end of the stream (the other side has gone)."""
    head = stream.read(_LENGTH.size)
    if len(head) < _LENGTH.size:
        return None
    (size,) = _LENGTH.unpack(head)
    body = stream.read(size)
    return body if len(body) == size else None


class _RemoteTracebackError(Exception):
    """The traceback of an exception raised in a figure worker (the cause of the one raised
    here)."""

    def __str__(self) -> str:
        return str(self.args[0])


def _failure(exc: BaseException) -> tuple[Any, str]:
    """What a worker sends back for an exception: the exception if it pickles, and the text
    of its traceback."""
    text = "".join(traceback.format_exception(exc))
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # an exception that does not pickle: its type and message as text
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc, text


# ------------------------------------------------------------------------------ the worker
#: The worker's command: the folder holding this package goes last on its path (so that this
#: very package is found, and an installed one's site-packages shadows no standard module).
_BOOT = (
    "import sys; {root!r} in sys.path or sys.path.append({root!r}); "
    "from sentencing_cli.report.figure_pool import _worker_main; _worker_main({fds!r})"
)


def _warm_up() -> None:
    """Import Matplotlib and the figure modules and draw one small figure into memory, once
    as PNG and once as SVG, with mathtext, a Chinese glyph and a legend: the fonts, the
    mathtext parser and the renderers are loaded while the parent still replays, not in the
    first report figure. Only caches are filled: the files drawn afterwards are unchanged
    (``tests/test_figure_pool.py``)."""
    import io

    from sentencing_cli.report import bias_figures, figures  # noqa: F401 (imports are the point)

    fig = figures.running_criterion_figure(
        {"proposed": (np.arange(1.0, 3.0), np.array([0.5, 0.4]))}, title="广东 (Guangdong)"
    )  # (the legend and the y label carry mathtext)
    for fmt in ("png", "svg"):
        fig.savefig(io.BytesIO(), format=fmt)
    figures.plt.close(fig)


def _threads() -> int | None:
    """Threads of this process as the kernel counts them (Linux), or None where that cannot be
    read (then the workers are not forked: macOS, for one, advises against forking)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Threads:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def _worker_main(fds: list[tuple[int, int]]) -> None:  # pragma: no cover (in the workers)
    """The first worker: warm up once, then fork one copy of itself per further pair of pipes
    ``(jobs, answers)`` (a copy starts warm, at almost no cost), and serve the first pair.

    It forks only while it has a single thread (NumPy's BLAS is told to start none: the
    workers do no linear algebra); otherwise the further pairs are closed unused and the
    parent's feeders for them stop at once."""
    import gc

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent stops the workers
    os.dup2(2, 1)  # whatever a library prints goes to stderr, never into the answers
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the warm-up draws nothing a user asked for
        _warm_up()
    gc.collect()
    gc.freeze()  # the imported modules are never garbage: do not traverse them again
    children = []
    for i, pair in enumerate(fds[1:], start=1):
        pid = os.fork() if hasattr(os, "fork") and _threads() == 1 else -1
        if pid == 0:
            try:
                # the pairs still open here: the first and those after this one (this
                # process closed each earlier pair once it had forked its copy)
                for other in (fds[0], *fds[i + 1 :]):
                    for fd in other:
                        os.close(fd)
                _serve(*pair)
            finally:
                os._exit(0)  # (a copy never goes on into the first worker's code)
        for fd in pair:
            os.close(fd)
        if pid > 0:
            children.append(pid)
    _serve(*fds[0])
    for pid in children:
        os.waitpid(pid, 0)


def _serve(jobs_fd: int, answers_fd: int) -> None:  # pragma: no cover (in the workers)
    """A worker's loop: say it is ready, then read a job, draw it, answer
    ``(id, error, warnings, (stem, pid, CPU seconds))``; stop at the end of the input."""
    # (closed on the way out: an unclosed pipe is a ResourceWarning under `-W default`)
    with os.fdopen(jobs_fd, "rb") as jobs, os.fdopen(answers_fd, "wb") as answers:
        _serve_loop(jobs, answers)


def _serve_loop(jobs: IO[bytes], answers: IO[bytes]) -> None:  # pragma: no cover (workers)
    """:func:`_serve`'s loop, on its two open pipes."""
    _send(answers, pickle.dumps(("ready", os.getpid())))
    while (frame := _receive(jobs)) is not None:
        job_id, job, folder = pickle.loads(frame)
        error = None
        start = time.process_time()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")  # the parent's filters decide, when raised again
            try:
                job.draw(folder)
            except BaseException as exc:
                error = _failure(exc)
        raised = [(str(w.message), w.category, w.filename, w.lineno) for w in caught]
        cpu = time.process_time() - start
        _send(answers, pickle.dumps((job_id, error, raised, (job.stem, os.getpid(), cpu))))


# ------------------------------------------------------------------------------ the pool
class FigurePool:
    """Worker processes drawing :class:`FigureJob` s, each taking the next job when free.

    One interpreter is started; once warm it forks the others (:func:`_worker_main`), all in
    a process group of their own. :meth:`submit` returns at once; :meth:`wait` returns when
    every job submitted so far is drawn, and raises the first error; :meth:`close` stops the
    workers (``abort``: at once) and returns when none is left. Use it through
    :func:`figure_pool`.
    """

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError("a figure pool needs at least one worker")
        self.workers = workers
        self._proc: subprocess.Popen[bytes] | None = None
        self._pipes: list[tuple[IO[bytes], IO[bytes]]] = []
        self._threads: list[threading.Thread] = []
        self._jobs: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._cond = threading.Condition()
        self._pending = 0
        self._next_id = 0
        self._error: tuple[BaseException, str] | None = None
        self._warnings: list[tuple[str, type[Warning], str, int]] = []
        self._registry: dict[Any, Any] = {}
        #: ``(stem, worker pid, CPU seconds)`` of each figure drawn (``benchmarks/bench_run.py``)
        self.timings: list[tuple[str, int, float]] = []
        self.closed = False

    def start(self) -> None:
        """Start the workers (they import Matplotlib in the background)."""
        root = str(Path(__file__).resolve().parents[2])
        theirs, mine = [], []
        for _ in range(self.workers):
            jobs_r, jobs_w = os.pipe()
            answers_r, answers_w = os.pipe()
            theirs.append((jobs_r, answers_w))
            mine.append((jobs_w, answers_r))
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        argv = [sys.executable, "-c", _BOOT.format(root=root, fds=theirs)]
        try:
            self._proc = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, env=env, start_new_session=True,
                pass_fds=[fd for pair in theirs for fd in pair],
            )  # fmt: skip
        except BaseException:  # (no worker: this process's ends are closed too)
            for fd in (fd for pair in mine for fd in pair):
                os.close(fd)
            raise
        finally:
            for fd in (fd for pair in theirs for fd in pair):
                os.close(fd)
        for jobs_w, answers_r in mine:
            pipes = (os.fdopen(jobs_w, "wb"), os.fdopen(answers_r, "rb"))
            self._pipes.append(pipes)
            thread = threading.Thread(target=self._dispatch, args=pipes, daemon=True)
            thread.start()
            self._threads.append(thread)

    def submit(
        self, job: FigureJob, folder: str | Path, done: Callable[[], None] | None = None
    ) -> list[Path]:
        """Queue ``job`` (drawn into ``folder``); ``done`` is called, from another thread,
        once its files are written. Returns the paths the job writes."""
        if self.closed:
            raise RuntimeError("the figure pool is closed")
        Path(folder).mkdir(parents=True, exist_ok=True)
        with self._cond:
            self._pending += 1
            self._next_id += 1
            job_id = self._next_id
        self._jobs.put((job_id, job, str(folder), done))
        return job.paths(folder)

    def _dispatch(self, jobs: IO[bytes], answers: IO[bytes]) -> None:
        """One worker's feeder (a thread here): wait until the worker is ready, then send it a
        job, wait for its answer, repeat. A worker that never came up (it could not be forked)
        leaves the jobs to the others."""
        if _receive(answers) is None:
            with self._cond:
                self._threads.remove(threading.current_thread())
                self._cond.notify_all()
            return
        while (item := self._jobs.get()) is not None:
            job_id, job, folder, done = item
            error = None
            raised: list[Any] = []
            try:
                if self._error is None:  # after an error, the remaining jobs are dropped
                    _send(jobs, pickle.dumps((job_id, job, folder), protocol=5))
                    frame = _receive(answers)
                    if frame is None:
                        raise RuntimeError("a figure worker stopped while drawing")
                    _, error, raised, timing = pickle.loads(frame)
                    self.timings.append(timing)
                    if error is None and done is not None:
                        done()
            except BaseException as exc:
                error = _failure(exc)
            with self._cond:
                self._pending -= 1
                self._warnings += raised
                if error is not None and self._error is None:
                    self._error = error
                self._cond.notify_all()
            if error is not None:
                return  # this worker is finished (or broken); the others drain the queue

    def wait(self) -> None:
        """Wait until every submitted job is drawn; raise the first error (after stopping the
        workers, so that no file is written after it)."""
        with self._cond:
            while self._pending and self._error is None:
                if not any(t.is_alive() for t in self._threads):
                    break  # no worker came up: what is left is drawn here, below
                self._cond.wait(0.5)
            raised, self._warnings = self._warnings, []
            error = self._error
        while error is None and self._pending:
            try:
                _, job, folder, done = self._jobs.get_nowait()
            except queue.Empty:
                break
            job.draw(folder)
            self._pending -= 1
            if done is not None:
                done()
        if error is not None:
            self.close(abort=True)
            exc, text = error
            raise exc from _RemoteTracebackError(text)
        for message, category, filename, lineno in raised:
            warnings.warn_explicit(message, category, filename, lineno, registry=self._registry)

    def close(self, abort: bool = False) -> None:
        """Stop the workers: let them finish and exit (or, ``abort``, terminate them at once),
        and wait until every one has gone, so that none writes a file after this returns (a
        worker's answer pipe reads its end only once the worker has exited)."""
        if self.closed:
            return
        self.closed = True
        if abort:
            with self._cond:  # the feeders drop what is still queued
                if self._error is None:
                    self._error = _failure(RuntimeError("figure pool aborted"))
            if self._proc is not None:
                with contextlib.suppress(OSError):
                    os.killpg(self._proc.pid, signal.SIGTERM)  # the first worker and its forks
        for _ in self._threads:
            self._jobs.put(None)
        for jobs, _ in self._pipes:
            with contextlib.suppress(OSError):
                jobs.close()
        for thread in list(self._threads):
            thread.join()
        for _, answers in self._pipes:  # the end of each answer pipe: that worker is gone
            while answers.read(65536):
                pass
            answers.close()
        if self._proc is not None:
            try:
                self._proc.wait(EXIT_GRACE)
            except subprocess.TimeoutExpired:  # pragma: no cover (a worker that hangs)
                with contextlib.suppress(OSError):
                    os.killpg(self._proc.pid, signal.SIGKILL)
                self._proc.wait()


_ACTIVE: ContextVar[FigurePool | None] = ContextVar("sentencing_figure_pool", default=None)


@contextlib.contextmanager
def figure_pool(workers: int | None = None) -> Iterator[FigurePool | None]:
    """Start figure workers for the block (:func:`default_workers` unless ``workers``); inside
    it, :func:`draw` uses them. An enclosing pool is reused; with no workers, or when they
    cannot be started, figures are drawn in this process. On leaving, the workers are stopped;
    at once, and before the exception goes on, if the block raised (also for a reused pool: the
    staged folder around the block is removed next)."""
    active = _ACTIVE.get()
    if active is not None:
        try:
            yield active
        except BaseException:  # the enclosing folder is about to be removed: stop the workers
            active.close(abort=True)
            raise
        return
    n = default_workers() if workers is None else workers
    pool = FigurePool(n) if n > 0 else None
    if pool is not None:
        try:
            pool.start()
        except OSError:  # no interpreter to start (an embedded Python): draw here
            pool.close(abort=True)
            pool = None
    token = _ACTIVE.set(pool)
    try:
        yield pool
    except BaseException:
        if pool is not None:
            pool.close(abort=True)
        raise
    finally:
        _ACTIVE.reset(token)
        if pool is not None:
            pool.close()


@contextlib.contextmanager
def figure_batch() -> Iterator[None]:
    """A block of :func:`draw` calls: on leaving it, every figure is written (or the first
    error raised); if the block itself raises, the workers are stopped first, so that no
    figure is written after the error."""
    pool = _ACTIVE.get()
    try:
        yield
        if pool is not None and not pool.closed:
            pool.wait()  # (Ctrl-C while waiting: stopped below, too)
    except BaseException:
        if pool is not None:
            pool.close(abort=True)
        raise


def draw(job: FigureJob, folder: str | Path, done: Callable[[], None] | None = None) -> list[Path]:
    """Draw ``job`` into ``folder``: in a worker of the active :func:`figure_pool` (the files
    are there at the end of the enclosing :func:`figure_batch`), or here, at once, without a
    pool or for a job with large arrays. Returns the two paths (PNG first)."""
    pool = _ACTIVE.get()
    if pool is None or pool.closed or job.nbytes() > INLINE_BYTES:
        paths = job.draw(folder)
        if done is not None:
            done()
        return paths
    return pool.submit(job, folder, done)
