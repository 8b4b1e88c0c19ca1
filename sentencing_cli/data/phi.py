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

__all__ = ["fill_phi"]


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
    """
    n = dense.shape[1]
    if out is None or out.shape[0] < n or out.shape[1] != dim:
        out = np.empty((n, dim), dtype=np.float64)
    else:
        out = out[:n]
    _fill(
        out,
        np.ascontiguousarray(dense, dtype=np.float64),
        np.ascontiguousarray(slots, dtype=np.int64).reshape(len(offsets), n),
        np.ascontiguousarray(offsets, dtype=np.int64),
    )
    return out
