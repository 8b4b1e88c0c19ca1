"""Accuracy metrics for sentence predictions, as used in the paper and in the field.

All terms are in months. ``y`` is the imposed term (NaN where the case has no month term: life,
death, exemption or a missing value); ``pred`` the prediction made *before* the case was learned
from. A case is *scored* by the paper's criterion when ``y > 0``.

* The paper's criterion (Liu, Zheng, Liu and Guo, Section 4.1, equation (37)):
  ``(1/T) sum_k |y_{k+1} - y_hat_{k+1}| / y_{k+1}`` over the ``T`` cases with ``y > 0``.
* MAE and RMSE in months, over the cases with a month term.
* The share of scored cases predicted within 10%, 20% and 30% (``|y - y_hat| / y <= tol``).
* The CAIL2018 term-of-penalty score (``thunlp/CAIL2018``, ``judger/judger.py``):
  ``v = |log(y + 1) - log(y_hat + 1)|``; a case scores 1.0 if ``v <= 0.2``, 0.8 if ``<= 0.4``,
  0.6 if ``<= 0.6``, 0.4 if ``<= 0.8``, 0.2 if ``<= 1.0``, else 0; a life or death sentence scores
  1 only on an exact match (a prediction in months never is one, so it scores 0); an exemption is
  a term of 0 months, as in CAIL2018. The task score is the mean over every case with a known
  outcome. Negative predictions (possible with an unsaturated linear model) count as 0 months.
* The paper's average regret against the optimal predictor (Section 4.2):
  ``(1/T) sum_k (f(phi_k, theta*) - f(phi_k, theta_k))^2``, where the input carries the oracle.

The array functions compute one number from whole arrays; :class:`Accumulator` computes the same
numbers (per group, e.g. by year) from a stream of batches, so that a report on ten million cases
never holds them all; :class:`RunningCurve` records the running criterion
``(1/k) sum_{i<=k} |y_i - y_hat_i| / y_i`` at evenly spaced ``k``.

>>> import numpy as np
>>> y = np.array([10.0, 20.0, np.nan, 40.0])
>>> pred = np.array([12.0, 20.0, 5.0, 30.0])
>>> round(criterion(y, pred), 6)  # (0.2 + 0 + 0.25) / 3
0.15
>>> float(mae(y, pred)), float(within_share(y, pred, 0.2))
(4.0, 0.6666666666666666)
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "CAIL_THRESHOLDS",
    "READ_BATCH",
    "SPECIAL_TYPES",
    "SUMS",
    "WITHIN",
    "Accumulator",
    "GroupSums",
    "RunningCurve",
    "average_regret",
    "cail_scores_masked",
    "cail_term_scores",
    "case_terms",
    "criterion",
    "mae",
    "metrics_of_sums",
    "relative_errors",
    "rmse",
    "running_criterion",
    "within_share",
]

#: CAIL2018: the score of a case whose log-distance ``v`` is at most each threshold.
CAIL_THRESHOLDS: tuple[tuple[float, float], ...] = (
    (0.2, 1.0),
    (0.4, 0.8),
    (0.6, 0.6),
    (0.8, 0.4),
    (1.0, 0.2),
)
#: Sentence types scored by exact match only in CAIL2018.
SPECIAL_TYPES: frozenset[str] = frozenset({"life", "death"})
#: Tolerances of the "share within" metrics.
WITHIN: tuple[float, ...] = (0.1, 0.2, 0.3)
#: Cases summed at a time by the report (and by a sweep's cells, so that both give the same bits).
READ_BATCH = 65_536


def _f(a: Any) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


def relative_errors(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """``|y - y_hat| / y`` for the scored cases (``y > 0``), in order.

    >>> relative_errors(np.array([10.0, 0.0, np.nan, 4.0]), np.array([5.0, 1.0, 1.0, 5.0]))
    array([0.5 , 0.25])
    """
    y, pred = _f(y), _f(pred)
    scored = y > 0  # NaN > 0 is False
    # |y_{k+1} - y_hat_{k+1}| / y_{k+1}   (paper, equation (37))
    return np.abs(y[scored] - pred[scored]) / y[scored]


def criterion(y: np.ndarray, pred: np.ndarray) -> float:
    """The paper's criterion ``(1/T) sum |y - y_hat| / y`` over cases with ``y > 0`` (NaN if none).

    >>> criterion(np.array([10.0, 20.0]), np.array([11.0, 18.0]))
    0.1
    """
    rel = relative_errors(y, pred)
    return float(rel.mean()) if rel.size else math.nan


def running_criterion(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """``(1/k) sum_{i<=k} |y_i - y_hat_i| / y_i`` for ``k = 1..T`` over the scored cases.

    >>> running_criterion(np.array([10.0, 20.0, 10.0]), np.array([11.0, 20.0, 13.0])).round(4)
    array([0.1   , 0.05  , 0.1333])
    """
    rel = relative_errors(y, pred)
    return np.cumsum(rel) / np.arange(1, rel.size + 1)


def mae(y: np.ndarray, pred: np.ndarray) -> float:
    """Mean absolute error in months over the cases with a month term (finite ``y``)."""
    y, pred = _f(y), _f(pred)
    m = np.isfinite(y)
    return float(np.abs(y[m] - pred[m]).mean()) if m.any() else math.nan


def rmse(y: np.ndarray, pred: np.ndarray) -> float:
    """Root mean squared error in months over the cases with a month term.

    >>> rmse(np.array([1.0, 3.0, np.nan]), np.array([2.0, 2.0, 0.0]))
    1.0
    """
    y, pred = _f(y), _f(pred)
    m = np.isfinite(y)
    return float(np.sqrt(((y[m] - pred[m]) ** 2).mean())) if m.any() else math.nan


def within_share(y: np.ndarray, pred: np.ndarray, tol: float) -> float:
    """Share of scored cases with ``|y - y_hat| / y <= tol``."""
    rel = relative_errors(y, pred)
    return float((rel <= tol).mean()) if rel.size else math.nan


def _cail_from_v(v: np.ndarray) -> np.ndarray:
    score = np.zeros(v.shape)
    for threshold, value in reversed(CAIL_THRESHOLDS):  # smallest threshold written last wins
        score[v <= threshold] = value
    return score


def cail_term_scores(
    y: np.ndarray, pred: np.ndarray, sentence_type: Sequence[Any] | np.ndarray | None = None
) -> np.ndarray:
    """Per-case CAIL2018 term-of-penalty scores (NaN where the outcome is unknown).

    Args:
        y: imposed term in months (NaN where none).
        pred: predicted term in months (negative values count as 0).
        sentence_type: per case; ``life``/``death`` score 0 (a prediction in months is never an
            exact match), ``exempt`` is a term of 0 months. ``None``: every case is a month term.

    >>> y = np.array([10.0, 10.0, 10.0, np.nan, np.nan])
    >>> pred = np.array([10.0, 13.0, 30.0, 4.0, 0.4])
    >>> cail_term_scores(y, pred, ["fixed_term"] * 3 + ["life", "exempt"]).tolist()
    [1.0, 0.8, 0.0, 0.0, 0.8]
    """
    special = exempt = None
    if sentence_type is not None:
        st = np.asarray(sentence_type, dtype=object)
        special = np.isin(st, list(SPECIAL_TYPES))
        exempt = st == "exempt"
    return cail_scores_masked(y, pred, special, exempt)


def cail_scores_masked(
    y: np.ndarray, pred: np.ndarray, special: np.ndarray | None, exempt: np.ndarray | None
) -> np.ndarray:
    """:func:`cail_term_scores` with the sentence types given as two boolean masks: ``special``
    (life or death: exact match only) and ``exempt`` (a term of 0 months); None: no such case.

    >>> cail_scores_masked(np.array([np.nan]), np.array([0.4]), None, np.array([True])).tolist()
    [0.8]
    """
    y, pred = _f(y).copy(), np.maximum(_f(pred), 0.0)
    if exempt is not None:
        y[exempt & ~np.isfinite(y)] = 0.0  # exemption = 0 months (CAIL2018)
    known = np.isfinite(y)
    # v = |log(y + 1) - log(y_hat + 1)|   (CAIL2018 judger)
    v = np.abs(np.log1p(np.where(known, y, 0.0)) - np.log1p(pred))
    out = np.where(known, _cail_from_v(v), np.nan)
    if special is not None:
        out[special] = 0.0
    return out


def average_regret(pred: np.ndarray, oracle: np.ndarray) -> float:
    """The paper's average regret ``(1/T) sum (f(phi, theta*) - f(phi, theta_k))^2`` (Section 4.2).

    >>> average_regret(np.array([1.0, 2.0]), np.array([1.0, 4.0]))
    2.0
    """
    pred, oracle = _f(pred), _f(oracle)
    m = np.isfinite(oracle)
    return float(((oracle[m] - pred[m]) ** 2).mean()) if m.any() else math.nan


# ------------------------------------------------------------------------------ streaming
#: The per-case terms whose sums give every metric, in the order the compiled pass adds them.
SUMS: tuple[str, ...] = (
    "n_cases",
    "n_month_term",
    "n_scored",
    "sum_rel",
    "sum_abs",
    "sum_sq",
    "n_cail",
    "sum_cail",
    "within_10",
    "within_20",
    "within_30",
    "n_oracle",
    "sum_regret",
)


def case_terms(
    y: np.ndarray,
    pred: np.ndarray,
    cail: np.ndarray,
    oracle: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The per-case terms whose group sums give every metric (see :data:`SUMS`).

    ``cail`` is the per-case CAIL2018 score (:func:`cail_scores_masked`). Computed once per
    prediction column and batch, then summed for each grouping (:class:`GroupSums`).

    >>> t = case_terms(np.array([10.0, np.nan]), np.array([12.0, 3.0]), np.array([0.8, np.nan]))
    >>> t["sum_rel"].tolist(), t["n_month_term"].tolist(), t["n_cail"].tolist()
    ([0.2, 0.0], [1.0, 0.0], [1.0, 0.0])
    """
    y, pred = _f(y), _f(pred)
    month = np.isfinite(y)
    scored = y > 0
    ys = np.where(scored, y, 1.0)
    rel = np.where(scored, np.abs(y - pred) / ys, 0.0)  # |y - y_hat| / y  (paper)
    err = np.where(month, y - pred, 0.0)
    terms = {
        "n_cases": np.ones(y.size),
        "n_month_term": month.astype(float),
        "n_scored": scored.astype(float),
        "sum_rel": rel,
        "sum_abs": np.abs(err),
        "sum_sq": err**2,
        "n_cail": np.isfinite(cail).astype(float),
        "sum_cail": np.nan_to_num(cail, nan=0.0),
    }
    for tol in WITHIN:
        terms[f"within_{round(tol * 100)}"] = (scored & (rel <= tol)).astype(float)
    if oracle is not None:
        o = _f(oracle)
        has = np.isfinite(o)
        terms["n_oracle"] = has.astype(float)
        terms["sum_regret"] = np.where(has, (o - pred) ** 2, 0.0)
    return terms


