"""Predictors ``f(phi, theta)`` and their gradients ``grad_theta f``.

Every model here is a *single-index* model: ``f(phi, theta) = h(phi' theta)`` for a scalar link
``h``, so ``grad_theta f = h'(phi' theta) * phi`` and ``|grad_theta f|^2 = h'(z)^2 |phi|^2``. The
link functions are compiled with numba so that the replay kernel
(:mod:`sentencing_cli.engine.kernel`)
calls them without overhead; each is also usable from plain Python.

Models (Liu, Zheng, Liu and Guo, Remark 3, Examples 1-4):

``linear``
    ``h(z) = z``.
``saturated``
    Example 2, generalised to a noise scale ``sigma`` and per-case bounds ``L < U``:
    ``h(z) = G(z) = E[clip(z + sigma Z, L, U)]`` with ``Z ~ N(0, 1)``, and ``G'(z) = Phi((U - z) /
    sigma) - Phi((L - z) / sigma)``. With ``sigma = 1`` this is the paper's
    ``G(x) = U + (L-x) F(L-x) - (U-x) F(U-x) + f(L-x) - f(U-x)``.
``logistic`` (alias ``sigmoid``)
    Example 3: ``h(z) = 1 / (1 + exp(-z))``, ``h'(z) = h(z) (1 - h(z))``.
``tanh``
    ``h(z) = tanh z``, ``h'(z) = 1 / cosh(z)^2``.
``relu``
    ``h(z) = max(z, 0)``, ``h'(z) = 1[z > 0]`` (the subgradient 0 is used at ``z = 0``). A
    consequence: from ``theta_0 = 0`` every gradient is 0 and nothing is ever learned (a "dead"
    unit); start the ReLU model from a non-zero ``theta0``.

The lifted quadratic network of Example 4 is not a separate link: :func:`kron_lift` maps ``phi``
to ``phi (x) phi`` so that the network becomes a ``linear`` model in the lifted features.

>>> import numpy as np
>>> phi = np.array([1.0, 2.0])
>>> theta = np.array([0.5, -0.25])
>>> float(predict(phi, theta, "linear"))
0.0
>>> round(float(predict(phi, theta, "saturated", lower=1.0, upper=3.0)), 6)  # E[clip(Z, 1, 3)]
1.082933
>>> gradient(phi, theta, "logistic")
array([0.25, 0.5 ])
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sentencing_cli.engine.registry import lookup_code

LINEAR = 0
SATURATED = 1
LOGISTIC = 2
TANH = 3
RELU = 4

#: Model name -> integer code used by the compiled kernel.
MODELS: dict[str, int] = {
    "linear": LINEAR,
    "saturated": SATURATED,
    "logistic": LOGISTIC,
    "sigmoid": LOGISTIC,
    "tanh": TANH,
    "relu": RELU,
}

_SQRT_HALF = 1.0 / math.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


@numba.njit(cache=True, inline="always")
def normal_cdf(t: float) -> float:
    """Standard normal distribution function ``Phi(t)``, accurate in both tails (via ``erfc``).

    >>> round(normal_cdf(1.959963984540054), 12)
    0.975
    """
    return 0.5 * math.erfc(-t * _SQRT_HALF)


@numba.njit(cache=True, inline="always")
def normal_pdf(t: float) -> float:
    """Standard normal density ``phi(t)``.

    >>> round(normal_pdf(0.0), 12)
    0.398942280401
    """
    return _INV_SQRT_2PI * math.exp(-0.5 * t * t)


@numba.njit(cache=True, inline="always")
def saturated_link(z: float, L: float, U: float, sigma: float) -> tuple[float, float]:
    """``G(z) = E[clip(z + sigma Z, L, U)]`` and ``G'(z)`` (Example 2, ``sigma`` general).

    Written as ``G = L + E[(X - L)^+] - E[(X - U)^+]`` with ``X = z + sigma Z`` and
    ``E[(X - c)^+] = sigma psi((z - c) / sigma)``, ``psi(t) = t Phi(t) + phi(t)``; for ``z`` above
    the middle of ``[L, U]`` the mirror form ``G = U - E[(U - X)^+] + E[(L - X)^+]`` is used, so
    that no large terms cancel when ``z`` is far outside the bounds.

    >>> g, dg = saturated_link(0.0, -1.0, 1.0, 1.0)
    >>> round(g, 12), round(dg, 12)  # symmetric bounds: G(0) = 0, G'(0) = Phi(1) - Phi(-1)
    (0.0, 0.682689492137)
    >>> saturated_link(2.0, -math.inf, math.inf, 1.0)  # no bounds: the identity
    (2.0, 1.0)
    >>> g, dg = saturated_link(0.0, 0.0, math.inf, 1.0)  # E[max(Z, 0)] = 1 / sqrt(2 pi)
    >>> round(g, 12), dg
    (0.398942280401, 0.5)
    """
    if math.isinf(L) and math.isinf(U):  # no bound on either side (L < U): G(z) = z
        return z, 1.0
    if z <= 0.5 * (L + U):
        p = (z - L) / sigma  # q < p and q < 0
        q = (z - U) / sigma
        base = L
        sign = 1.0
    else:
        p = (U - z) / sigma
        q = (L - z) / sigma
        base = U
        sign = -1.0
    Pp = normal_cdf(p)
    Pq = normal_cdf(q)
    # psi(p) - psi(q), psi(t) = t Phi(t) + phi(t)
    if math.isinf(q):  # an absent bound (L = -inf or U = inf) makes q = -inf: psi(q) = 0
        dpsi = p * Pp + normal_pdf(p)
    else:  # (the finite-bound expression exactly as before: the same bits under fastmath)
        dpsi = (p * Pp + normal_pdf(p)) - (q * Pq + normal_pdf(q))
    # G = L + sigma (psi((z-L)/s) - psi((z-U)/s))   or   G = U - sigma (psi((U-z)/s) - psi((L-z)/s))
    value = base + sign * sigma * dpsi
    # G'(z) = Phi((U - z)/s) - Phi((L - z)/s), here = Phi(p) - Phi(q) in both branches
    return value, Pp - Pq


@numba.njit(cache=True, inline="always")
def link(model: int, z: float, L: float, U: float, sigma: float) -> tuple[float, float]:
    """The link ``h(z)`` and its derivative ``h'(z)`` for a model code (see :data:`MODELS`).

    ``L``, ``U`` and ``sigma`` are used by the saturated model only.

    >>> link(TANH, 0.0, 0.0, 0.0, 1.0)
    (0.0, 1.0)
    """
    if model == LINEAR:
        return z, 1.0
    if model == SATURATED:
        return saturated_link(z, L, U, sigma)
    if model == LOGISTIC:
        if z >= 0.0:
            x = 1.0 / (1.0 + math.exp(-z))
        else:
            e = math.exp(z)
            x = e / (1.0 + e)
        # h'(z) = h(z) (1 - h(z)) = h(z) h(-z); 1 - h(z) computed without cancellation
        return x, x / (1.0 + math.exp(z))
    if model == TANH:
        c = math.cosh(z)
        return math.tanh(z), 1.0 / (c * c)
    # RELU
    if z > 0.0:
        return z, 1.0
    return 0.0, 0.0


def model_code(name: str) -> int:
    """The kernel's integer code for a model name; ``ValueError`` naming the choices otherwise.

    >>> model_code("sigmoid") == model_code("logistic")
    True
    """
    return lookup_code(MODELS, "model", name)


@numba.njit(cache=True)
def _predict_rows(
    phi: np.ndarray,
    theta: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    offset: np.ndarray,
    model: int,
    sigma: float,
    out_value: np.ndarray,
    out_slope: np.ndarray,
) -> None:
    n, d = phi.shape
    for i in range(n):
        z = offset[i]  # z = o_k + phi_k' theta
        for j in range(d):
            z += phi[i, j] * theta[j]
        out_value[i], out_slope[i] = link(model, z, lower[i], upper[i], sigma)


def _broadcast_bounds(
    n: int, lower: float | np.ndarray | None, upper: float | np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    lo = np.broadcast_to(np.asarray(-np.inf if lower is None else lower, dtype=np.float64), (n,))
    hi = np.broadcast_to(np.asarray(np.inf if upper is None else upper, dtype=np.float64), (n,))
    return np.ascontiguousarray(lo), np.ascontiguousarray(hi)


def _evaluate(
    phi: np.ndarray,
    theta: np.ndarray,
    model: str,
    lower: float | np.ndarray | None,
    upper: float | np.ndarray | None,
    sigma: float,
    offset: float | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    phi2 = np.ascontiguousarray(np.atleast_2d(np.asarray(phi, dtype=np.float64)))
    theta = np.ascontiguousarray(np.asarray(theta, dtype=np.float64))
    n = phi2.shape[0]
    lo, hi = _broadcast_bounds(n, lower, upper)
    value = np.empty(n)
    slope = np.empty(n)
    off = np.ascontiguousarray(
        np.broadcast_to(np.asarray(0.0 if offset is None else offset, dtype=np.float64), (n,))
    )
    _predict_rows(phi2, theta, lo, hi, off, model_code(model), float(sigma), value, slope)
    return phi2, value, slope


def predict(
    phi: np.ndarray,
    theta: np.ndarray,
    model: str = "linear",
    *,
    lower: float | np.ndarray | None = None,
    upper: float | np.ndarray | None = None,
    sigma: float = 1.0,
    offset: float | np.ndarray | None = None,
) -> np.ndarray | float:
    """``f(phi, theta) = h(o + phi' theta)`` for one regressor (shape ``(d,)``) or many
    (``(n, d)``); the offset ``o`` is 0 unless given.

    With ``theta = theta*`` this is the oracle (optimal) predictor used for regret.

    >>> predict([[1.0, 0.0], [0.0, 1.0]], [2.0, -3.0], "relu")
    array([2., 0.])
    """
    phi_arr = np.asarray(phi, dtype=np.float64)
    _, value, _ = _evaluate(phi_arr, theta, model, lower, upper, sigma, offset)
    return float(value[0]) if phi_arr.ndim == 1 else value


def gradient(
    phi: np.ndarray,
    theta: np.ndarray,
    model: str = "linear",
    *,
    lower: float | np.ndarray | None = None,
    upper: float | np.ndarray | None = None,
    sigma: float = 1.0,
    offset: float | np.ndarray | None = None,
) -> np.ndarray:
    """``grad_theta f(phi, theta) = h'(phi' theta) phi``; shape ``(d,)`` or ``(n, d)`` like ``phi``.

    >>> gradient([1.0, -2.0], [0.0, 0.0], "linear")
    array([ 1., -2.])
    """
    phi_arr = np.asarray(phi, dtype=np.float64)
    phi2, _, slope = _evaluate(phi_arr, theta, model, lower, upper, sigma, offset)
    g = slope[:, None] * phi2
    return g[0] if phi_arr.ndim == 1 else g


def kron_lift(phi: np.ndarray, times: int = 1) -> np.ndarray:
    """Kronecker feature lift of Example 4: ``phi -> phi (x) phi``, applied ``times`` times.

    The two-layer network with quadratic activations
    ``y = sum_i a_i (sum_j b_ij (c_ij' phi)^2)^2`` equals ``theta*' Phi`` with
    ``Phi = (phi (x) phi) (x) (phi (x) phi)``, i.e. ``times=2``; ``times=1`` gives a quadratic form.
    Works row-wise on ``(n, d)`` input, giving ``(n, d ** (2 ** times))``.

    >>> kron_lift(np.array([1.0, 2.0]))
    array([1., 2., 2., 4.])
    >>> kron_lift(np.ones((3, 2)), times=2).shape
    (3, 16)
    """
    out = np.asarray(phi, dtype=np.float64)
    for _ in range(times):
        if out.ndim == 1:
            out = np.kron(out, out)
        else:
            out = np.einsum("ni,nj->nij", out, out).reshape(out.shape[0], -1)
    return out
