"""The closed-loop control simulation: the control law, the SG update, determinism, regret."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sentencing_cli import EngineConfig, EngineState, replay
from sentencing_cli.errors import ConfigError, DivergenceError
from sentencing_cli.simulate.control import (
    THETA_STAR,
    ControlConfig,
    certainty_equivalence_input,
    control_loop,
    control_noise,
    run_algorithm,
    simulate_control,
)
from sentencing_cli.simulate.diagnostics import running_average_regret


def _phi(run) -> np.ndarray:
    """Rebuild phi_k = [y_k, y_{k-1}, y_{k-2}, u_k, u_{k-1}] from a run's y_{k+1} and u_k."""
    n = run.y.shape[0]
    y = np.concatenate([[0.0, 0.0, 0.0], run.y[:-1]])  # y_{k-2}.. with zero initial conditions
    u = np.concatenate([[0.0], run.u])
    return np.column_stack([y[2 : n + 2], y[1 : n + 1], y[0:n], u[1 : n + 1], u[0:n]])


@pytest.mark.parametrize("seed", range(5))
def test_control_law_solves_its_equation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        theta = rng.normal(size=5)
        theta[3] = rng.choice([-1, 1]) * rng.uniform(0.01, 3.0)
        y0, y1, y2, u1 = rng.normal(size=4)
        target = rng.uniform(-0.95, 0.95)
        u, guarded = certainty_equivalence_input(theta, y0, y1, y2, u1, target, 1e-3)
        assert not guarded
        z = theta @ np.array([y0, y1, y2, u, u1])
        assert abs(math.tanh(z) - target) < 1e-12  # f(phi_k, theta_k) = y*


@pytest.mark.parametrize("algorithm", ["proposed", "classical"])
def test_closed_loop_residual_is_rounding_where_unguarded(algorithm: str) -> None:
    runs = simulate_control(ControlConfig(n=3000), seed=3)
    run = runs[algorithm]
    assert not run.guarded.any()  # the paper's theta_0 never triggers the default floor
    assert np.abs(run.residual).max() < 1e-12
    # with f(phi_k, theta_k) = y*, the regret is the control error (E[y_{k+1}|F_k] - y*)^2
    x_star = np.tanh(_phi(run) @ np.array(THETA_STAR))
    np.testing.assert_allclose(run.regret, (x_star - 0.5) ** 2, atol=1e-12)


@pytest.mark.parametrize(("theta4", "used"), [(0.0, 1e-3), (-1e-5, -1e-3), (5e-4, 1e-3)])
def test_safeguard_floors_the_input_gain_and_keeps_its_sign(theta4: float, used: float) -> None:
    theta = np.array([0.1, 0.2, 0.3, theta4, 0.4])
    u, guarded = certainty_equivalence_input(theta, 1.0, 0.5, 0.25, 2.0, 0.5, 1e-3)
    assert guarded
    a = 0.1 * 1.0 + 0.2 * 0.5 + 0.3 * 0.25 + 0.4 * 2.0
    assert u == pytest.approx((math.atanh(0.5) - a) / used, rel=1e-14)


def test_safeguard_is_flagged_in_the_loop() -> None:
    run = simulate_control(ControlConfig(n=50, theta0=0.0), seed=0)["proposed"]
    assert run.guarded[0]  # theta_0 = 0: no solution, the floor is used
    assert np.isfinite(run.u).all()
    assert np.abs(run.residual[~run.guarded]).max() < 1e-12


@pytest.mark.parametrize("algorithm", ["proposed", "classical"])
def test_sg_update_is_the_engines(algorithm: str) -> None:
    """Replaying the closed loop's (phi_k, y_{k+1}) through the engine gives the same estimates."""
    config = ControlConfig(n=2000)
    run = simulate_control(config, seed=1)[algorithm]
    cfg = config.engine_config(algorithm)
    state = EngineState.initial(cfg, 5, theta0=np.full(5, 0.01))
    res = replay(_phi(run), run.y, state)
    # predictions before each update: f(phi_k, theta_k) = tanh(phi_k' theta_k)
    np.testing.assert_allclose(res.predictions, np.tanh(np.sum(_phi(run) * run.theta, axis=1)))
    np.testing.assert_allclose(res.r, run.r, rtol=1e-12)
    np.testing.assert_allclose(res.gains, run.gains, rtol=1e-10)
    np.testing.assert_allclose(res.state.theta, run.theta_final, rtol=1e-9, atol=1e-12)


