"""The compiled replay kernel (through the public ``replay()``) against the plain-Python reference,
chunked replay, bounds, offsets, divergence and the properties the paper's analysis relies on.

One file, stacked parametrisation: every step-size rule in :data:`RULES` x every model with every
loss it admits (:data:`MODEL_LOSS`) x two input layouts (:data:`LAYOUTS`), to 1e-12 against the
reference. To add an algorithm to every comparison, add its rule name to :data:`RULES`.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sentencing_cli import ConfigError, DivergenceError, EngineConfig, EngineState, replay
from sentencing_cli.engine.losses import LOSSES
from sentencing_cli.engine.models import MODELS
from sentencing_cli.engine.models import predict as sc_predict
from sentencing_cli.engine.reference import reference_replay

#: Step-size rules compared with the reference: one line per algorithm.
RULES = [
    "proposed",
    "classical",
]
#: Every model with every loss it admits (cross-entropy needs a probability: logistic only).
MODEL_LOSS = [
    (model, loss)
    for model in sorted(set(MODELS) - {"sigmoid"})
    for loss in sorted(LOSSES)
    if loss != "cross_entropy" or model == "logistic"
]
#: How cases are marked "predict only" and how the saturation bounds are given:
#: ``missing``: NaN observations, an offset o_k, per-case bounds for every model (3,000, d = 4);
#: ``learn``: an explicit learn mask, per-case bounds for the saturated model only (2,000, d = 5).
LAYOUTS = ["missing", "learn"]

N_STEPS = 3000
D = 4


def _stream(model: str, loss: str, n: int, seed: int, d: int = D) -> dict:
    """Data that suits the model and loss: bounds for the saturated model, labels for the
    classification losses, 5% of the cases marked "not learned from" (``skip``), an offset."""
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(n, d))
    phi[:, 0] = 1.0
    theta_star = np.resize(np.array([1.5, -1.0, 0.5, 2.0]), d)
    z = phi @ theta_star
    if loss == "squared_hinge":
        y = np.where(z >= 0, 1.0, -1.0)
    elif loss == "cross_entropy":
        y = (rng.uniform(size=n) < 1 / (1 + np.exp(-z))).astype(float)
    elif model == "saturated":
        y = np.clip(z + rng.normal(size=n), -1.0, 3.0)
    else:
        y = z + 0.3 * rng.normal(size=n)
    skip = rng.uniform(size=n) < 0.05  # cases with no month term: predicted, not learned
    lower = np.full(n, -1.0) + 0.1 * rng.uniform(size=n)
    upper = np.full(n, 3.0) + 0.1 * rng.uniform(size=n)
    # a known per-case term of the index (e.g. a tier floor); its coefficient is fixed at 1
    offset = 0.5 * rng.choice([0.0, 1.0, -1.0], size=n)
    y_missing = y.copy()
    y_missing[skip] = np.nan
    return {
        "phi": phi,
        "y": y_missing,  # NaN where not learned
        "y_finite": y,
        "learn": ~skip,
        "lower": lower,
        "upper": upper,
        "offset": offset,
    }


def _config(model: str, loss: str, rule: str, layout: str = "missing") -> EngineConfig:
    if layout == "missing":
        # ReLU has zero gradient at theta = 0 (a dead unit): start it elsewhere
        theta0 = 0.1 if model == "relu" else 0.0
        return EngineConfig(
            model=model, loss=loss, rule=rule, noise_sd=0.8, huber_delta=0.7,
            quantile_tau=0.3, theta0=theta0,
        )  # fmt: skip
    return EngineConfig(
        model=model, loss=loss, rule=rule, huber_delta=0.5, quantile_tau=0.3, theta0=0.1
    )


#: Every (model, loss, rule) configuration, for the property tests.
CONFIGS = [_config(model, loss, rule) for (model, loss) in MODEL_LOSS for rule in RULES]


# ------------------------------------------------------------------------ against the reference


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize(("model", "loss"), MODEL_LOSS)
def test_kernel_matches_reference(model: str, loss: str, rule: str, layout: str) -> None:
    cfg = _config(model, loss, rule, layout)
    if layout == "missing":
        n, d = N_STEPS, D
        s = _stream(model, loss, n, seed=11, d=d)
        y, learn, offset = s["y"], None, s["offset"]
        lower, upper = s["lower"], s["upper"]
    else:
        n, d = 2000, 5
        s = _stream(model, loss, n, seed=0, d=d)
        y, learn, offset = s["y_finite"], s["learn"], None
        lower, upper = (s["lower"], s["upper"]) if model == "saturated" else (None, None)
    theta0 = np.full(d, cfg.theta0)
    state = EngineState.initial(cfg, d, theta0=theta0)
    res = replay(s["phi"], y, state, lower=lower, upper=upper, learn=learn, offset=offset)
    ref = reference_replay(
        s["phi"].tolist(),
        y.tolist(),
        cfg,
        theta0.tolist(),
        cfg.r_initial,
        0,
        None if lower is None else lower.tolist(),
        None if upper is None else upper.tolist(),
        None if learn is None else learn.tolist(),
        offset=None if offset is None else offset.tolist(),
    )
    tol = {"rtol": 1e-12, "atol": 1e-12}
    for name in ("predictions", "losses", "grad_sq", "gains", "r"):
        got = getattr(res, name)
        np.testing.assert_allclose(got, ref[name], equal_nan=True, err_msg=name, **tol)
    np.testing.assert_allclose(res.state.theta, ref["theta"], **tol)
    assert res.state.r == pytest.approx(ref["r_final"], rel=1e-12)
    assert res.state.k == ref["k"] == int((~np.isnan(s["y"])).sum())
    # the estimate actually moved: the comparison is not between two idle runs
    assert np.abs(res.state.theta - theta0).max() > (0.05 if layout == "missing" else 1e-3)


@pytest.mark.parametrize("rule", RULES)
def test_shared_bounds_equal_per_case_bounds(rule: str) -> None:
    """One shared pair of bounds, one pair per case, or a mix: identical results, bit for bit."""
    cfg = EngineConfig(model="saturated", rule=rule, noise_sd=0.7)
    s = _stream("saturated", "squared", 2000, seed=1)
    n = 2000
    shared = replay(s["phi"], s["y_finite"], config=cfg, lower=-0.8, upper=1.3)
    per_case = replay(
        s["phi"], s["y_finite"], config=cfg, lower=np.full(n, -0.8), upper=np.full(n, 1.3)
    )
    _assert_same(shared, per_case)
    mixed = replay(s["phi"], s["y_finite"], config=cfg, lower=-0.8, upper=np.full(n, 1.3))
    _assert_same(shared, mixed)


def _assert_same(a: object, b: object) -> None:
    for name in ("predictions", "losses", "grad_sq", "gains", "r"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.state.theta, b.state.theta)
    assert a.state.r == b.state.r
    assert a.state.k == b.state.k


# ------------------------------------------------------------------------ the linear fast paths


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
    s = _stream("linear", loss, 2000, seed=4)
    res = replay(s["phi"], s["y_finite"], config=cfg, learn=s["learn"])
    ref = reference_replay(
        s["phi"].tolist(), s["y_finite"].tolist(), cfg, [0.0] * D, cfg.r_initial, 0, None, None,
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
    s = _stream("linear", "squared", 2000, seed=5)
    one = replay(s["phi"], s["y_finite"], config=cfg, learn=s["learn"])
    state = EngineState.initial(cfg, D)
    parts = []
    for a, b in [(0, 3), (3, 10), (10, 11), (11, 1234), (1234, 2000)]:
        parts.append(replay(s["phi"][a:b], s["y_finite"][a:b], state, learn=s["learn"][a:b]))
        state = parts[-1].state
    for name in ("predictions", "losses", "grad_sq", "gains", "r"):
        joined = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_array_equal(joined, getattr(one, name), err_msg=name)
    np.testing.assert_array_equal(state.theta, one.state.theta)
    assert (state.r, state.k) == (one.state.r, one.state.k)


@pytest.mark.parametrize("bad", [0, 6, 7, 8, 20, 49])
def test_linear_bad_regressor_named(linear_path: str, bad: int) -> None:
    s = _stream("linear", "squared", 50, seed=6)
    phi = s["phi"].copy()
    phi[bad, 3] = np.inf
    with pytest.raises(ConfigError, match=f"case {bad} \\(0-based\\), column 3"):
        replay(phi, s["y_finite"], config=EngineConfig())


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


# ------------------------------------------------------------------------ chunks and missing cases


def test_cases_without_an_observation_are_predicted_but_not_learned() -> None:
    data = _stream("linear", "squared", 50, seed=2)
    y = data["y"].copy()
    y[10] = np.nan
    res = replay(data["phi"], y)
    assert np.isnan(res.losses[10])
    assert res.gains[10] == 0.0
    assert res.r[10] == res.r[9]
    assert np.isfinite(res.predictions[10])
    # the state after case 10 equals the state after case 9: replaying 0..9 then 11.. gives the same
    keep = np.arange(50) != 10
    skip = replay(data["phi"][keep], y[keep])
    np.testing.assert_array_equal(skip.state.theta, res.state.theta)


@given(
    cuts=st.lists(st.integers(min_value=0, max_value=400), max_size=5),
    cfg_index=st.integers(min_value=0, max_value=len(CONFIGS) - 1),
)
def test_chunked_replay_equals_one_pass_bit_for_bit(cuts: list[int], cfg_index: int) -> None:
    cfg = CONFIGS[cfg_index]
    data = _stream(cfg.model, cfg.loss, 400, seed=5)
    one = replay(
        data["phi"], data["y"], config=cfg, lower=data["lower"], upper=data["upper"],
        offset=data["offset"],
    )  # fmt: skip
    state = EngineState.initial(cfg, D)
    preds = []
    bounds = [0, *sorted(cuts), 400]
    for a, b in itertools.pairwise(bounds):
        # copies, so that chunks live in separate buffers as they do when read from a file
        part = replay(
            data["phi"][a:b].copy(),
            data["y"][a:b].copy(),
            state,
            lower=data["lower"][a:b].copy(),
            upper=data["upper"][a:b].copy(),
            offset=data["offset"][a:b].copy(),
        )
        state = EngineState.from_json(part.state.to_json())  # through JSON, as `fit --resume` does
        preds.append(part.predictions)
    assert np.array_equal(np.concatenate(preds), one.predictions)
    assert np.array_equal(state.theta, one.state.theta)
    assert state.r == one.state.r
    assert (state.k, state.n_seen) == (one.state.k, one.state.n_seen)


@pytest.mark.parametrize("per_case", [True, False])
@pytest.mark.parametrize("model", ["linear", "saturated"])
def test_chunked_equals_one_pass_with_a_learn_mask(model: str, per_case: bool) -> None:
    cfg = EngineConfig(model=model)
    n = 2000
    s = _stream(model, "squared", n, seed=2)
    if model == "saturated":
        lo, hi = (s["lower"], s["upper"]) if per_case else (-1.0, 1.5)
    else:
        lo = hi = None
    y, learn = s["y_finite"], s["learn"]
    one = replay(s["phi"], y, config=cfg, lower=lo, upper=hi, learn=learn)
    state = EngineState.initial(cfg, D)
    parts = []
    for a, b in [(0, 1), (1, 333), (333, 334), (334, 1500), (1500, n)]:
        sl = slice(a, b)
        kw = {}
        if lo is not None:
            kw = {"lower": lo[sl], "upper": hi[sl]} if per_case else {"lower": lo, "upper": hi}
        part = replay(s["phi"][sl], y[sl], state, learn=learn[sl], **kw)
        parts.append(part)
        state = part.state
    for name in ("predictions", "losses", "grad_sq", "gains", "r"):
        joined = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_array_equal(joined, getattr(one, name), err_msg=name)
    np.testing.assert_array_equal(state.theta, one.state.theta)
    assert (state.r, state.k, state.n_seen) == (one.state.r, one.state.k, one.state.n_seen)


# ------------------------------------------------------------------------ the paper's properties


@given(
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    model=st.sampled_from(["linear", "saturated", "logistic", "tanh", "relu"]),
    scale=st.floats(min_value=1e-3, max_value=1e3),
    mu=st.floats(min_value=1e-3, max_value=0.99),
)
def test_proposed_gain_times_gradient_is_below_mu_and_r_never_decreases(
    seed: int, model: str, scale: float, mu: float
) -> None:
    rng = np.random.default_rng(seed)
    n = 200
    phi = scale * rng.normal(size=(n, 3))
    y = scale * rng.normal(size=n)
    cfg = EngineConfig(model=model, mu=mu)
    res = replay(phi, y, config=cfg, lower=-scale, upper=scale)
    assert np.all(res.gains * res.grad_sq < mu)  # mu_k |g_k|^2 < mu
    r = np.concatenate([[cfg.r_initial], res.r])
    assert np.all(np.diff(r) >= 0)  # r_k is non-decreasing
    assert np.all(res.gains > 0)


# ------------------------------------------------------------------------ divergence


def test_divergence_names_the_case_and_keeps_the_last_finite_state() -> None:
    rng = np.random.default_rng(0)
    phi = rng.normal(size=(500, 3))
    y = phi @ np.array([1.0, 2.0, 3.0])
    cfg = EngineConfig(rule="classical", mu=1e10)  # far outside Theorem 1: mu in (0, 1)
    with pytest.raises(DivergenceError) as info:
        replay(phi, y, config=cfg)
    err = info.value
    assert 0 < err.case_index < 500
    assert f"diverged at case {err.case_index}" in str(err)
    last = err.last_state
    assert np.all(np.isfinite(last.theta))
    assert last.n_seen == err.case_index
    # the last finite state is exactly the state after the cases before the failing one
    again = replay(phi[: err.case_index], y[: err.case_index], config=cfg)
    assert np.array_equal(again.state.theta, last.theta)


def _diverges_keeping_the_last_finite_state(
    phi: np.ndarray, y: np.ndarray, cfg: EngineConfig
) -> EngineState:
    """The replay diverges inside the stream; its last state is finite, counts the cases before
    the failing one, and is what replaying those cases alone gives (returned)."""
    with pytest.raises(DivergenceError) as info:
        replay(phi, y, config=cfg)
    stop = info.value.case_index
    last = info.value.last_state
    assert 0 < stop < len(y)
    assert last.n_seen == stop
    assert np.all(np.isfinite(last.theta))
    again = replay(phi[:stop], y[:stop], config=cfg)
    np.testing.assert_array_equal(again.state.theta, last.theta)
    return last


def test_update_divergence_on_huge_regressors_is_detected() -> None:
    # The classical rule with a huge mu on huge regressors blows theta up within a few cases.
    cfg = EngineConfig(rule="classical", mu=1e6, r0=1e-300)
    rng = np.random.default_rng(3)
    phi = 1e50 * rng.standard_normal((400, 5))
    y = 1e50 * rng.standard_normal(400)
    _diverges_keeping_the_last_finite_state(phi, y, cfg)


def test_divergence_in_a_later_chunk_reports_the_stream_index() -> None:
    rng = np.random.default_rng(1)
    phi = rng.normal(size=(300, 2))
    y = phi.sum(axis=1)
    cfg = EngineConfig(rule="classical", mu=1e12)
    with pytest.raises(DivergenceError) as whole:
        replay(phi, y, config=cfg)
    first = replay(phi[:5], y[:5], config=cfg)
    with pytest.raises(DivergenceError) as chunked:
        replay(phi[5:], y[5:], first.state)
    assert chunked.value.case_index == whole.value.case_index


@pytest.mark.parametrize("shared", [True, False])
def test_prediction_divergence_is_detected(shared: bool) -> None:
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


# ------------------------------------------------------------------------ inputs refused


def test_non_finite_regressors_are_refused_with_their_position() -> None:
    phi = np.ones((4, 3))
    phi[2, 1] = np.inf
    with pytest.raises(ConfigError, match=r"non-finite value at case 2 \(0-based\), column 1"):
        replay(phi, np.ones(4))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"phi": np.ones(3)}, "phi must be a 2-d array"),
        ({"y": np.ones(2)}, r"y must have shape \(4,\), got \(2,\)"),
        ({"config": EngineConfig(model="saturated")}, "needs lower and upper bounds"),
        (
            {"config": EngineConfig(model="saturated"), "lower": 2.0, "upper": 1.0},
            "bounds need lower < upper",
        ),
        (
            {"config": EngineConfig(model="saturated"), "lower": 1.0, "upper": 1.0},
            "lower < upper",
        ),
        (
            {"config": EngineConfig(model="saturated"), "lower": np.zeros(3), "upper": 1.0},
            "lower must have shape",
        ),
        ({"learn": np.ones(4, bool), "y": np.array([1.0, np.nan, 1.0, 1.0])}, "y is not finite"),
    ],
)
def test_inconsistent_inputs_are_refused(kwargs: dict, message: str) -> None:
    args = {"phi": np.ones((4, 2)), "y": np.ones(4), **kwargs}
    with pytest.raises(ConfigError, match=message):
        replay(args.pop("phi"), args.pop("y"), **args)


def test_a_non_finite_offset_is_refused() -> None:
    with pytest.raises(ConfigError, match="the offset is not finite at case 1"):
        replay(np.ones((3, 2)), np.ones(3), offset=np.array([0.0, np.nan, 0.0]))


# ------------------------------------------------------------------------ state, cache, offset


def test_the_input_state_is_not_modified() -> None:
    state = EngineState.initial(EngineConfig(), 2)
    before = state.to_json()
    replay(np.ones((3, 2)), np.ones(3), state)
    assert state.to_json() == before


def test_compilation_is_cached_on_disk() -> None:
    from numba.core.caching import NullCache

    from sentencing_cli.engine.kernel import replay_kernel

    assert not isinstance(replay_kernel._cache, NullCache)


def test_an_offset_is_a_fixed_coefficient_on_a_known_regressor() -> None:
    """h(o_k + phi_k' theta) with o_k = c * w_k equals the model with w_k as a regressor whose
    coefficient is held at c: predictions agree with a direct evaluation at every step."""
    rng = np.random.default_rng(8)
    phi = rng.normal(size=(400, 3))
    floor = rng.choice([1.0, 36.0, 120.0], size=400)
    y = np.clip(
        floor + phi @ np.array([3.0, -2.0, 1.0]) + 5 * rng.normal(size=400), floor, floor + 60
    )
    cfg = EngineConfig(model="saturated", noise_sd=5.0)
    res = replay(phi, y, config=cfg, lower=floor, upper=floor + 60, offset=floor)
    again = replay(phi[:399], y[:399], config=cfg, lower=floor[:399], upper=floor[:399] + 60,
                   offset=floor[:399])  # fmt: skip
    direct = sc_predict(phi[399], again.state.theta, "saturated", lower=floor[399],
                        upper=floor[399] + 60, sigma=5.0, offset=floor[399])  # fmt: skip
    assert res.predictions[399] == pytest.approx(direct, rel=1e-13)
    # with the floor as offset every tier learns from the first case: the gradient is not ~0
    assert np.all(res.grad_sq[:10] > 1e-3)
    without = replay(phi, y, config=cfg, lower=floor, upper=floor + 60)
    assert np.all(without.grad_sq[floor > 1.0][:10] < 1e-12)  # without it, upper tiers stall


def _one_coefficient_diverges(rule: str) -> tuple[np.ndarray, np.ndarray, EngineConfig]:
    # Only theta_0 can move (phi_1 = 0 in every case). SG: regressors of 1e5 and mu = 1e20, far
    # outside Theorem 1. RLS: P_0 = 1e300 I and regressors of 1e-150, so that P phi stays finite,
    # then a target of 1e200 from the 11th case on: theta_0 overflows in the update while the
    # prediction before it, the gain and theta_1 (0 + c * 0) stay finite.
    rng = np.random.default_rng(3)
    phi = np.zeros((400, 2))
    if rule == "classical":
        phi[:, 0] = 1e5 * (1 + 0.1 * rng.standard_normal(400))
        y = 1e5 * rng.standard_normal(400)
        return phi, y, EngineConfig(model="linear", rule="classical", mu=1e20)
    phi[:, 0] = 1e-150 * (1 + 0.1 * rng.standard_normal(400))
    y = rng.standard_normal(400)
    y[10:] = 1e200
    return phi, y, EngineConfig(model="linear", rule="rls", rls_delta=1e300)


@pytest.mark.parametrize("rule", ["classical", "rls"])
def test_divergence_of_one_coefficient_while_the_last_stays_finite(rule: str) -> None:
    # The update must see theta_0 overflow at the case it happens, not a case later when the
    # next prediction overflows: the finiteness check covers every coefficient, not just the
    # last one written. The last finite state is the state before the failing case, and
    # replaying the cases before it gives it exactly.
    phi, y, cfg = _one_coefficient_diverges(rule)
    last = _diverges_keeping_the_last_finite_state(phi, y, cfg)
    assert last.theta[1] == 0.0
