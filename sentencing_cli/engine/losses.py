"""Losses ``L(y, x)`` between an observation ``y`` and a prediction ``x``, with ``dL/dx``.

The engine updates ``theta <- theta - mu_k * grad_theta f * dL/dx(y, f)`` (equation (6) of Liu,
Zheng, Liu and Guo), so only the derivative in the prediction ``x`` matters to the recursion; the
value is reported per case.

``squared``
    ``L = (y - x)^2``, ``dL/dx = 2 (x - y)``. This is the convention under which the paper's remark
    gives ``delta = 2, c1 = 4`` for a linear model. It follows that the engine's ``mu`` is *half*
    the ``mu`` of the classical form ``theta += mu / r * phi * (y - phi' theta)``: the same run in
    that form needs ``2 mu``.
``absolute``
    ``L = |y - x|``, ``dL/dx = sign(x - y)`` (0 at ``x = y``). Its optimal predictor is the
    conditional median (Remark 1).
``huber``
    ``L = r^2 / 2`` for ``|r| <= delta``, ``delta (|r| - delta / 2)`` otherwise, ``r = x - y``;
    ``dL/dx = clip(r, -delta, delta)``. ``delta`` is the ``huber_delta`` parameter.
``quantile``
    Pinball loss at level ``tau``: ``L = (y - x) (tau - 1[y < x])``, ``dL/dx = 1[x > y] - tau``.
    ``tau = 1/2`` is half the absolute loss.
``cross_entropy``
    For the logistic model, ``y`` in ``[0, 1]``: ``L = -y log x - (1 - y) log(1 - x)``,
    ``dL/dx = (x - y) / (x (1 - x))``. The engine never forms this ratio: with ``x = s(z)``,
    ``dL/dx * h'(z) = x - y`` exactly (see :func:`update_scale`), and ``L = softplus(z) - y z``.
``squared_hinge``
    Example 1, labels ``y`` in ``{-1, +1}``: ``L = max(0, 1 - y x)^2``,
    ``dL/dx = -2 y max(0, 1 - y x)``.
``relative``
    The paper's sentencing criterion, per case: ``L = |y - x| / y`` for ``y > 0``, subgradient
    ``dL/dx = sign(x - y) / y`` (0 at ``x = y``). A case with ``y <= 0`` carries no weight in the
    criterion and none here: ``L = 0``, ``dL/dx = 0``. The best constant under this loss is a
    weighted median of ``y`` with weights ``1 / y``, below the median (docs/engine.md).

>>> loss_value(SQUARED, 3.0, 1.0, 1.0, 0.0), loss_derivative(SQUARED, 3.0, 1.0, 0.0)
(4.0, -4.0)
>>> loss_derivative(QUANTILE, 3.0, 1.0, 0.9)  # under-prediction at tau = 0.9
-0.9
"""

from __future__ import annotations

import math

import numba

from sentencing_cli.engine.models import LOGISTIC
from sentencing_cli.engine.registry import lookup_code

SQUARED = 0
ABSOLUTE = 1
HUBER = 2
QUANTILE = 3
CROSS_ENTROPY = 4
SQUARED_HINGE = 5
RELATIVE = 6

#: Loss name -> integer code used by the compiled kernel.
LOSSES: dict[str, int] = {
    "squared": SQUARED,
    "absolute": ABSOLUTE,
    "huber": HUBER,
    "quantile": QUANTILE,
    "cross_entropy": CROSS_ENTROPY,
    "squared_hinge": SQUARED_HINGE,
    "relative": RELATIVE,
}


def loss_code(name: str) -> int:
    """The kernel's integer code for a loss name; ``ValueError`` naming the choices otherwise.

    >>> loss_code("huber")
    2
    """
    return lookup_code(LOSSES, "loss", name)


@numba.njit(cache=True, inline="always")
def _softplus(z: float) -> float:
    # log(1 + e^z) without overflow
    return max(z, 0.0) + math.log1p(math.exp(-abs(z)))


@numba.njit(cache=True, inline="always")
def loss_value(loss: int, y: float, x: float, z: float, param: float) -> float:
    """``L(y, x)``; ``z`` is the index ``phi' theta`` (used by cross-entropy for stability).

    ``param`` is ``delta`` for Huber and ``tau`` for the quantile loss, unused otherwise.

    >>> round(loss_value(CROSS_ENTROPY, 1.0, 0.5, 0.0, 0.0), 12)  # log 2
    0.69314718056
    """
    r = x - y
    if loss == SQUARED:
        return r * r  # (y - x)^2
    if loss == ABSOLUTE:
        return abs(r)
    if loss == HUBER:
        a = abs(r)
        return 0.5 * r * r if a <= param else param * (a - 0.5 * param)
    if loss == QUANTILE:
        return (y - x) * (param - (1.0 if y < x else 0.0))
    if loss == CROSS_ENTROPY:
        # -y log s(z) - (1 - y) log(1 - s(z)) = softplus(z) - y z
        return _softplus(z) - y * z
    if loss == RELATIVE:
        # |y - x| / y for y > 0, else 0
        return abs(r) / y if y > 0.0 else 0.0
    # SQUARED_HINGE: max(0, 1 - y x)^2
    m = 1.0 - y * x
    return m * m if m > 0.0 else 0.0


@numba.njit(cache=True, inline="always")
def loss_derivative(loss: int, y: float, x: float, param: float) -> float:
    """``dL/dx (y, x)`` (for cross-entropy the ratio ``(x - y) / (x (1 - x))``; see the module).

    >>> loss_derivative(HUBER, 0.0, 5.0, 1.0), loss_derivative(SQUARED_HINGE, 1.0, 0.25, 0.0)
    (1.0, -1.5)
    """
    r = x - y
    if loss == SQUARED:
        return 2.0 * r  # d/dx (y - x)^2 = 2 (x - y)
    if loss == ABSOLUTE:
        return 1.0 if r > 0.0 else (-1.0 if r < 0.0 else 0.0)
    if loss == HUBER:
        return min(max(r, -param), param)
    if loss == QUANTILE:
        return (1.0 if x > y else 0.0) - param
    if loss == CROSS_ENTROPY:
        return r / (x * (1.0 - x))
    if loss == RELATIVE:
        # sign(x - y) / y for y > 0, else 0
        if y <= 0.0:
            return 0.0
        return (1.0 if r > 0.0 else (-1.0 if r < 0.0 else 0.0)) / y
    # SQUARED_HINGE
    m = 1.0 - y * x
    return -2.0 * y * m if m > 0.0 else 0.0


@numba.njit(cache=True, inline="always")
def update_scale(loss: int, model: int, y: float, x: float, slope: float, param: float) -> float:
    """The scalar ``dL/dx (y, x) * h'(z)`` that multiplies ``phi`` in the update.

    For cross-entropy with the logistic model it is ``x - y``, computed directly: the ratio
    ``(x - y) / (x (1 - x))`` times ``h' = x (1 - x)`` would be ``0 / 0`` once ``x`` rounds to 0
    or 1.

    >>> update_scale(CROSS_ENTROPY, LOGISTIC, 1.0, 1.0, 0.0, 0.0)  # saturated sigmoid: no 0/0
    0.0
    """
    if loss == CROSS_ENTROPY and model == LOGISTIC:
        return x - y
    return loss_derivative(loss, y, x, param) * slope