def test_compiled_loop_matches_python_reference() -> None:
    config = ControlConfig(n=400)
    noise = control_noise(config, 7)
    outs = []
    for fn in (control_loop, control_loop.py_func):
        theta = np.full(5, 0.01)
        o = [np.empty(400) for _ in range(3)]
        th = np.empty((400, 5))
        rest = [np.empty(400) for _ in range(4)]
        guarded = np.zeros(400, dtype=np.bool_)
        hyper = EngineConfig(model="tanh", mu=0.3, beta1=0.5, beta2=2.0 / 3.0).hyper
        stop, status = fn(
            np.array(THETA_STAR), theta, noise, 0.5, hyper, 1e-3, 2.0, *o, th, *rest, guarded
        )
        assert (stop, status) == (400, 0)
        outs.append((o, th, theta))
    (o1, th1, t1), (o2, th2, t2) = outs
    for a, b in zip(o1, o2, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(th1, th2, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(t1, t2, rtol=1e-12, atol=1e-14)


def test_deterministic_per_seed_and_seeds_differ() -> None:
    a = simulate_control(ControlConfig(n=500), seed=4)
    b = simulate_control(ControlConfig(n=500), seed=4)
    c = simulate_control(ControlConfig(n=500), seed=5)
    for alg in a:
        assert np.array_equal(a[alg].y, b[alg].y)
        assert np.array_equal(a[alg].theta, b[alg].theta)
        assert not np.array_equal(a[alg].y, c[alg].y)


def test_both_algorithms_share_the_disturbance() -> None:
    runs = simulate_control(ControlConfig(n=10), seed=2)
    noise = control_noise(ControlConfig(n=10), 2)
    for run in runs.values():
        x_star = np.tanh(_phi(run) @ np.array(THETA_STAR))
        np.testing.assert_allclose(run.y - x_star, noise, atol=1e-15)


@pytest.mark.parametrize("seed", range(10))
def test_proposed_regret_below_classical_after_2000_steps(seed: int) -> None:
    runs = simulate_control(ControlConfig(n=2000), seed=seed)
    prop = running_average_regret(runs["proposed"].regret)[-1]
    clas = running_average_regret(runs["classical"].regret)[-1]
    assert prop < clas


def test_proposed_transient_overshoot_is_real_at_1000_steps() -> None:
    """Measured, reported in docs/simulate.md: between k ~ 600 and ~1650 the proposed rule's
    average regret is *above* the classical one (it leaves saturation and overshoots)."""
    runs = simulate_control(ControlConfig(n=1000), seed=0)
    assert (
        running_average_regret(runs["proposed"].regret)[-1]
        > running_average_regret(runs["classical"].regret)[-1]
    )


def test_paper_configuration_numbers_pinned_for_the_docs() -> None:
    """Regression baseline: the numbers quoted in docs/simulate.md, pinned from the code itself
    (seed 0, n = 5000); they detect a change of behaviour, not a wrong formula."""
    runs = simulate_control(ControlConfig(), seed=0)
    assert running_average_regret(runs["proposed"].regret)[-1] == pytest.approx(0.1496, abs=5e-4)
    assert running_average_regret(runs["classical"].regret)[-1] == pytest.approx(0.2495, abs=5e-4)


def test_divergence_is_reported() -> None:
    noise = np.zeros(5)
    noise[2] = np.inf
    with pytest.raises(DivergenceError, match="diverged at step 2"):
        run_algorithm(ControlConfig(n=5), "proposed", noise)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"n": 0}, "n must be a positive integer"),
        ({"target": 1.0}, "target must be in"),
        ({"target": float("nan")}, "target must be in"),
        ({"noise_sd": -1.0}, "noise_sd"),
        ({"gain_floor": 0.0}, "gain_floor"),
        ({"mu": -0.3}, "mu must be > 0"),
        ({"theta_star": (1.0, 2.0)}, "5 entries"),
    ],
)
def test_config_errors(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        ControlConfig(**changes)


def test_engine_config_is_tanh_squared() -> None:
    cfg = ControlConfig().engine_config("proposed")
    assert (cfg.model, cfg.loss, cfg.beta2) == ("tanh", "squared", 2.0 / 3.0)
    assert cfg == EngineConfig(model="tanh", mu=0.3, beta2=2.0 / 3.0, theta0=0.01)
    with pytest.raises(ConfigError):
        ControlConfig().engine_config("newton")
