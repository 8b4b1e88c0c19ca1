"""The compiled replay kernel: one numba loop over a batch of cases, predict first, then update.

For each case ``i`` (in replay order), with ``theta`` the estimate before the case:

1. ``z = o_i + phi_i' theta``, ``x = f(phi_i, theta) = h(z)``: the prediction, recorded *before*
   any use of ``y_i`` (``o_i`` is a known per-case offset, 0 unless given: a term of the index
   whose coefficient is fixed at 1, e.g. the floor of the case's statutory tier);
2. ``g = grad_theta f = h'(z) phi_i``, so ``|g|^2 = h'(z)^2 |phi_i|^2``;
3. if the case is learned from, one step of the learner (:func:`sg_update`, the one step shared
   by every compiled loop, the paper's closed-loop control included): ``r <- r + |g|^2``,
   ``mu_k`` from the step-size rule and ``theta <- theta - mu_k * h'(z) * dL/dx(y_i, x) * phi_i``
   (equation (6) of Liu, Zheng, Liu and Guo), or the per-coordinate
   (``adagrad``) or ``P``-matrix (``rls``) update; otherwise ``theta`` and ``r`` are left alone
   and ``mu_k = 0``, loss NaN.

The kernel's arguments are typed records, read by field name: :class:`Cases` (the batch),
:class:`Hyper` (codes and hyper-parameters), :class:`Outputs` (per-case records), beside the
state ``theta``, ``aux``, ``r``, ``k``.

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
from typing import NamedTuple

import numba
import numpy as np

from sentencing_cli.engine.algorithms import ADAGRAD, RLS
from sentencing_cli.engine.losses import loss_value, update_scale
from sentencing_cli.engine.models import LINEAR, link
from sentencing_cli.engine.stepsize import accumulate, gain
from sentencing_cli.engine.stepsize import gains as stepsize_gains

_FASTMATH = {"reassoc", "contract", "nsz"}

#: Kernel exit statuses.
STOP_OK, STOP_DIVERGED, STOP_BAD_INPUT = 0, 1, 2


class Hyper(NamedTuple):
    """What the kernel needs of an :class:`~sentencing_cli.engine.config.EngineConfig`, by name.

    A typed record numba compiles as a struct (the fields are read as ``hyper.mu``, ...), built
    by :meth:`EngineConfig.hyper <sentencing_cli.engine.config.EngineConfig.hyper>`.

    Attributes:
        model, loss, rule: integer codes (:mod:`.models`, :mod:`.losses`, :mod:`.algorithms`).
        mu, beta1, beta2: the step-size scalar and the proposed rule's exponents.
        sigma: the saturated model's noise scale.
        loss_param: Huber ``delta`` or quantile ``tau`` (0 otherwise).
        eps: the regulariser of ``nlms`` and ``adagrad``.
        forgetting: ``lambda`` of ``rls``.
    """

    model: int
    loss: int
    rule: int
    mu: float
    beta1: float
    beta2: float
    sigma: float
    loss_param: float
    eps: float
    forgetting: float


class Cases(NamedTuple):
    """One batch of cases, in replay order (``n`` cases, ``d`` regressors).

    Attributes:
        phi: regressors, float64 ``(n, d)``, C-contiguous.
        y: observations ``y_{k+1}``, float64 ``(n,)`` (ignored where ``learn`` is false).
        lower, upper: saturation bounds ``L_k < U_k``, float64 ``(n,)``, or ``(1,)`` for one pair
            shared by every case (other models ignore them).
        offset: the known term ``o_k`` of the index, float64 ``(n,)`` or ``(1,)`` (shared).
        learn: bool ``(n,)``: whether the case updates the estimate.
    """

    phi: np.ndarray
    y: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    offset: np.ndarray
    learn: np.ndarray


class Outputs(NamedTuple):
    """Per-case records the kernel fills, float64 ``(n,)`` each.

    Attributes:
        pred: the prediction before the update; loss: ``L(y, pred)`` (NaN if not learned from);
        grad_sq: ``|g_k|^2``; gain: ``mu_k`` (see :func:`sg_update`); r: ``r_k`` after the case.
    """

    pred: np.ndarray
    loss: np.ndarray
    grad_sq: np.ndarray
    gain: np.ndarray
    r: np.ndarray


def new_outputs(n: int) -> Outputs:
    """Uninitialised :class:`Outputs` for ``n`` cases."""
    return Outputs(*(np.empty(n) for _ in Outputs._fields))


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
def _adagrad_step(
    hyper: Hyper, theta: np.ndarray, G: np.ndarray, row: np.ndarray, slope: float, s: float
) -> tuple[float, bool]:
    """``adagrad``'s step of :func:`sg_update` (a call of its own: it keeps the scalar rules'
    inlined loop small).

    Compiled with ``error_model="numpy"``: under numba's default (Python) error model every
    float division carries a test for a zero divisor (to raise ``ZeroDivisionError``), and that
    branch kept the loop over ``j`` scalar: one ``sqrt`` and one division at a time. Without it
    the loop vectorises (``vsqrtpd``/``vdivpd``, both correctly rounded like their scalar forms:
    ``theta`` and ``G`` are bit for bit those of the scalar loop; only the sum of the gains in
    ``mu_k`` is reassociated). Nothing else changes: ``eps > 0`` (the configuration refuses
    anything else) and ``G_j >= 0``, so the divisor ``sqrt(eps + G_j)`` is never 0, and
    ``d >= 1``.
    """
    d = theta.shape[0]
    mu = hyper.mu
    eps = hyper.eps
    slope_sq = slope * slope
    total = 0.0
    check = 0.0
    for j in range(d):
        p = row[j]
        g = G[j] + slope_sq * p * p  # G_j += g_{k,j}^2,  g_{k,j} = h'(z) phi_{k,j}
        G[j] = g
        mu_j = mu / math.sqrt(eps + g)
        total += mu_j
        # theta_j <- theta_j - mu / sqrt(eps + G_j) * dL/dx h'(z) phi_{k,j}
        t = theta[j] - mu_j * s * p
        theta[j] = t
        check += t
    return total / d, math.isfinite(check)


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH)
def _rls_step(
    hyper: Hyper,
    theta: np.ndarray,
    P: np.ndarray,
    work: np.ndarray,
    row: np.ndarray,
    slope: float,
    s: float,
) -> tuple[float, bool]:
    """``rls``'s step of :func:`sg_update`; ``P`` is ``(d * d,)``, row-major."""
    d = theta.shape[0]
    lam = hyper.forgetting
    # work = P phi_k,  q = phi_k' P phi_k
    q = 0.0
    for a in range(d):
        acc = 0.0
        for b in range(d):
            acc += P[a * d + b] * row[b]
        work[a] = acc
        q += row[a] * acc
    # 1 / (lambda + g' P g), g = h'(z) phi_k
    mu_k = 1.0 / (lam + slope * slope * q)
    # theta <- theta - (1/2) dL/dx P g / (lambda + g' P g) = theta - (s / 2) mu_k P phi_k
    c = -0.5 * s * mu_k
    check = 0.0
    for j in range(d):
        t = theta[j] + c * work[j]
        theta[j] = t
        check += t
    # P <- (P - P g g' P / (lambda + g' P g)) / lambda, kept exactly symmetric
    w = slope * slope * mu_k
    for a in range(d):
        wa = w * work[a]
        for b in range(a, d):
            v = (P[a * d + b] - wa * work[b]) / lam
            P[a * d + b] = v
            P[b * d + a] = v
    return mu_k, math.isfinite(check)


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH, inline="always")
def sg_step(
    hyper: Hyper,
    theta: np.ndarray,
    row: np.ndarray,
    y: float,
    x: float,
    slope: float,
    grad_sq: float,
    r: float,
) -> tuple[float, float, bool]:
    """One step of a scalar-gain rule (``proposed``, ``classical``, ``nlms``), in place.

    ``r_k = r_{k-1} + |g_k|^2``, ``mu_k`` from :func:`sentencing_cli.engine.stepsize.gain` and
    ``theta <- theta - mu_k s phi_k`` with ``s = dL/dx(y, x) h'(z)`` (so ``g_k dL/dx = s phi_k``).
    Returns ``(r_k, mu_k, finite)``; ``finite`` is false when the new ``theta`` is not finite.
    """
    r = accumulate(r, grad_sq)  # r_k = r_{k-1} + |grad f|^2
    mu_k = gain(hyper.rule, r, grad_sq, hyper.mu, hyper.beta1, hyper.beta2, hyper.eps)
    # theta_{k+1} = theta_k - mu_k grad f dL/dx(y_{k+1}, f)
    c = -mu_k * update_scale(hyper.loss, hyper.model, y, x, slope, hyper.loss_param)
    check = 0.0
    if c != 0.0:
        for j in range(theta.shape[0]):
            t = theta[j] + c * row[j]
            theta[j] = t
            check += t
    return r, mu_k, math.isfinite(check)


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH, inline="always")
def sg_update(
    hyper: Hyper,
    theta: np.ndarray,
    aux: np.ndarray,
    work: np.ndarray,
    row: np.ndarray,
    y: float,
    x: float,
    slope: float,
    grad_sq: float,
    r: float,
) -> tuple[float, float, bool]:
    """One learning step of any learner, in place: the step every compiled loop shares.

    Given the case's regressor ``row = phi_k`` (``(d,)``), its observation ``y = y_{k+1}``, the
    prediction ``x = h(z)``, the slope ``h'(z)`` and ``grad_sq = |g_k|^2 = h'(z)^2 |phi_k|^2``:
    ``r_k = r_{k-1} + |g_k|^2`` and, with ``s = dL/dx(y, x) h'(z)``,

    * ``proposed``, ``classical``, ``nlms``: :func:`sg_step`;
    * ``adagrad``: ``G_j <- G_j + g_{k,j}^2`` (``aux`` holds ``G``, ``(d,)``),
      ``theta_j <- theta_j - mu / sqrt(eps + G_j) s phi_{k,j}``; ``mu_k`` is the mean of the
      per-coordinate gains;
    * ``rls``: with ``P = aux`` (``(d * d,)``, row-major) and ``g = h'(z) phi_k``,
      ``K = P g / (lambda + g' P g)``, ``theta <- theta - (1/2) dL/dx K`` (for the squared loss,
      ``dL/dx = 2 (x - y)``, this is ``theta + K (y - x)``, the textbook update),
      ``P <- (P - K g' P) / lambda``; ``mu_k = 1 / (lambda + g' P g)``.

    ``work`` is a scratch vector ``(d,)``. Returns ``(r_k, mu_k, finite)``.
    """
    rule = hyper.rule
    if rule != ADAGRAD and rule != RLS:
        return sg_step(hyper, theta, row, y, x, slope, grad_sq, r)
    r = accumulate(r, grad_sq)  # r_k = r_{k-1} + |grad f|^2
    s = update_scale(hyper.loss, hyper.model, y, x, slope, hyper.loss_param)
    if rule == ADAGRAD:
        mu_k, finite = _adagrad_step(hyper, theta, aux, row, slope, s)
    else:
        mu_k, finite = _rls_step(hyper, theta, aux, work, row, slope, s)
    return r, mu_k, finite


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH, inline="always")
def _replay_loop(
    cases: Cases,
    hyper: Hyper,
    theta: np.ndarray,
    aux: np.ndarray,
    r: float,
    k: int,
    out: Outputs,
    every_rule: bool,
) -> tuple[int, int, float, int]:
    # The case loop of replay_kernel, inlined twice there: with every_rule a constant, the
    # compiler drops the branch not taken, and the scalar rules' loop carries no call to the
    # matrix learners' steps (which made it twice as slow at d = 20, benchmarks/RESULTS.md).
    phi = cases.phi
    n, d = phi.shape
    offset = cases.offset
    lower = cases.lower
    upper = cases.upper
    work = np.empty(d)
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
        x, slope = link(hyper.model, z, lower[b], upper[b], hyper.sigma)
        if not math.isfinite(x):
            return i, STOP_DIVERGED, r, k
        out.pred[i] = x
        grad_sq = slope * slope * norm_sq  # |grad f|^2 = h'(z)^2 |phi_k|^2
        out.grad_sq[i] = grad_sq
        if cases.learn[i]:
            yi = cases.y[i]
            out.loss[i] = loss_value(hyper.loss, yi, x, z, hyper.loss_param)
            if every_rule:
                r, mu_k, finite = sg_update(
                    hyper, theta, aux, work, phi[i], yi, x, slope, grad_sq, r
                )
            else:
                r, mu_k, finite = sg_step(hyper, theta, phi[i], yi, x, slope, grad_sq, r)
            if not finite:
                return i, STOP_DIVERGED, r, k
            k += 1
        else:
            out.loss[i] = np.nan
            mu_k = 0.0
        out.gain[i] = mu_k
        out.r[i] = r
    return n, STOP_OK, r, k


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH)
def replay_kernel(
    cases: Cases,
    hyper: Hyper,
    theta: np.ndarray,
    aux: np.ndarray,
    r: float,
    k: int,
    out: Outputs,
) -> tuple[int, int, float, int]:
    """Replay ``n`` cases through a learner, updating ``theta`` (and ``aux``) in place.

    Args:
        cases: the batch (:class:`Cases`).
        hyper: codes and hyper-parameters (:class:`Hyper`).
        theta: float64 ``(d,)``, the estimate before the first case; updated in place.
        aux: the learner's own state, updated in place: ``adagrad`` ``G`` ``(d,)``, ``rls``
            ``P`` ``(d * d,)``; empty for the scalar-gain rules.
        r, k: ``r`` and the update count before the first case.
        out: per-case records (:class:`Outputs`).

    Returns:
        ``(stop, status, r, k)``: ``stop == n`` and ``status == STOP_OK`` when every case was
        replayed; otherwise ``stop`` is the index of the case whose regressor was not finite
        (``STOP_BAD_INPUT``) or whose prediction or update was not finite (``STOP_DIVERGED``).
        Outputs before ``stop`` are valid; ``theta`` is then no longer usable.
    """
    if hyper.rule == ADAGRAD or hyper.rule == RLS:
        return _replay_loop(cases, hyper, theta, aux, r, k, out, True)
    return _replay_loop(cases, hyper, theta, aux, r, k, out, False)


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

