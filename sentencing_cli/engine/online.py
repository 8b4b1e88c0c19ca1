"""The engine's public entry point: replay a batch of cases through one SG algorithm.

:func:`replay` validates the arrays, calls the compiled kernel
(:mod:`sentencing_cli.engine.kernel`) and
returns the per-case records together with the final
:class:`~sentencing_cli.engine.state.EngineState`,
which can be fed back in to continue (chunked replay equals one pass, bit for bit).

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> phi = rng.normal(size=(2000, 3))
>>> theta_star = np.array([1.0, -2.0, 0.5])
>>> y = phi @ theta_star + 0.1 * rng.normal(size=2000)
>>> res = replay(phi, y, config=EngineConfig(model="linear"))
>>> res.predictions.shape, res.state.k
((2000,), 2000)
>>> bool(np.abs(res.state.theta - theta_star).max() < 0.05)
True
>>> first = replay(phi[:700], y[:700])
>>> rest = replay(phi[700:], y[700:], first.state)
>>> bool(np.array_equal(rest.state.theta, res.state.theta))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sentencing_cli.engine.algorithms import PROPOSED, is_learner
from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.kernel import (
    LINEAR_BLOCK_MAX_DIM,
    STOP_BAD_INPUT,
    Cases,
    new_outputs,
    replay_kernel,
    replay_linear,
)
from sentencing_cli.engine.models import LINEAR, SATURATED, predict
from sentencing_cli.errors import ConfigError, DivergenceError

__all__ = ["ReplayResult", "oracle_predict", "replay"]


@dataclass
class ReplayResult:
    """Per-case records of a replay and the final state.

    Attributes:
        predictions: ``f(phi_k, theta_k)``, the prediction made *before* case ``k`` was learned
            from, shape ``(n,)``.
        losses: ``L(y_k, prediction)``; NaN for cases not learned from.
        grad_sq: ``|grad_theta f(phi_k, theta_k)|^2``.
        gains: the step size ``mu_k`` used (0 for cases not learned from).
        r: ``r_k`` after the case.
        state: the state after the last case.
    """

    predictions: np.ndarray
    losses: np.ndarray
    grad_sq: np.ndarray
    gains: np.ndarray
    r: np.ndarray
    state: EngineState


from sentencing_cli.engine.state import EngineState  # noqa: E402  (after ReplayResult for the doc order)


def _as_vector(name: str, value: object, n: int) -> np.ndarray:
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))
    except ValueError:
        shape = np.shape(value)
        raise ConfigError(f"{name} must have shape ({n},), got {shape}") from None
    return np.ascontiguousarray(arr)


def _bounds(
    lower: np.ndarray | float | None, upper: np.ndarray | float | None, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """The bounds as the kernel wants them: two ``(1,)`` arrays when one pair serves every case
    (scalars, or absent: no ``n``-long arrays are allocated), else two ``(n,)`` arrays."""
    lo = np.asarray(-np.inf if lower is None else lower, dtype=np.float64)
    hi = np.asarray(np.inf if upper is None else upper, dtype=np.float64)
    if lo.size == 1 and hi.size == 1:
        return lo.reshape(1).copy(), hi.reshape(1).copy()
    return _as_vector("lower", lo, n), _as_vector("upper", hi, n)


def _prepare(
    phi: np.ndarray,
    y: np.ndarray,
    state: EngineState,
    lower: np.ndarray | float | None,
    upper: np.ndarray | float | None,
    learn: np.ndarray | None,
    offset: np.ndarray | float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    phi = np.ascontiguousarray(np.asarray(phi, dtype=np.float64))
    if phi.ndim != 2:
        raise ConfigError(f"phi must be a 2-d array (n, d), got shape {phi.shape}")
    n, d = phi.shape
    if d != state.dim:
        raise ConfigError(f"phi has {d} columns but the state has {state.dim} coefficients")
    y = _as_vector("y", y, n)
    saturated = state.config.codes[0] == SATURATED
    if saturated and (lower is None or upper is None):
        raise ConfigError("the saturated model needs lower and upper bounds")
    lo, hi = _bounds(lower, upper, n)
    if learn is None:
        mask = np.isfinite(y)
    else:
        mask = np.ascontiguousarray(np.asarray(learn, dtype=np.bool_).reshape(-1))
        if mask.shape != (n,):
            raise ConfigError(f"learn must have shape ({n},), got {mask.shape}")
        bad = mask & ~np.isfinite(y)
        if bad.any():
            raise ConfigError(
                f"case {int(np.argmax(bad))} is to be learned from but y is not finite"
            )
    if saturated:
        wrong = ~(lo < hi)
        if wrong.any():
            i = int(np.argmax(wrong))
            where = f"case {i}: " if lo.size == n and n > 1 else ""
            raise ConfigError(
                f"{where}saturation bounds need lower < upper, got {lo[i]} >= {hi[i]}"
            )
    off = _offset(offset, n)
    return phi, y, lo, hi, mask, off


def _offset(offset: np.ndarray | float | None, n: int) -> np.ndarray:
    """The offset as the kernel wants it: ``(1,)`` when shared (or absent), else ``(n,)``."""
    off = np.asarray(0.0 if offset is None else offset, dtype=np.float64)
    off = off.reshape(1).copy() if off.size == 1 else _as_vector("offset", off, n)
    if not np.all(np.isfinite(off)):
        i = int(np.argmax(~np.isfinite(off)))
        raise ConfigError(f"the offset is not finite at case {i}")
    return off


def replay(
    phi: np.ndarray,
    y: np.ndarray,
    state: EngineState | None = None,
    *,
    config: EngineConfig | None = None,
    lower: np.ndarray | float | None = None,
    upper: np.ndarray | float | None = None,
    learn: np.ndarray | None = None,
    offset: np.ndarray | float | None = None,
    groups: np.ndarray | None = None,
) -> ReplayResult:
    """Replay cases in order through one algorithm: predict each case, then learn from it.

    Every name of :data:`sentencing_cli.engine.algorithms.ALGORITHMS` is accepted as
    ``config.rule``: the learners run the compiled kernel; the references
    (:mod:`sentencing_cli.engine.references`) predict from past targets. ``hindsight_ols`` fits
    the arrays it is given once, unless its state was already fitted
    (:func:`sentencing_cli.engine.references.NormalEquations`): pass the whole table.

    Args:
        phi: regressors ``phi_k``, shape ``(n, d)``.
        y: observations ``y_{k+1}``, shape ``(n,)``; NaN marks a case with nothing to learn.
        state: where to start; ``None`` starts from ``EngineState.initial(config, d)``.
        config: used only when ``state`` is ``None`` (default :class:`EngineConfig()`).
        lower, upper: saturation bounds ``L_k``, ``U_k`` (arrays or scalars), needed by the
            saturated model.
        learn: which cases update the estimate (default: where ``y`` is finite).
        offset: a known term ``o_k`` of the index, ``f = h(o_k + phi_k' theta)`` (array or
            scalar; default 0). Its coefficient is fixed at 1 and not learned; the gradient
            ``h'(z) phi_k`` is unchanged. Used to start each case at its statutory floor.
        groups: per-case group labels, needed by ``group_median`` only.

    Returns:
        A :class:`ReplayResult`. The input ``state`` is not modified.

    Raises:
        ConfigError: inconsistent inputs (shapes, bounds, non-finite regressors).
        DivergenceError: a prediction or the estimate became non-finite; the error names the case
            index and carries the last finite state.
    """
    if state is None:
        phi_arr = np.asarray(phi)
        if phi_arr.ndim != 2:
            raise ConfigError(f"phi must be a 2-d array (n, d), got shape {phi_arr.shape}")
        state = EngineState.initial(config or EngineConfig(), phi_arr.shape[1])
    elif config is not None and config != state.config:
        raise ConfigError("give either a state or a config, not a different config for a state")
    phi, y, lo, hi, mask, off = _prepare(phi, y, state, lower, upper, learn, offset)
    n = phi.shape[0]
    cfg = state.config
    if not is_learner(cfg.rule):
        pred, losses, new = _replay_reference(phi, y, state, mask, off, groups)
        zeros = np.zeros(n)
        return ReplayResult(pred, losses, zeros, zeros.copy(), np.full(n, state.r), new)
    hyper = cfg.hyper
    theta = state.theta.copy()
    aux = state.aux_array()
    out = new_outputs(n)
    # The linear model's proposed gain is theta-free: compute it block-wise with SIMD (kernel.py).
    fast = hyper.model == LINEAR and hyper.rule == PROPOSED and phi.shape[1] <= LINEAR_BLOCK_MAX_DIM
    run = replay_linear if fast else replay_kernel
    stop, status, r, k = run(
        Cases(phi, y, lo, hi, off, mask), hyper, theta, aux, state.r, state.k, out
    )
    if status == STOP_BAD_INPUT:
        j = int(np.argmax(~np.isfinite(phi[stop])))
        raise ConfigError(
            f"phi has a non-finite value at case {state.n_seen + stop} (0-based), column {j}"
        )
    if stop < n:
        # Replay the cases before the failing one again to recover the last finite state exactly.
        last = (
            state
            if stop == 0
            else replay(
                phi[:stop],
                y[:stop],
                state,
                lower=lo[:stop] if lo.size == n else lo,
                upper=hi[:stop] if hi.size == n else hi,
                learn=mask[:stop],
                offset=off[:stop] if off.size == n else off,
            ).state
        )
        raise DivergenceError(
            f"the recursion diverged at case {state.n_seen + stop} (0-based, in replay order):"
            f" prediction or estimate not finite; last finite state after {last.n_seen} cases"
            f" (k = {last.k}, r = {last.r:.6g}, max |theta| = {np.abs(last.theta).max():.6g})",
            case_index=state.n_seen + stop,
            last_state=last,
        )
    new_state = EngineState(
        cfg, theta, r, k, state.n_seen + n, state.feature_names, dict(state.meta),
        _aux_back(cfg.rule, aux, theta.size),
    )  # fmt: skip
    return ReplayResult(*out, state=new_state)


def _aux_back(rule: str, aux: np.ndarray, dim: int) -> dict[str, object]:
    """The kernel's flat ``aux`` array as the state's JSON-ready dict."""
    if rule == "adagrad":
        return {"G": aux.tolist()}
    if rule == "rls":
        return {"P": aux.reshape(dim, dim).tolist()}
    return {}


def oracle_predict(
    phi: np.ndarray,
    theta_star: np.ndarray,
    config: EngineConfig,
    *,
    lower: np.ndarray | float | None = None,
    upper: np.ndarray | float | None = None,
    offset: np.ndarray | float | None = None,
) -> np.ndarray:
    """The optimal predictor ``f(phi_k, theta*)`` for a known ``theta*`` (synthetic runs).

    Regret against it is ``L(f(phi_k, theta*), f(phi_k, theta_k))``.

    >>> oracle_predict(np.eye(2), np.array([1.0, 2.0]), EngineConfig())
    array([1., 2.])
    """
    return np.asarray(
        predict(
            np.atleast_2d(phi),
            theta_star,
            config.model,
            lower=lower,
            upper=upper,
            sigma=config.noise_sd,
            offset=offset,
        )
    )


def _replay_reference(
    phi: np.ndarray,
    y: np.ndarray,
    state: EngineState,
    learn: np.ndarray,
    offset: np.ndarray,
    groups: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, EngineState]:
    """Replay a batch through a reference (:mod:`sentencing_cli.engine.references`):
    ``(predictions, losses, new state)``.

    The losses are the configuration's loss at each prediction (NaN where not learned from); the
    state's ``theta``, ``r`` and ``k`` are those of a learner that never moves, except that ``k``
    counts the targets learned from and ``hindsight_ols``'s ``theta`` is its fit.
    """
    from sentencing_cli.engine import references as refs

    cfg = state.config
    rule = cfg.rule
    aux = dict(state.aux)
    theta = state.theta
    n = phi.shape[0]
    if rule == "mean":
        pred, s, c, m = refs.running_mean(
            y, learn, float(aux["sum"]), float(aux["compensation"]), int(aux["count"])
        )
        aux = {"sum": s, "compensation": c, "count": m}
    elif rule == "median":
        pred, med = refs.running_median(y, learn, refs.MedianState.from_dict(aux))
        aux = med.to_dict()
    elif rule == "group_median":
        if groups is None or len(groups) != n:
            raise ConfigError("group_median needs a group label for every case")
        states = {k: refs.MedianState.from_dict(v) for k, v in dict(aux["groups"]).items()}
        pred, states, overall = refs.group_median(
            y, learn, groups, states, refs.MedianState.from_dict(aux["overall"])
        )
        aux = {"overall": overall.to_dict(), "groups": {k: v.to_dict() for k, v in states.items()}}
    elif rule == "hindsight_ols":
        if not aux.get("fitted"):
            ne = refs.NormalEquations(phi.shape[1])
            ne.add(phi, y, learn, offset)
            theta = ne.solve()
            aux = {"fitted": True}
        # o_k + phi_k' theta_hat
        pred = phi @ theta + (offset if offset.shape[0] == n else offset[0])
    else:  # pragma: no cover - the registry and this function list the same references
        raise ConfigError(f"{rule} is not a reference")
    losses = refs.reference_losses(cfg.codes[1], y, pred, learn, cfg.loss_param)
    new = EngineState(
        cfg, theta, state.r, state.k + int(learn.sum()), state.n_seen + n, state.feature_names,
        dict(state.meta), aux,
    )  # fmt: skip
    return pred, losses, new


def fitted_ols_state(state: EngineState, theta: np.ndarray) -> EngineState:
    """``state`` (a ``hindsight_ols`` state) with its fit set to ``theta``."""
    new = state.copy()
    new.theta = np.asarray(theta, np.float64).copy()
    new.aux = {"fitted": True}
    return new