class GroupSums:
    """Running sums of :func:`case_terms` per group, the groups given as integer ids.

    :meth:`add` takes one batch's ids (``0 <= id < n_groups``) and terms; the sums grow as new
    groups appear. Each batch adds ``np.bincount`` of its terms, so the result does not depend
    on how the ids are numbered.

    >>> g = GroupSums()
    >>> g.add(np.array([0, 1, 0]), 2, {"n_cases": np.ones(3)})
    >>> g.sums["n_cases"].tolist()
    [2.0, 1.0]
    """

    def __init__(self) -> None:
        self.sums: dict[str, np.ndarray] = {name: np.zeros(0) for name in SUMS}

    def add(self, ids: np.ndarray, n_groups: int, terms: dict[str, np.ndarray]) -> None:
        """Add one batch: a group id and the terms per case."""
        for name, arr in self.sums.items():
            if arr.size < n_groups:
                self.sums[name] = np.concatenate([arr, np.zeros(n_groups - arr.size)])
        names = list(terms)
        self.add_stacked(ids, n_groups, names, np.stack([_f(terms[k]) for k in names]))

    def add_stacked(
        self, ids: np.ndarray, n_groups: int, names: list[str], weights: np.ndarray
    ) -> None:
        """:meth:`add` with the terms stacked as the rows of ``weights``, named by ``names``."""
        for name, arr in self.sums.items():
            if arr.size < n_groups:
                self.sums[name] = np.concatenate([arr, np.zeros(n_groups - arr.size)])
        batch = _bincounts(ids, n_groups, weights)
        for j, name in enumerate(names):
            self.sums[name] += batch[j]

    def add_sums(self, names: list[str], batch: np.ndarray) -> None:
        """Add one batch's sums per group (row ``j`` of ``batch``: the sums of ``names[j]``, one
        column per group id), as :meth:`add_stacked` adds its ``np.bincount``."""
        n_groups = batch.shape[1]
        for name, arr in self.sums.items():
            if arr.size < n_groups:
                self.sums[name] = np.concatenate([arr, np.zeros(n_groups - arr.size)])
        for j, name in enumerate(names):
            self.sums[name][:n_groups] += batch[j]

    def result(self, j: int) -> dict[str, float | int | None]:
        """The metrics of group ``j`` (NaN where the group has no case to compute one on)."""
        s = self.sums

        def ratio(num: str, den: str) -> float:
            return float(s[num][j] / s[den][j]) if s[den][j] > 0 else math.nan

        row: dict[str, float | int | None] = {
            "n_cases": int(s["n_cases"][j]),
            "n_month_term": int(s["n_month_term"][j]),
            "n_scored": int(s["n_scored"][j]),
            "criterion": ratio("sum_rel", "n_scored"),
            "mae_months": ratio("sum_abs", "n_month_term"),
            "rmse_months": math.sqrt(ratio("sum_sq", "n_month_term")),
            "cail_term_score": ratio("sum_cail", "n_cail"),
            "n_cail": int(s["n_cail"][j]),
        }
        for tol in WITHIN:
            pct = round(tol * 100)
            row[f"within_{pct}pct"] = ratio(f"within_{pct}", "n_scored")
        if s["n_oracle"][j] > 0:
            row["average_regret"] = ratio("sum_regret", "n_oracle")
        return row


