"""Theory diagnostics: the quantities Theorems 1 and 2 say converge, computed from one run.

Theorem 1 (Liu, Zheng, Liu and Guo): under Assumptions 1-2, with ``beta3 > 1`` and either
``beta1 = 1/2, beta2 > 1/2`` or ``beta1 in (1/2, 1], beta2 = 0``, ``|theta_n - theta*|`` converges
(to a finite random limit, not necessarily 0), and, with ``d_n`` bounding ``|grad f|^2``,

    sum_{k<=n} L(f(phi_k, theta*), f(phi_k, theta_k)) = o(r_n^beta1 log^beta2 r_n + d_n).

:func:`theorem1_ratio` is the left side divided by the right side's rate, with ``d_n`` the running
maximum of ``|grad f(phi_k, theta_k)|^2`` (an observable stand-in for the deterministic ``d_n``);
the theorem says it tends to 0. The same denominator is used for the classical rule (whose own
known bound is ``o(r_n)``, :func:`classical_ratio`), so both algorithms are measured on one scale.

Theorem 2: in the closed loop with certainty-equivalence control,
``(1/n) sum_{k<=n} (E[y_{k+1} | F_k] - y*_{k+1})^2 = o(log^beta2 n / n^(1 - beta1) + alpha_n / n)``;
:func:`theorem2_ratio` divides the average control error by ``log^beta2 n / n^(1 - beta1)``.

>>> import numpy as np
>>> running_average_regret(np.array([1.0, 0.0, 2.0])).tolist()
[1.0, 0.5, 1.0]
>>> theorem1_ratio(np.ones(3), np.array([3.0, 4.0, 5.0]), np.ones(3), 0.5, 0.0).round(3).tolist()
[0.366, 0.667, 0.927]
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "band",
    "classical_ratio",
    "running_average_regret",
    "theorem1_denominator",
    "theorem1_ratio",
    "theorem2_ratio",
]


def running_average_regret(regret: np.ndarray) -> np.ndarray:
    """``(1/(k+1)) sum_{i=0}^{k} regret_i`` for every ``k`` (the paper's average regret).

    Works along the last axis, so a ``(seeds, n)`` matrix gives one curve per seed.
    """
    regret = np.asarray(regret, dtype=np.float64)
    k = np.arange(1, regret.shape[-1] + 1, dtype=np.float64)
    return np.cumsum(regret, axis=-1) / k


def theorem1_denominator(
    r: np.ndarray, grad_sq: np.ndarray, beta1: float, beta2: float
) -> np.ndarray:
    """``r_n^beta1 log^beta2 r_n + d_n`` with ``d_n = max_{k<=n} |grad f_k|^2``.

    ``log r_n`` is floored at 0 (``r_n < 1`` is possible only for a classical ``r_0 < 1``).

    >>> theorem1_denominator(np.array([np.e]), np.array([2.0]), 1.0, 1.0).round(6).tolist()
    [4.718282]
    """
    r = np.asarray(r, dtype=np.float64)
    d = np.maximum.accumulate(np.asarray(grad_sq, dtype=np.float64), axis=-1)
    log_r = np.maximum(np.log(r), 0.0)
    scale = r**beta1 * (log_r**beta2 if beta2 != 0 else 1.0)
    return scale + d


def theorem1_ratio(
    loss: np.ndarray, r: np.ndarray, grad_sq: np.ndarray, beta1: float, beta2: float
) -> np.ndarray:
    """``sum_{k<=n} L_k / (r_n^beta1 log^beta2 r_n + d_n)`` for every ``n`` (Theorem 1: -> 0)."""
    cum = np.cumsum(np.asarray(loss, dtype=np.float64), axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):  # 0/0 before any gradient: NaN
        return cum / theorem1_denominator(r, grad_sq, beta1, beta2)


def classical_ratio(loss: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``sum_{k<=n} L_k / r_n``: the classical SG's known bound is ``o(r_n)``.

    >>> classical_ratio(np.ones(2), np.array([2.0, 4.0])).tolist()
    [0.5, 0.5]
    """
    return np.cumsum(np.asarray(loss, dtype=np.float64), axis=-1) / np.asarray(r)


def theorem2_ratio(avg_error: np.ndarray, beta1: float, beta2: float) -> np.ndarray:
    """Average control error at ``n = k + 1`` over ``log^beta2 n / n^(1 - beta1)`` (Theorem 2).

    The first entry (``n = 1``, ``log n = 0``) is NaN.

    >>> theorem2_ratio(np.array([1.0, 1.0]), 0.5, 0.0).round(4).tolist()
    [1.0, 1.4142]
    """
    avg_error = np.asarray(avg_error, dtype=np.float64)
    n = np.arange(1, avg_error.shape[-1] + 1, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.log(n) ** beta2 / n ** (1.0 - beta1) if beta2 != 0 else n ** (beta1 - 1.0)
        out = avg_error / rate
    if beta2 != 0:
        out[..., 0] = np.nan
    return out


def band(values: np.ndarray, low: float = 5.0, high: float = 95.0) -> dict[str, np.ndarray]:
    """Mean and the ``low``-``high`` percentile band over the first axis (seeds).

    >>> b = band(np.array([[0.0, 1.0], [2.0, 3.0]]))
    >>> b["mean"].tolist(), b["q05"].tolist(), b["q95"].tolist()
    ([1.0, 2.0], [0.1, 1.1], [1.9, 2.9])
    """
    values = np.asarray(values, dtype=np.float64)
    lo, hi = np.percentile(values, [low, high], axis=0)
    return {"mean": values.mean(axis=0), f"q{low:02.0f}": lo, f"q{high:02.0f}": hi}
