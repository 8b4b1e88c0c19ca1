"""Work on a second core: a producer or a consumer run in a background thread, in order.

The data path of a replay is a chain: read and check a batch, featurise it, replay it, write its
predictions. Reading (Arrow), the compiled featuriser and kernel (numba, ``nogil``) and writing
(Arrow's Parquet encoder) all release the GIL for most of their time, so two stages of the chain
can run at once on two cores. Two helpers do this and nothing else:

* :func:`ahead` iterates a producer in a background thread, at most ``depth`` items ahead of
  the consumer, and yields its items in the producer's order;
* :class:`Behind` calls a consumer in a background thread on the items :meth:`Behind.put` hands
  it, in the order they were put, at most ``depth`` items behind.

Order is kept exactly (one thread, one first-in first-out queue), so the outputs are the bytes a
plain loop would write. An exception in the background thread is raised in the calling thread
(at the next item, or at :meth:`Behind.close`) with its own type and message; an exception in the
calling thread (a ``DataError``, Ctrl-C, SIGTERM raised as Ctrl-C) stops the background thread
after the item it is working on (waiting at most :data:`STOP_WAIT` seconds for it), and the
caller's exception propagates as it would without the thread. Signals are delivered to the main
thread only, so a background thread never sees one.

>>> list(ahead(range(5), depth=2))
[0, 1, 2, 3, 4]
>>> seen = []
>>> with Behind(seen.append) as behind:
...     for i in range(3):
...         behind.put(i)
>>> seen
[0, 1, 2]
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from types import TracebackType
from typing import Any, Generic, TypeVar

__all__ = ["Behind", "ahead"]

T = TypeVar("T")

_DONE = object()  # end of the producer's items
_POLL = 0.1  # seconds between looks at the stop flag while a queue is full or empty
#: Seconds an interrupted caller waits for the background thread to finish the item in hand.
#: An item is one batch (tens of milliseconds); a thread stuck longer (a hung disk) is left to
#: finish on its own, as a daemon, so that Ctrl-C and SIGTERM still end the command promptly.
STOP_WAIT = 2.0


class _Failed:
    """An exception raised in the background thread, carried to the calling thread."""

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


def _put(q: queue.Queue[Any], item: Any, stop: threading.Event) -> bool:
    """Put ``item`` unless ``stop`` is set first; whether it was put."""
    while not stop.is_set():
        try:
            q.put(item, timeout=_POLL)
            return True
        except queue.Full:
            continue
    return False


def ahead(items: Iterable[T], depth: int = 2, name: str = "sentencing-ahead") -> Iterator[T]:
    """Yield ``items`` in order, produced in a background thread up to ``depth`` items ahead.

    ``name``: the thread's name (what a profiler or ``threading.enumerate()`` shows).

    The producer's exception is raised here when its turn comes (after the items produced before
    it). Closing this generator early (``break``, an exception in the consumer) stops the
    producer at its next item and waits for it to finish the one in hand.

    >>> def boom():
    ...     yield 1
    ...     raise ValueError("bad row")
    >>> out = []
    >>> try:
    ...     for x in ahead(boom()):
    ...         out.append(x)
    ... except ValueError as exc:
    ...     out.append(str(exc))
    >>> out
    [1, 'bad row']
    """
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    q: queue.Queue[Any] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                if not _put(q, item, stop):
                    return
            _put(q, _DONE, stop)
        except BaseException as exc:  # carried to the consumer, raised there
            _put(q, _Failed(exc), stop)
        finally:
            close = getattr(items, "close", None)
            if stop.is_set() and close is not None:
                close()  # a generator producer runs its own clean-up in its thread

    thread = threading.Thread(target=produce, name=name, daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is _DONE:
                break
            if isinstance(item, _Failed):
                raise item.exc
            yield item
    finally:
        stop.set()
        thread.join(STOP_WAIT)


class Behind(Generic[T]):
    """Calls ``consume(item)`` in a background thread for each item :meth:`put`, in order.

    Used as a context manager: a clean exit waits for every item to be consumed and raises the
    consumer's exception, if any; an exception in the block stops the consumer after the item
    in hand and drops the rest. :meth:`put` raises the consumer's exception as soon as it is
    known, so the caller does not keep producing for a consumer that failed.
    """

    def __init__(
        self, consume: Callable[[T], None], depth: int = 2, name: str = "sentencing-behind"
    ) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._consume = consume
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=_POLL)
            except queue.Empty:
                if self._stop.is_set():
                    return
                continue
            if item is _DONE or self._stop.is_set():
                return
            try:
                self._consume(item)
            except BaseException as exc:  # carried to the caller
                self._error = exc
                self._stop.set()
                return

    def _raise(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

    def put(self, item: T) -> None:
        """Hand ``item`` to the consumer (waits while ``depth`` items are pending)."""
        self._raise()
        if not _put(self._queue, item, self._stop):
            self._raise()

    def close(self) -> None:
        """Wait for every item put to be consumed; raise the consumer's exception, if any."""
        if self._thread.is_alive():
            _put(self._queue, _DONE, self._stop)
            self._thread.join()
        self._raise()

    def abort(self) -> None:
        """Stop the consumer after the item in hand (waiting at most :data:`STOP_WAIT` seconds
        for it); drop the items not consumed yet."""
        self._stop.set()
        self._thread.join(STOP_WAIT)

    @property
    def running(self) -> bool:
        """Whether the consumer is still at work (after :meth:`abort`: on an item it has not
        finished within :data:`STOP_WAIT`); the caller must not touch what it writes to then."""
        return self._thread.is_alive()

    def __enter__(self) -> Behind[T]:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
