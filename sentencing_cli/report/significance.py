"""Paired comparison of two predictors on the same cases: Diebold-Mariano and a block bootstrap.

For two series of per-case errors ``e_a`` and ``e_b`` on the same cases in replay order (here
the criterion's ``|y - y_hat| / y``), the loss differential is ``d_t = e_a,t - e_b,t`` and its
mean ``dbar`` is the difference in the criterion.

* Diebold-Mariano: ``DM = dbar / sqrt(S / T)`` with ``S`` the Newey-West (Bartlett kernel) HAC
  estimate of the long-run variance of ``d_t``, ``L = floor(4 (T / 100)^(2/9))`` lags (the
  Newey-West 1994 rule of thumb); two-sided p-value from the standard normal. Computed with
  statsmodels' HAC covariance of the mean (OLS of ``d`` on a constant).
* Moving-block bootstrap (``arch.bootstrap.MovingBlockBootstrap``): a 95% percentile interval of
  ``dbar`` from ``reps`` resamples of blocks of ``b = ceil(T^(1/3))`` consecutive cases (so that
  serial dependence within a block is kept), with a fixed seed, so the report is reproducible.

Errors that are NaN in either series (cases not scored) are dropped pairwise.

>>> rng = np.random.default_rng(0)
>>> e_b = rng.uniform(size=400)
>>> out = paired_comparison(e_b + 0.2, e_b + rng.normal(0, 0.01, 400), reps=199)
>>> out["significant"], round(out["mean_difference"], 3), out["block_length"]
(True, 0.2, 8)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["newey_west_lags", "paired_comparison"]

#: Bootstrap resamples and seed of the report's intervals.
REPS = 999
SEED = 20240101
LEVEL = 0.95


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
    from arch.bootstrap import MovingBlockBootstrap
    from statsmodels.regression.linear_model import OLS

    a = np.asarray(e_a, np.float64)
    b = np.asarray(e_b, np.float64)
    keep = np.isfinite(a) & np.isfinite(b)
    d = a[keep] - b[keep]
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
        return out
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
        return out
    fit = OLS(d, np.ones(T)).fit(
        cov_type="HAC", cov_kwds={"maxlags": lags, "use_correction": False}
    )
    se = float(np.sqrt(fit.cov_params()[0, 0]))
    dm = float(fit.params[0]) / se
    from scipy.stats import norm

    p = float(2.0 * norm.sf(abs(dm)))
    bs = MovingBlockBootstrap(block, d, seed=seed)
    ci = bs.conf_int(np.mean, reps=reps, method="percentile", size=level)
    out.update(
        dm_statistic=dm,
        p_value=p,
        ci_low=float(ci[0, 0]),
        ci_high=float(ci[1, 0]),
        significant=p < 1.0 - level,
    )
    return out