def metrics_of_sums(names: Sequence[str], sums: np.ndarray) -> dict[str, float | int | None]:
    """The metrics (:meth:`GroupSums.result`) of one group whose sums of the terms ``names``
    are ``sums`` (one each, in that order; the terms not named count as 0).

    >>> m = metrics_of_sums(["n_cases", "n_scored", "sum_rel"], np.array([3.0, 2.0, 0.5]))
    >>> m["n_cases"], m["criterion"]  # 0.5 / 2
    (3, 0.25)
    """
    out = GroupSums()
    out.add_sums(list(names), np.asarray(sums, dtype=np.float64).reshape(-1, 1))
    return out.result(0)


def _bincounts(ids: np.ndarray, n_groups: int, weights: np.ndarray) -> np.ndarray:
    """``np.bincount(ids, weights=w, minlength=n_groups)`` for every row ``w`` of ``weights``,
    in one compiled pass (the same additions in the same order, so the same bits)."""
    from sentencing_cli.report._sums import bincounts  # numba, loaded on first use

    return bincounts(np.ascontiguousarray(ids, dtype=np.int64), n_groups, weights)


class Accumulator:
    """Streaming sums of every metric for one prediction column, per group.

    Call :meth:`add` once per batch with a group key per case (use one constant key for the
    overall figures); :meth:`result` gives the metrics of each group, identical (up to float
    summation order) to the array functions above on the concatenated batches.

    >>> acc = Accumulator()
    >>> acc.add(["a", "a", "b"], np.array([10.0, 20.0, 5.0]), np.array([11.0, 20.0, 4.0]))
    >>> acc.add(["b"], np.array([np.nan]), np.array([3.0]), sentence_type=["life"])
    >>> r = acc.result()
    >>> r["a"]["criterion"], r["b"]["n_cases"], r["b"]["cail_term_score"]
    (0.05, 2, 0.5)
    """

    def __init__(self) -> None:
        self._index: dict[Hashable, int] = {}
        self._sums = GroupSums()

    def _ids(self, keys: Sequence[Hashable] | np.ndarray) -> tuple[np.ndarray, int]:
        import pandas as pd  # its hash-based factorize of any keys; loaded on first use

        codes, uniques = pd.factorize(np.asarray(keys, dtype=object), use_na_sentinel=False)
        lookup = np.empty(len(uniques), dtype=np.int64)
        for i, key in enumerate(uniques.tolist()):
            j = self._index.get(key)
            if j is None:
                j = self._index[key] = len(self._index)
            lookup[i] = j
        return lookup[codes], len(self._index)

    def add(
        self,
        keys: Sequence[Hashable] | np.ndarray,
        y: np.ndarray,
        pred: np.ndarray,
        *,
        sentence_type: Sequence[Any] | np.ndarray | None = None,
        oracle: np.ndarray | None = None,
    ) -> None:
        """Add one batch: a group key, ``y`` and the prediction per case."""
        ids, n = self._ids(keys)
        cail = cail_term_scores(y, pred, sentence_type)
        self._sums.add(ids, n, case_terms(y, pred, cail, oracle))

    def keys(self) -> list[Hashable]:
        """Group keys in order of first appearance."""
        return list(self._index)

    def result(self) -> dict[Hashable, dict[str, float | int | None]]:
        """The metrics of each group (NaN where a group has no case to compute one on)."""
        return {key: self._sums.result(j) for key, j in self._index.items()}


