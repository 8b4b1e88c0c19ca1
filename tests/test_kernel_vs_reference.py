"""The compiled replay (through the public ``replay()``) against the plain-Python reference.

Every model, every loss it admits and both step-size rules, over 2,000 steps, to 1e-12; plus the
bound layouts the kernel accepts (one shared pair or one pair per case), which must give identical
results, bit for bit, and chunked replay with each layout.
"""

from __future__ import annotations

import numpy as np
import pytest

from sentencing_cli import DivergenceError, EngineConfig, EngineState, replay
from sentencing_cli.engine.losses import LOSSES
from sentencing_cli.engine.models import MODELS
from sentencing_cli.engine.reference import reference_replay

N_STEPS = 2000
D = 5

COMBOS = [
    (model, loss)
    for model in sorted(set(MODELS) - {"sigmoid"})
    for loss in sorted(LOSSES)
    if loss != "cross_entropy" or model == "logistic"
]


def _stream(model: str, loss: str, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    phi = 0.7 * rng.standard_normal((N_STEPS, D))
    index = phi @ rng.standard_normal(D)
    lower = rng.uniform(-1.5, -0.5, N_STEPS)
    upper = lower + rng.uniform(0.5, 2.5, N_STEPS)
    if loss == "cross_entropy":
        y = (rng.uniform(size=N_STEPS) < 1 / (1 + np.exp(-index))).astype(float)
    elif loss == "squared_hinge":
        y = np.where(index + 0.3 * rng.standard_normal(N_STEPS) > 0, 1.0, -1.0)
    elif model == "saturated":
        y = np.clip(index + rng.standard_normal(N_STEPS), lower, upper)
    else:
        y = index + 0.3 * rng.standard_normal(N_STEPS)
    learn = rng.uniform(size=N_STEPS) > 0.1  # some cases predicted only
    return {"phi": phi, "y": y, "lower": lower, "upper": upper, "learn": learn}


@pytest.mark.parametrize("rule", ["proposed", "classical"])
@pytest.mark.parametrize(("model", "loss"), COMBOS)
def test_kernel_matches_reference(model: str, loss: str, rule: str) -> None:
    cfg = EngineConfig(model=model, loss=loss, rule=rule, huber_delta=0.5, quantile_tau=0.3)
    s = _stream(model, loss)
    bounds = {"lower": s["lower"], "upper": s["upper"]} if model == "saturated" else {}
    theta0 = np.full(D, 0.1)
    state = EngineState.initial(cfg, D, theta0=theta0)
    res = replay(s["phi"], s["y"], state, learn=s["learn"], **bounds)
    ref = reference_replay(
        s["phi"].tolist(),
        s["y"].tolist(),
        cfg,
        theta0.tolist(),
        cfg.r_initial,
        0,
        s["lower"].tolist() if bounds else None,
        s["upper"].tolist() if bounds else None,
        s["learn"].tolist(),
    )
    tol = {"rtol": 1e-12, "atol": 1e-12}
    np.testing.assert_allclose(res.predictions, ref["predictions"], **tol)
    np.testing.assert_allclose(res.losses, ref["losses"], equal_nan=True, **tol)
    np.testing.assert_allclose(res.grad_sq, ref["grad_sq"], **tol)
    np.testing.assert_allclose(res.gains, ref["gains"], **tol)
    np.testing.assert_allclose(res.r, ref["r"], **tol)
    np.testing.assert_allclose(res.state.theta, ref["theta"], **tol)
    assert res.state.r == pytest.approx(ref["r_final"], rel=1e-12)
    assert res.state.k == ref["k"] == int(s["learn"].sum())
    # The run must have moved theta: a kernel that never updates would match a broken reference.
    assert np.abs(res.state.theta - theta0).max() > 1e-3


def _assert_same(a: object, b: object) -> None:
    for name in ("predictions", "losses", "grad_sq", "gains", "r"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.state.theta, b.state.theta)
    assert a.state.r == b.state.r
    assert a.state.k == b.state.k


@pytest.mark.parametrize("rule", ["proposed", "classical"])
def test_shared_bounds_equal_per_case_bounds(rule: str) -> None:
    cfg = EngineConfig(model="saturated", rule=rule, noise_sd=0.7)
    s = _stream("saturated", "squared", seed=1)
    n = N_STEPS
    shared = replay(s["phi"], s["y"], config=cfg, lower=-0.8, upper=1.3)
    per_case = replay(s["phi"], s["y"], config=cfg, lower=np.full(n, -0.8), upper=np.full(n, 1.3))
    _assert_same(shared, per_case)
    mixed = replay(s["phi"], s["y"], config=cfg, lower=-0.8, upper=np.full(n, 1.3))
    _assert_same(shared, mixed)


@pytest.mark.parametrize("per_case", [True, False])
@pytest.mark.parametrize("model", ["linear", "saturated"])
def test_chunked_equals_one_pass(model: str, per_case: bool) -> None:
    cfg = EngineConfig(model=model)
    s = _stream(model, "squared", seed=2)
    if model == "saturated":
        lo, hi = (s["lower"], s["upper"]) if per_case else (-1.0, 1.5)
    else:
        lo = hi = None
    one = replay(s["phi"], s["y"], config=cfg, lower=lo, upper=hi, learn=s["learn"])
    state = EngineState.initial(cfg, D)
    parts = []
    for a, b in [(0, 1), (1, 333), (333, 334), (334, 1500), (1500, N_STEPS)]:
        sl = slice(a, b)
        kw = {}
        if lo is not None:
            kw = {"lower": lo[sl], "upper": hi[sl]} if per_case else {"lower": lo, "upper": hi}
        part = replay(s["phi"][sl], s["y"][sl], state, learn=s["learn"][sl], **kw)
        parts.append(part)
        state = part.state
    for name in ("predictions", "losses", "grad_sq", "gains", "r"):
        joined = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_array_equal(joined, getattr(one, name), err_msg=name)
    np.testing.assert_array_equal(state.theta, one.state.theta)
    assert (state.r, state.k, state.n_seen) == (one.state.r, one.state.k, one.state.n_seen)


def test_update_divergence_still_detected() -> None:
    # The classical rule with a huge mu on huge regressors blows theta up within a few cases.
    cfg = EngineConfig(rule="classical", mu=1e6, r0=1e-300)
    rng = np.random.default_rng(3)
    phi = 1e50 * rng.standard_normal((400, D))
    y = 1e50 * rng.standard_normal(400)
    with pytest.raises(DivergenceError) as info:
        replay(phi, y, config=cfg)
    stop = info.value.case_index
    last = info.value.last_state
    assert 0 < stop < 400
    assert last.n_seen == stop
    assert np.all(np.isfinite(last.theta))
    # The cases before the failing one replay without error and give that state.
    again = replay(phi[:stop], y[:stop], config=cfg)
    np.testing.assert_array_equal(again.state.theta, last.theta)


@pytest.mark.parametrize("shared", [True, False])
def test_prediction_divergence_still_detected(shared: bool) -> None:
    # phi' theta overflows at case 2, so the saturated prediction is not finite there.
    cfg = EngineConfig(model="saturated")
    phi = np.ones((5, D))
    phi[2] = 1e150  # |phi|^2 stays finite, phi' theta does not
    lo, hi = (-1.0, 1.0) if shared else (np.full(5, -1.0), np.full(5, 1.0))
    state = EngineState.initial(cfg, D, theta0=np.full(D, 1e160))
    with pytest.raises(DivergenceError) as info:
        replay(phi, np.zeros(5), state, lower=lo, upper=hi)
    assert info.value.case_index == 2
    assert info.value.last_state.n_seen == 2


def test_bad_bound_shape_is_a_config_error() -> None:
    from sentencing_cli.errors import ConfigError

    cfg = EngineConfig(model="saturated")
    with pytest.raises(ConfigError, match="lower must have shape"):
        replay(np.ones((4, 2)), np.ones(4), config=cfg, lower=np.zeros(3), upper=1.0)
    with pytest.raises(ConfigError, match="lower < upper"):
        replay(np.ones((4, 2)), np.ones(4), config=cfg, lower=1.0, upper=1.0)


@pytest.fixture(params=["blocks", "tiny blocks", "general kernel"])
def linear_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Which implementation replay() uses for the linear model with the proposed rule."""
    import sentencing_cli.engine.kernel
    import sentencing_cli.engine.online

    if request.param == "tiny blocks":  # 7 cases per block: many block boundaries
        monkeypatch.setattr(sentencing_cli.engine.kernel, "LINEAR_BLOCK_BYTES", 8 * D * 7)
    elif request.param == "general kernel":
        monkeypatch.setattr(sentencing_cli.engine.online, "LINEAR_BLOCK_MAX_DIM", 0)
    return request.param


@pytest.mark.parametrize("loss", sorted(set(LOSSES) - {"cross_entropy"}))
def test_linear_paths_match_reference(linear_path: str, loss: str) -> None:
    cfg = EngineConfig(loss=loss, huber_delta=0.5, quantile_tau=0.3)
    s = _stream("linear", loss, seed=4)
    res = replay(s["phi"], s["y"], config=cfg, learn=s["learn"])
    ref = reference_replay(
        s["phi"].tolist(), s["y"].tolist(), cfg, [0.0] * D, cfg.r_initial, 0, None, None,
        s["learn"].tolist(),
    )  # fmt: skip
    tol = {"rtol": 1e-12, "atol": 1e-12}
    for name in ("predictions", "grad_sq", "gains", "r"):
        np.testing.assert_allclose(getattr(res, name), ref[name], err_msg=name, **tol)
    np.testing.assert_allclose(res.losses, ref["losses"], equal_nan=True, **tol)
    np.testing.assert_allclose(res.state.theta, ref["theta"], **tol)
    assert (res.state.r, res.state.k) == (ref["r"][-1], ref["k"])


def test_linear_chunked_equals_one_pass(linear_path: str) -> None:
    cfg = EngineConfig()
    s = _stream("linear", "squared", seed=5)
    one = replay(s["phi"], s["y"], config=cfg, learn=s["learn"])
    state = EngineState.initial(cfg, D)
    parts = []
    for a, b in [(0, 3), (3, 10), (10, 11), (11, 1234), (1234, N_STEPS)]:
        parts.append(replay(s["phi"][a:b], s["y"][a:b], state, learn=s["learn"][a:b]))
        state = parts[-1].state
    for name in ("predictions", "losses", "grad_sq", "gains", "r"):
        joined = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_array_equal(joined, getattr(one, name), err_msg=name)
    np.testing.assert_array_equal(state.theta, one.state.theta)
    assert (state.r, state.k) == (one.state.r, one.state.k)


@pytest.mark.parametrize("bad", [0, 6, 7, 8, 20, 49])
def test_linear_bad_regressor_named(linear_path: str, bad: int) -> None:
    from sentencing_cli.errors import ConfigError

    s = _stream("linear", "squared", seed=6)
    phi = s["phi"][:50].copy()
    phi[bad, 3] = np.inf
    with pytest.raises(ConfigError, match=f"case {bad} \\(0-based\\), column 3"):
        replay(phi, s["y"][:50], config=EngineConfig())


def test_linear_divergence_before_bad_regressor(linear_path: str) -> None:
    # Divergence at an early case is reported even though a later case has a NaN regressor.
    cfg = EngineConfig(mu=1e6, beta2=0.0, beta3=1e-300)
    phi = 1e100 * np.ones((30, D))
    phi[25, 0] = np.nan
    with pytest.raises(DivergenceError) as info:
        replay(phi, 1e200 * np.ones(30), config=cfg)
    assert info.value.case_index < 25


@pytest.mark.parametrize(("beta1", "beta2"), [(0.5, 0.51), (0.75, 0.0), (0.6, 0.3)])
def test_vectorised_gains_do_not_depend_on_position(beta1: float, beta2: float) -> None:
    # Chunked replay equals one pass only if mu_k is the same whatever block it is computed in.
    # (numpy's SIMD log/power differ from the scalar libm in a few % of values, so a fallback
    # to a scalar path for short slices would show here.)
    from sentencing_cli.engine.stepsize import PROPOSED, gain, gains

    rng = np.random.default_rng(7)
    g2 = rng.chisquare(20, 5000)
    r = 2.0 + np.cumsum(g2)
    whole = gains(PROPOSED, r, g2, 0.3, beta1, beta2, np.empty_like(r))
    for a in range(0, 600, 7):
        for length in (1, 2, 3, 5, 9, 17):
            sl = slice(a, a + length)
            part = gains(PROPOSED, r[sl], g2[sl], 0.3, beta1, beta2, np.empty(length))
            np.testing.assert_array_equal(part, whole[sl])
    pairs = zip(r, g2, strict=True)
    scalar = np.array([gain(PROPOSED, ri, gi, 0.3, beta1, beta2) for ri, gi in pairs])
    np.testing.assert_allclose(whole, scalar, rtol=1e-14)
