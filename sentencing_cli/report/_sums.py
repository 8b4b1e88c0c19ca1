"""Group sums of several weight rows in one compiled pass (see ``metrics.GroupSums``).

>>> import numpy as np
>>> bincounts(np.array([0, 1, 0]), 3, np.array([[1.0, 2.0, 3.0], [1.0, 1.0, 1.0]])).tolist()
[[4.0, 2.0, 0.0], [2.0, 1.0, 0.0]]
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["bincounts", "case_sums", "lagged_products", "resample_sums"]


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


@numba.njit(cache=True, nogil=True)
def _case_sums(  # pragma: no cover  (compiled; checked against metrics.case_terms)
    y: np.ndarray,
    pred: np.ndarray,
    special: np.ndarray,
    exempt: np.ndarray,
    oracle: np.ndarray,
    ids: np.ndarray,
    out: np.ndarray,
    within: np.ndarray,
    cail_t: np.ndarray,
    cail_v: np.ndarray,
) -> None:
    n = y.size
    k = ids.shape[0]
    grouped = ids.shape[1] > 0  # no ids: one grouping, every case in group 0
    typed = special.size > 0
    with_oracle = oracle.size > 0
    n_within = within.size
    n_cail = cail_t.size
    for i in range(n):
        yi = y[i]
        pi = pred[i]
        month = np.isfinite(yi)
        scored = yi > 0.0  # NaN > 0 is False
        # |y - y_hat| / y   (paper, equation (37)); 0 where not scored
        rel = abs(yi - pi) / yi if scored else 0.0
        err = yi - pi if month else 0.0
        # CAIL2018: exemption = 0 months; v = |log(y + 1) - log(y_hat + 1)|, y_hat below 0 as 0
        yc = 0.0 if (typed and exempt[i] and not month) else yi
        known = np.isfinite(yc)
        pc = pi if (pi != pi or pi >= 0.0) else 0.0  # np.maximum(pred, 0.0)
        v = abs(np.log1p(yc if known else 0.0) - np.log1p(pc))
        score = 0.0
        for t in range(n_cail):  # the smallest threshold that v is under
            if v <= cail_t[t]:
                score = cail_v[t]
                break
        cail = score if known else np.nan
        if typed and special[i]:
            cail = 0.0
        has_cail = np.isfinite(cail)
        t_month = 1.0 if month else 0.0
        t_scored = 1.0 if scored else 0.0
        t_cail = 1.0 if has_cail else 0.0
        s_cail = cail if has_cail else 0.0
        t_abs = abs(err)
        t_sq = err * err  # err ** 2
        t_oracle = r_oracle = 0.0
        if with_oracle:
            oi = oracle[i]
            if np.isfinite(oi):
                t_oracle = 1.0
                r_oracle = (oi - pi) * (oi - pi)
        for g in range(k):
            j = ids[g, i] if grouped else 0
            out[g, 0, j] += 1.0
            out[g, 1, j] += t_month
            out[g, 2, j] += t_scored
            out[g, 3, j] += rel
            out[g, 4, j] += t_abs
            out[g, 5, j] += t_sq
            out[g, 6, j] += t_cail
            out[g, 7, j] += s_cail
            for w in range(n_within):
                out[g, 8 + w, j] += 1.0 if (scored and rel <= within[w]) else 0.0
            if with_oracle:
                out[g, 8 + n_within, j] += t_oracle
                out[g, 9 + n_within, j] += r_oracle


def case_sums(
    y: np.ndarray,
    pred: np.ndarray,
    special: np.ndarray | None,
    exempt: np.ndarray | None,
    oracle: np.ndarray | None,
    ids: np.ndarray | None,
    out: np.ndarray,
    within: tuple[float, ...],
    cail: tuple[tuple[float, float], ...],
) -> None:
    """Add the per-case terms of :func:`sentencing_cli.report.metrics.case_terms` (rows in
    ``metrics.SUMS`` order; the two oracle rows only with ``oracle``) of every case, in case
    order, to ``out[g, :, ids[g, i]]`` for each grouping ``g``: one compiled pass, no per-term
    arrays; each sum receives the same additions in the same order as ``np.bincount`` of the
    terms would give it, so the bits are those of :func:`bincounts` of ``case_terms``.

    ``ids`` has shape ``(k, n)`` (int64; None: one grouping, every case in group 0), ``out``
    ``(k, rows, n_groups)`` (float64, C-ordered, added to in place);
    ``special`` and ``exempt`` are the sentence types' masks (None: a generic table); ``within``
    the tolerances and ``cail`` the ``(threshold, score)`` pairs, thresholds ascending.

    >>> out = np.zeros((1, 13, 1))
    >>> case_sums(
    ...     np.array([10.0, np.nan]),
    ...     np.array([12.0, 3.0]),
    ...     None,
    ...     None,
    ...     None,
    ...     np.zeros((1, 2), np.int64),
    ...     out,
    ...     (0.1, 0.2, 0.3),
    ...     ((0.2, 1.0), (0.4, 0.8)),
    ... )
    >>> out[0, :11, 0].tolist()  # 2 cases, 1 month term, 1 scored, rel 0.2, |err| 2, err^2 4
    [2.0, 1.0, 1.0, 0.2, 2.0, 4.0, 1.0, 1.0, 0.0, 1.0, 1.0]
    """
    rows = 10 + len(within) if oracle is not None else 8 + len(within)
    k = 1 if ids is None else ids.shape[0]
    if out.ndim != 3 or out.shape[0] != k or out.shape[1] < rows or not out.flags.c_contiguous:
        raise ValueError("case_sums: out must be C-ordered of shape (groupings, rows, n_groups)")
    if ids is not None and (ids.shape[1] != y.size or (ids.size and ids.max() >= out.shape[2])):
        raise ValueError("case_sums: ids must have one column per case, each below n_groups")
    empty_b = np.zeros(0, dtype=np.bool_)
    f = np.ascontiguousarray
    _case_sums(
        f(y, dtype=np.float64),
        f(pred, dtype=np.float64),
        empty_b if special is None else f(special, dtype=np.bool_),
        empty_b if exempt is None else f(exempt, dtype=np.bool_),
        np.zeros(0) if oracle is None else f(oracle, dtype=np.float64),
        np.zeros((1, 0), np.int64) if ids is None else f(ids, dtype=np.int64),
        out,
        np.array(within, dtype=np.float64),
        np.array([t for t, _ in cail], dtype=np.float64),
        np.array([v for _, v in cail], dtype=np.float64),
    )


#: Cases per partial sum of :func:`lagged_products` (two-level summation: accurate and fixed).
_BLOCK = 4096


@numba.njit(cache=True, nogil=True)
def _lagged_products(u: np.ndarray, lags: int, out: np.ndarray) -> None:  # pragma: no cover
    n = u.size
    part = np.zeros(lags + 1)
    for start in range(0, n, _BLOCK):
        part[:] = 0.0
        for t in range(start, min(n, start + _BLOCK)):
            ut = u[t]
            for lag in range(min(lags, t) + 1):
                part[lag] += ut * u[t - lag]
        for lag in range(lags + 1):
            out[lag] += part[lag]


def lagged_products(u: np.ndarray, lags: int) -> np.ndarray:
    """``sum_t u_t u_{t-l}`` for ``l = 0 .. lags`` in one compiled pass: partial sums over blocks
    of 4,096 cases, then their sum (the same bits on every machine; no BLAS threads).

    >>> lagged_products(np.array([1.0, 2.0, 3.0]), 2).tolist()  # 1+4+9, 2+6, 3
    [14.0, 8.0, 3.0]
    """
    out = np.zeros(lags + 1)
    _lagged_products(np.ascontiguousarray(u, dtype=np.float64), int(lags), out)
    return out


@numba.njit(cache=True, nogil=True)
def _resample_sums(
    F: np.ndarray, L: np.ndarray, s: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover
    k, m = s.shape
    c = F.shape[1]
    acc = np.empty(c)
    for r in range(k):
        acc[:] = 0.0
        for i in range(m - 1):
            row = s[r, i]
            for j in range(c):
                acc[j] += F[row, j]
        last = s[r, m - 1]
        for j in range(c):
            out[j, r] = acc[j] + L[last, j]


def resample_sums(F: np.ndarray, L: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """The sums of moving-block resamples: ``out[j, r] = sum_i F[s_ri, j] + L[s_r,last, j]``
    over the first ``m - 1`` starts of resample ``r`` (whole blocks, ``F``) and its last one
    (the cut block, ``L``), for every series ``j`` (a column of ``F`` and ``L``), added in start
    order: one random read per start fetches the block sums of every series.

    >>> F = np.array([[1.0, 10.0], [2.0, 20.0]])
    >>> resample_sums(F, F / 2, np.array([[0, 1, 1], [1, 1, 0]])).tolist()
    [[4.0, 4.5], [40.0, 45.0]]
    """
    out = np.empty((F.shape[1], starts.shape[0]))
    f = np.ascontiguousarray
    _resample_sums(f(F, dtype=np.float64), f(L, dtype=np.float64), f(starts, np.int64), out)
    return out
