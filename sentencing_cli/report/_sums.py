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


def bincounts(ids: np.ndarray, n_groups: int, weights: np.ndarray) -> np.ndarray:
    """Row ``j`` of the result is ``np.bincount(ids, weights=weights[j], minlength=n_groups)``:
    each group's weights added one by one in case order, from 0.0, as ``np.bincount`` does."""
    if ids.size and (ids.min() < 0 or ids.max() >= n_groups):
        raise ValueError("bincounts: a group id is outside [0, n_groups)")
    out = np.zeros((weights.shape[0], n_groups), dtype=np.float64)
    _bincounts(ids, out, np.ascontiguousarray(weights, dtype=np.float64))
    return out
