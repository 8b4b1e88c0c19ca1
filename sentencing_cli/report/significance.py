"""Paired comparison of two predictors on the same cases: Diebold-Mariano and a block bootstrap.

For two series of per-case errors ``e_a`` and ``e_b`` on the same cases in replay order (here
the criterion's ``|y - y_hat| / y``), the loss differential is ``d_t = e_a,t - e_b,t`` and its
mean ``dbar`` is the difference in the criterion.

* Diebold-Mariano: ``DM = dbar / sqrt(S / T^2)`` with ``S`` the Newey-West (Bartlett kernel)
  HAC estimate ``S = sum_t u_t^2 + 2 sum_{l=1..L} (1 - l / (L + 1)) sum_t u_t u_{t-l}``,
  ``u_t = d_t - dbar``, ``L = floor(4 (T / 100)^(2/9))`` lags (the Newey-West 1994 rule of
  thumb), no small-sample correction; two-sided p-value from the standard normal. This is the
  HAC variance of the mean (OLS of ``d`` on a constant) that statsmodels computes with
  ``cov_type="HAC", cov_kwds={"maxlags": L, "use_correction": False}``, written out in numpy;
  ``tests/test_significance.py`` checks it against statsmodels to 1e-12.
* Moving-block bootstrap: a 95% percentile interval of ``dbar`` from ``reps`` resamples of
  ``ceil(T / b)`` blocks of ``b = ceil(T^(1/3))`` consecutive cases (so that serial dependence
  within a block is kept), cut to ``T`` cases, with a fixed seed, so the report is reproducible.
  The block starts are drawn exactly as ``arch.bootstrap.MovingBlockBootstrap(b, d, seed=SEED)``
  draws them (``numpy.random.default_rng(SEED).integers(T - b + 1, size=ceil(T / b))`` per
  resample) and the interval is ``numpy.percentile`` of the resampled means at 2.5 and 97.5, as
  arch's ``conf_int(np.mean, reps, method="percentile")``. The mean of a resample is summed
  from block sums (local prefix sums of ``d``, see :func:`block_bootstrap_means`) in
  ``O(T / b)`` instead of gathering ``T`` cases: the same interval up to summation rounding
  (``tests/test_significance.py`` checks it against arch itself to 1e-12).

Errors that are NaN in either series (cases not scored) are dropped pairwise.

>>> rng = np.random.default_rng(0)
>>> e_b = rng.uniform(size=400)
>>> out = paired_comparison(e_b + 0.2, e_b + rng.normal(0, 0.01, 400), reps=199)
>>> out["significant"], round(out["mean_difference"], 3), out["block_length"]
(True, 0.2, 8)

A worked example small enough to check by hand: ``d = (1, 2, 3, 4, 5, 6)``, ``T = 6``, one lag
(``floor(4 (0.06)^(2/9)) = 2``, but set here by hand through :func:`hac_variance`): ``u = (-2.5,
-1.5, -0.5, 0.5, 1.5, 2.5)``, ``sum u^2 = 17.5``, ``sum u_t u_{t-1} = 3.75 + 0.75 - 0.25 + 0.75
+ 3.75 = 8.75``, weight ``1 - 1/2``, so ``S = 17.5 + 2 * 0.5 * 8.75 = 26.25`` and the variance of
the mean is ``26.25 / 36``:

>>> hac_variance(np.arange(1.0, 7.0), 1) * 36
26.25
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

import numpy as np

__all__ = [
    "block_bootstrap_means",
    "block_bootstrap_means_many",
    "block_length",
    "differential",
    "hac_variance",
    "newey_west_lags",
    "normal_two_sided_p",
    "paired_comparison",
    "paired_comparisons",
    "paired_differentials",
]

#: Bootstrap resamples and seed of the report's intervals.
REPS = 999
SEED = 20240101
LEVEL = 0.95
#: Block starts drawn at a time (bounds the memory of a 10-million-case bootstrap).
_DRAW_CELLS = 1 << 20
#: Bytes of differentials and block sums held for comparisons that share their draws (320 MB:
#: all six comparisons of a 2-million-case league together, one at a time above 6.7 million).
_GROUP_BYTES = 320 << 20
#: Block sums above which the resamples are summed in two threads (their random reads, not the
#: arithmetic, take the time; each resample's sum is the same either way).
_THREADED_STARTS = 1 << 20


def newey_west_lags(T: int) -> int:
    """``floor(4 (T / 100)^(2/9))``, the Newey-West (1994) rule for the HAC bandwidth.

    >>> newey_west_lags(100), newey_west_lags(5000)
    (4, 9)
    """
    return math.floor(4.0 * (T / 100.0) ** (2.0 / 9.0))


def block_length(T: int) -> int:
    """``ceil(T^(1/3))``, the bootstrap's block length (at least 1).

    >>> block_length(5000)
    18
    """
    return max(1, math.ceil(T ** (1.0 / 3.0) - 1e-9))


def hac_variance(d: np.ndarray, lags: int) -> float:
    """The Newey-West (Bartlett kernel) variance of the mean of ``d``: ``S / T^2`` with
    ``S = sum u_t^2 + 2 sum_{l=1..lags} (1 - l / (lags + 1)) sum_t u_t u_{t-l}``,
    ``u = d - mean(d)`` (no small-sample correction), as statsmodels' HAC covariance of an OLS
    fit on a constant.

    >>> hac_variance(np.array([1.0, -1.0, 1.0, -1.0]), 0)  # sum u^2 / T^2 = 4 / 16
    0.25
    """
    from sentencing_cli.report._sums import centred_lagged_products  # numba, on first use

    d = np.asarray(d, np.float64)
    T = d.size
    # g_l = sum_t u_t u_{t-l},  u = d - mean(d)  (u_t computed where it is used)
    g = centred_lagged_products(d, d.mean(), lags)
    # S = w_0 u'u + sum_l w_l (u_l'u_{-l} + its transpose),  w_l = 1 - l / (L + 1)
    s = float(g[0])
    for lag in range(1, lags + 1):
        s += 2.0 * (1.0 - lag / (lags + 1.0)) * float(g[lag])
    return s / (T * T)


def normal_two_sided_p(z: float) -> float:
    """``2 P(N(0, 1) > |z|)``, computed as scipy's ``2 * norm.sf(abs(z))`` does (the Cephes
    ``ndtr`` of ``-|z|``: ``erf`` near 0, ``erfc`` in the tail).

    >>> normal_two_sided_p(0.0), round(normal_two_sided_p(1.959963984540054), 12)
    (1.0, 0.05)
    """
    # ndtr(a) with a = -|z|:  x = a / sqrt(2)
    x = -abs(z) * math.sqrt(0.5)
    near = abs(x) < math.sqrt(0.5)
    y = 0.5 + 0.5 * math.erf(x) if near else 0.5 * math.erfc(abs(x))
    return 2.0 * y


def block_bootstrap_means(d: np.ndarray, block: int, reps: int, seed: int) -> np.ndarray:
    """The means of ``reps`` moving-block resamples of ``d``, as ``arch``'s
    ``MovingBlockBootstrap(block, d, seed=seed)`` draws them, in ``O(reps T / block)``.

    Resample ``j`` takes ``m = ceil(T / block)`` starts ``s_i`` uniform on ``0 .. T - block``
    (``default_rng(seed).integers(T - block + 1, size=m)``, one call per resample), the blocks
    ``d[s_i : s_i + block]`` one after another, cut to ``T`` cases (the last block keeps its
    first ``T - (m - 1) block`` cases). Its mean is the sum of its block sums over ``T``; a
    block sum is read from the local prefix sums of ``d`` in chunks of ``block`` cases
    (``P_i = d_{qb} + ... + d_{i-1}`` for ``i`` in chunk ``q``), so every term is a sum of at most
    ``block`` cases: ``sum d[s : e] = P_e - P_s`` in one chunk, ``(C_q - P_s) + P_e`` across two
    (``C_q`` the total of chunk ``q``).

    By hand, ``d = 0, 1, ..., 9`` in blocks of 3 (4 blocks, the last cut to 1 case), seed 1:
    ``default_rng(1)`` draws the starts ``3 4 6 7``, then ``0 1 6 7``, so the resamples are
    ``3 4 5 | 4 5 6 | 6 7 8 | 7`` (mean 55 / 10) and ``0 1 2 | 1 2 3 | 6 7 8 | 7`` (37 / 10):

    >>> block_bootstrap_means(np.arange(10.0), 3, 2, 1).round(12).tolist()
    [5.5, 3.7]
    """
    return block_bootstrap_means_many([d], block, reps, seed)[0]


def _block_sums(d: np.ndarray, b: int, full: np.ndarray, tail: np.ndarray) -> None:
    """For each start ``s`` in ``0 .. T - b``, write into ``full[s]`` the sum of the block
    ``d[s : s + b]`` and into ``tail[s]`` that of the cut last block ``d[s : s + last]``
    (:func:`block_bootstrap_means`), from local prefix sums, in one compiled pass
    (:func:`sentencing_cli.report._sums.block_sums`)."""
    from sentencing_cli.report._sums import block_sums  # numba, loaded on first use

    block_sums(d, b, full, tail)


def block_bootstrap_means_many(
    ds: list[np.ndarray], block: int, reps: int, seed: int, scratch: np.ndarray | None = None
) -> np.ndarray:
    """:func:`block_bootstrap_means` of several series of the same length at once, shape
    ``(len(ds), reps)``: every series gets the same starts (as ``arch`` would draw for each,
    from the same seed), drawn once; a start's block sums of all series sit side by side, so
    one random read fetches them all.

    ``scratch``: a float64 buffer the caller does not need meanwhile, used for the block sums
    when it is large enough (``(T - block + 1) * len(ds)`` values).

    >>> d = np.arange(10.0)
    >>> block_bootstrap_means_many([d, 2 * d], 3, 2, 1).round(12).tolist()
    [[5.5, 3.7], [11.0, 7.4]]
    """
    from sentencing_cli.report._sums import (  # numba, loaded on first use
        block_sums,
        resample_sums_with_tails,
        tail_sums,
    )

    c = len(ds)
    ds = [np.asarray(d, np.float64) for d in ds]
    T = int(ds[0].size)
    b = int(block)
    m = -(-T // b)
    n_starts = T - b + 1
    # block sums: row s, one column per series
    if scratch is not None and scratch.dtype == np.float64 and scratch.size >= n_starts * c:
        F = scratch[: n_starts * c].reshape(n_starts, c)
    else:
        F = np.empty((n_starts, c))
    for i, d in enumerate(ds):
        if d.size != T:
            raise ValueError("block_bootstrap_means_many: the series differ in length")
        block_sums(d, b, F[:, i], np.empty(0))  # (the cut blocks: one per resample, below)
    rng = np.random.default_rng(int(seed))
    out = np.empty((c, reps))
    per = max(1, _DRAW_CELLS // m)
    big = n_starts * c > _THREADED_STARTS
    threads = min(2, os.cpu_count() or 1) if big else 1

    def draws() -> Iterator[tuple[int, np.ndarray]]:
        for j in range(0, reps, per):
            k = min(per, reps - j)
            # k resamples of m starts in one call: the same numbers as k calls of size m
            yield j, rng.integers(n_starts, size=(k, m), dtype=np.int64)

    for j, s in _ahead(draws()) if threads > 1 else draws():
        tails = np.array([tail_sums(d, b, s[:, -1]) for d in ds])  # the cut last blocks
        out[:, j : j + s.shape[0]] = resample_sums_with_tails(F, tails, s, threads) / T
    return out


def _ahead(items: Iterator[Any]) -> Iterator[Any]:
    """``items``, each produced in a background thread while the one before is used (numpy's
    generator draws without the GIL; the draws stay in order, so the numbers are the same)."""
    import queue
    import threading

    q: queue.Queue[Any] = queue.Queue(maxsize=1)
    done = object()
    failed: list[BaseException] = []

    def run() -> None:
        try:
            for item in items:
                q.put(item)
        except BaseException as exc:  # handed to the consumer
            failed.append(exc)
        finally:
            q.put(done)

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    while (item := q.get()) is not done:
        yield item
    worker.join()
    if failed:
        raise failed[0]


def paired_comparison(
    e_a: np.ndarray,
    e_b: np.ndarray,
    *,
    reps: int = REPS,
    seed: int = SEED,
    level: float = LEVEL,
) -> dict[str, Any]:
    """Compare per-case errors ``e_a`` against ``e_b`` (``e_a - e_b``: negative favours ``a``).

    Returns ``n``, ``mean_difference``, ``dm_statistic``, ``p_value``, ``hac_lags``,
    ``ci_low``, ``ci_high`` (the bootstrap interval of ``mean_difference``), ``block_length``,
    ``reps``, ``level`` and ``significant`` (``p_value < 1 - level``); NaN where fewer than 3
    cases are shared, and a zero-variance differential gives a ``p_value`` of 1 when identical.
    """
    return paired_comparisons(e_b, {"a": e_a}, reps=reps, seed=seed, level=level)["a"]


def paired_comparisons(
    e_b: np.ndarray,
    others: Mapping[str, np.ndarray],
    *,
    reps: int = REPS,
    seed: int = SEED,
    level: float = LEVEL,
) -> dict[str, dict[str, Any]]:
    """:func:`paired_comparison` of ``others[name]`` against ``e_b`` for every name, in order:
    the same numbers, with the bootstrap's starts drawn once for the comparisons on the same
    number of cases (up to :data:`_GROUP_BYTES` of block sums at a time), so that six
    comparisons cost little more than one. ``others`` may compute each series when asked.

    >>> rng = np.random.default_rng(0)
    >>> e = rng.uniform(size=300)
    >>> both = paired_comparisons(e, {"x": e + 0.1, "y": e + rng.normal(0, 0.1, 300)}, reps=99)
    >>> both["x"] == paired_comparison(e + 0.1, e, reps=99), both["y"]["significant"]
    (True, False)
    """
    return paired_differentials(
        ((name, differential(others[name], e_b)) for name in others),
        reps=reps,
        seed=seed,
        level=level,
    )


def paired_differentials(
    differentials: Iterable[tuple[str, np.ndarray]],
    *,
    reps: int = REPS,
    seed: int = SEED,
    level: float = LEVEL,
    scratch: np.ndarray | Callable[[], np.ndarray] | None = None,
) -> dict[str, dict[str, Any]]:
    """:func:`paired_comparisons` from the loss differentials ``d = e_a - e_b`` themselves
    (:func:`differential`), one ``(name, d)`` after another: a caller that computes each ``d``
    when asked (the league, column by column) holds one at a time. ``d`` may be a buffer the
    caller reuses once the next pair is asked for: it is copied where the bootstrap's group
    keeps it until the group is drawn. ``scratch``: a buffer free whenever a pair has been
    handed over, for the bootstrap's block sums (:func:`block_bootstrap_means_many`), or a
    function returning it, called when a group is drawn (once the caller's use of it ends).

    >>> e = np.arange(1.0, 7.0) ** 2 % 5
    >>> d = differential(e + 0.5, e)
    >>> paired_differentials([("x", d)], reps=9) == paired_comparisons(e, {"x": e + 0.5}, reps=9)
    True
    """
    results: dict[str, dict[str, Any]] = {}
    pending: dict[int, list[tuple[str, np.ndarray]]] = {}
    alpha = (1.0 - level) / 2

    def flush(T: int) -> None:
        group = pending.pop(T)
        ds = [d for _, d in group]
        buf = scratch() if callable(scratch) else scratch
        means = block_bootstrap_means_many(ds, block_length(T), reps, seed, buf)
        for (name, _), row in zip(group, means, strict=True):
            # percentile interval, as arch's conf_int(size=level, method="percentile")
            lo, hi = np.percentile(row, [100 * alpha, 100 * (1.0 - alpha)])
            results[name].update(ci_low=float(lo), ci_high=float(hi))

    # the DM statistic's HAC sums (one compiled pass, without the GIL) are taken in a second
    # thread while the bootstrap draws from the same d; both are done before the next pair
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        for name, d_all in differentials:
            out, d, dm = _compare_parts(d_all, reps, level)
            results[name] = out
            job = pool.submit(dm) if dm is not None else None
            if d is not None:
                pending.setdefault(d.size, []).append((name, d))
                if len(pending[d.size]) >= max(1, _GROUP_BYTES // (24 * d.size)):  # d, 2 sums
                    flush(d.size)
                else:
                    pending[d.size][-1] = (name, d.copy())
            if job is not None:
                job.result()  # (d_all may be reused by the caller once the next pair is asked)
    for T in list(pending):
        flush(T)
    return results


def differential(e_a: np.ndarray, e_b: np.ndarray) -> np.ndarray:
    """The loss differential ``e_a - e_b`` on the cases where both errors are finite (pairwise
    deletion), in case order.

    >>> differential(np.array([1.0, np.nan, 3.0]), np.array([0.5, 1.0, 1.0])).tolist()
    [0.5, 2.0]
    """
    a = np.asarray(e_a, np.float64)
    b = np.asarray(e_b, np.float64)
    keep = np.isfinite(a) & np.isfinite(b)
    d = a[keep]
    d -= b[keep]
    return d


def _compare(d: np.ndarray, reps: int, level: float) -> tuple[dict[str, Any], np.ndarray | None]:
    """Everything of :func:`paired_comparison` but the interval, from the differential ``d``,
    and ``d`` itself when the interval is still to be bootstrapped (None when it is settled
    already)."""
    out, kept, dm = _compare_parts(d, reps, level)
    if dm is not None:
        dm()
    return out, kept


def _compare_parts(
    d: np.ndarray, reps: int, level: float
) -> tuple[dict[str, Any], np.ndarray | None, Callable[[], None] | None]:
    """:func:`_compare` without the DM statistic of a varying ``d``: instead, a function that
    computes it (the HAC sums over ``d``) and puts it into the result (None when settled)."""
    T = int(d.size)
    lags = newey_west_lags(T) if T else 0
    block = block_length(T) if T else 0
    out: dict[str, Any] = {
        "n": T,
        "mean_difference": float(d.mean()) if T else math.nan,
        "dm_statistic": math.nan,
        "p_value": math.nan,
        "hac_lags": lags,
        "ci_low": math.nan,
        "ci_high": math.nan,
        "block_length": block,
        "reps": reps,
        "level": level,
        "significant": False,
    }
    if T < 3:
        return out, None, None
    if np.all(d == d[0]):
        # no variation: identical predictors (d = 0) cannot be told apart; a constant shift is
        # certain, but the HAC statistic is undefined
        same = bool(d[0] == 0.0)
        out.update(
            dm_statistic=0.0 if same else math.copysign(math.inf, d[0]),
            p_value=1.0 if same else 0.0,
            ci_low=float(d[0]),
            ci_high=float(d[0]),
            significant=not same,
        )
        return out, None, None

    def dm_statistic() -> None:
        # DM = dbar / sqrt(S / T^2)
        dm = float(d.mean()) / math.sqrt(hac_variance(d, lags))
        p = normal_two_sided_p(dm)
        out.update(dm_statistic=dm, p_value=p, significant=p < 1.0 - level)

    return out, d, dm_statistic
