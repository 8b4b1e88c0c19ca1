"""The compiled replay kernel: one numba loop over a batch of cases, predict first, then update.

For each case ``i`` (in replay order), with ``theta`` the estimate before the case:

1. ``z = phi_i' theta``, ``x = f(phi_i, theta) = h(z)``: the prediction, recorded *before* any
   use of ``y_i``;
2. ``g = grad_theta f = h'(z) phi_i``, so ``|g|^2 = h'(z)^2 |phi_i|^2``;
3. if the case is learned from: ``r <- r + |g|^2``, ``mu_k`` from the step-size rule and
   ``theta <- theta - mu_k * h'(z) * dL/dx(y_i, x) * phi_i`` (equation (sgalg) of Liu, Zheng, Liu
   and Guo); otherwise ``theta`` and ``r`` are left alone and ``mu_k = 0``, loss NaN.

The kernel stops at the first case whose prediction or updated ``theta`` is not finite and returns
its index; :func:`sentencing_cli.engine.replay` turns that into a
:class:`~sentencing_cli.errors.DivergenceError`. It is compiled once and cached on disk
(``cache=True``), so a CLI call does not pay the compilation again.

Floating-point reassociation is allowed inside the loops over ``d`` (so they vectorise); the
summation order depends only on ``d``, so results are reproducible run to run and chunked replay is
bit-identical to one pass. NaN/Inf semantics are kept (no ``nnan``/``ninf`` flags) because the
divergence check relies on them.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sentencing_cli.losses import loss_value, update_scale
from sentencing_cli.models import link
from sentencing_cli.stepsize import accumulate, gain

_FASTMATH = {"reassoc", "contract", "nsz"}

#: Kernel exit statuses.
STOP_OK, STOP_DIVERGED, STOP_BAD_INPUT = 0, 1, 2

#: Indices into the ``params`` array passed to :func:`replay_kernel`.
P_MU, P_BETA1, P_BETA2, P_SIGMA, P_LOSS = 0, 1, 2, 3, 4


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH)
def replay_kernel(
    phi: np.ndarray,
    y: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    learn: np.ndarray,
    model: int,
    loss: int,
    rule: int,
    params: np.ndarray,
    theta: np.ndarray,
    r: float,
    k: int,
    out_pred: np.ndarray,
    out_loss: np.ndarray,
    out_grad_sq: np.ndarray,
    out_gain: np.ndarray,
    out_r: np.ndarray,
) -> tuple[int, int, float, int]:
    """Replay ``n`` cases, updating ``theta`` in place.

    Args:
        phi: regressors, float64 ``(n, d)``, C-contiguous.
        y: observations ``y_{k+1}``, float64 ``(n,)`` (ignored where ``learn`` is false).
        lower, upper: saturation bounds ``L_k < U_k``, float64 ``(n,)``, or ``(1,)`` for one
            pair shared by every case (no ``n``-long array is then needed; other models ignore
            the bounds).
        learn: bool ``(n,)``: whether the case updates the estimate.
        model, loss, rule: integer codes (:mod:`models`, :mod:`losses`, :mod:`stepsize`).
        params: float64 ``[mu, beta1, beta2, sigma, loss_param]``.
        theta: float64 ``(d,)``, the estimate before the first case; updated in place.
        r, k: ``r`` and the update count before the first case.
        out_*: float64 ``(n,)`` arrays receiving per case the prediction before the update, the
            loss, ``|g|^2``, ``mu_k`` and ``r_k``.

    Returns:
        ``(stop, status, r, k)``: ``stop == n`` and ``status == STOP_OK`` when every case was
        replayed; otherwise ``stop`` is the index of the case whose regressor was not finite
        (``STOP_BAD_INPUT``) or whose prediction or update was not finite (``STOP_DIVERGED``).
        Outputs before ``stop`` are valid; ``theta`` is then no longer usable.
    """
    n, d = phi.shape
    mu = params[P_MU]
    beta1 = params[P_BETA1]
    beta2 = params[P_BETA2]
    sigma = params[P_SIGMA]
    loss_param = params[P_LOSS]
    per_case_bounds = lower.shape[0] == n  # else one pair (L, U) for every case
    for i in range(n):
        # z = phi_k' theta_k and |phi_k|^2
        z = 0.0
        norm_sq = 0.0
        for j in range(d):
            p = phi[i, j]
            z += p * theta[j]
            norm_sq += p * p
        if not math.isfinite(norm_sq):
            return i, STOP_BAD_INPUT, r, k
        # x = f(phi_k, theta_k) = h(z);  grad f = h'(z) phi_k
        b = i if per_case_bounds else 0
        x, slope = link(model, z, lower[b], upper[b], sigma)
        if not math.isfinite(x):
            return i, STOP_DIVERGED, r, k
        out_pred[i] = x
        grad_sq = slope * slope * norm_sq  # |grad f|^2 = h'(z)^2 |phi_k|^2
        out_grad_sq[i] = grad_sq
        if learn[i]:
            yi = y[i]
            out_loss[i] = loss_value(loss, yi, x, z, loss_param)
            r = accumulate(r, grad_sq)  # r_k = r_{k-1} + |grad f|^2
            mu_k = gain(rule, r, grad_sq, mu, beta1, beta2)
            # theta_{k+1} = theta_k - mu_k grad f dL/dx(y_{k+1}, f)
            c = -mu_k * update_scale(loss, model, yi, x, slope, loss_param)
            if c != 0.0:
                check = 0.0
                for j in range(d):
                    t = theta[j] + c * phi[i, j]
                    theta[j] = t
                    check += t
                if not math.isfinite(check):
                    return i, STOP_DIVERGED, r, k
            k += 1
        else:
            out_loss[i] = np.nan
            mu_k = 0.0
        out_gain[i] = mu_k
        out_r[i] = r
    return n, STOP_OK, r, k
