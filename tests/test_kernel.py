"""The compiled replay kernel against the plain-Python reference, chunked replay, divergence and
the properties the paper's analysis relies on."""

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

N_STEPS = 3000
D = 4


def _stream(model: str, loss: str, n: int, seed: int) -> dict:
    """Data that suits the model and loss: bounds for the saturated model, labels for the
    classification losses, some cases without an observation (not learned from)."""
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(n, D))
    phi[:, 0] = 1.0
    theta_star = np.array([1.5, -1.0, 0.5, 2.0])
    z = phi @ theta_star
    if loss == "squared_hinge":
        y = np.where(z >= 0, 1.0, -1.0)
    elif loss == "cross_entropy":
        y = (rng.uniform(size=n) < 1 / (1 + np.exp(-z))).astype(float)
    elif model == "saturated":
        y = np.clip(z + rng.normal(size=n), -1.0, 3.0)
    else:
        y = z + 0.3 * rng.normal(size=n)
    y[rng.uniform(size=n) < 0.05] = np.nan  # cases with no month term: predicted, not learned
    lower = np.full(n, -1.0) + 0.1 * rng.uniform(size=n)
    upper = np.full(n, 3.0) + 0.1 * rng.uniform(size=n)
    # a known per-case term of the index (e.g. a tier floor); its coefficient is fixed at 1
    offset = 0.5 * rng.choice([0.0, 1.0, -1.0], size=n)
    return {"phi": phi, "y": y, "lower": lower, "upper": upper, "offset": offset}


def _configs() -> list[EngineConfig]:
    out = []
    for model in sorted(set(MODELS) - {"sigmoid"}):
        for loss in sorted(LOSSES):
            if loss == "cross_entropy" and model != "logistic":
                continue
            for rule in ("proposed", "classical"):
                # ReLU has zero gradient at theta = 0 (a dead unit): start it elsewhere
                theta0 = 0.1 if model == "relu" else 0.0
                out.append(
                    EngineConfig(
                        model=model,
                        loss=loss,
                        rule=rule,
                        noise_sd=0.8,
                        huber_delta=0.7,
                        quantile_tau=0.3,
                        theta0=theta0,
                    )
                )
    return out


@pytest.mark.parametrize("cfg", _configs(), ids=lambda c: f"{c.model}-{c.loss}-{c.rule}")
def test_compiled_kernel_matches_the_python_reference(cfg: EngineConfig) -> None:
    data = _stream(cfg.model, cfg.loss, N_STEPS, seed=11)
    res = replay(
        data["phi"], data["y"], config=cfg, lower=data["lower"], upper=data["upper"],
        offset=data["offset"],
    )  # fmt: skip
    ref = reference_replay(
        data["phi"].tolist(),
        data["y"].tolist(),
        cfg,
        [cfg.theta0] * D,
        cfg.r_initial,
        0,
        data["lower"].tolist(),
        data["upper"].tolist(),
        offset=data["offset"].tolist(),
    )
    for key, got in (
        ("predictions", res.predictions),
        ("losses", res.losses),
        ("grad_sq", res.grad_sq),
        ("gains", res.gains),
        ("r", res.r),
    ):
        np.testing.assert_allclose(
            got, ref[key], rtol=1e-12, atol=1e-12, equal_nan=True, err_msg=key
        )
    np.testing.assert_allclose(res.state.theta, ref["theta"], rtol=1e-12, atol=1e-12)
    assert res.state.r == pytest.approx(ref["r_final"], rel=1e-12)
    assert res.state.k == ref["k"] == int(np.isfinite(data["y"]).sum())
    # the estimate actually moved: the comparison is not between two idle runs
    assert np.abs(res.state.theta).max() > 0.05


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
    cfg_index=st.integers(min_value=0, max_value=len(_configs()) - 1),
)
def test_chunked_replay_equals_one_pass_bit_for_bit(cuts: list[int], cfg_index: int) -> None:
    cfg = _configs()[cfg_index]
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
        ({"learn": np.ones(4, bool), "y": np.array([1.0, np.nan, 1.0, 1.0])}, "y is not finite"),
    ],
)
def test_inconsistent_inputs_are_refused(kwargs: dict, message: str) -> None:
    args = {"phi": np.ones((4, 2)), "y": np.ones(4), **kwargs}
    with pytest.raises(ConfigError, match=message):
        replay(args.pop("phi"), args.pop("y"), **args)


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


def test_a_non_finite_offset_is_refused() -> None:
    with pytest.raises(ConfigError, match="the offset is not finite at case 1"):
        replay(np.ones((3, 2)), np.ones(3), offset=np.array([0.0, np.nan, 0.0]))
