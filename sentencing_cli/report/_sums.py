"""Group sums of several weight rows in one compiled pass (see ``metrics.GroupSums``).

>>> import numpy as np
>>> bincounts(np.array([0, 1, 0]), 3, np.array([[1.0, 2.0, 3.0], [1.0, 1.0, 1.0]])).tolist()
[[4.0, 2.0, 0.0], [2.0, 1.0, 0.0]]
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["bincounts"]


@numba.njit(cache=True, nogil=True)
def _bincounts(ids: np.ndarray, out: np.ndarray, weights: np.ndarray) -> None:  # pragma: no cover
    k, n = weights.shape
    for i in range(n):
        g = ids[i]
        for j in range(k):
            out[j, g] += weights[j, i]


def bincounts(
    ids: np.ndarray, n_groups: int, weights: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """Row ``j`` of the result is ``np.bincount(ids, weights=weights[j], minlength=n_groups)``:
    each group's weights added one by one in case order, from 0.0, as ``np.bincount`` does.

    With ``out`` (C-ordered float64 of shape ``(k, n_groups)``) the weights are added to it, in
    place, in case order: batches added one after another give the bits of one pass.

    >>> acc = np.zeros((1, 1))
    >>> for w in ([0.1, 0.2], [0.3]):
    ...     _ = bincounts(np.zeros(len(w), np.int64), 1, np.array([w]), out=acc)
    >>> one = bincounts(np.zeros(3, np.int64), 1, np.array([[0.1, 0.2, 0.3]]))
    >>> float(acc[0, 0]), float(acc[0, 0]) == float(one[0, 0])
    (0.6000000000000001, True)
    """
    if ids.size and (ids.min() < 0 or ids.max() >= n_groups):
        raise ValueError("bincounts: a group id is outside [0, n_groups)")
    if out is None:
        out = np.zeros((weights.shape[0], n_groups), dtype=np.float64)
    elif out.shape != (weights.shape[0], n_groups) or not out.flags.c_contiguous:
        raise ValueError("bincounts: out must be C-ordered of shape (rows of weights, n_groups)")
    _bincounts(ids, out, np.ascontiguousarray(weights, dtype=np.float64))
    return out
