"""Metrics: hand-computed values, the CAIL2018 rule, streaming sums equal to array functions."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sentencing_cli.io.jsonio import clean_float
from sentencing_cli.report import metrics as mt


def test_criterion_is_mean_relative_error_over_positive_terms() -> None:
    y = np.array([10.0, 0.0, np.nan, 40.0, 5.0])
    pred = np.array([15.0, 3.0, 7.0, 30.0, 5.0])
    # (0.5 + 0.25 + 0) / 3; y = 0 and NaN are not scored
    assert mt.criterion(y, pred) == pytest.approx(0.25, abs=1e-15)
    assert mt.relative_errors(y, pred).tolist() == [0.5, 0.25, 0.0]
    assert math.isnan(mt.criterion(np.array([np.nan, 0.0]), np.array([1.0, 1.0])))


def test_running_criterion_by_hand() -> None:
    # relative errors 0.5, (y = 0 not scored), 0.25, 0: running means 0.5, 0.375, 0.25
    got = mt.running_criterion(np.array([10.0, 0.0, 4.0, 2.0]), np.array([5.0, 1.0, 5.0, 2.0]))
    np.testing.assert_allclose(got, [0.5, 0.375, 0.25], rtol=1e-15)


def test_running_criterion_last_value_is_criterion() -> None:
    # consistency of two functions, each checked by hand above
    rng = np.random.default_rng(1)
    y = rng.uniform(1, 50, 300)
    pred = y + rng.normal(0, 5, 300)
    run = mt.running_criterion(y, pred)
    assert run[0] == pytest.approx(abs(y[0] - pred[0]) / y[0])
    assert run[-1] == pytest.approx(mt.criterion(y, pred), rel=1e-12)


def test_mae_rmse_over_month_terms_including_zero() -> None:
    y = np.array([0.0, 4.0, np.nan])
    pred = np.array([1.0, 1.0, 100.0])
    assert mt.mae(y, pred) == 2.0
    assert mt.rmse(y, pred) == pytest.approx(math.sqrt(5.0))


def test_within_share_is_inclusive() -> None:
    y = np.array([10.0, 10.0, 10.0, 10.0])
    # relative errors 1/10, 2/10, 3/10, 4/10: each division rounds to the same float as the
    # literal 0.1, 0.2, 0.3, 0.4, so "within tol" includes the case exactly at tol
    pred = np.array([11.0, 12.0, 13.0, 6.0])
    assert mt.relative_errors(y, pred).tolist() == [0.1, 0.2, 0.3, 0.4]
    assert mt.within_share(y, pred, 0.1) == 0.25
    assert mt.within_share(y, pred, 0.2) == 0.5
    assert mt.within_share(y, pred, 0.3) == 0.75
    assert mt.within_share(y, pred, 0.5) == 1.0
    assert mt.within_share(y, pred, 0.05) == 0.0
    assert math.isnan(mt.within_share(np.array([np.nan]), np.array([1.0]), 0.1))


@pytest.mark.parametrize(
    ("v", "score"),
    [(0.0, 1.0), (0.1999, 1.0), (0.2001, 0.8), (0.3999, 0.8), (0.59, 0.6), (0.7999, 0.4),
     (0.9999, 0.2), (1.0001, 0.0), (3.0, 0.0)],
)  # fmt: skip
def test_cail_thresholds(v: float, score: float) -> None:
    y = 10.0
    pred = math.exp(math.log(y + 1) + v) - 1  # |log(y+1) - log(pred+1)| = v
    got = mt.cail_term_scores(np.array([y]), np.array([pred]))[0]
    assert got == score
    pred_below = math.exp(math.log(y + 1) - v) - 1
    if pred_below >= 0:
        assert mt.cail_term_scores(np.array([y]), np.array([pred_below]))[0] == score


def test_cail_life_death_exact_match_only_and_exempt_is_zero_months() -> None:
    y = np.array([np.nan, np.nan, np.nan, np.nan, 12.0])
    pred = np.array([180.0, 0.0, 0.0, 5.0, -3.0])
    types = ["life", "death", "exempt", "fixed_term", "fixed_term"]
    s = mt.cail_term_scores(y, pred, types)
    assert s[0] == 0.0
    assert s[1] == 0.0
    assert s[2] == 1.0  # exempt = 0 months, predicted 0
    assert math.isnan(s[3])  # unknown outcome: not scored
    assert s[4] == 0.0  # negative prediction counts as 0 months: v = log(13) > 1


def test_average_regret_is_papers_definition() -> None:
    # (1/T) sum (f* - f)^2 over the cases with an oracle: ((1 - 1)^2 + (4 - 2)^2) / 2
    pred = np.array([1.0, 2.0, 3.0])
    oracle = np.array([1.0, 4.0, np.nan])
    assert mt.average_regret(pred, oracle) == 2.0
    # the sign of the error does not matter, its square does: (1 + 9 + 0.25) / 3
    got = mt.average_regret(np.array([2.0, 1.0, 5.5]), np.array([1.0, 4.0, 5.0]))
    assert got == pytest.approx(10.25 / 3, rel=1e-15)
    assert math.isnan(mt.average_regret(np.array([1.0]), np.array([np.nan])))


def test_clean_float() -> None:
    assert clean_float(1 / 3) == 0.333333333333
    assert clean_float(float("inf")) is None
    assert clean_float(None) is None
    assert clean_float(1234.5678, digits=3) == 1230.0
    assert clean_float(-0.000123456789012345) == -0.000123456789012
    assert clean_float(float("-inf")) is None


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 120),
    cuts=st.lists(st.integers(0, 120), max_size=4),
    seed=st.integers(0, 10_000),
)
def test_accumulator_in_batches_equals_array_functions(n: int, cuts: list[int], seed: int) -> None:
    rng = np.random.default_rng(seed)
    y = rng.choice([0.0, 3.0, 12.0, 40.0, np.nan], size=n) + rng.uniform(0, 2, n) * (
        rng.random(n) < 0.5
    )
    types = rng.choice(["fixed_term", "life", "exempt"], size=n).astype(object)
    y[types != "fixed_term"] = np.nan
    pred = rng.normal(10, 8, n)
    oracle = np.where(rng.random(n) < 0.9, rng.normal(10, 3, n), np.nan)
    groups = rng.choice(["a", "b"], size=n).astype(object)
    acc = mt.Accumulator()
    curve = mt.RunningCurve(stride=1)
    bounds = sorted({0, n, *[c for c in cuts if c <= n]})
    for lo, hi in itertools.pairwise(bounds):
        sl = slice(lo, hi)
        acc.add(groups[sl], y[sl], pred[sl], sentence_type=types[sl], oracle=oracle[sl])
        curve.add(y[sl], pred[sl])
    result = acc.result()
    for g in set(groups):
        m = groups == g
        r = result[g]
        assert r["n_cases"] == int(m.sum())
        assert r["n_scored"] == int((y[m] > 0).sum())

        def close(a: float | None, b: float) -> bool:
            if a is None or math.isnan(a):
                return math.isnan(b)
            return a == pytest.approx(b, rel=1e-9)

        assert close(r["criterion"], mt.criterion(y[m], pred[m]))
        assert close(r["mae_months"], mt.mae(y[m], pred[m]))
        assert close(r["rmse_months"], mt.rmse(y[m], pred[m]))
        assert close(r["within_20pct"], mt.within_share(y[m], pred[m], 0.2))
        assert close(
            r["cail_term_score"],
            float(np.nanmean(mt.cail_term_scores(y[m], pred[m], types[m])))
            if np.isfinite(mt.cail_term_scores(y[m], pred[m], types[m])).any()
            else math.nan,
        )
        if np.isfinite(oracle[m]).any():
            assert close(r["average_regret"], mt.average_regret(pred[m], oracle[m]))
    k, v = curve.points()
    want = mt.running_criterion(y, pred)
    assert k.tolist() == list(range(1, want.size + 1))
    np.testing.assert_allclose(v, want, rtol=1e-9)


def test_running_curve_stride_keeps_last_point() -> None:
    y = np.full(10, 10.0)
    pred = np.arange(10.0)
    curve = mt.RunningCurve(stride=4)
    curve.add(y[:3], pred[:3])
    curve.add(y[3:], pred[3:])
    k, v = curve.points()
    assert k.tolist() == [4, 8, 10]
    np.testing.assert_allclose(v, mt.running_criterion(y, pred)[[3, 7, 9]])


def test_no_month_term_gives_nan_everywhere() -> None:
    y = np.array([np.nan, np.nan])
    pred = np.array([1.0, 2.0])
    assert math.isnan(mt.mae(y, pred))
    assert math.isnan(mt.rmse(y, pred))
    assert math.isnan(mt.within_share(y, pred, 0.2))
    assert mt.relative_errors(y, pred).size == 0
    assert mt.running_criterion(y, pred).size == 0


def test_accumulator_by_hand() -> None:
    acc = mt.Accumulator()
    # group a: y = 10, 20, 0 (month term, not scored), NaN (no term); pred = 12, 15, 3, 7
    acc.add(["a"] * 4, np.array([10.0, 20.0, 0.0, np.nan]), np.array([12.0, 15.0, 3.0, 7.0]),
            oracle=np.array([11.0, 20.0, np.nan, np.nan]))  # fmt: skip
    # group b: only a case without a term
    acc.add(["b"], np.array([np.nan]), np.array([4.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # empty groups give NaN without a 0/0 warning
        r = acc.result()
    a = r["a"]
    assert (a["n_cases"], a["n_month_term"], a["n_scored"], a["n_cail"]) == (4, 3, 2, 3)
    assert a["criterion"] == pytest.approx((0.2 + 0.25) / 2, rel=1e-15)
    assert a["mae_months"] == pytest.approx((2 + 5 + 3) / 3, rel=1e-15)
    assert a["rmse_months"] == pytest.approx(math.sqrt((4 + 25 + 9) / 3), rel=1e-15)
    assert (a["within_10pct"], a["within_20pct"], a["within_30pct"]) == (0.0, 0.5, 1.0)
    # (11 - 12)^2 and (20 - 15)^2 over the two cases with an oracle
    assert a["average_regret"] == pytest.approx(13.0, rel=1e-15)
    # CAIL: |log 11 - log 13| = 0.167 -> 1.0; |log 21 - log 16| = 0.272 -> 0.8;
    # |log 1 - log 4| = 1.386 -> 0.0
    assert a["cail_term_score"] == pytest.approx((1.0 + 0.8 + 0.0) / 3, rel=1e-15)
    b = r["b"]
    assert (b["n_cases"], b["n_scored"], b["n_cail"]) == (1, 0, 0)
    assert math.isnan(b["criterion"])
    assert math.isnan(b["mae_months"])
    assert math.isnan(b["cail_term_score"])
    assert "average_regret" not in b
    assert acc.keys() == ["a", "b"]


def test_running_curve_edges() -> None:
    empty = mt.RunningCurve(stride=3)
    empty.add(np.array([np.nan, 0.0]), np.array([1.0, 1.0]))  # nothing scored
    k, v = empty.points()
    assert (k.tolist(), v.tolist()) == ([], [])
    assert mt.RunningCurve(stride=0).stride == 1
    curve = mt.RunningCurve(stride=2)
    curve.add(np.array([10.0, 10.0]), np.array([11.0, 12.0]))  # 0.1, 0.2
    curve.add(np.array([10.0]), np.array([16.0]))  # 0.6
    k, v = curve.points()
    assert k.tolist() == [2, 3]
    np.testing.assert_allclose(v, [0.15, 0.3], rtol=1e-15)


def test_group_sums_grow_with_new_groups() -> None:
    g = mt.GroupSums()
    g.add(np.array([0, 0]), 1, {"n_cases": np.ones(2), "sum_abs": np.array([1.0, 2.0])})
    g.add(np.array([1, 0, 2]), 3, {"n_cases": np.ones(3), "sum_abs": np.array([4.0, 8.0, 16.0])})
    assert g.sums["n_cases"].tolist() == [3.0, 1.0, 1.0]
    assert g.sums["sum_abs"].tolist() == [11.0, 4.0, 16.0]
    assert g.sums["n_scored"].tolist() == [0.0, 0.0, 0.0]  # grown, never added to
    h = mt.GroupSums()
    h.add_stacked(np.array([0]), 1, ["n_cases"], np.ones((1, 1)))
    h.add_stacked(np.array([1, 1]), 2, ["n_cases"], np.ones((1, 2)))
    assert h.sums["n_cases"].tolist() == [1.0, 2.0]
    assert h.sums["sum_rel"].tolist() == [0.0, 0.0]


def test_cail_thresholds_are_inclusive() -> None:
    # y = 0 months and y_hat = expm1(t): v = |log1p(0) - log1p(expm1(t))| = t exactly (checked
    # for these t), so each threshold itself still earns its score (the judger's "<=")
    thresholds = [0.2, 0.4, 0.6, 0.8, 1.0]
    pred = np.array([math.expm1(t) for t in thresholds])
    assert [abs(math.log1p(p)) for p in pred] == thresholds
    got = mt.cail_term_scores(np.zeros(5), pred)
    assert got.tolist() == [1.0, 0.8, 0.6, 0.4, 0.2]


def test_a_missing_group_key_is_a_group_of_its_own() -> None:
    acc = mt.Accumulator()
    acc.add(["a", None, "a", None], np.array([10.0, 10.0, 10.0, 10.0]),
            np.array([11.0, 15.0, 12.0, 17.0]))  # fmt: skip
    r = acc.result()
    first, missing = acc.keys()  # the missing key comes back as NaN (pandas' factorize)
    assert first == "a"
    assert isinstance(missing, float)
    assert math.isnan(missing)
    assert r["a"]["criterion"] == pytest.approx(0.15, rel=1e-15)  # (0.1 + 0.2) / 2
    assert r[missing]["criterion"] == pytest.approx(0.6, rel=1e-15)  # (0.5 + 0.7) / 2


def test_running_curve_default_stride_is_every_case() -> None:
    curve = mt.RunningCurve()
    curve.add(np.array([10.0, 10.0, 10.0]), np.array([11.0, 12.0, 13.0]))
    k, v = curve.points()
    assert k.tolist() == [1, 2, 3]
    np.testing.assert_allclose(v, [0.1, 0.15, 0.2], rtol=1e-15)
