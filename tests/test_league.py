"""The league table's statistics against independent computations, and its place in a report."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sentencing_cli.report.league import bias, log_ratio_error
from sentencing_cli.report.significance import block_length, newey_west_lags, paired_comparison


def _newey_west_variance(d: np.ndarray, lags: int) -> float:
    """The Bartlett-kernel long-run variance, written out from Newey and West (1987):
    gamma_0 + 2 sum_{j=1..L} (1 - j / (L + 1)) gamma_j, gamma_j = (1/T) sum (d_t - m)(d_{t-j} - m).
    """
    T = d.size
    u = d - d.mean()
    s = float(u @ u) / T
    for j in range(1, lags + 1):
        s += 2.0 * (1.0 - j / (lags + 1.0)) * float(u[j:] @ u[:-j]) / T
    return s


def test_dm_statistic_equals_the_newey_west_formula_written_out() -> None:
    rng = np.random.default_rng(11)
    # an AR(1) loss differential with a small positive mean: serial dependence matters
    e = rng.normal(size=2000)
    d = np.empty(2000)
    d[0] = e[0]
    for t in range(1, 2000):
        d[t] = 0.6 * d[t - 1] + e[t]
    d += 0.1
    base = rng.uniform(size=2000)
    out = paired_comparison(base + d, base, reps=99)
    lags = newey_west_lags(2000)
    dm = d.mean() / math.sqrt(_newey_west_variance(d, lags) / 2000)
    assert out["hac_lags"] == lags == 7  # floor(4 * 20^(2/9)) = floor(7.78)
    assert out["dm_statistic"] == pytest.approx(dm, rel=1e-10)
    assert out["p_value"] == pytest.approx(math.erfc(abs(dm) / math.sqrt(2.0)), rel=1e-9)
    assert out["mean_difference"] == pytest.approx(d.mean(), rel=1e-12)


def test_block_bootstrap_interval_on_iid_data_is_close_to_the_normal_one() -> None:
    rng = np.random.default_rng(12)
    d = rng.normal(0.05, 1.0, 3000)
    out = paired_comparison(d, np.zeros(3000), reps=999)
    half = 1.959963984540054 * d.std(ddof=0) / math.sqrt(3000)
    assert out["ci_low"] == pytest.approx(d.mean() - half, abs=0.25 * half)
    assert out["ci_high"] == pytest.approx(d.mean() + half, abs=0.25 * half)
    assert out["block_length"] == block_length(3000) == 15  # ceil(3000^(1/3)) = ceil(14.42)


def test_identical_predictors_are_not_significantly_different() -> None:
    e = np.random.default_rng(0).uniform(size=100)
    out = paired_comparison(e, e.copy(), reps=99)
    assert out["p_value"] == 1.0
    assert out["significant"] is False
    nan = paired_comparison(np.array([np.nan, 1.0]), np.array([1.0, np.nan]))
    assert nan["n"] == 0
    assert math.isnan(nan["p_value"])


def test_log_ratio_and_bias_by_hand() -> None:
    y = np.array([9.0, 19.0, np.nan])
    pred = np.array([19.0, -5.0, 3.0])
    # |log(20/10)| and |log(1/20)| (the negative prediction counts as 0 months)
    assert log_ratio_error(y, pred) == pytest.approx((math.log(2.0) + math.log(20.0)) / 2)
    assert bias(y, pred) == pytest.approx((10.0 - 24.0) / 2)


def test_criterion_best_constant_is_below_the_median() -> None:
    # the criterion's best constant is the weighted median of y with weights 1/y (docs/engine.md)
    y = np.array([2.0, 4.0, 8.0, 16.0, 32.0])
    grid = np.linspace(0.0, 40.0, 40001)
    crit = (np.abs(y[None, :] - grid[:, None]) / y).mean(axis=1)
    best = grid[np.argmin(crit)]
    # weights 1/y: 0.5, 0.25, 0.125, 0.0625, 0.03125 (total 0.96875): the first alone exceeds
    # half the total, so the weighted median (the slope sum sign(c - y) / y changes sign) is 2
    assert best == pytest.approx(2.0, abs=1e-3)
    assert best < np.median(y)


def test_log_ratio_of_targets_at_or_below_minus_one_is_nan_without_a_warning() -> None:
    """A generic table's target may be -1 or less (a net change, a balance): log(y + 1) is
    undefined there, the error is NaN, and no RuntimeWarning reaches the terminal."""
    import warnings

    from sentencing_cli.report.league import _log_ratio

    y = np.array([3.0, -2.0, np.nan, -1.0, 0.5])
    pred = np.array([1.0, 2.0, 5.0, 0.0, 0.5])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        whole = log_ratio_error(y, pred)
        sliced = _log_ratio(pred, y, int(np.isfinite(y).sum()), np.empty(y.size))
    assert math.isnan(whole)
    assert math.isnan(sliced)
    # one valid case alone: |log(2 / 4)| = log 2, by hand
    assert log_ratio_error(np.array([3.0]), np.array([1.0])) == pytest.approx(math.log(2.0))


def _row(name: str, rank: int) -> dict[str, object]:
    keys = ("criterion", "mae_months", "rmse_months", "log_ratio_error", "bias_months",
            "cail_term_score", "within_10pct", "within_20pct", "within_30pct")  # fmt: skip
    return {"name": name, "rank": rank, "online": True, **dict.fromkeys(keys, 0.5)}


def test_the_league_names_only_the_references_it_holds() -> None:
    """A replay with --no-references said "References: mean and median of the past targets,
    ..." above a table holding none of them."""
    from sentencing_cli.report.league import League, league_markdown

    default = ["proposed", "classical", "mean", "median", "group_median", "hindsight_ols"]
    text = league_markdown(League([_row(n, i + 1) for i, n in enumerate(default)], {}))[2]
    assert text.endswith(
        " References: mean and median of the past targets, group_median (past cases of the same"
        " tier), hindsight_ols (one least-squares fit on the whole table: not an online"
        " predictor, the ceiling a linear model could reach)."
    )
    none = league_markdown(League([_row("proposed", 1), _row("classical", 2)], {}))[2]
    assert "References:" not in none
    assert none.endswith(
        " No references in this run (replayed with --no-references): nothing here says whether"
        " the adaptive rules beat the running mean or median of past targets."
    )
    some = league_markdown(League([_row("proposed", 1), _row("median", 2)], {}), group=None)[2]
    assert some.endswith(" References: median of the past targets.")
