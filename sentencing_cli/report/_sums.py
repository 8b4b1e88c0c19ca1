"""Group sums of several weight rows in one compiled pass (see ``metrics.GroupSums``).

>>> import numpy as np
>>> bincounts(np.array([0, 1, 0]), 3, np.array([[1.0, 2.0, 3.0], [1.0, 1.0, 1.0]])).tolist()
[[4.0, 2.0, 0.0], [2.0, 1.0, 0.0]]
"""

from __future__ import annotations

import itertools

import numba
import numpy as np

__all__ = [
    "bincounts",
    "block_sums",
    "case_sums",
    "centred_lagged_products",
    "compact_finite",
    "criterion_differences",
    "criterion_errors",
    "group_error_sums",
    "hexbin_counts",
    "hexbin_grid",
    "histogram_counts",
    "lagged_products",
    "month_differences",
    "month_values",
    "resample_sums",
    "resample_sums_with_tails",
    "running_batch",
    "running_points",
    "tail_sums",
    "target_logs",
]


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
def _target_logs(y: np.ndarray, exempt: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    typed = exempt.size > 0
    for i in range(y.size):
        yi = y[i]
        yc = 0.0 if (typed and exempt[i] and not np.isfinite(yi)) else yi
        out[i] = np.log1p(yc if np.isfinite(yc) else 0.0)


def target_logs(y: np.ndarray, exempt: np.ndarray | None) -> np.ndarray:
    """``log(y + 1)`` of each case as CAIL2018's distance takes it (an exemption without a month
    term as 0 months, another missing ``y`` as 0): the value :func:`case_sums` computes for
    every prediction column, computed once for all of them (the same function, the same bits).

    >>> target_logs(np.array([0.0, np.nan, np.e - 1.0]), None).tolist()
    [0.0, 0.0, 1.0]
    """
    out = np.empty(np.size(y))
    _target_logs(_c(y), np.zeros(0, np.bool_) if exempt is None else _b(exempt), out)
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
    log_y: np.ndarray,
    rows: int,
    total: np.ndarray,
) -> None:
    # out: (groupings, n_groups, rows), each case's terms side by side (one short vector added
    # to its group's row of every grouping, instead of rows scattered adds); total: (rows,) or
    # empty, every case's terms added to it too, across calls
    n = y.size
    k = ids.shape[0]
    grouped = ids.shape[1] > 0  # no ids: one grouping, every case in group 0
    typed = special.size > 0
    with_oracle = oracle.size > 0
    with_logs = log_y.size > 0
    with_total = total.size > 0
    n_within = within.size
    n_cail = cail_t.size
    t = np.zeros(rows)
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
        ly = log_y[i] if with_logs else np.log1p(yc if known else 0.0)
        v = abs(ly - np.log1p(pc))
        score = 0.0
        for c in range(n_cail):  # the smallest threshold that v is under
            if v <= cail_t[c]:
                score = cail_v[c]
                break
        cail = score if known else np.nan
        if typed and special[i]:
            cail = 0.0
        has_cail = np.isfinite(cail)
        t[0] = 1.0
        t[1] = 1.0 if month else 0.0
        t[2] = 1.0 if scored else 0.0
        t[3] = rel
        t[4] = abs(err)
        t[5] = err * err  # err ** 2
        t[6] = 1.0 if has_cail else 0.0
        t[7] = cail if has_cail else 0.0
        for w in range(n_within):
            t[8 + w] = 1.0 if (scored and rel <= within[w]) else 0.0
        if with_oracle:
            t_oracle = r_oracle = 0.0
            oi = oracle[i]
            if np.isfinite(oi):
                t_oracle = 1.0
                r_oracle = (oi - pi) * (oi - pi)
            t[8 + n_within] = t_oracle
            t[9 + n_within] = r_oracle
        for g in range(k):
            j = ids[g, i] if grouped else 0
            for r in range(rows):
                out[g, j, r] += t[r]
        if with_total:
            for r in range(rows):
                total[r] += t[r]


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
    log_y: np.ndarray | None = None,
    total: np.ndarray | None = None,
) -> None:
    """Add the per-case terms of :func:`sentencing_cli.report.metrics.case_terms` (rows in
    ``metrics.SUMS`` order; the two oracle rows only with ``oracle``) of every case, in case
    order, to ``out[g, :, ids[g, i]]`` for each grouping ``g``: one compiled pass, no per-term
    arrays; each sum receives the same additions in the same order as ``np.bincount`` of the
    terms would give it, so the bits are those of :func:`bincounts` of ``case_terms``.

    ``ids`` has shape ``(k, n)`` (int64; None: one grouping, every case in group 0), ``out``
    ``(k, rows, n_groups)`` (float64, C-ordered, added to in place);
    ``special`` and ``exempt`` are the sentence types' masks (None: a generic table); ``within``
    the tolerances and ``cail`` the ``(threshold, score)`` pairs, thresholds ascending;
    ``log_y``: :func:`target_logs` of ``y`` and ``exempt``, when several prediction columns
    are summed against the same ``y`` (else computed here, the same values);
    ``total``: a float64 array of ``rows`` sums that every case's terms are also added to, in
    case order (over several calls: one whole column's sums, batch after batch, the bits of a
    single call on the whole column with ``ids=None``).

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
    if log_y is not None and np.size(log_y) != np.size(y):
        raise ValueError("case_sums: log_y must have one value per case")
    if total is not None and (
        total.shape != (rows,) or total.dtype != np.float64 or not total.flags.c_contiguous
    ):
        raise ValueError("case_sums: total must be a contiguous float64 array of the rows")
    empty_b = np.zeros(0, dtype=np.bool_)
    f = np.ascontiguousarray
    # the sums with each group's terms side by side: out's values, added to, then put back
    work = np.ascontiguousarray(out[:, :rows, :].transpose(0, 2, 1))
    _case_sums(
        f(y, dtype=np.float64),
        f(pred, dtype=np.float64),
        empty_b if special is None else f(special, dtype=np.bool_),
        empty_b if exempt is None else f(exempt, dtype=np.bool_),
        np.zeros(0) if oracle is None else f(oracle, dtype=np.float64),
        np.zeros((1, 0), np.int64) if ids is None else f(ids, dtype=np.int64),
        work,
        np.array(within, dtype=np.float64),
        np.array([t for t, _ in cail], dtype=np.float64),
        np.array([v for _, v in cail], dtype=np.float64),
        np.zeros(0) if log_y is None else f(log_y, dtype=np.float64),
        rows,
        np.zeros(0) if total is None else total,
    )
    out[:, :rows, :] = work.transpose(0, 2, 1)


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
    F: np.ndarray, tails: np.ndarray, s: np.ndarray, out: np.ndarray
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
        for j in range(c):
            out[j, r] = acc[j] + tails[j, r]


@numba.njit(cache=True, nogil=True)
def _resample_sums_one(
    F: np.ndarray, tails: np.ndarray, s: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover
    # _resample_sums of one series (F a contiguous column): the same additions in the same
    # order, the sum kept in a register instead of an array, so that the random reads of F are
    # not serialised behind a store and a load of each addition (5.6 ns a read instead of 13.7
    # at ten million cases: the league's comparisons are bootstrapped one at a time there)
    k, m = s.shape
    for r in range(k):
        acc = 0.0
        for i in range(m - 1):
            acc += F[s[r, i]]
        out[0, r] = acc + tails[0, r]


def resample_sums(F: np.ndarray, L: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """The sums of moving-block resamples: ``out[j, r] = sum_i F[s_ri, j] + L[s_r,last, j]``
    over the first ``m - 1`` starts of resample ``r`` (whole blocks, ``F``) and its last one
    (the cut block, ``L``), for every series ``j`` (a column of ``F`` and ``L``), added in start
    order: one random read per start fetches the block sums of every series.

    >>> F = np.array([[1.0, 10.0], [2.0, 20.0]])
    >>> resample_sums(F, F / 2, np.array([[0, 1, 1], [1, 1, 0]])).tolist()
    [[4.0, 4.5], [40.0, 45.0]]
    """
    starts = np.ascontiguousarray(starts, np.int64)
    return resample_sums_with_tails(F, np.asarray(L)[starts[:, -1]].T, starts)


def resample_sums_with_tails(
    F: np.ndarray, tails: np.ndarray, starts: np.ndarray, threads: int = 1
) -> np.ndarray:
    """:func:`resample_sums` with the cut blocks' sums given per resample (``tails[j, r]``, as
    :func:`tail_sums` computes them) instead of for every start; ``threads`` > 1 splits the
    resamples between threads (each resample's sum is the same, whoever adds it).

    >>> F = np.array([[1.0, 10.0], [2.0, 20.0]])
    >>> resample_sums_with_tails(
    ...     F, np.array([[1.0, 0.5], [10.0, 5.0]]), np.array([[0, 1, 1], [1, 1, 0]]), threads=2
    ... ).tolist()
    [[4.0, 4.5], [40.0, 45.0]]
    """
    F = np.ascontiguousarray(F, dtype=np.float64)
    tails = np.ascontiguousarray(tails, dtype=np.float64)
    starts = np.ascontiguousarray(starts, np.int64)
    k = starts.shape[0]
    out = np.empty((F.shape[1], k))

    def kernel(t: np.ndarray, s: np.ndarray, o: np.ndarray) -> None:
        if F.shape[1] == 1:  # (F[:, 0] is contiguous: F is C-ordered)
            _resample_sums_one(F[:, 0], t, s, o)
        else:
            _resample_sums(F, t, s, o)

    if threads <= 1 or k < 2:
        kernel(tails, starts, out)
        return out
    from concurrent.futures import ThreadPoolExecutor

    cuts = np.linspace(0, k, min(threads, k) + 1).astype(int)
    parts = [np.empty((F.shape[1], b - a)) for a, b in itertools.pairwise(cuts)]
    with ThreadPoolExecutor(len(parts)) as pool:  # (the compiled loop releases the GIL)
        list(pool.map(lambda i: kernel(tails[:, cuts[i] : cuts[i + 1]],
                                       starts[cuts[i] : cuts[i + 1]], parts[i]),
                      range(len(parts))))  # fmt: skip
    for i, part in enumerate(parts):
        out[:, cuts[i] : cuts[i + 1]] = part
    return out


@numba.njit(cache=True, nogil=True)
def _tail_sums(
    d: np.ndarray, b: int, last: int, starts: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover
    P = np.empty(b)
    Q = np.empty(b)
    for i in range(starts.size):
        s = starts[i]
        q = s // b
        r = s - q * b
        C = _chunk_prefix(d, q * b, b, P)
        if r < b - last:
            out[i] = P[r + last] - P[r]
        else:
            _chunk_prefix(d, (q + 1) * b, b, Q)
            out[i] = (C - P[r]) + Q[r + last - b]


def tail_sums(d: np.ndarray, b: int, starts: np.ndarray) -> np.ndarray:
    """The sums of the cut last blocks ``d[s : s + last]`` for the given starts, the values
    :func:`block_sums` writes into ``tail[s]`` (the same additions), from ``d`` itself: a
    bootstrap needs one per resample, not one per start.

    >>> full, tail = np.empty(8), np.empty(8)
    >>> block_sums(np.arange(10.0), 3, full, tail)
    >>> tail_sums(np.arange(10.0), 3, np.array([7, 2, 0])).tolist() == tail[[7, 2, 0]].tolist()
    True
    """
    d = _c(d)
    T = d.size
    b = int(b)
    last = T - (-(-T // b) - 1) * b
    starts = np.ascontiguousarray(starts, np.int64)
    out = np.empty(starts.size)
    _tail_sums(d, b, last, starts, out)
    return out


@numba.njit(cache=True, nogil=True)
def _centred_lagged_products(
    d: np.ndarray, mean: float, lags: int, out: np.ndarray
) -> None:  # pragma: no cover
    # the additions of _lagged_products(d - mean): each part[lag] receives u_t u_{t-lag} for
    # t ascending within each block, then out[lag] the blocks' parts in order. u of the block
    # (and of the lags cases before it) is kept reversed, r[j] = u[hi - 1 - j], so that for each
    # t the products with every lag read one contiguous window, r[base : base + lags + 1]: the
    # loop over the lags is then vectorised (independent accumulators, no reassociation), 4-5
    # times as fast at 51 lags as reading d[t - lag] - mean lag by lag
    n = d.size
    width = lags + 1
    part = np.zeros(width)
    r = np.empty(_BLOCK + lags)
    for start in range(0, n, _BLOCK):
        part[:] = 0.0
        hi = min(n, start + _BLOCK)
        for t in range(max(0, start - lags), hi):
            r[hi - 1 - t] = d[t] - mean
        t = start
        while t < hi and t < lags:  # the table's first cases: fewer lags before them
            base = hi - 1 - t
            ut = r[base]
            for lag in range(t + 1):
                part[lag] += ut * r[base + lag]
            t += 1
        for tt in range(t, hi):
            base = hi - 1 - tt
            ut = r[base]
            w = r[base : base + width]
            for lag in range(width):
                part[lag] += ut * w[lag]
        for lag in range(width):
            out[lag] += part[lag]


def centred_lagged_products(d: np.ndarray, mean: float, lags: int) -> np.ndarray:
    """:func:`lagged_products` of ``u = d - mean``, without the array ``u`` (``u_t`` is computed
    block by block into a small buffer: the same values, the same additions).

    >>> d = np.array([2.0, 3.0, 4.0])
    >>> centred_lagged_products(d, 1.0, 2).tolist() == lagged_products(d - 1.0, 2).tolist()
    True
    """
    out = np.zeros(lags + 1)
    _centred_lagged_products(_c(d), float(mean), int(lags), out)
    return out


@numba.njit(cache=True, nogil=True)
def _group_error_sums(
    gid: np.ndarray, err: np.ndarray, n: np.ndarray, s1: np.ndarray, s2: np.ndarray
) -> None:  # pragma: no cover  (compiled; checked against np.bincount)
    ns = err.shape[1]
    for i in range(gid.size):
        g = gid[i]
        n[g] += 1
        for j in range(ns):
            e = err[i, j]
            s1[g, j] += e
            s2[g, j] += e * e  # err ** 2


def group_error_sums(
    gid: np.ndarray, err: np.ndarray, m: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per group ``g < m``: the number of cases, and for every column ``j`` of ``err`` (shape
    ``(n, ns)``) the sums of ``err[:, j]`` and of ``err[:, j] ** 2``, each added in case order
    from 0.0 as ``np.bincount(gid, weights=..., minlength=m)`` adds them (the same bits).

    >>> n, s1, s2 = group_error_sums(np.array([0, 1, 0]), np.array([[1.0], [2.0], [-3.0]]), 3)
    >>> n.tolist(), s1.tolist(), s2.tolist()
    ([2, 1, 0], [[-2.0], [2.0], [0.0]], [[10.0], [4.0], [0.0]])
    """
    gid = np.ascontiguousarray(gid, np.int64)
    err = np.ascontiguousarray(err, np.float64)
    if err.ndim != 2 or err.shape[0] != gid.size:
        raise ValueError("group_error_sums: err must have one row per case")
    if gid.size and (gid.min() < 0 or gid.max() >= m):
        raise ValueError("group_error_sums: a group id is outside [0, m)")
    n = np.zeros(m, np.int64)
    s1 = np.zeros((m, err.shape[1]))
    s2 = np.zeros((m, err.shape[1]))
    _group_error_sums(gid, err, n, s1, s2)
    return n, s1, s2


# ------------------------------------------------------------------------------ the league's
# per-column passes: each writes what a line of numpy would have computed, element by element
# in case order, without the temporaries of that line (ten million cases: 80 MB each)


@numba.njit(cache=True, nogil=True)
def _running_points(
    y: np.ndarray, p: np.ndarray, stride: int, k_out: np.ndarray, v_out: np.ndarray
) -> tuple[int, int, float]:  # pragma: no cover  (compiled; checked against RunningCurve)
    s = 0.0
    c = 0
    j = 0
    for i in range(y.size):
        yi = y[i]
        if yi > 0.0:  # NaN > 0 is False
            s += abs(yi - p[i]) / yi  # np.cumsum: one addition after another
            c += 1
            if c % stride == 0:
                k_out[j] = c
                v_out[j] = s / c
                j += 1
    return j, c, s


def running_points(y: np.ndarray, p: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """``RunningCurve(stride)`` fed the whole column at once, then its ``points()``: the running
    criterion ``(1/k) sum_{i<=k} |y_i - y_hat_i| / y_i`` every ``stride`` scored cases and at the
    last one, summed one case after another as ``np.cumsum`` does (the same bits), without the
    column-sized arrays of errors, sums and indices.

    >>> k, v = running_points(np.array([10.0, 20.0, 10.0]), np.array([11.0, 20.0, 13.0]), 2)
    >>> k.tolist(), v.round(4).tolist()
    ([2, 3], [0.05, 0.1333])
    """
    y = np.ascontiguousarray(y, dtype=np.float64)
    p = np.ascontiguousarray(p, dtype=np.float64)
    stride = max(1, int(stride))
    cap = y.size // stride + 1
    k_out = np.empty(cap, np.int64)
    v_out = np.empty(cap)
    j, n, total = _running_points(y, p, stride, k_out, v_out)
    k, v = k_out[:j].tolist(), v_out[:j].tolist()
    if n and (not k or k[-1] != n):
        k.append(n)
        v.append(total / n)
    return np.array(k, dtype=np.int64), np.array(v)


@numba.njit(cache=True, nogil=True)
def _running_batch(
    y: np.ndarray,
    p: np.ndarray,
    stride: int,
    n0: int,
    s0: float,
    k_out: np.ndarray,
    v_out: np.ndarray,
) -> tuple[int, int, float]:  # pragma: no cover  (compiled; checked against RunningCurve)
    c = 0.0
    n = n0
    j = 0
    for i in range(y.size):
        yi = y[i]
        if yi > 0.0:  # NaN > 0 is False
            c += abs(yi - p[i]) / yi  # np.cumsum of the batch: one addition after another
            n += 1
            if n % stride == 0:
                k_out[j] = n
                v_out[j] = (s0 + c) / n  # (the sum before the batch + the batch's cumsum)
                j += 1
    return j, n, (s0 + c) if n > n0 else s0


def running_batch(
    y: np.ndarray, p: np.ndarray, stride: int, n0: int, s0: float
) -> tuple[list[int], list[float], int, float]:
    """One batch of :meth:`sentencing_cli.report.metrics.RunningCurve.add` after ``n0`` scored
    cases summing to ``s0``: ``(k, values, n, s)``, the points recorded (``k % stride == 0``) and
    the new count and sum. The same operations in the same order: each point is ``s0`` plus the
    batch's ``np.cumsum`` of ``|y - y_hat| / y`` so far, over ``k``; without the arrays of
    errors, sums and indices.

    >>> running_batch(np.array([10.0, 20.0, 10.0]), np.array([11.0, 20.0, 13.0]), 2, 1, 0.5)
    ([2, 4], [0.3, 0.225], 4, 0.9)
    """
    y = _c(y)
    p = _c(p)
    stride = max(1, int(stride))
    cap = y.size // stride + 1
    k_out = np.empty(cap, np.int64)
    v_out = np.empty(cap)
    j, n, s = _running_batch(y, p, stride, int(n0), float(s0), k_out, v_out)
    return k_out[:j].tolist(), v_out[:j].tolist(), int(n), float(s)


@numba.njit(cache=True, nogil=True)
def _month_differences(y: np.ndarray, p: np.ndarray, out: np.ndarray) -> int:  # pragma: no cover
    j = 0
    for i in range(y.size):
        if np.isfinite(y[i]):
            out[j] = p[i] - y[i]
            j += 1
    return j


def month_differences(y: np.ndarray, p: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``p[m] - y[m]`` with ``m = np.isfinite(y)``, written into the start of ``out``.

    >>> month_differences(np.array([1.0, np.nan, 3.0]), np.array([2.0, 5.0, 1.0]), np.empty(3))
    array([ 1., -2.])
    """
    return out[: _month_differences(_c(y), _c(p), out)]


@numba.njit(cache=True, nogil=True)
def _criterion_errors(y: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    for i in range(y.size):
        yi = y[i]
        out[i] = abs(yi - p[i]) / yi if yi > 0.0 else np.nan


def criterion_errors(y: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The criterion's per-case errors ``|y - y_hat| / y``, NaN where not scored (``y > 0``
    fails): ``np.where(y > 0, np.abs(y - p) / np.where(y > 0, y, 1.0), np.nan)``.

    >>> criterion_errors(np.array([10.0, 0.0]), np.array([12.0, 1.0])).tolist()
    [0.2, nan]
    """
    out = np.empty(np.size(y))
    _criterion_errors(_c(y), _c(p), out)
    return out


@numba.njit(cache=True, nogil=True)
def _criterion_differences(
    y: np.ndarray, p: np.ndarray, e_b: np.ndarray, out: np.ndarray
) -> int:  # pragma: no cover
    j = 0
    for i in range(y.size):
        yi = y[i]
        a = abs(yi - p[i]) / yi if yi > 0.0 else np.nan
        b = e_b[i]
        if np.isfinite(a) and np.isfinite(b):
            if j >= out.size:
                return -1  # out too short
            out[j] = a - b
            j += 1
    return j


def criterion_differences(
    y: np.ndarray, p: np.ndarray, e_b: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """The paired loss differential ``e_a - e_b`` on the cases where both are finite, with
    ``e_a = criterion_errors(y, p)``, without holding ``e_a``: written into the start of
    ``out`` (at least as long as the finite ``e_b``), or a fresh array.

    >>> criterion_differences(
    ...     np.array([10.0, 0.0, 5.0]), np.array([12.0, 1.0, 5.0]), np.array([0.1, 0.5, np.nan])
    ... ).round(12).tolist()
    [0.1]
    """
    if out is None:
        out = np.empty(np.size(y))
        n = _criterion_differences(_c(y), _c(p), _c(e_b), out)
        return out if n == out.size else out[:n].copy()
    n = _criterion_differences(_c(y), _c(p), _c(e_b), out)
    return out[:n] if n >= 0 else criterion_differences(y, p, e_b)


@numba.njit(cache=True, nogil=True)
def _hexbin_counts(
    x: np.ndarray,
    y: np.ndarray,
    xmin: float,
    ymin: float,
    sx: float,
    sy: float,
    nx1: int,
    ny1: int,
    nx2: int,
    ny2: int,
    counts: np.ndarray,
) -> None:  # pragma: no cover  (compiled; checked against matplotlib's hexbin)
    off = nx1 * ny1
    for i in range(x.size):
        tx = x[i]
        ty = y[i]
        if not (np.isfinite(tx) and np.isfinite(ty)):
            continue  # cbook.delete_masked_points
        ix = (tx - xmin) / sx
        iy = (ty - ymin) / sy
        ix1 = np.rint(ix)  # np.round
        iy1 = np.rint(iy)
        ix2 = np.floor(ix)
        iy2 = np.floor(iy)
        a = ix - ix1
        b = iy - iy1
        d1 = a * a + 3.0 * (b * b)
        a = ix - ix2 - 0.5
        b = iy - iy2 - 0.5
        d2 = a * a + 3.0 * (b * b)
        if d1 < d2:
            if 0 <= ix1 < nx1 and 0 <= iy1 < ny1:
                counts[int(ix1) * ny1 + int(iy1)] += 1
        elif 0 <= ix2 < nx2 and 0 <= iy2 < ny2:
            counts[off + int(ix2) * ny2 + int(iy2)] += 1


def hexbin_counts(
    x: np.ndarray, y: np.ndarray, grid: tuple[float, float, float, float, int, int, int, int]
) -> np.ndarray:
    """The number of points ``(x_i, y_i)`` in each hexagon of matplotlib's ``Axes.hexbin`` grid
    ``grid = (xmin, ymin, sx, sy, nx1, ny1, nx2, ny2)`` (:func:`hexbin_grid`), in its order
    (the ``nx1 * ny1`` hexagons of the first lattice, then the second): the same arithmetic,
    point by point (non-finite points dropped, each point to the nearer lattice's centre),
    without its ten arrays of the points' length; add the counts of several calls.

    >>> hexbin_counts(
    ...     np.array([0.0, 1.0, 1.0]),
    ...     np.array([0.0, 1.0, 1.0]),
    ...     hexbin_grid((0.0, 1.0, 0.0, 1.0), 2),
    ... ).tolist()
    [1, 0, 0, 0, 0, 2, 0, 0]
    """
    xmin, ymin, sx, sy, nx1, ny1, nx2, ny2 = grid
    counts = np.zeros(nx1 * ny1 + nx2 * ny2, np.int64)
    _hexbin_counts(_c(x), _c(y), xmin, ymin, sx, sy, nx1, ny1, nx2, ny2, counts)
    return counts


def hexbin_grid(
    extent: tuple[float, float, float, float], gridsize: int
) -> tuple[float, float, float, float, int, int, int, int]:
    """``(xmin, ymin, sx, sy, nx1, ny1, nx2, ny2)`` of ``Axes.hexbin(..., gridsize=gridsize,
    extent=extent)`` on linear axes, computed as matplotlib computes it (``xmin`` padded by
    ``1e-9`` of the width).

    >>> hexbin_grid((0.0, 1.0, 0.0, 1.0), 2)[4:]
    (3, 2, 2, 1)
    """
    import math

    xmin, xmax, ymin, ymax = extent
    nx = gridsize
    ny = int(nx / math.sqrt(3))
    padding = 1.0e-9 * (xmax - xmin)
    xmin -= padding
    xmax += padding
    sx = (xmax - xmin) / nx
    sy = (ymax - ymin) / ny
    return xmin, ymin, sx, sy, nx + 1, ny + 1, nx, ny


@numba.njit(cache=True, nogil=True)
def _histogram_counts(
    y: np.ndarray, p: np.ndarray, edges: np.ndarray, counts: np.ndarray
) -> None:  # pragma: no cover  (compiled; checked against np.histogram)
    lo = edges[0]
    hi = edges[-1]
    last = edges.size - 2
    scale = (last + 1) / (hi - lo) if hi > lo else 0.0
    for i in range(y.size):
        if not np.isfinite(y[i]):
            continue
        e = p[i] - y[i]
        if e != e:
            continue  # NaN: no bin
        v = min(max(e, lo), hi)  # np.clip
        # np.histogram's search: the bin whose left edge is the last one <= v; the last bin
        # holds its right edge too (a first guess by arithmetic, settled by the edges alone)
        a = int((v - lo) * scale)
        a = min(max(a, 0), last)
        while a > 0 and edges[a] > v:
            a -= 1
        while a < last and edges[a + 1] <= v:
            a += 1
        counts[a] += 1


def histogram_counts(y: np.ndarray, p: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``np.histogram(np.clip(p[m] - y[m], edges[0], edges[-1]), bins=edges)[0]`` with
    ``m = np.isfinite(y)`` (NaN differences in no bin), without the clipped copy.

    >>> histogram_counts(
    ...     np.array([1.0, 2.0, np.nan]), np.array([1.5, 9.0, 0.0]), np.array([-1.0, 0.0, 1.0])
    ... ).tolist()
    [0, 2]
    """
    counts = np.zeros(max(0, edges.size - 1), np.int64)
    edges = np.ascontiguousarray(edges, dtype=np.float64)
    if edges.size >= 2:
        _histogram_counts(_c(y), _c(p), edges, counts)
    return counts


@numba.njit(cache=True, nogil=True)
def _month_values(y: np.ndarray, p: np.ndarray, out: np.ndarray) -> int:  # pragma: no cover
    j = 0
    for i in range(y.size):
        if np.isfinite(y[i]):
            out[j] = p[i]
            j += 1
    return j


def month_values(y: np.ndarray, p: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``p[np.isfinite(y)]`` written into the start of ``out`` (``np.compress``, faster).

    >>> month_values(np.array([1.0, np.nan, 3.0]), np.array([2.0, 5.0, 1.0]), np.empty(3))
    array([2., 1.])
    """
    return out[: _month_values(_c(y), _c(p), out)]


@numba.njit(cache=True, nogil=True)
def _compact_finite(a: np.ndarray) -> int:  # pragma: no cover
    j = 0
    for i in range(a.size):
        if np.isfinite(a[i]):
            a[j] = a[i]  # (j <= i: nothing unread is overwritten)
            j += 1
    return j


def compact_finite(a: np.ndarray) -> np.ndarray:
    """``a[np.isfinite(a)]``, moved to the start of ``a`` itself (a contiguous float64 array):
    the same values in the same order, without a copy.

    >>> compact_finite(np.array([1.0, np.nan, 3.0, np.inf])).tolist()
    [1.0, 3.0]
    """
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        raise ValueError("compact_finite: a contiguous float64 array")
    return a[: _compact_finite(a)]


def _c(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _b(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.bool_)


@numba.njit(cache=True, nogil=True)
def _chunk_prefix(d: np.ndarray, start: int, b: int, P: np.ndarray) -> float:  # pragma: no cover
    T = d.size
    acc = d[start] if start < T else 0.0  # np.cumsum starts from the first element
    P[0] = 0.0
    for j in range(1, b):
        P[j] = acc
        acc += d[start + j] if start + j < T else 0.0  # (the zero padding past T)
    return acc


@numba.njit(cache=True, nogil=True)
def _block_sums(
    d: np.ndarray, b: int, last: int, full: np.ndarray, tail: np.ndarray
) -> None:  # pragma: no cover  (compiled; checked bit for bit against the numpy version)
    T = d.size
    n = T - b + 1
    with_tail = tail.size > 0
    P = np.empty(b)  # exclusive prefix sums of chunk q
    Q = np.empty(b)  # of chunk q + 1
    C = _chunk_prefix(d, 0, b, P)
    q = 0
    while q * b < n:
        D = _chunk_prefix(d, (q + 1) * b, b, Q)
        for r in range(b):
            s = q * b + r
            if s >= n:
                break
            head = C - P[r]  # the rest of the start's chunk
            full[s] = head + Q[r]
            if not with_tail:
                continue
            if r < b - last:
                tail[s] = P[r + last] - P[r]
            else:
                tail[s] = head + Q[r + last - b]
        P, Q = Q, P
        C = D
        q += 1


def block_sums(d: np.ndarray, b: int, full: np.ndarray, tail: np.ndarray) -> None:
    """For each start ``s`` in ``0 .. T - b``, ``full[s]`` = the sum of ``d[s : s + b]`` and
    ``tail[s]`` = that of ``d[s : s + last]`` (``last = T - (ceil(T / b) - 1) b``), from the local
    prefix sums of ``d`` in chunks of ``b`` cases, exactly as
    :func:`sentencing_cli.report.significance.block_bootstrap_means` describes them (the same
    additions as its numpy form: ``np.cumsum`` per chunk, then ``(C_q - P_s) + P_e`` or
    ``P_e - P_s``), two chunks at a time instead of four arrays of ``T``.

    >>> full, tail = np.empty(8), np.empty(8)
    >>> block_sums(np.arange(10.0), 3, full, tail)
    >>> full.tolist(), tail.tolist()
    ([3.0, 6.0, 9.0, 12.0, 15.0, 18.0, 21.0, 24.0], [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    """
    T = int(np.size(d))
    b = int(b)
    last = T - (-(-T // b) - 1) * b
    _block_sums(_c(d), b, last, full, tail)
