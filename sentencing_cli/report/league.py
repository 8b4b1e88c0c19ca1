"""The league table: every algorithm and reference on the same cases, ranked by the criterion,
with a paired test of each against the proposed rule.

Rows are the algorithms of the replay, the references replayed beside them (``mean``,
``median``, ``group_median``, ``hindsight_ols``; see :mod:`sentencing_cli.engine.references`) and,
on a synthetic table, the oracle. Columns: the paper's criterion ``(1/T) sum |y - y_hat| / y``,
MAE and RMSE in months, the symmetric log-ratio error ``mean |log((y_hat + 1) / (y + 1))|``
(predictions below 0 count as 0 months), the bias ``mean (y_hat - y)`` in months (negative:
under-prediction, which the criterion rewards: predicting 0 scores exactly 1), the CAIL2018
score, the shares within 10/20/30%, and the average regret against the oracle where there is one.

Each row other than ``proposed`` is compared with ``proposed`` on the per-case errors of the
criterion (:func:`sentencing_cli.report.significance.paired_comparison`).

>>> y = np.array([10.0, 20.0, 30.0, 40.0])
>>> log_ratio_error(y, np.array([10.0, 20.0, 30.0, 40.0])), bias(y, y - 1.0)
(0.0, -1.0)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from sentencing_cli.engine.algorithms import ALGORITHMS, NOT_ONLINE
from sentencing_cli.errors import DataError
from sentencing_cli.report.metrics import (
    CAIL_THRESHOLDS,
    SPECIAL_TYPES,
    SUMS,
    WITHIN,
    metrics_of_sums,
)
from sentencing_cli.report.significance import paired_differentials

__all__ = ["League", "bias", "league_markdown", "league_parts", "league_table", "log_ratio_error"]

#: What the league's table says about rows that are not online predictors.
NOTES = {
    "hindsight_ols": "not online: fitted on the whole table",
    "oracle": "not online: knows the ground truth",
}


def log_ratio_error(y: np.ndarray, pred: np.ndarray) -> float:
    """``mean |log((y_hat + 1) / (y + 1))|`` over finite ``y`` (predictions below 0 as 0)."""
    m = np.isfinite(y)
    if not m.any():
        return math.nan
    with np.errstate(invalid="ignore", divide="ignore"):  # y <= -1: undefined, NaN (no warning)
        return float(np.mean(np.abs(np.log1p(np.maximum(pred[m], 0.0)) - np.log1p(y[m]))))


def bias(y: np.ndarray, pred: np.ndarray) -> float:
    """The mean signed error ``mean (y_hat - y)`` in months over finite ``y``."""
    m = np.isfinite(y)
    return float(np.mean(pred[m] - y[m])) if m.any() else math.nan


@dataclass
class LeagueFigureData:
    """What the league's three figures draw, computed column by column (never the columns):

    * ``curves``: each row's running criterion ``(k, value)``, sampled every
      ``max(1, T // 2000)`` scored cases, in the order of the table;
    * ``hexbin_extent`` ``(lo, hi)`` and ``hexbins``: for the two best online predictors, the
      number of cases in each hexagon of the predicted-against-actual grid
      (:func:`~sentencing_cli.report._sums.hexbin_counts`; 40 hexagons across);
    * ``error_edges`` and ``error_counts``: the 60 bins over the middle 98% of every row's
      signed errors ``y_hat - y`` and each row's counts (errors outside clipped into the end bins);
    * ``any_month``: whether any case has a month term (else the panels say so).
    """

    curves: dict[str, tuple[np.ndarray, np.ndarray]]
    hexbin_extent: tuple[float, float]
    hexbins: dict[str, np.ndarray]
    error_edges: np.ndarray
    error_counts: dict[str, np.ndarray]
    any_month: bool


class League:
    """The league of one replay folder: ``rows`` ranked by the criterion, ``comparisons`` with
    the proposed rule, and the data of its figures (``figures``)."""

    def __init__(self, rows: list[dict[str, Any]], comparisons: dict[str, dict[str, Any]],
                 figures: LeagueFigureData | None = None) -> None:  # fmt: skip
        self.rows = rows
        self.comparisons = comparisons
        self.figures = figures

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"rows": [...], "against_proposed": {name: comparison}}``."""
        return {"rows": self.rows, "against_proposed": self.comparisons}

    def best(self, k: int = 2, online_only: bool = True) -> list[str]:
        """The ``k`` best rows by the criterion (online predictors only, by default)."""
        names = [r["name"] for r in self.rows if not (online_only and not r["online"])]
        return names[:k]


#: Samples of each running curve (about; every ``T // CURVE_POINTS`` scored cases).
CURVE_POINTS = 2000
#: Hexagons across the predicted-against-actual panels, and the bins of the error histogram.
HEXBIN_GRIDSIZE = 40
ERROR_BINS = 60


def league_table(folder: str | Path, manifest: dict[str, Any]) -> League:
    """Read ``predictions.parquet`` of a replay folder and build its league.

    Column by column: ``y`` (and the sentence types, and the oracle where there is one) are
    held; each prediction column is read once for its metrics, running curve, error quantiles
    and paired test, and the figures' histogram and hexagon counts are taken in a second read,
    once the ranking and the bins are known. Every number is the one that whole-column numpy
    gives (the same operations on the same values, in the same order).
    """
    league, figures = league_parts(folder, manifest)
    figures()
    return league


def league_parts(
    folder: str | Path,
    manifest: dict[str, Any],
    given: Mapping[str, Callable[[], dict[str, Any] | None]] | None = None,
) -> tuple[League, Callable[[], None]]:
    """:func:`league_table` in two steps: the league ranked, with its paired tests (the first
    read), and a function that takes the second read and sets ``league.figures`` (the caller
    may do other work beside it, as the report does the bias pass, which needs the ranking).

    ``given``: for some prediction columns, a function returning the column's metrics (what
    :func:`_metrics` computes; the report's own pass sums them for the algorithms and the
    oracle, see ``ReportData.columns``), called once the rest of the first read is done: their
    metric passes are skipped (None: not given after all, the column is read again for them).
    """
    from sentencing_cli.io.runfolder import PREDICTIONS, REFERENCES
    from sentencing_cli.report import _sums

    path = Path(folder) / PREDICTIONS
    config = manifest.get("config", {})
    algorithms = list(config.get("algorithms", []))
    references = list(config.get("references", []))
    unreadable = f"{path.parent}: predictions not readable for the league"
    try:
        # (pq.read_table would import pyarrow.dataset, and pandas; pre-buffering would keep a
        # column's compressed pages, 70 MB at ten million cases, after it is read)
        pf = pq.ParquetFile(path, pre_buffer=False)
        rf = pq.ParquetFile(Path(folder) / REFERENCES, pre_buffer=False) if references else None
    except Exception as exc:  # pyarrow raises ArrowInvalid, FileNotFoundError and friends
        raise DataError(f"{unreadable} ({exc})") from None
    schema = pf.schema_arrow
    typed = "sentence_type" in schema.names  # a generic table has none
    if rf is not None and rf.metadata.num_rows != pf.metadata.num_rows:
        raise DataError(f"{path.parent / REFERENCES}: not the rows of {PREDICTIONS}")
    names = [*algorithms, *references, *(["oracle"] if "pred_oracle" in schema.names else [])]

    n_rows = pf.metadata.num_rows
    column = np.empty(n_rows)  # the prediction column being read (pass 1), reused

    def read(name: str, out: np.ndarray | None = None) -> np.ndarray:
        src = rf if rf is not None and name in references else pf
        try:
            return _read_into(src, f"pred_{name}", np.empty(n_rows) if out is None else out)
        except Exception as exc:
            raise DataError(f"{unreadable} ({exc})") from None

    try:
        y = _read_into(pf, "y", np.empty(n_rows))
        special, exempt = _type_masks(path, n_rows) if typed else (None, None)
    except Exception as exc:
        raise DataError(f"{unreadable} ({exc})") from None
    oracle = read("oracle") if "oracle" in names else None
    has_oracle = oracle is not None and bool(np.isfinite(oracle).any())
    n_month = int(np.count_nonzero(np.isfinite(y)))
    buf = np.empty(n_month)  # one column's values of the cases with a month term, reused
    log_y = _month_logs(y, n_month)  # (the first read's, for the log-ratio error of every row)
    stride = max(1, y.size // CURVE_POINTS)
    # the error quantiles (1% and 99% of every row's errors together) from each row's k
    # smallest and k largest errors: enough for any rank within 1% of either end
    keep = int(0.01 * n_month * len(names)) + 3
    lows: list[np.ndarray] = []
    highs: list[np.ndarray] = []
    n_errors = 0
    made: dict[str, dict[str, Any]] = {}
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    e_prop = None
    # a column's metrics (the compiled pass, which releases the GIL) are summed in a second
    # thread while this one takes its errors, curve and differential; settled before the
    # column's buffer is read into again or lent to the bootstrap
    pool = ThreadPoolExecutor(1)
    given = dict(given or {})
    pending: list[tuple[dict[str, Any], Callable[[], dict[str, Any]]]] = []
    later: list[tuple[dict[str, Any], Callable[[], dict[str, Any]]]] = []  # (given)

    def metrics(n: str, p: np.ndarray) -> dict[str, Any]:
        return _metrics(y, p, special, exempt, oracle if has_oracle and n != "oracle" else None)

    def given_or_read(n: str) -> dict[str, Any]:
        m = given[n]()
        return m if m is not None else metrics(n, oracle if n == "oracle" else read(n, column))

    def settle(
        rows: list[tuple[dict[str, Any], Callable[[], dict[str, Any]]]] = pending,
    ) -> np.ndarray:
        while rows:
            row, metrics = rows.pop()
            m = metrics()
            for key in _METRIC_KEYS:
                row[key] = m[key]
            if "average_regret" in m:
                row["average_regret"] = m["average_regret"]
        return column

    def first_pass() -> Iterator[tuple[str, np.ndarray]]:
        nonlocal e_prop, n_errors
        for n in sorted(names, key=lambda n: n != "proposed"):  # proposed first, then in order
            settle()
            p = oracle if n == "oracle" else read(n, column)
            assert p is not None
            fut = None if n in given else pool.submit(metrics, n, p)
            e = _sums.month_differences(y, p, buf)  # p[m] - y[m]
            row = {
                "name": n,
                "online": n not in NOT_ONLINE and n != "oracle",
                "kind": "learner"
                if n in config.get("algorithms", []) and n in _LEARNERS
                else ("oracle" if n == "oracle" else "reference"),
                "criterion": math.nan,  # (the metrics: when settled, in this order)
                "mae_months": math.nan,
                "rmse_months": math.nan,
                "log_ratio_error": math.nan,
                "bias_months": float(np.mean(e)) if e.size else math.nan,
                "cail_term_score": math.nan,
                "within_10pct": math.nan,
                "within_20pct": math.nan,
                "within_30pct": math.nan,
            }
            if fut is None:
                later.append((row, lambda n=n: given_or_read(n)))
            else:
                pending.append((row, fut.result))
            e = _sums.compact_finite(e)  # e[np.isfinite(e)], in place
            n_errors += e.size
            if lows and lows[0].size == keep and highs[0].size == keep:
                # only values at or beyond the kept ones can be among the keep smallest or
                # largest of all: one pass picks them out (no partition of the column)
                _keep_beyond(lows, e, keep, low=True)
                _keep_beyond(highs, e, keep, low=False)
            else:
                k = min(keep, e.size)
                if k < e.size:
                    e.partition([k - 1, e.size - k])  # in place: the k smallest, the k largest
                _keep_extremes(lows, e[:k], keep, low=True)
                _keep_extremes(highs, e[e.size - k :], keep, low=False)
            del e
            row["log_ratio_error"] = _log_ratio(p, y, n_month, buf, log_y)
            made[n] = row
            curves[n] = _sums.running_points(y, p, stride)
            if n == "proposed":
                e_prop = _sums.criterion_errors(y, p)
            elif e_prop is not None:
                d = _sums.criterion_differences(y, p, e_prop, out=buf)
                del p
                yield n, d  # (buf: copied if kept)

    comparisons: dict[str, dict[str, Any]] = {}
    try:
        if "proposed" in names:
            # (p is done with once its metrics are settled)
            comparisons = paired_differentials(first_pass(), scratch=settle)
        else:
            for _ in first_pass():
                pass
        settle()
        settle(later)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    e_prop = log_y = None  # (not needed by the second read)
    rows = [made[n] for n in names]
    rows.sort(key=lambda r: (_key(r["criterion"]), names.index(r["name"])))
    for rank, r in enumerate(rows, 1):
        r["rank"] = rank
    league = League(rows, comparisons)

    # (what the second read needs, let go of once it is done: the columns are 300 MB at 10 M)
    state = {"args": (league, names, lows, highs, n_errors, read, y, oracle, column, buf,
                      n_month, curves)}  # fmt: skip

    def figures() -> None:
        league.figures = _figure_data(*state.pop("args"))

    return league, figures


def _figure_data(
    league: League,
    names: list[str],
    lows: list[np.ndarray],
    highs: list[np.ndarray],
    n_errors: int,
    read: Callable[..., np.ndarray],
    y: np.ndarray,
    oracle: np.ndarray | None,
    column: np.ndarray,
    buf: np.ndarray,
    n_month: int,
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
) -> LeagueFigureData:
    """The league's second read (:func:`league_parts`): the histogram of the errors over the
    middle 98% of all of them (as np.percentile of all the finite errors together, from each
    row's ``lows`` and ``highs``), the hexagons of the two best, every row's error counts."""
    from sentencing_cli.report import _sums

    n_rows = y.size
    ranked = [r["name"] for r in league.rows]
    if not names:
        lo, hi = np.percentile(np.zeros(1), [1, 99])
    elif n_errors:
        lo, hi = _percentiles_of_union(lows, highs, n_errors, (1, 99))
    else:
        lo, hi = -1.0, 1.0
    lows.clear()
    highs.clear()
    if hi <= lo:
        lo, hi = lo - 1.0, hi + 1.0
    edges = np.linspace(lo, hi, ERROR_BINS + 1)
    best = league.best(2)
    spare = [column, buf if buf.size == n_rows else np.empty(n_rows)]  # (buf: free till ym)
    held = {n: (oracle if n == "oracle" else read(n, spare.pop(0))) for n in best}
    counts = {n: _sums.histogram_counts(y, held[n], edges) for n in best}
    extent_v = []
    if n_month:
        work = np.empty(n_month) if any(h is buf for h in held.values()) else buf
        extent_v.append(_extremes(_sums.month_values(y, y, work)))  # y[m]
        for n in best:
            extent_v.append(_extremes(_sums.month_values(y, held[n], work)))
        del work
    hi_x = max((v[1] for v in extent_v), default=1.0)
    lo_x = min([0.0, *(v[0] for v in extent_v)])
    if not hi_x > lo_x:
        lo_x, hi_x = lo_x - 1.0, lo_x + 1.0
    grid = _sums.hexbin_grid((lo_x, hi_x, lo_x, hi_x), HEXBIN_GRIDSIZE)
    hexbins = {n: _sums.hexbin_counts(y, held[n], grid) for n in best}
    held.clear()
    for n in ranked:
        if n not in counts:
            p = oracle if n == "oracle" else read(n, column)
            counts[n] = _sums.histogram_counts(y, p, edges)
            del p
    return LeagueFigureData(
        curves={n: curves[n] for n in ranked},
        hexbin_extent=(lo_x, hi_x),
        hexbins=hexbins,
        error_edges=edges,
        error_counts={n: counts[n] for n in ranked},
        any_month=bool(n_month),
    )


#: The metrics of a league row taken from :func:`_metrics` (``average_regret`` too, where the
#: row has one).
_METRIC_KEYS = ("criterion", "mae_months", "rmse_months", "cail_term_score", "within_10pct",
                "within_20pct", "within_30pct")  # fmt: skip


def _read_into(src: Any, name: str, out: np.ndarray) -> np.ndarray:
    """Column ``name`` of a Parquet file as float64 (null as NaN, as ``to_numpy`` gives it)
    into ``out``, batch by batch (no whole Arrow copy beside it; one thread: as fast, and not
    slowed by a busy machine)."""
    at = 0
    for rb in src.iter_batches(batch_size=1 << 17, columns=[name], use_threads=False):
        a = rb.column(0).to_numpy(zero_copy_only=False)
        out[at : at + a.size] = a
        at += a.size
    if at != out.size:
        raise ValueError(f"{name}: {at} rows, expected {out.size}")
    return out


def _keep_extremes(kept: list[np.ndarray], part: np.ndarray, k: int, low: bool) -> None:
    """Merge ``part`` into ``kept[0]``, the ``k`` smallest (``low``) or largest values so far."""
    both = np.concatenate([*kept, part])
    if both.size > k:
        both.partition(k - 1 if low else both.size - k)
        both = both[:k] if low else both[both.size - k :]
    kept[:] = [both.copy()]


def _keep_beyond(kept: list[np.ndarray], e: np.ndarray, k: int, low: bool) -> None:
    """:func:`_keep_extremes` of the values of ``e`` at or beyond the ``k`` kept ones (``kept[0]``
    full), a slice of ``e`` at a time: the bound tightens as the slices are merged, so no
    temporary is much larger than ``k`` values (one copy of most of a column of a poor
    predictor's errors, 100 MB at ten million cases, was the first read's peak), and the
    values kept are the same: the ``k`` smallest (largest) of the kept and ``e``."""
    for i in range(0, e.size, _EXTREME_SLICE):
        part = e[i : i + _EXTREME_SLICE]
        part = part[part <= kept[0].max()] if low else part[part >= kept[0].min()]
        if part.size:
            _keep_extremes(kept, part, k, low)


#: Errors per slice of :func:`_keep_beyond`.
_EXTREME_SLICE = 1 << 20


def _extremes(v: np.ndarray) -> tuple[float, float]:
    """``(percentile 0.5, percentile 99.5)`` of ``v`` as floats, in one selection (each is the
    number ``np.percentile(v, q)`` gives alone; ``v`` is reordered)."""
    lo, hi = np.percentile(v, [0.5, 99.5], overwrite_input=True)
    return float(lo), float(hi)


def _log_ratio(
    p: np.ndarray, y: np.ndarray, n_month: int, buf: np.ndarray, log_y: np.ndarray | None = None
) -> float:
    """:func:`log_ratio_error` of ``p``, with ``n_month`` the finite ``y``: the same operations
    on the same values, in ``buf``; ``log_y``: ``np.log1p(y[m])`` (:func:`_month_logs`), when
    several columns are compared with the same ``y`` (else taken a slice of cases at a time)."""
    from sentencing_cli.report._sums import month_values

    if not n_month:
        return math.nan
    t = month_values(y, p, buf)  # p[m]
    np.maximum(t, 0.0, out=t)
    np.log1p(t, out=t)
    if log_y is not None:
        t -= log_y
    else:
        at = 0
        for ly in _month_log_slices(y):
            t[at : at + ly.size] -= ly
            at += ly.size
    np.abs(t, out=t)
    return float(np.mean(t))


def _month_log_slices(y: np.ndarray) -> Iterator[np.ndarray]:
    """``np.log1p(y[np.isfinite(y)])``, a slice of cases at a time (an element's value does not
    depend on the slice it is in: numpy's ``log1p`` is taken element by element)."""
    for i in range(0, y.size, _SLICE):
        ly = y[i : i + _SLICE]
        with np.errstate(invalid="ignore", divide="ignore"):  # y <= -1 (a generic target): NaN
            yield np.log1p(ly[np.isfinite(ly)])


def _month_logs(y: np.ndarray, n_month: int) -> np.ndarray:
    """``np.log1p(y[m])`` with ``m = np.isfinite(y)`` (``n_month`` of them), without a temporary
    of the column's size: the values :func:`_log_ratio` subtracts, computed once for every
    column of the league instead of once per column (0.14 of its 0.31 s at ten million cases)."""
    out = np.empty(n_month)
    at = 0
    for ly in _month_log_slices(y):
        out[at : at + ly.size] = ly
        at += ly.size
    return out


#: Cases per slice where a whole-column temporary is avoided.
_SLICE = 1 << 16


def _percentiles_of_union(
    lows: list[np.ndarray], highs: list[np.ndarray], n: int, qs: tuple[float, ...]
) -> np.ndarray:
    """``np.percentile(values, qs)`` (linear method) of ``n`` values known only through
    ``lows`` and ``highs``: for each part of the values, its ``k`` smallest and ``k`` largest
    (or all of it), with ``k`` larger than any rank the quantiles need from either end. The
    ranks and the interpolation are numpy's (its ``_quantile``: virtual index ``(n - 1) q``,
    ``_lerp``), the order statistics are selected from the kept values.

    >>> rng = np.random.default_rng(3)
    >>> parts = [rng.normal(size=s) for s in (400, 7, 250)]
    >>> low = [np.sort(p)[:20] for p in parts]
    >>> high = [np.sort(p)[-20:] for p in parts]
    >>> got = _percentiles_of_union(low, high, 657, (1, 99))
    >>> got.tobytes() == np.percentile(np.concatenate(parts), [1, 99]).tobytes()
    True
    """
    quantiles = np.true_divide(np.asanyarray(qs), 100)
    virtual = (n - 1) * quantiles
    prev = np.floor(virtual)
    nxt = prev + 1
    above = virtual >= n - 1
    prev[above] = -1
    nxt[above] = -1
    below = virtual < 0
    prev[below] = 0
    nxt[below] = 0
    prev_i = prev.astype(np.intp)
    next_i = nxt.astype(np.intp)
    gamma = np.asanyarray(virtual - prev_i, dtype=virtual.dtype)
    low = np.concatenate(lows)
    high = np.concatenate(highs)
    start = n - high.size  # the rank of the smallest kept high value

    def ranked(r: int, q: float) -> float:
        r = r % n  # -1: the largest
        if q < 50:
            return low[np.argpartition(low, r)[r]] if r < low.size else math.nan
        return high[np.argpartition(high, r - start)[r - start]] if r >= start else math.nan

    a = np.array([ranked(int(r), q) for r, q in zip(prev_i, qs, strict=True)])
    b = np.array([ranked(int(r), q) for r, q in zip(next_i, qs, strict=True)])
    # numpy's _lerp(a, b, gamma)
    diff_b_a = b - a
    out = np.add(a, diff_b_a * gamma)
    np.subtract(b, diff_b_a * (1 - gamma), out=out, where=gamma >= 0.5)
    return out


def _metrics(
    y: np.ndarray,
    p: np.ndarray,
    special: np.ndarray | None,
    exempt: np.ndarray | None,
    oracle: np.ndarray | None,
) -> dict[str, Any]:
    """Every metric of one prediction column: the sums of the per-case terms of
    :func:`~sentencing_cli.report.metrics.case_terms` over the whole column, in one compiled
    pass without per-term arrays (the bits of ``np.bincount`` of the terms)."""
    from sentencing_cli.report._sums import case_sums  # numba, loaded on first use

    names = list(SUMS if oracle is not None else SUMS[:-2])
    out = np.zeros((1, len(names), 1))
    case_sums(y, p, special, exempt, oracle, None, out, WITHIN, CAIL_THRESHOLDS)
    return metrics_of_sums(names, out[0, :, 0])


def _type_masks(path: Path, n_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """``(special, exempt)`` per case from the ``sentence_type`` column, read batch by batch as
    an Arrow dictionary (one comparison per distinct type, not per case): life or death, and
    exemption."""
    import pyarrow as pa
    import pyarrow.compute as pc

    special = np.empty(n_rows, dtype=bool)
    exempt = np.empty(n_rows, dtype=bool)
    pf = pq.ParquetFile(path, read_dictionary=["sentence_type"], pre_buffer=False)
    at = 0
    for rb in pf.iter_batches(batch_size=1 << 17, columns=["sentence_type"], use_threads=False):
        col = rb.column(0)
        if not pa.types.is_dictionary(col.type):
            col = col.dictionary_encode()
        values = col.dictionary.to_pylist()
        idx = pc.fill_null(col.indices, len(values)).to_numpy(zero_copy_only=False)
        values.append(None)  # a missing type: neither
        n = idx.size
        special[at : at + n] = np.array([v in SPECIAL_TYPES for v in values])[idx]
        exempt[at : at + n] = np.array([v == "exempt" for v in values])[idx]
        at += n
    if at != n_rows:
        raise ValueError(f"sentence_type: {at} rows, expected {n_rows}")
    return special, exempt


_LEARNERS = {n for n in ALGORITHMS if n not in ("mean", "median", "group_median", *NOT_ONLINE)}


def _key(value: float) -> float:
    return value if value is not None and math.isfinite(value) else math.inf


def _f(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def league_markdown(league: League, unit: str = "months", group: str | None = "tier") -> list[str]:
    """The league's Markdown section (the report's first table), as lines; ``unit`` is the
    target's unit and ``group`` what ``group_median`` groups by (a generic table's declared
    column; None: no group_median)."""
    has_regret = any("average_regret" in r for r in league.rows)
    present = {r["name"] for r in league.rows}
    said = []  # the references in this league, in a default run's words
    past = [name for name in ("mean", "median") if name in present]
    if past:
        said.append(f" {' and '.join(past)} of the past targets,")
    if "group_median" in present:
        said.append(f" group_median (past cases of the same {group}),")
    if "hindsight_ols" in present:
        said.append(
            " hindsight_ols (one least-squares fit on the whole table: not an online predictor,"
            " the ceiling a linear model could reach),"
        )
    if said:
        references = " References:" + "".join(said)[:-1] + "."
    else:
        references = (
            " No references in this run (replayed with --no-references): nothing here says"
            " whether the adaptive rules beat the running mean or median of past targets."
        )
    header = ["rank", "algorithm", "criterion", "MAE", "RMSE", "log-ratio", f"bias ({unit})",
              "CAIL2018", "within 10%", "within 20%", "within 30%"]  # fmt: skip
    if has_regret:
        header.append("regret vs oracle")
    out = [
        "## League table",
        "",
        "Every algorithm and reference on the same cases, ranked by the paper's criterion"
        " (1/T) sum |y - y_hat| / y (lower is better). The criterion rewards under-prediction"
        " (predicting 0 scores exactly 1), so read it with the bias and the log-ratio error"
        f" mean |log((y_hat + 1) / (y + 1))|.{references}",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---:", "---", *["---:"] * (len(header) - 2)]) + "|",
    ]
    for r in league.rows:
        name = r["name"] + (f" ({NOTES[r['name']]})" if r["name"] in NOTES else "")
        cells = [str(r["rank"]), name, _f(r["criterion"]), _f(r["mae_months"], 3),
                 _f(r["rmse_months"], 3), _f(r["log_ratio_error"]), _f(r["bias_months"], 3),
                 _f(r["cail_term_score"]), _f(r["within_10pct"]), _f(r["within_20pct"]),
                 _f(r["within_30pct"])]  # fmt: skip
        if has_regret:
            cells.append(_f(r.get("average_regret"), 3))
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    if league.comparisons:
        any_c = next(iter(league.comparisons.values()))
        out += [
            "### Paired comparison with the proposed rule",
            "",
            "Difference in the criterion, other minus proposed (negative: the other is better),"
            " on the per-case errors |y - y_hat| / y of the same cases: Diebold-Mariano statistic"
            f" with a Newey-West (HAC) variance ({any_c['hac_lags']} lags), two-sided p-value, and"
            f" a moving-block bootstrap {round(100 * any_c['level'])}% interval"
            f" (blocks of {any_c['block_length']} consecutive cases, {any_c['reps']} resamples).",
            "",
            "| algorithm | difference | 95% interval | DM | p-value | verdict |",
            "|---|---:|---:|---:|---:|---|",
        ]
        for r in league.rows:
            c = league.comparisons.get(r["name"])
            if c is None:
                continue
            if not c["significant"]:
                verdict = "not significant at 5%"
            else:
                verdict = (
                    "better than proposed" if c["mean_difference"] < 0 else "worse than proposed"
                )
            out.append(
                f"| {r['name']} | {_f(c['mean_difference'])} |"
                f" [{_f(c['ci_low'])}, {_f(c['ci_high'])}] | {_f(c['dm_statistic'], 2)} |"
                f" {_pval(c['p_value'])} | {verdict} |"
            )
        out.append("")
    return out


def _pval(p: float) -> str:
    if p is None or not math.isfinite(p):
        return "-"
    return "< 0.0001" if p < 1e-4 else f"{p:.4f}"


# ------------------------------------------------------------------------------ files
#: The league's figures (PNG and SVG each) and table, relative to the report folder.
FIGURES = {
    "league_running_criterion": "Running criterion of every algorithm and reference",
    "predicted_vs_actual": "Predicted against actual, the two best online predictors",
    "error_distribution": "Distribution of errors",
}
TABLE = "tables/league.csv"


def league_outputs() -> list[str]:
    """The files :func:`write_league` writes."""
    return [*(f"figures/{f}.{ext}" for f in FIGURES for ext in ("png", "svg")), TABLE]


def write_league(league: League, folder: Path) -> dict[str, Path]:
    """Write the league's figures and CSV table into ``folder``; return the PNG paths."""
    import csv
    import io

    from sentencing_cli.io.atomic import write_text
    from sentencing_cli.report.figure_pool import FigureJob, draw  # (drawn in its workers)

    data = league.figures
    assert data is not None, "a league without its figures' data"
    figdir = folder / "figures"
    made: dict[str, Path] = {}
    fig = FigureJob("figures.running_criterion_figure", "league_running_criterion",
        (data.curves,), {"title": "Running criterion: every algorithm and reference"}
    )  # fmt: skip
    made["league_running_criterion"] = draw(fig, figdir)[0]
    fig = FigureJob("figures.predicted_actual_figure", "predicted_vs_actual",
        (data.hexbins, data.hexbin_extent, HEXBIN_GRIDSIZE, data.any_month)
    )  # fmt: skip
    made["predicted_vs_actual"] = draw(fig, figdir)[0]
    fig = FigureJob("figures.error_distribution_figure", "error_distribution",
        (data.error_counts, data.error_edges, data.any_month)
    )  # fmt: skip
    made["error_distribution"] = draw(fig, figdir)[0]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    keys = [k for k in league.rows[0] if k not in ("name", "rank")] if league.rows else []
    cmp_keys = ["mean_difference", "ci_low", "ci_high", "dm_statistic", "p_value"]
    w.writerow(["rank", "name", *keys, *(f"vs_proposed_{k}" for k in cmp_keys)])
    for r in league.rows:
        c = league.comparisons.get(r["name"], {})
        w.writerow([r["rank"], r["name"], *(_cell(r.get(k)) for k in keys),
                    *(_cell(c.get(k)) for k in cmp_keys)])  # fmt: skip
    (folder / "tables").mkdir(parents=True, exist_ok=True)
    write_text(folder / TABLE, buf.getvalue(), force=True)
    return made


def _cell(v: Any) -> Any:
    from sentencing_cli.io.jsonio import clean_float

    if v is None:
        return ""
    if isinstance(v, bool):
        return v
    if isinstance(v, float):
        c = clean_float(v)
        return "" if c is None else repr(c)
    return v


def league_figures_markdown() -> list[str]:
    """Markdown image lines of the league's figures."""
    out = []
    for stem, title in FIGURES.items():
        out += [f"![{title}](figures/{stem}.png)", ""]
    return out


def league_html(
    league: League, figs: dict[str, Path], unit: str = "months", group: str | None = "tier"
) -> list[str]:
    """The league's section of ``report.html``: its tables (from the Markdown) and figures."""
    import base64
    import html

    parts = []
    for line in league_markdown(league, unit, group):
        if line.startswith("## "):
            parts.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("### "):
            parts.append(f"<h3>{html.escape(line[4:])}</h3>")
        elif line.startswith("|---") or line.startswith("|:"):
            continue
        elif line.startswith("| "):
            cells = [c.strip() for c in line.strip("|").split("|")]
            tag = "td"
            if not (parts and parts[-1].startswith("<tr")):
                parts.append("<table>")
                tag = "th"
            parts.append(
                "<tr>" + "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in cells) + "</tr>"
            )
        else:
            if parts and parts[-1].startswith("<tr"):
                parts.append("</table>")
            if line:
                parts.append(f"<p>{html.escape(line)}</p>")
    if parts and parts[-1].startswith("<tr"):
        parts.append("</table>")
    for stem, title in FIGURES.items():
        b64 = base64.b64encode(figs[stem].read_bytes()).decode("ascii")
        parts.append(
            f'<figure><img alt="{html.escape(title)}" src="data:image/png;base64,{b64}">'
            f"<figcaption>{html.escape(title)}</figcaption></figure>"
        )
    return parts
