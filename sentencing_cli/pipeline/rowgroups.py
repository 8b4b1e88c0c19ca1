"""Per-case Parquet outputs in fixed row groups, whatever ``--batch-size``.

``predictions.parquet`` (either profile) and ``references.parquet`` are written in row groups
of :data:`PREDICTION_ROW_GROUP` rows, the last one shorter: the same input and options give the
same bytes however the input was batched. :class:`RowGroupWriter` is the one home of that
buffering; the writers of :mod:`sentencing_cli.pipeline.replay` and
:mod:`sentencing_cli.pipeline.tables` build each batch's table and hand it over.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.io.atomic import with_filename

__all__ = ["PREDICTION_ROW_GROUP", "RowGroupWriter"]

#: Rows per row group of the per-case outputs, whatever ``--batch-size``: a file's bytes do not
#: depend on how the input was batched (equal to the default batch size, so a default replay
#: lays the files out as before).
PREDICTION_ROW_GROUP = DEFAULT_BATCH_SIZE


class RowGroupWriter:
    """A Parquet file written in row groups of :data:`PREDICTION_ROW_GROUP` rows (the last one
    shorter) whatever the batch size, so that its bytes do not depend on ``--batch-size``.

    The one home of that buffering for every per-case output: a subclass opens ``_writer`` on
    its first batch and hands each batch's table to :meth:`_append`; :meth:`close` writes the
    last row group and the footer.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._writer: pq.ParquetWriter | None = None
        self._pending: list[pa.Table] = []
        self._n_pending = 0
        self.n_rows = 0

    def _append(self, table: pa.Table) -> None:
        """Buffer one batch's rows; write every row group they complete."""
        n = table.num_rows
        if n:
            self._pending.append(table)
            self._n_pending += n
        self.n_rows += n
        if self._n_pending >= PREDICTION_ROW_GROUP:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        """Write every complete row group buffered (and the remainder when ``final``)."""
        if not self._pending or self._writer is None:
            return
        whole = pa.concat_tables(self._pending).combine_chunks()
        start, size = 0, PREDICTION_ROW_GROUP
        try:
            while whole.num_rows - start >= size or (final and start < whole.num_rows):
                part = whole.slice(start, size)
                self._writer.write_table(part, row_group_size=part.num_rows)
                start += part.num_rows
        except OSError as exc:
            raise with_filename(exc, self.path) from None
        rest = whole.slice(start)
        self._pending = [rest] if rest.num_rows else []
        self._n_pending = rest.num_rows

    def close(self) -> None:
        """Write the last row group and finish the file (the footer)."""
        if self._writer is not None:
            try:
                self._flush(final=True)
                self._writer.close()
            except OSError as exc:
                raise with_filename(exc, self.path) from None
            finally:
                self._writer = None