#
# Why only the proposed rule, and only d <= 32 (measured, benchmarks/RESULTS.md, "Engine kernel"):
# * classical (mu / r_k) and nlms (mu / (eps + |g_k|^2)) gains are one division, no log or pow:
#   there is nothing for SIMD to take over, and the one-loop kernel is already faster than the
#   proposed rule's blocks (linear, d = 20: 43.8 ns per case classical one loop against 69.0 ns
#   proposed blocks);
# * adagrad's d square roots and divisions per case are vectorised by the compiled loop over j
#   (see _adagrad_step), and its update needs them inside that loop: a separate pass would read
#   G twice;
# * rls is O(d^2) per case in the P update; the gain is a by-product of P phi_k;
# * above d = 32 reading phi dominates (d = 200: one loop 368.5 ns, blocks 448.3 ns): the second
#   read of each row in step (3) costs more than the scalar log and pow it saves.

#: Bytes of ``phi`` per block (about half an L2 cache: step (3) re-reads the rows step (1) read).
LINEAR_BLOCK_BYTES = 1 << 20
#: Largest ``d`` sent through :func:`replay_linear` by
#:func:`sentencing_cli.engine.online.replay`: above
#: it the recursion is bound by reading ``phi`` and the gain is no longer the bottleneck.
LINEAR_BLOCK_MAX_DIM = 32


