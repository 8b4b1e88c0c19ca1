"""Step-size (adaptation gain) rules ``mu_k`` of the SG recursion.

For case ``k = 1, 2, ...`` with ``g_k = grad_theta f(phi_k, theta_k)``:

``proposed`` (Liu, Zheng, Liu and Guo, equation (6))
    ``r_0 = beta3``, ``r_k = r_{k-1} + |g_k|^2``,
    ``mu_k = mu / (r_k^beta1 * (log r_k)^beta2 + |g_k|^2)``.
``classical`` (the standard SG of Guo 1985, cited in the paper)
    ``r_0 = r0`` (default 1), ``r_k = r_{k-1} + |g_k|^2``, ``mu_k = mu / r_k``.
``nlms`` (normalised least mean squares, the adaptive-filtering standard)
    ``mu_k = mu / (eps + |g_k|^2)``; ``r_k`` is accumulated as above but not used.

The per-coordinate (``adagrad``) and matrix (``rls``) learners have no scalar gain; their steps
are in :func:`sentencing_cli.engine.kernel.sg_update`. The names and codes of every algorithm are
in :mod:`sentencing_cli.engine.algorithms`.

Note that ``r_k`` includes the current case's gradient before ``mu_k`` is formed. A consequence of
the proposed rule, used by the tests: ``mu_k |g_k|^2 < mu`` always.

>>> r = accumulate(2.0, 3.0)
>>> r, round(gain(PROPOSED, r, 3.0, 0.3, 0.5, 0.51), 12)
(5.0, 0.051279520205)
>>> gain(CLASSICAL, accumulate(1.0, 3.0), 3.0, 0.3, 0.0, 0.0)
0.075
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sentencing_cli.engine.algorithms import ALGORITHMS as _REGISTRY
from sentencing_cli.engine.algorithms import CLASSICAL, NLMS, PROPOSED
from sentencing_cli.engine.registry import lookup_code

__all__ = [
    "ALGORITHMS",
    "CLASSICAL",
    "NLMS",
    "PROPOSED",
    "RULES",
    "accumulate",
    "gain",
    "gains",
    "rule_code",
]

#: Rule (algorithm) name -> integer code used by the compiled kernel: the engine's one registry
#: (:mod:`sentencing_cli.engine.algorithms`).
RULES: dict[str, int] = _REGISTRY
#: Every algorithm name, in registry order (the names ``--algorithms`` accepts).
ALGORITHMS: tuple[str, ...] = tuple(RULES)


def rule_code(name: str) -> int:
    """The kernel's integer code for a rule name; ``ValueError`` naming the choices otherwise.

    >>> rule_code("classical")
    1
    """
    return lookup_code(RULES, "step-size rule", name)


@numba.njit(cache=True, inline="always")
def accumulate(r_prev: float, grad_sq: float) -> float:
    """``r_k = r_{k-1} + |g_k|^2``."""
    return r_prev + grad_sq


@numba.njit(cache=True, inline="always")
def gain(
    rule: int, r: float, grad_sq: float, mu: float, beta1: float, beta2: float, eps: float = 1.0
) -> float:
    """``mu_k`` given ``r = r_k`` (already including ``|g_k|^2 = grad_sq``).

    >>> gain(NLMS, 10.0, 3.0, 0.3, 0.0, 0.0, 1.0)  # mu / (eps + |g|^2)
    0.075
    """
    if rule == CLASSICAL:
        # mu_k = mu / r_k
        return mu / r
    if rule == NLMS:
        # mu_k = mu / (eps + |g_k|^2)
        return mu / (eps + grad_sq)
    # mu_k = mu / (r_k^beta1 * log^beta2 r_k + |g_k|^2)
    scale = math.sqrt(r) if beta1 == 0.5 else r**beta1
    if beta2 != 0.0:
        scale *= math.log(r) ** beta2
    return mu / (scale + grad_sq)


def gains(
    rule: int,
    r: np.ndarray,
    grad_sq: np.ndarray,
    mu: float,
    beta1: float,
    beta2: float,
    out: np.ndarray,
) -> np.ndarray:
    """:func:`gain` for arrays of ``r_k`` and ``|g_k|^2``, written into ``out`` and returned.

    The same formulas, evaluated with numpy's vectorised (SIMD) ``log``/``power``, which are
    several times faster than the scalar calls the compiled loop can make. Results agree with
    :func:`gain` to rounding (a few ulp) and, element by element, do not depend on where an
    element sits in the array, so a replay cut into chunks still equals one pass bit for bit.
    Used by the linear model's replay (:func:`sentencing_cli.engine.kernel.replay_linear`), whose
    ``r_k`` does not depend on ``theta``.

    >>> r = np.array([5.0, 9.0])
    >>> g = gains(PROPOSED, r, np.array([3.0, 4.0]), 0.3, 0.5, 0.51, np.empty(2))
    >>> bool(abs(g[0] - gain(PROPOSED, 5.0, 3.0, 0.3, 0.5, 0.51)) < 1e-15)
    True
    >>> gains(CLASSICAL, r, r, 0.3, 0.0, 0.0, np.empty(2)).tolist()
    [0.06, 0.03333333333333333]
    """
    if rule == CLASSICAL:
        # mu_k = mu / r_k
        return np.divide(mu, r, out=out)
    # mu_k = mu / (r_k^beta1 * log^beta2 r_k + |g_k|^2)
    scale = np.sqrt(r) if beta1 == 0.5 else np.power(r, beta1)
    if beta2 != 0.0:
        np.log(r, out=out)
        np.power(out, beta2, out=out)
        np.multiply(out, scale, out=out)
    else:
        out[...] = scale
    np.add(out, grad_sq, out=out)
    return np.divide(mu, out, out=out)
