"""A spill of checked batches to disk: a table read and checked once, replayed a second time.

A replay with the hindsight least-squares reference needs two passes over the table: one to fit
it (the fit needs every case before its first prediction), one to replay. Reading, coercing and
checking the table twice would double the cost of the data path (for a CSV file, parsing it
twice); instead the first pass writes each canonical batch, exactly as the checks passed it, to
an uncompressed Arrow IPC stream file, and the second pass reads the batches back from it in
the same order, with the same rows, columns, types and chunks. Nothing is checked again: the
file was written by this process from batches that passed every check.

A small table stays in memory (up to :data:`MEMORY_LIMIT` bytes of batches). A larger one goes to
files in a folder the caller chooses (the replay's staging folder, so that an aborted replay
leaves nothing behind, on the disk the outputs go to): one Arrow IPC stream per segment of about
:data:`SEGMENT_BYTES`, removed when the spill is closed; its batches are read back one at a time
into ordinary buffers (not memory-mapped), so the memory used does not grow with the table.

A spill read only once (``read_once``) removes each segment as soon as its last batch has been
read, in a thread of its own, and :meth:`BatchSpill.close` waits for that. Removing a large file
is not free (on ext4 mounted with ``discard``, 0.5 s in ``unlink`` for the 1.1 GB spill of a
10 M-case replay): this way it is spread over the replay, beside the kernels, instead of
following its last batch, and the disk space is given back as the replay goes.

>>> import tempfile
>>> import pyarrow as pa
>>> tables = [pa.table({"x": [1, 2]}), pa.table({"x": [3]})]
>>> with tempfile.TemporaryDirectory() as folder, BatchSpill(folder, memory_limit=0) as spill:
...     first = [t.num_rows for t in spill.keep(tables)]
...     again = list(spill)
...     on_disk = [p.exists() for p in spill.paths]
>>> first, [t.column("x").to_pylist() for t in again], again[0].equals(tables[0]), on_disk
([2, 1], [[1, 2], [3]], True, [True])
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

import pyarrow as pa

from sentencing_cli.errors import DataError
from sentencing_cli.io.atomic import with_filename
from sentencing_cli.io.background import Behind

__all__ = ["BatchSpill"]


#: Bytes of Arrow data a spill keeps in memory before it moves to its file (a few hundred
#: thousand cases: a small table is never written to disk).
MEMORY_LIMIT = 64 * 2**20
#: Bytes of Arrow data per spill file: a new file is begun once the current one holds this much
#: (about 600,000 cases of the bundled schema; 17 files for the 10 M-case replay's 1.1 GB).
SEGMENT_BYTES = 64 * 2**20


class BatchSpill:
    """Tables written once (:meth:`keep`) and read back in the same order (iteration).

    Args:
        folder: where the spill files are created (hidden ``.spill-*.arrows`` files), once the
            tables kept exceed ``memory_limit`` bytes; until then they are kept in memory.
        memory_limit: see above (0: always in files).
        read_once: the tables are read back once: each file is removed (in a background
            thread) as soon as its last table has been read, and iterating again raises
            :class:`DataError`.
        segment_bytes: bytes of tables per file (:data:`SEGMENT_BYTES` if None).

    The tables kept must share one schema (the canonical batches of a stream do). Iterating
    before :meth:`keep` has run to its end raises :class:`DataError`; iterating again is
    allowed unless ``read_once``. :meth:`close` (or leaving the ``with`` block) removes the
    files, or waits until their removal has finished: once it has returned, they are gone (a
    failure to remove one is raised there, as an :class:`OSError`). A write that fails (a full
    disk, a file-size limit) raises an :class:`OSError` naming ``folder``.

    >>> import tempfile
    >>> tables = [pa.table({"x": [1, 2]}), pa.table({"x": [3]})]
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     with BatchSpill(folder, memory_limit=0, read_once=True, segment_bytes=1) as spill:
    ...         _ = list(spill.keep(tables))
    ...         files = len(spill.paths)  # (a table is never split: one file each here)
    ...         again = [t.num_rows for t in spill]
    ...     gone = not any(p.exists() for p in spill.paths)
    >>> files, again, gone
    (2, [2, 1], True)
    """

    def __init__(
        self,
        folder: str | Path,
        memory_limit: int = MEMORY_LIMIT,
        read_once: bool = False,
        segment_bytes: int | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.memory_limit = memory_limit
        self.read_once = read_once
        self.segment_bytes = SEGMENT_BYTES if segment_bytes is None else segment_bytes
        #: The spill files, in order (none while the tables are in memory).
        self.paths: list[Path] = []
        self._memory: list[pa.Table] = []
        self._bytes = 0
        # record batches per table, by file, in order
        self._chunks: list[list[int]] = []
        self._in_file = 0  # bytes of tables in the file being written
        self._schema: pa.Schema | None = None
        self._sink: pa.NativeFile | None = None
        self._writer: pa.ipc.RecordBatchStreamWriter | None = None
        self._complete = False
        self._read = False
        self._remover: Behind[Path] | None = None  # removes the files read once, in order
        self._remove_error: OSError | None = None
        self.n_rows = 0

    @property
    def path(self) -> Path | None:
        """The first spill file, once there is one."""
        return self.paths[0] if self.paths else None

    def _open_file(self, schema: pa.Schema) -> None:
        fd, name = tempfile.mkstemp(prefix=".spill-", suffix=".arrows", dir=self.folder)
        os.close(fd)
        self.paths.append(Path(name))
        self._chunks.append([])
        self._in_file = 0
        self._sink = pa.OSFile(name, "wb")
        self._writer = pa.ipc.new_stream(self._sink, schema)

    def _write(self, table: pa.Table) -> None:
        assert self._schema is not None
        if self._writer is None or self._in_file >= self.segment_bytes:
            self._close_file()
            self._open_file(self._schema)
        assert self._writer is not None
        batches = table.to_batches()
        for batch in batches:
            self._writer.write_batch(batch)
        self._chunks[-1].append(len(batches))
        self._in_file += table.nbytes

    def _add(self, table: pa.Table) -> None:
        if self._schema is None:
            self._schema = table.schema
        if not self.paths:
            self._memory.append(table)
            self._bytes += table.nbytes
            if self._bytes <= self.memory_limit:
                return
            for kept in self._memory:
                self._write(kept)
            self._memory = []
        else:
            self._write(table)

    def _close_file(self) -> None:
        try:
            if self._writer is not None:
                self._writer.close()
        finally:
            self._writer = None
            if self._sink is not None:
                self._sink.close()
                self._sink = None

    def _named(self, step: Callable[..., None], *args: Any) -> None:
        try:
            step(*args)
        except OSError as exc:
            raise with_filename(exc, self.folder) from None

    def add(self, table: pa.Table) -> None:
        """Append one table (for a caller that does not hand the tables on: :meth:`keep`)."""
        self._named(self._add, table)
        self.n_rows += table.num_rows

    def seal(self) -> None:
        """The last table was added: close the file; the spill may be read from now on."""
        self._named(self._close_file)
        self._complete = True

    def keep(
        self, tables: Iterable[pa.Table], columns: Callable[[pa.Table], list[str]] | None = None
    ) -> Iterator[pa.Table]:
        """Yield each of ``tables`` unchanged, after appending it to the spill (only the
        columns ``columns(table)`` names, in that order, when given: what a second pass reads).
        """
        try:
            for table in tables:  # (an error reading the input passes through as it is)
                self.add(table if columns is None else table.select(columns(table)))
                yield table
            self.seal()
        finally:
            with contextlib.suppress(OSError):  # (after a failure: the first error is reported)
                self._close_file()

    def __iter__(self) -> Iterator[pa.Table]:
        if not self._complete:
            raise DataError(f"{self.folder}: the spill is read before it was written whole")
        if self.read_once:
            if self._read:
                raise DataError(f"{self.folder}: a spill read once is read again")
            self._read = True
        if not self.paths:
            yield from self._memory
            return
        for path, chunks in zip(self.paths, self._chunks, strict=True):
            with pa.OSFile(str(path), "rb") as source:
                reader = pa.ipc.open_stream(source)
                for n in chunks:
                    batches = [reader.read_next_batch() for _ in range(n)]
                    yield pa.Table.from_batches(batches, schema=self._schema)
            if self.read_once:  # (closed: its space is freed by the unlink)
                self._remove_later(path)

    def _remove_later(self, path: Path) -> None:
        """Hand ``path`` to the remover thread (started on the first file)."""
        if self._remover is None:  # (never waits: room for every file)
            self._remover = Behind(self._remove, len(self.paths), "sentencing-spill-remove")
        self._remover.put(path)

    def _remove(self, path: Path) -> None:
        """In the remover thread: unlink ``path``; a failure is kept for :meth:`close`."""
        try:
            path.unlink(missing_ok=True)
        except OSError as exc:
            if self._remove_error is None:
                self._remove_error = exc

    def close(self) -> None:
        """Forget the tables and remove the spill files (waiting for the remover thread)."""
        with contextlib.suppress(OSError):  # (only after a failed write, already reported)
            self._close_file()
        self._memory = []
        if self._remover is not None:
            self._remover.close()  # (every file handed to it removed, or its failure kept)
            self._remover = None
        error, self._remove_error = self._remove_error, None
        if error is not None:
            raise error
        for path in self.paths:
            path.unlink(missing_ok=True)

    def __enter__(self) -> BatchSpill:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