@numba.njit(cache=True, nogil=True, fastmath=_FASTMATH)
def linear_pass(
    block: Cases,
    hyper: Hyper,
    theta: np.ndarray,
    k: int,
    out: Outputs,
    nxt: Cases,
    next_out: Outputs,
    r: float,
) -> tuple[int, int, int, int, float]:
    """Step (3) for one block (``block``, ``out``) fused with step (1) for the next (``nxt``).

    Updates ``theta`` in place with the gains ``mu_k`` already in ``out.gain``; fills
    ``out.pred`` and ``out.loss``, and ``next_out.grad_sq`` and ``next_out.r`` for the next block.
    Returns ``(stop, status, k, next_stop, r)``: ``stop`` and ``status`` as in
    :func:`replay_kernel` for this block; ``next_stop`` the first case of the next block whose
    ``|phi_k|^2`` is not finite (its length if none) and ``r`` the value after the next block's
    cases before ``next_stop``.
    """
    phi = block.phi
    n, d = phi.shape
    offset = block.offset
    per_case_offset = offset.shape[0] == n
    next_phi = nxt.phi
    n_next = next_phi.shape[0]
    next_stop = n_next
    for i in range(max(n, n_next)):
        if i < next_stop:
            norm_sq = 0.0
            for j in range(d):
                p = next_phi[i, j]
                norm_sq += p * p
            if math.isfinite(norm_sq):
                next_out.grad_sq[i] = norm_sq  # |grad f|^2 = |phi_k|^2 for h(z) = z
                if nxt.learn[i]:
                    r = accumulate(r, norm_sq)  # r_k = r_{k-1} + |grad f|^2
                next_out.r[i] = r
            else:
                next_stop = i
        if i < n:
            # x = f(phi_k, theta_k) = o_k + phi_k' theta_k
            z = offset[i if per_case_offset else 0]
            for j in range(d):
                z += phi[i, j] * theta[j]
            if not math.isfinite(z):
                return i, STOP_DIVERGED, k, next_stop, r
            out.pred[i] = z
            if block.learn[i]:
                yi = block.y[i]
                out.loss[i] = loss_value(hyper.loss, yi, z, z, hyper.loss_param)
                # theta_{k+1} = theta_k - mu_k phi_k dL/dx(y_{k+1}, f)
                c = -out.gain[i] * update_scale(hyper.loss, LINEAR, yi, z, 1.0, hyper.loss_param)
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
                out.loss[i] = np.nan
    return n, STOP_OK, k, next_stop, r


