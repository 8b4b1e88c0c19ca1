"""A spill of checked batches to disk: a table read and checked once, replayed a second time.

A replay with the hindsight least-squares reference needs two passes over the table: one to fit
it (the fit needs every case before its first prediction), one to replay. Reading, coercing and
checking the table twice would double the cost of the data path (for a CSV file, parsing it
twice); instead the first pass writes each canonical batch, exactly as the checks passed it, to
an uncompressed Arrow IPC stream file, and the second pass reads the batches back from it in
the same order, with the same rows, columns, types and chunks. Nothing is checked again: the
file was written by this process from batches that passed every check.

The file lives in a folder the caller chooses (the replay's staging folder, so that an aborted
replay leaves nothing behind, and on the disk the outputs go to, not in memory) and is removed
when the spill is closed. Batches are read back one at a time into ordinary buffers (not
memory-mapped), so the memory used does not grow with the table.

>>> import tempfile
>>> import pyarrow as pa
>>> tables = [pa.table({"x": [1, 2]}), pa.table({"x": [3]})]
>>> with tempfile.TemporaryDirectory() as folder, BatchSpill(folder) as spill:
...     first = [t.num_rows for t in spill.keep(tables)]
...     again = list(spill)
>>> first, [t.column("x").to_pylist() for t in again], again[0].equals(tables[0])
([2, 1], [[1, 2], [3]], True)
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from types import TracebackType

import pyarrow as pa

from sentencing_cli.errors import DataError

__all__ = ["BatchSpill"]


class BatchSpill:
    """Tables written once (:meth:`keep`) and read back in the same order (iteration).

    Args:
        folder: where the spill file is created (a hidden ``.spill-*.arrows`` file).

    The tables kept must share one schema (the canonical batches of a stream do). Iterating
    before :meth:`keep` has run to its end raises :class:`DataError`; iterating again is
    allowed. :meth:`close` (or leaving the ``with`` block) removes the file.
    """

    def __init__(self, folder: str | Path) -> None:
        fd, name = tempfile.mkstemp(prefix=".spill-", suffix=".arrows", dir=folder)
        os.close(fd)
        self.path = Path(name)
        self._chunks: list[int] = []  # record batches per kept table, in order
        self._schema: pa.Schema | None = None
        self._complete = False
        self.n_rows = 0

    def keep(self, tables: Iterable[pa.Table]) -> Iterator[pa.Table]:
        """Yield each of ``tables`` unchanged, after appending it to the spill file."""
        writer: pa.ipc.RecordBatchStreamWriter | None = None
        sink = pa.OSFile(str(self.path), "wb")
        try:
            for table in tables:
                if writer is None:
                    self._schema = table.schema
                    writer = pa.ipc.new_stream(sink, table.schema)
                batches = table.to_batches()
                for batch in batches:
                    writer.write_batch(batch)
                self._chunks.append(len(batches))
                self.n_rows += table.num_rows
                yield table
            if writer is not None:
                writer.close()
                writer = None
        finally:
            if writer is not None:
                writer.close()
            sink.close()
        self._complete = True

    def __iter__(self) -> Iterator[pa.Table]:
        if not self._complete:
            raise DataError(f"{self.path}: the spill is read before it was written whole")
        if self._schema is None:
            return
        with pa.OSFile(str(self.path), "rb") as source:
            reader = pa.ipc.open_stream(source)
            for n in self._chunks:
                batches = [reader.read_next_batch() for _ in range(n)]
                yield pa.Table.from_batches(batches, schema=self._schema)

    def close(self) -> None:
        """Remove the spill file (if it is still there)."""
        self.path.unlink(missing_ok=True)

    def __enter__(self) -> BatchSpill:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
