"""Causal standardisation of numeric features: Welford's running mean and standard deviation.

``scale = "standardize"`` (generic feature specs) turns feature ``x`` of case ``k`` into
``(x_k - m_k) / s_k``, where ``m_k`` and ``s_k`` are the mean and the sample standard deviation of
the values of cases ``1..k`` (the case itself included, so ``phi_k`` uses only case ``k`` and the
cases before it; no statistic of the whole table). ``s_k = 1`` until two distinct values have been
seen. An empty cell gives 0 and leaves the statistics alone.

Welford's recurrence (Welford 1962; Knuth, TAOCP vol. 2, 4.2.2), for each non-empty value::

    n_k = n_{k-1} + 1
    d   = x_k - m_{k-1}
    m_k = m_{k-1} + d / n_k
    M_k = M_{k-1} + d (x_k - m_k)          s_k = sqrt(M_k / (n_k - 1))

The statistics are part of the saved state (:meth:`RunningStandardiser.to_dict`, floats in
shortest round-trip form), and the recurrence runs case by case in a compiled loop, so that
replaying a table in chunks, or fitting it in two resumed parts, gives the same bits as one pass.

Values around ``1e154`` and beyond overflow ``M_k`` (a sum of squares) to infinity: the recurrence
stops at the first value whose statistics are no longer finite and :meth:`transform` raises
:class:`StatisticsOverflowError` naming it (the state could not be saved, nor the feature be used).

>>> import numpy as np
>>> sc = RunningStandardiser(["x"])
>>> sc.transform(np.array([[2.0], [4.0], [np.nan], [6.0]])).ravel().tolist()
[0.0, 0.7071067811865475, 0.0, 1.0]
>>> sc.n.tolist(), sc.mean.tolist(), sc.m2.tolist()
([3.0], [4.0], [8.0])
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from sentencing_cli.errors import DataError

__all__ = ["RunningStandardiser", "StatisticsOverflowError"]


class StatisticsOverflowError(DataError):
    """The running statistics of a standardised column stopped being finite at one value.

    Attributes:
        column: the column's name; index: the row of the matrix passed to
            :meth:`RunningStandardiser.transform` (0-based); value: its value.
    """

    def __init__(self, column: str, index: int, value: float) -> None:
        super().__init__(
            f"standardising {column!r}: its running mean and variance are no longer finite at"
            f" the value {value:g} (too large to square); take its log first"
            ' ([features.transform], positive values only) or do not standardise (scale = "none")'
        )
        self.column = column
        self.index = index
        self.value = value


@numba.njit(cache=True)
def _welford(
    x: np.ndarray,
    n: np.ndarray,
    mean: np.ndarray,
    m2: np.ndarray,
    first: np.ndarray,
    distinct: np.ndarray,
    out: np.ndarray,
) -> tuple[int, int]:  # pragma: no cover - compiled (the doctests and tests run it)
    """Run the recurrence over ``x`` (column by column); ``(row, column)`` of the first value
    whose statistics are not finite, where it stopped, or ``(-1, -1)``."""
    rows, cols = x.shape
    for j in range(cols):
        for i in range(rows):
            v = x[i, j]
            if math.isnan(v):
                out[i, j] = 0.0
                continue
            n[j] += 1.0
            if n[j] == 1.0:
                first[j] = v
            elif v != first[j]:
                distinct[j] = True
            d = v - mean[j]  # d = x_k - m_{k-1}
            mean[j] += d / n[j]  # m_k = m_{k-1} + d / n_k
            m2[j] += d * (v - mean[j])  # M_k = M_{k-1} + d (x_k - m_k)
            if not (math.isfinite(mean[j]) and math.isfinite(m2[j])):
                return i, j  # (an inf or NaN stays one: every later value would be NaN)
            s = 1.0
            if distinct[j] and m2[j] > 0.0:
                s = math.sqrt(m2[j] / (n[j] - 1.0))  # s_k = sqrt(M_k / (n_k - 1))
            out[i, j] = (v - mean[j]) / s
    return -1, -1


class RunningStandardiser:
    """Running mean and standard deviation of named columns, applied causally.

    Attributes:
        names: the columns, in the order of the matrix passed to :meth:`transform`.
        n, mean, m2: per column, the count of non-empty values, their mean and the sum of
            squared deviations ``M_k``.
        first, distinct: per column, the first value seen and whether another value was seen.
    """

    def __init__(self, names: list[str] | tuple[str, ...]) -> None:
        self.names = list(names)
        p = len(self.names)
        self.n = np.zeros(p)
        self.mean = np.zeros(p)
        self.m2 = np.zeros(p)
        self.first = np.zeros(p)
        self.distinct = np.zeros(p, dtype=np.bool_)

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Standardise the rows of ``x`` (shape ``(n, len(names))``, NaN = empty) in order,
        updating the statistics; returns a new array of the same shape.

        Raises:
            StatisticsOverflowError: a value made the statistics non-finite (unusable then).
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != len(self.names):
            raise DataError(f"standardiser: expected {len(self.names)} columns, got {x.shape}")
        out = np.empty_like(x)
        i, j = _welford(x, self.n, self.mean, self.m2, self.first, self.distinct, out)
        if i >= 0:
            raise StatisticsOverflowError(self.names[j], i, float(x[i, j]))
        return out

    def sd(self) -> np.ndarray:
        """The current ``s_k`` of each column (1 until two distinct values were seen)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.sqrt(self.m2 / (self.n - 1.0))
        return np.where(self.distinct & (self.m2 > 0), s, 1.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready statistics (floats round-trip exactly through ``json``)."""
        return {
            "names": list(self.names),
            "n": self.n.tolist(),
            "mean": self.mean.tolist(),
            "m2": self.m2.tolist(),
            "first": self.first.tolist(),
            "distinct": [bool(v) for v in self.distinct],
        }

    @classmethod
    def from_dict(cls, d: Any) -> RunningStandardiser:
        """Restore :meth:`to_dict` output; :class:`DataError` if it is malformed.

        >>> sc = RunningStandardiser(["a", "b"])
        >>> _ = sc.transform(np.array([[1.0, 5.0], [3.0, 5.0]]))
        >>> RunningStandardiser.from_dict(sc.to_dict()).to_dict() == sc.to_dict()
        True
        """
        try:
            out = cls(list(d["names"]))
            p = len(out.names)
            arrays = {k: np.asarray(d[k], dtype=np.float64) for k in ("n", "mean", "m2", "first")}
            distinct = np.asarray(d["distinct"], dtype=np.bool_)
        except (KeyError, TypeError, ValueError):
            raise DataError("standardiser state: malformed") from None
        if any(a.shape != (p,) for a in arrays.values()) or distinct.shape != (p,):
            raise DataError("standardiser state: wrong number of columns")
        if not all(np.all(np.isfinite(a)) for a in arrays.values()):
            raise DataError("standardiser state: non-finite statistics")
        out.n, out.mean, out.m2, out.first = (arrays[k] for k in ("n", "mean", "m2", "first"))
        out.distinct = distinct
        return out
