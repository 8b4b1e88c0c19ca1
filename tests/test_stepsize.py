"""The first three steps of each step-size rule, computed by hand on a tiny example."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sentencing_cli import EngineConfig, replay
from sentencing_cli.engine.stepsize import (
    ALGORITHMS,
    CLASSICAL,
    PROPOSED,
    RULES,
    gain,
    gains,
    rule_code,
)

# A tiny stream: linear model, squared loss (dL/dx = 2 (x - y)), theta_0 = 0.
PHI = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
Y = np.array([1.0, 2.0, -1.0])


def test_classical_rule_first_three_steps_by_hand() -> None:
    # mu = 0.3, r_0 = 1, mu_k = mu / r_k
    # k=1: x = 0,    |g|^2 = 1, r = 2, mu_1 = 0.15,   dL/dx = 2(0 - 1) = -2,   theta = [0.3, 0]
    # k=2: x = 0.3,  |g|^2 = 2, r = 4, mu_2 = 0.075,  dL/dx = 2(0.3 - 2) = -3.4,
    #      theta = [0.555, 0.255]
    # k=3: x = 0.51, |g|^2 = 4, r = 8, mu_3 = 0.0375, dL/dx = 2(0.51 + 1) = 3.02,
    #      theta = [0.555, 0.255 - 0.0375 * 3.02 * 2] = [0.555, 0.0285]
    res = replay(PHI, Y, config=EngineConfig(model="linear", rule="classical"))
    np.testing.assert_allclose(res.predictions, [0.0, 0.3, 0.51], rtol=1e-14)
    np.testing.assert_allclose(res.grad_sq, [1.0, 2.0, 4.0])
    np.testing.assert_allclose(res.r, [2.0, 4.0, 8.0])
    np.testing.assert_allclose(res.gains, [0.15, 0.075, 0.0375], rtol=1e-14)
    np.testing.assert_allclose(res.losses, [1.0, 1.7**2, 1.51**2], rtol=1e-14)
    np.testing.assert_allclose(res.state.theta, [0.555, 0.0285], rtol=1e-13)
    assert res.state.k == 3
    assert res.state.r == 8.0


def test_proposed_rule_first_three_steps_by_hand() -> None:
    # mu = 0.3, beta1 = 0.5, beta2 = 0.51, beta3 = r_0 = 2;
    # mu_k = mu / (sqrt(r_k) log^0.51 r_k + |g_k|^2)
    mu1 = 0.3 / (math.sqrt(3.0) * math.log(3.0) ** 0.51 + 1.0)  # r_1 = 2 + 1 = 3
    t1 = np.array([0.0, 0.0]) - mu1 * 2 * (0.0 - 1.0) * PHI[0]  # x_1 = 0
    x2 = float(PHI[1] @ t1)
    mu2 = 0.3 / (math.sqrt(5.0) * math.log(5.0) ** 0.51 + 2.0)  # r_2 = 3 + 2 = 5
    t2 = t1 - mu2 * 2 * (x2 - 2.0) * PHI[1]
    x3 = float(PHI[2] @ t2)
    mu3 = 0.3 / (math.sqrt(9.0) * math.log(9.0) ** 0.51 + 4.0)  # r_3 = 5 + 4 = 9
    t3 = t2 - mu3 * 2 * (x3 + 1.0) * PHI[2]
    # the same numbers written out (by calculator):
    # mu_1 = 0.1064905, theta_1 = [0.2129810, 0]; x_2 = 0.2129810, mu_2 = 0.0618520,
    # theta_2 = [0.4340424, 0.2210613]; x_3 = 0.4421227, mu_3 = 0.0353688,
    # theta_3 = [0.4340424, 0.0170368]
    assert [mu1, mu2, mu3] == pytest.approx([0.1064905, 0.0618520, 0.0353688], abs=1e-7)
    assert t3 == pytest.approx([0.4340424, 0.0170368], abs=1e-7)

    res = replay(PHI, Y, config=EngineConfig(model="linear"))
    np.testing.assert_allclose(res.predictions, [0.0, x2, x3], rtol=1e-14)
    np.testing.assert_allclose(res.r, [3.0, 5.0, 9.0])
    np.testing.assert_allclose(res.gains, [mu1, mu2, mu3], rtol=1e-14)
    np.testing.assert_allclose(res.state.theta, t3, rtol=1e-13)


def test_proposed_rule_first_step_on_the_saturated_model() -> None:
    # One case with bounds [1, 36], sigma = 5, theta_0 = 0, phi = [1]:
    # x = G(0) = E[clip(5 Z, 1, 36)], G'(0) = Phi(36/5) - Phi(1/5); r_1 = 2 + G'^2
    from sentencing_cli.engine.models import normal_cdf, normal_pdf

    p, q = (0.0 - 1.0) / 5.0, (0.0 - 36.0) / 5.0
    g = 1.0 + 5.0 * ((p * normal_cdf(p) + normal_pdf(p)) - (q * normal_cdf(q) + normal_pdf(q)))
    slope = normal_cdf(36.0 / 5.0) - normal_cdf(1.0 / 5.0)
    r1 = 2.0 + slope**2
    mu1 = 0.3 / (math.sqrt(r1) * math.log(r1) ** 0.51 + slope**2)
    theta1 = -mu1 * slope * 2 * (g - 12.0)
    res = replay(
        np.array([[1.0]]),
        np.array([12.0]),
        config=EngineConfig(model="saturated", noise_sd=5.0),
        lower=1.0,
        upper=36.0,
    )
    assert res.predictions[0] == pytest.approx(g, rel=1e-14)
    assert res.state.theta[0] == pytest.approx(theta1, rel=1e-13)


def test_gain_functions_directly() -> None:
    assert gain(CLASSICAL, 4.0, 2.0, 0.3, 0.0, 0.0) == pytest.approx(0.075)
    r = 10.0
    expected = 0.3 / (r**0.7 + 1.5)  # beta1 = 0.7, beta2 = 0: log factor absent
    assert gain(PROPOSED, r, 1.5, 0.3, 0.7, 0.0) == pytest.approx(expected, rel=1e-15)


E = math.e


@pytest.mark.parametrize(
    ("r", "grad_sq", "beta1", "beta2", "denominator"),
    [
        # mu_k = mu / (r^beta1 log^beta2 r + |g|^2), written out by hand:
        (E**2, 1.5, 0.5, 1.0, E * 2.0 + 1.5),  # sqrt(e^2) = e, log e^2 = 2
        (E**4, 0.5, 0.5, 0.5, E**2 * 2.0 + 0.5),  # log^(1/2) e^4 = 2
        (16.0, 2.0, 0.75, 0.0, 8.0 + 2.0),  # 16^(3/4) = 8, no log factor
        (E**4, 1.0, 0.75, 1.0, E**3 * 4.0 + 1.0),  # (e^4)^(3/4) = e^3
        (81.0, 0.0, 1.0, 0.0, 81.0),  # beta1 = 1, beta2 = 0: mu / r (plus |g|^2 = 0)
        (4.0, 1.0, 1.5, 0.0, 9.0),  # outside Theorem 1 but computed all the same: 4^1.5 = 8
    ],
)
def test_proposed_gain_hand_values(
    r: float, grad_sq: float, beta1: float, beta2: float, denominator: float
) -> None:
    want = 0.3 / denominator
    assert gain(PROPOSED, r, grad_sq, 0.3, beta1, beta2) == pytest.approx(want, rel=1e-14)
    # the vectorised form, on an array holding the point twice
    got = gains(PROPOSED, np.array([r, r]), np.array([grad_sq, grad_sq]), 0.3, beta1, beta2,
                np.empty(2))  # fmt: skip
    np.testing.assert_allclose(got, [want, want], rtol=1e-14)


def test_classical_gains_hand_values() -> None:
    # mu / r_k whatever |g|^2 and the exponents
    got = gains(CLASSICAL, np.array([2.0, 4.0, 8.0]), np.array([9.0, 9.0, 9.0]), 0.3, 0.5, 0.51,
                np.empty(3))  # fmt: skip
    np.testing.assert_allclose(got, [0.15, 0.075, 0.0375], rtol=1e-15)


def test_rule_codes_are_distinct_small_integers() -> None:
    # the compiled kernel dispatches on these integers
    assert (PROPOSED, CLASSICAL) == (0, 1)
    assert {"proposed": PROPOSED, "classical": CLASSICAL}.items() <= RULES.items()
    assert sorted(RULES.values()) == list(range(len(RULES)))  # every algorithm, codes 0..n-1
    assert rule_code("proposed") == PROPOSED
    # every rule, in registry order: the paper's two first
    assert tuple(RULES) == ALGORITHMS
    assert ALGORITHMS[:2] == ("proposed", "classical")


def test_unknown_rule_names_the_choices() -> None:
    with pytest.raises(ValueError, match="unknown step-size rule 'adam'"):
        rule_code("adam")
    with pytest.raises(ValueError, match=r"; choose one of adagrad, classical, .*, rls$"):
        rule_code("adam")