class RunningCurve:
    """The running criterion ``(1/k) sum_{i<=k} |y_i - y_hat_i| / y_i``, sampled every ``stride``
    scored cases (and at the last one), from a stream of batches.

    >>> curve = RunningCurve(stride=2)
    >>> curve.add(np.array([10.0, 20.0, 10.0]), np.array([11.0, 20.0, 13.0]))
    >>> k, value = curve.points()
    >>> k.tolist(), value.round(4).tolist()
    ([2, 3], [0.05, 0.1333])
    """

    def __init__(self, stride: int = 1) -> None:
        self.stride = max(1, int(stride))
        self._n = 0
        self._sum = 0.0
        self._k: list[int] = []
        self._v: list[float] = []

    def add(self, y: np.ndarray, pred: np.ndarray) -> None:
        """Add one batch in replay order."""
        rel = relative_errors(y, pred)
        if not rel.size:
            return
        cum = self._sum + np.cumsum(rel)
        ks = self._n + np.arange(1, rel.size + 1)
        take = ks % self.stride == 0
        self._k.extend(ks[take].tolist())
        self._v.extend((cum[take] / ks[take]).tolist())
        self._n = int(ks[-1])
        self._sum = float(cum[-1])

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """``(k, running criterion at k)``, always including the last scored case."""
        k, v = list(self._k), list(self._v)
        if self._n and (not k or k[-1] != self._n):
            k.append(self._n)
            v.append(self._sum / self._n)
        return np.array(k, dtype=np.int64), np.array(v)