def replay_linear(
    cases: Cases,
    hyper: Hyper,
    theta: np.ndarray,
    aux: np.ndarray,
    r: float,
    k: int,
    out: Outputs,
) -> tuple[int, int, float, int]:
    """:func:`replay_kernel` for the linear model under the proposed rule, block by block.

    Same arguments, outputs and return value (``lower``, ``upper`` and ``aux`` are ignored);
    ``mu_k`` is computed with :func:`sentencing_cli.engine.stepsize.gains` (see the comment above).

    >>> phi = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]])
    >>> y = np.array([1.0, 2.0, 3.0])
    >>> cases = Cases(phi, y, np.empty(1), np.empty(1), np.zeros(1), np.ones(3, dtype=bool))
    >>> hyper = Hyper(LINEAR, 0, 0, 0.3, 0.5, 0.51, 1.0, 0.0, 1.0, 1.0)
    >>> out = new_outputs(3)
    >>> replay_linear(cases, hyper, np.zeros(2), np.empty(0), 2.0, 0, out)
    (3, 0, 10.0, 3)
    >>> out.pred.round(3).tolist()  # the predictions
    [0.0, 0.213, 0.876]
    """
    phi, learn = cases.phi, cases.learn
    n, d = phi.shape
    if n == 0:
        return 0, STOP_OK, r, k
    block = max(1, LINEAR_BLOCK_BYTES // (8 * d))
    starts = [*range(0, n, block), n]
    r_initial = r
    shared_offset = cases.offset.shape[0] != n

    def part(a: int, b: int) -> Cases:
        off = cases.offset if shared_offset else cases.offset[a:b]
        return Cases(phi[a:b], cases.y[a:b], cases.lower, cases.upper, off, learn[a:b])

    def outs(a: int, b: int) -> Outputs:
        return Outputs(*(f[a:b] for f in out))

    # Step (1) for the first block, fused with an empty step (3).
    b = starts[1]
    _, _, _, bad, r = linear_pass(
        part(0, 0), hyper, theta, k, outs(0, 0), part(0, b), outs(0, b), r
    )
    for a, b, c in zip(starts[:-1], starts[1:], [*starts[2:], n], strict=True):
        end = a + bad  # cases a .. end-1 of this block have a finite |phi_k|^2
        mu_k = out.gain[a:end]
        stepsize_gains(
            hyper.rule, out.r[a:end], out.grad_sq[a:end], hyper.mu, hyper.beta1, hyper.beta2, mu_k
        )
        skip = ~learn[a:end]
        if skip.any():
            mu_k[skip] = 0.0  # mu_k = 0 for a case not learned from
        if end < b:
            c = b  # bad input in this block: do not start the next one
        stop, status, k, bad, r = linear_pass(
            part(a, end), hyper, theta, k, outs(a, end), part(b, c), outs(b, c), r
        )
        if status != STOP_OK or end < b:
            i = a + stop if status != STOP_OK else end
            # r as it was before the failing case (theta is no longer usable anyway)
            return (
                i,
                (status if status != STOP_OK else STOP_BAD_INPUT),
                _r_before(out.r, i, r_initial),
                k,
            )
    return n, STOP_OK, float(out.r[n - 1]), k


def _r_before(out_r: np.ndarray, i: int, r_initial: float) -> float:
    return float(out_r[i - 1]) if i > 0 else r_initial
