"""The compiled replay kernel: one numba loop over a batch of cases, predict first, then update.

For each case ``i`` (in replay order), with ``theta`` the estimate before the case:

1. ``z = o_i + phi_i' theta``, ``x = f(phi_i, theta) = h(z)``: the prediction, recorded *before*
   any use of ``y_i`` (``o_i`` is a known per-case offset, 0 unless given: a term of the index
   whose coefficient is fixed at 1, e.g. the floor of the case's statutory tier);
2. ``g = grad_theta f = h'(z) phi_i``, so ``|g|^2 = h'(z)^2 |phi_i|^2``;
3. if the case is learned from: ``r <- r + |g|^2``, ``mu_k`` from the step-size rule and
   ``theta <- theta - mu_k * h'(z) * dL/dx(y_i, x) * phi_i`` (equation (6) of Liu, Zheng, Liu
   and Guo); otherwise ``theta`` and ``r`` are left alone and ``mu_k = 0``, loss NaN.

The kernel stops at the first case whose prediction or updated ``theta`` is not finite and returns
its index; :func:`sentencing_cli.engine.online.replay` turns that into a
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

from sentencing_cli.engine.losses import loss_value, update_scale
from sentencing_cli.engine.models import LINEAR, link
from sentencing_cli.engine.stepsize import accumulate, gain
from sentencing_cli.engine.stepsize import gains as stepsize_gains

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
    offset: np.ndarray,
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
        offset: float64 ``(n,)`` or ``(1,)`` (shared): the known term ``o_k`` of the index.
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
    per_case_offset = offset.shape[0] == n
    for i in range(n):
        # z = o_k + phi_k' theta_k and |phi_k|^2
        z = offset[i if per_case_offset else 0]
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


# ---------------------------------------------------------------------------------------------
# The linear model, proposed rule: block by block, the gains vectorised.
#
# For h(z) = z the gradient g_k = phi_k does not depend on theta, so neither do r_k and mu_k. The
# proposed gain's r^b1 log^b2 r costs a scalar sqrt, log and pow per case, more than the rest of
# the case. Here, for each block of cases, (1) |phi_k|^2 and r_k are computed (compiled), (2) mu_k
# for the whole block with numpy's SIMD log/power (stepsize.gains), (3) the theta recursion runs
# (compiled). Step (1) for block b+1 is done inside step (3) for block b, so that reading the next
# rows from memory overlaps the recursion's latency (and every |phi_k|^2 is computed by the same
# compiled loop, whatever the block boundaries). The mathematics and the order of every sum are
# those of replay_kernel; mu_k differs from it by rounding only (a few ulp) and is computed element
# by element, so chunked replay still equals one pass bit for bit.

#: Bytes of ``phi`` per block (about half an L2 cache: step (3) re-reads the rows step (1) read).
LINEAR_BLOCK_BYTES = 1 << 20
#: Largest ``d`` sent through :func:`replay_linear` by
#:func:`sentencing_cli.engine.online.replay`: above
#: it the recursion is bound by reading ``phi`` and the gain is no longer the bottleneck.
LINEAR_BLOCK_MAX_DIM = 32


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH)
def linear_pass(
    phi: np.ndarray,
    y: np.ndarray,
    offset: np.ndarray,
    learn: np.ndarray,
    loss: int,
    loss_param: float,
    gains: np.ndarray,
    theta: np.ndarray,
    k: int,
    out_pred: np.ndarray,
    out_loss: np.ndarray,
    next_phi: np.ndarray,
    next_learn: np.ndarray,
    r: float,
    next_grad_sq: np.ndarray,
    next_r: np.ndarray,
) -> tuple[int, int, int, int, float]:
    """Step (3) for one block (``phi`` ...) fused with step (1) for the next (``next_*``).

    Updates ``theta`` in place with the given ``mu_k`` (``gains``). Returns ``(stop, status, k,
    next_stop, r)``: ``stop`` and ``status`` as in :func:`replay_kernel` for this block;
    ``next_stop`` the first case of the next block whose ``|phi_k|^2`` is not finite (its length if
    none) and ``r`` the value after the next block's cases before ``next_stop``.
    """
    n, d = phi.shape
    per_case_offset = offset.shape[0] == n
    n_next = next_phi.shape[0]
    next_stop = n_next
    for i in range(max(n, n_next)):
        if i < next_stop:
            norm_sq = 0.0
            for j in range(d):
                p = next_phi[i, j]
                norm_sq += p * p
            if math.isfinite(norm_sq):
                next_grad_sq[i] = norm_sq  # |grad f|^2 = |phi_k|^2 for h(z) = z
                if next_learn[i]:
                    r = accumulate(r, norm_sq)  # r_k = r_{k-1} + |grad f|^2
                next_r[i] = r
            else:
                next_stop = i
        if i < n:
            # x = f(phi_k, theta_k) = o_k + phi_k' theta_k
            z = offset[i if per_case_offset else 0]
            for j in range(d):
                z += phi[i, j] * theta[j]
            if not math.isfinite(z):
                return i, STOP_DIVERGED, k, next_stop, r
            out_pred[i] = z
            if learn[i]:
                yi = y[i]
                out_loss[i] = loss_value(loss, yi, z, z, loss_param)
                # theta_{k+1} = theta_k - mu_k phi_k dL/dx(y_{k+1}, f)
                c = -gains[i] * update_scale(loss, LINEAR, yi, z, 1.0, loss_param)
                if c != 0.0:
                    check = 0.0
                    for j in range(d):
                        t = theta[j] + c * phi[i, j]
                        theta[j] = t
                        check += t
                    if not math.isfinite(check):
                        return i, STOP_DIVERGED, k, next_stop, r
                k += 1
            else:
                out_loss[i] = np.nan
    return n, STOP_OK, k, next_stop, r


def replay_linear(
    phi: np.ndarray,
    y: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    offset: np.ndarray,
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
    """:func:`replay_kernel` for the linear model (``model`` must be ``LINEAR``), block by block.

    Same arguments (``lower``, ``upper`` and ``model`` are ignored), outputs and return value;
    ``mu_k`` is computed with :func:`sentencing_cli.engine.stepsize.gains` (see the comment above).

    >>> phi = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]])
    >>> y = np.array([1.0, 2.0, 3.0])
    >>> outs = [np.empty(3) for _ in range(5)]
    >>> theta = np.zeros(2)
    >>> params = np.array([0.3, 0.5, 0.51, 1.0, 0.0])
    >>> empty = np.empty(1)
    >>> learn = np.ones(3, dtype=bool)
    >>> zero = np.zeros(1)
    >>> replay_linear(phi, y, empty, empty, zero, learn, LINEAR, 0, 0, params, theta, 2.0, 0, *outs)
    (3, 0, 10.0, 3)
    >>> outs[0].round(3).tolist()  # the predictions
    [0.0, 0.213, 0.876]
    """
    n, d = phi.shape
    if n == 0:
        return 0, STOP_OK, r, k
    mu, beta1, beta2 = params[P_MU], params[P_BETA1], params[P_BETA2]
    loss_param = params[P_LOSS]
    block = max(1, LINEAR_BLOCK_BYTES // (8 * d))
    starts = [*range(0, n, block), n]
    r_initial = r
    # Step (1) for the first block, fused with an empty step (3).
    b = starts[1]
    shared_offset = offset.shape[0] != n
    _, _, _, bad, r = linear_pass(
        phi[:0], y[:0], offset if shared_offset else offset[:0], learn[:0], loss, loss_param,
        out_gain[:0], theta, k, out_pred[:0], out_loss[:0], phi[:b], learn[:b], r,
        out_grad_sq[:b], out_r[:b],
    )  # fmt: skip
    for a, b, c in zip(starts[:-1], starts[1:], [*starts[2:], n], strict=True):
        end = a + bad  # cases a .. end-1 of this block have a finite |phi_k|^2
        mu_k = out_gain[a:end]
        stepsize_gains(rule, out_r[a:end], out_grad_sq[a:end], mu, beta1, beta2, mu_k)
        skip = ~learn[a:end]
        if skip.any():
            mu_k[skip] = 0.0  # mu_k = 0 for a case not learned from
        if end < b:
            c = b  # bad input in this block: do not start the next one
        stop, status, k, bad, r = linear_pass(
            phi[a:end], y[a:end], offset if shared_offset else offset[a:end], learn[a:end], loss,
            loss_param, mu_k, theta, k, out_pred[a:end], out_loss[a:end], phi[b:c], learn[b:c],
            r, out_grad_sq[b:c], out_r[b:c],
        )  # fmt: skip
        if status != STOP_OK or end < b:
            i = a + stop if status != STOP_OK else end
            # r as it was before the failing case (theta is no longer usable anyway)
            return (
                i,
                (status if status != STOP_OK else STOP_BAD_INPUT),
                _r_before(out_r, i, r_initial),
                k,
            )
    return n, STOP_OK, float(out_r[n - 1]), k


def _r_before(out_r: np.ndarray, i: int, r_initial: float) -> float:
    return float(out_r[i - 1]) if i > 0 else r_initial
