"""The example streams match their formulas; the runs use the engine on the same data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sentencing_cli import EngineConfig, kron_lift, replay
from sentencing_cli.errors import ConfigError
from sentencing_cli.simulate.diagnostics import band, running_average_regret, theorem1_ratio
from sentencing_cli.simulate.examples import (
    EXAMPLES,
    ExampleSettings,
    feedback_stream,
    hinge_stream,
    logistic_stream,
    make_stream,
    network_output,
    network_theta_star,
    quadratic_network_stream,
    regret_terms,
    run_example,
    saturated_stream,
)


def test_hinge_labels_are_signs_with_margin() -> None:
    s = hinge_stream(3000, np.random.default_rng(0))
    z = s.phi @ s.theta_star
    assert set(np.unique(s.y)) == {-1.0, 1.0}
    assert np.array_equal(s.y, np.sign(z))  # y = sgn(phi' theta*)
    assert np.abs(z).min() >= 1.0  # J_k(theta*) = 0
    assert regret_terms(s, z).max() == 0.0
    assert s.phi.shape == (3000, 3)


def _paper_G(x: float, L: float, U: float) -> float:
    F = lambda t: 0.5 * (1 + math.erf(t / math.sqrt(2)))  # noqa: E731
    f = lambda t: math.exp(-t * t / 2) / math.sqrt(2 * math.pi)  # noqa: E731
    # G(x) = U + (L-x) F(L-x) - (U-x) F(U-x) + f(L-x) - f(U-x)   (Example 2)
    return U + (L - x) * F(L - x) - (U - x) * F(U - x) + f(L - x) - f(U - x)


def test_saturated_stream_matches_its_formula() -> None:
    s = saturated_stream(4000, np.random.default_rng(3))
    assert (s.lower, s.upper) == (-1.0, 2.0)
    assert s.y.min() >= -1.0
    assert s.y.max() <= 2.0
    assert (s.y == -1.0).mean() > 0.05
    assert (s.y == 2.0).mean() > 0.05
    # the same draws, by hand: phi = [1, N, N], then e ~ N(0, 1)
    rng = np.random.default_rng(3)
    phi = np.column_stack([np.ones(4000), rng.normal(size=(4000, 2))])
    e = rng.normal(size=4000)
    np.testing.assert_array_equal(s.phi, phi)
    np.testing.assert_array_equal(s.y, np.clip(phi @ s.theta_star + e, -1.0, 2.0))
    z = phi @ s.theta_star
    for i in range(0, 4000, 397):
        assert s.oracle[i] == pytest.approx(_paper_G(z[i], -1.0, 2.0), abs=1e-12)


def test_saturated_oracle_is_the_conditional_mean() -> None:
    rng = np.random.default_rng(0)
    x = 1.3
    draws = np.clip(x + rng.normal(size=400_000), -1.0, 2.0)
    assert draws.mean() == pytest.approx(_paper_G(x, -1.0, 2.0), abs=5e-3)


def test_logistic_bernoulli_labels() -> None:
    s = logistic_stream(20000, np.random.default_rng(1))
    assert set(np.unique(s.y)) == {0.0, 1.0}
    np.testing.assert_allclose(s.oracle, 1 / (1 + np.exp(-(s.phi @ s.theta_star))))
    assert s.y.mean() == pytest.approx(s.oracle.mean(), abs=0.015)  # E[y | F_k] = p*


def test_logistic_paper_labels_are_p_plus_standard_normal() -> None:
    s = logistic_stream(20000, np.random.default_rng(1), labels="paper")
    e = s.y - s.oracle
    assert abs(e.mean()) < 0.03
    assert e.std() == pytest.approx(1.0, abs=0.03)
    with pytest.raises(ConfigError, match="label generator"):
        logistic_stream(10, np.random.default_rng(0), labels="probit")


def test_kl_regret_is_nonnegative_and_zero_at_the_truth() -> None:
    s = logistic_stream(500, np.random.default_rng(2))
    assert np.abs(regret_terms(s, s.oracle)).max() < 1e-15
    other = np.clip(s.oracle + 0.1, 0.01, 0.99)
    assert regret_terms(s, other).min() >= 0.0


def test_quadratic_network_is_linear_in_the_kronecker_lift() -> None:
    rng = np.random.default_rng(4)
    base = rng.uniform(-1, 1, size=(50, 3))
    np.testing.assert_allclose(kron_lift(base, 2) @ network_theta_star(), network_output(base))
    s = quadratic_network_stream(3000, np.random.default_rng(5))
    assert s.phi.shape == (3000, 81)
    assert (s.model, s.loss) == ("linear", "squared")
    assert (s.y - s.oracle).std() == pytest.approx(0.1, rel=0.05)


def test_network_output_by_hand() -> None:
    phi = np.array([[0.3, -0.2, 0.9]])
    from sentencing_cli.simulate.examples import NETWORK_A, NETWORK_B, NETWORK_C

    total = 0.0
    for i in range(2):
        hidden = sum(NETWORK_B[i, j] * float(NETWORK_C[i, j] @ phi[0]) ** 2 for j in range(2))
        total += NETWORK_A[i] * hidden**2
    assert network_output(phi)[0] == pytest.approx(total, rel=1e-13)


def test_feedback_stream_has_no_persistent_excitation() -> None:
    s = feedback_stream(2000, np.random.default_rng(6))
    np.testing.assert_allclose(s.phi[:, 1], -0.6 * s.phi[:, 0])  # u_k = -0.6 y_k
    np.testing.assert_array_equal(s.phi[1:, 0], s.y[:-1])  # phi_{k+1} starts with y_{k+1}
    assert np.linalg.matrix_rank(s.phi.T @ s.phi, tol=1e-8 * len(s.y)) == 1
    runs = run_example(s, ExampleSettings())
    for run in runs.values():
        # regret vanishes, but theta only moves along the regressors' line: |theta - theta*| > 0
        assert running_average_regret(run.regret)[-1] < 0.01
        direction = np.array([1.0, -0.6]) / math.hypot(1.0, 0.6)
        orth = np.array([0.6, 1.0]) / math.hypot(1.0, 0.6)
        assert run.theta_error[-1] >= abs(orth @ s.theta_star) - 1e-12
        assert direction @ s.theta_star != 0


def test_runs_are_the_engines_replay_on_the_same_stream() -> None:
    s = make_stream("saturated", 700, 0)
    settings = ExampleSettings(checkpoints=7)
    runs = run_example(s, settings)
    for alg, run in runs.items():
        cfg = settings.engine_config("saturated", "squared", alg)
        one = replay(s.phi, s.y, config=cfg, lower=-1.0, upper=2.0)
        np.testing.assert_array_equal(run.predictions, one.predictions)  # chunking is exact
        assert run.checkpoint_k[-1] == 700
        # wiring only: the run's ratio is built from the engine's r and |grad f|^2 (the ratio
        # itself is checked against hand-computed values in test_diagnostics.py)
        np.testing.assert_allclose(
            run.theorem1, theorem1_ratio(run.regret, one.r, one.grad_sq, 0.5, 2.0 / 3.0)
        )
    assert cfg == EngineConfig(model="saturated", rule="classical", beta2=2.0 / 3.0, noise_sd=1.0)


@pytest.mark.parametrize("name", ["hinge", "saturated", "logistic", "quadratic_network"])
def test_proposed_regret_below_classical_on_examples_1_to_4(name: str) -> None:
    """Measured on 20 seeds at n = 1000 and 5000: true on every seed (docs/simulate.md)."""
    for seed in range(3):
        runs = run_example(make_stream(name, 1000, seed), ExampleSettings(checkpoints=2))
        prop, clas = (running_average_regret(runs[a].regret)[-1] for a in ("proposed", "classical"))
        assert prop < clas


def test_make_stream_seeds_and_errors() -> None:
    a = make_stream("hinge", 100, 1)
    b = make_stream("hinge", 100, 1)
    c = make_stream("hinge", 100, 2)
    assert np.array_equal(a.phi, b.phi)
    assert not np.array_equal(a.phi, c.phi)
    assert set(EXAMPLES) == {"hinge", "saturated", "logistic", "quadratic_network", "feedback"}
    with pytest.raises(ConfigError, match="unknown example"):
        make_stream("example5", 10, 0)
    with pytest.raises(ConfigError, match="n must be"):
        make_stream("hinge", 0, 0)
    with pytest.raises(ConfigError):
        ExampleSettings(mu=0.0)
    with pytest.raises(ConfigError):
        ExampleSettings(checkpoints=0)


def test_band_is_mean_and_percentiles() -> None:
    values = np.arange(100.0).reshape(100, 1)
    b = band(values)
    assert b["mean"][0] == pytest.approx(49.5)
    assert b["q05"][0] == pytest.approx(4.95)
    assert b["q95"][0] == pytest.approx(94.05)
