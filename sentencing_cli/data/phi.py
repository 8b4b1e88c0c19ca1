"""Filling the regressor matrix ``phi`` of a batch in one pass, row by row (compiled).

The featuriser computes each feature as a whole column (numpy/Arrow); :func:`fill_phi` then
writes them into one C-ordered ``(n, dim)`` buffer, the layout the replay kernel reads row by
row: the dense features from a ``(k, n)`` stack, then a 1 in the one-hot slot of each categorical
column, zeros elsewhere. Written with numba because a strided numpy copy into a C-ordered matrix
(one feature column at a time, or a transpose) costs several times the memory traffic.
Imported only when a batch is featurised, so that reading and validating a table never loads
numba.

>>> import numpy as np
>>> # one dense feature (1, 2), one categorical column at offset 1: slot 0, then empty
>>> fill_phi(None, np.array([[1.0, 2.0]]), np.array([[0, -1]]), np.array([1]), 3)
array([[1., 1., 0.],
       [2., 0., 0.]])
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["dense_stack", "fill_phi"]


@numba.njit(cache=True, nogil=True)
def _fill(
    out: np.ndarray, dense: np.ndarray, slots: np.ndarray, offsets: np.ndarray
) -> None:  # pragma: no cover - compiled
    k, n = dense.shape
    m = slots.shape[0]
    d = out.shape[1]
    for i in range(n):
        for j in range(k):
            out[i, j] = dense[j, i]
        for j in range(k, d):
            out[i, j] = 0.0
        for c in range(m):
            s = slots[c, i]
            if s >= 0:
                out[i, offsets[c] + s] = 1.0


#: Padding (in float64 values) after each row of :func:`dense_stack` (one cache line).
DENSE_PAD = 8


def dense_stack(k: int, n: int, buffer: np.ndarray | None = None) -> np.ndarray:
    """A ``(k, n)`` float64 array for :func:`fill_phi`'s ``dense``, its rows ``n + DENSE_PAD``
    values apart; a view of ``buffer`` when that holds enough (reused from batch to batch: a
    fresh 19 MB array is mapped and paged in anew each time), else of a new array. The values
    are not set.

    >>> d = dense_stack(3, 5)
    >>> d.shape, d.strides
    ((3, 5), (104, 8))
    >>> dense_stack(2, 4, d.base).base is d.base  # (a smaller batch: the same buffer)
    True
    """
    width = n + DENSE_PAD
    if buffer is None or buffer.size < k * width:
        buffer = np.empty(max(k * width, 1), np.float64)
    return buffer[: k * width].reshape(k, width)[:, :n]


def fill_phi(
    out: np.ndarray | None,
    dense: np.ndarray,
    slots: np.ndarray,
    offsets: np.ndarray,
    dim: int,
) -> np.ndarray:
    """``phi`` of shape ``(n, dim)``, C-ordered: ``phi[i, :k] = dense[:, i]``, then for each
    categorical column ``c`` a 1 at ``offsets[c] + slots[c, i]`` (no 1 where the slot is -1).

    ``dense``: float64 ``(k, n)``; ``slots``: int64 ``(m, n)``; ``offsets``: int64 ``(m,)``.
    ``out``: a C-ordered float64 buffer of at least ``n`` rows to fill, or None for a new one.

    ``dense`` is best a view of rows of :func:`dense_stack` (its rows contiguous, the stride
    between them padded): it is read as it is. Each row of ``phi`` reads one value of every
    dense row; with rows ``n * 8`` bytes apart (a multiple of 4 KiB for a batch of 65,536) those
    ``k`` reads fall in one set of the L1 cache and evict each other: the padded stride made the
    fill 1.8 times as fast (8.0 -> 4.5 ms for 65,536 rows of 71).
    """
    n = dense.shape[1]
    if out is None or out.shape[0] < n or out.shape[1] != dim:
        out = np.empty((n, dim), dtype=np.float64)
    else:
        out = out[:n]
    rows_ok = dense.dtype == np.float64 and (dense.strides[1] == 8 or n <= 1)
    _fill(
        out,
        dense if rows_ok else np.ascontiguousarray(dense, dtype=np.float64),
        np.ascontiguousarray(slots, dtype=np.int64).reshape(len(offsets), n),
        np.ascontiguousarray(offsets, dtype=np.int64),
    )
    return out
