"""Every model's gradient against central finite differences of the same predictor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sentencing_cli.engine.models import (
    MODELS,
    gradient,
    kron_lift,
    link,
    model_code,
    normal_cdf,
    normal_pdf,
    predict,
    saturated_link,
)

RNG = np.random.default_rng(20261213)
MODEL_NAMES = sorted(set(MODELS) - {"sigmoid"})


def fd_gradient(fun, theta: np.ndarray, h: float) -> np.ndarray:
    """Five-point central finite differences of a scalar function of theta."""
    g = np.empty_like(theta)
    for j in range(theta.size):
        e = np.zeros_like(theta)
        e[j] = h
        g[j] = (
            -fun(theta + 2 * e) + 8 * fun(theta + e) - 8 * fun(theta - e) + fun(theta - 2 * e)
        ) / (12 * h)
    return g


def theta_for_index(phi: np.ndarray, z: float) -> np.ndarray:
    """A theta with phi' theta = z exactly along phi."""
    return phi * (z / float(phi @ phi))


# index values: random, at the saturation bounds, far outside them, large |z|
L, U, SIGMA = 2.0, 9.0, 1.5
INDICES = [
    -0.7,
    0.3,
    1.9,
    L,
    U,
    L - 0.5 * SIGMA,
    U + 0.5 * SIGMA,
    L - 8 * SIGMA,
    U + 8 * SIGMA,
    25.0,
    -25.0,
]


@pytest.mark.parametrize("model", MODEL_NAMES)
@pytest.mark.parametrize("z", INDICES)
def test_gradient_matches_finite_differences(model: str, z: float) -> None:
    if model == "relu" and abs(z) < 1e-3:
        pytest.skip("the ReLU kink")
    phi = RNG.normal(size=4)
    theta = theta_for_index(phi, z)
    kw = {"lower": L, "upper": U, "sigma": SIGMA}

    def f(t: np.ndarray) -> float:
        return float(predict(phi, t, model, **kw))

    analytic = gradient(phi, theta, model, **kw)
    numeric = fd_gradient(f, theta, h=1e-4)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("model", MODEL_NAMES)
def test_link_derivative_matches_finite_differences_in_z(model: str) -> None:
    for z in np.concatenate([RNG.normal(scale=4.0, size=20), INDICES]):
        if model == "relu" and abs(z) < 1e-3:
            continue
        code = model_code(model)
        h = 1e-5 * max(1.0, abs(z))
        fd = (link(code, z + h, L, U, SIGMA)[0] - link(code, z - h, L, U, SIGMA)[0]) / (2 * h)
        assert link(code, z, L, U, SIGMA)[1] == pytest.approx(fd, rel=1e-6, abs=1e-9), z


def _clip_mean_by_quadrature(z: float, lo: float, hi: float, sigma: float) -> float:
    t = np.linspace(-14.0, 14.0, 400_001)
    w = np.exp(-0.5 * t * t) / math.sqrt(2 * math.pi)
    return float(np.trapezoid(np.clip(z + sigma * t, lo, hi) * w, t))


@pytest.mark.parametrize("z", [-3.0, 0.0, 2.0, 5.5, 9.0, 12.0, 30.0, -40.0])
@pytest.mark.parametrize("sigma", [0.5, 1.0, 5.0])
def test_saturated_link_is_the_mean_of_the_clipped_normal(z: float, sigma: float) -> None:
    value, _ = saturated_link(z, L, U, sigma)
    assert value == pytest.approx(_clip_mean_by_quadrature(z, L, U, sigma), abs=1e-8)


@pytest.mark.parametrize("x", [-2.0, 0.0, 1.5, 4.0, 7.0])
def test_saturated_link_equals_the_papers_formula_at_sigma_one(x: float) -> None:
    # Example 2: G(x) = U + (L-x) F(L-x) - (U-x) F(U-x) + f(L-x) - f(U-x), with F and f
    # written here from math.erfc and math.exp (not the module's normal_cdf / normal_pdf)
    F = lambda t: 0.5 * math.erfc(-t / math.sqrt(2.0))  # noqa: E731
    f = lambda t: math.exp(-0.5 * t * t) / math.sqrt(2.0 * math.pi)  # noqa: E731
    paper = U + (L - x) * F(L - x) - (U - x) * F(U - x) + f(L - x) - f(U - x)
    value, slope = saturated_link(x, L, U, 1.0)
    assert value == pytest.approx(paper, abs=1e-12)
    # G'(x) = F(U - x) - F(L - x)
    assert slope == pytest.approx(F(U - x) - F(L - x), abs=1e-15)


def test_saturated_link_stays_inside_the_bounds_far_out() -> None:
    for z in [-1e6, -1e3, 1e3, 1e6]:
        value, slope = saturated_link(z, L, U, 5.0)
        assert L <= value <= U
        assert 0.0 <= slope < 1e-100


def test_saturated_link_is_exactly_at_its_bound_far_outside() -> None:
    # 8 to 14 sigma outside [L, U] the true G is within 1e-16 of the bound, so it must round to
    # the bound exactly: the branch that avoids cancelling large terms (the mirror form above the
    # middle of [L, U]) is what makes this hold on both sides
    s = 0.5
    for z in np.linspace(U + 8 * s, U + 14 * s, 200):
        assert saturated_link(z, L, U, s)[0] == U
    for z in np.linspace(L - 14 * s, L - 8 * s, 200):
        assert saturated_link(z, L, U, s)[0] == L


def test_predict_and_gradient_by_hand_and_their_defaults() -> None:
    # default model: linear, f = phi' theta, grad = phi
    assert predict([1.0, 2.0], [3.0, 4.0]) == 11.0
    np.testing.assert_array_equal(gradient([1.0, 2.0], [3.0, 4.0]), [1.0, 2.0])
    # several rows (n = 3 != d = 2), with an offset: f = o + phi' theta
    phi = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    got = predict(phi, [2.0, -3.0], "relu", offset=np.array([0.0, 4.0, 0.5]))
    np.testing.assert_array_equal(got, [2.0, 1.0, 0.0])  # relu(2), relu(1), relu(-0.5)
    np.testing.assert_array_equal(
        gradient(phi, [2.0, -3.0], "relu", offset=np.array([0.0, 4.0, 0.5])),
        [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]],
    )
    # the saturated model's default sigma is 1 (the paper's Example 2): G'(z) = Phi(U-z) - Phi(L-z)
    F = lambda t: 0.5 * math.erfc(-t / math.sqrt(2.0))  # noqa: E731
    z = 3.0
    want = F(U - z) - F(L - z)
    got = gradient([1.0], [z], "saturated", lower=L, upper=U)
    assert got[0] == pytest.approx(want, rel=1e-13)


def test_logistic_and_tanh_are_finite_at_extremes() -> None:
    for code in (model_code("logistic"), model_code("tanh")):
        for z in (-800.0, -40.0, 40.0, 800.0):
            value, slope = link(code, z, 0.0, 0.0, 1.0)
            assert math.isfinite(value)
            assert math.isfinite(slope)
            assert slope >= 0.0


@pytest.mark.parametrize(
    ("model", "z", "value", "slope"),
    [
        # h(z) and h'(z) written out by hand
        ("linear", -1.5, -1.5, 1.0),
        ("logistic", 0.0, 0.5, 0.25),
        ("logistic", math.log(3.0), 0.75, 0.1875),  # s = 3/4, s (1 - s) = 3/16
        ("logistic", -math.log(3.0), 0.25, 0.1875),
        ("tanh", 0.0, 0.0, 1.0),
        ("tanh", math.atanh(0.5), 0.5, 0.75),  # 1 - tanh^2
        ("tanh", -math.atanh(0.6), -0.6, 0.64),
        ("relu", 2.0, 2.0, 1.0),
        ("relu", -1.0, 0.0, 0.0),
        ("relu", 0.0, 0.0, 0.0),  # the subgradient 0 at the kink
        ("relu", 0.5, 0.5, 1.0),
    ],
)
def test_links_by_hand(model: str, z: float, value: float, slope: float) -> None:
    got_value, got_slope = link(model_code(model), z, 0.0, 0.0, 1.0)
    assert got_value == pytest.approx(value, rel=1e-14, abs=1e-15)
    assert got_slope == pytest.approx(slope, rel=1e-14, abs=1e-15)


def test_normal_cdf_and_pdf_by_hand() -> None:
    assert normal_cdf(0.0) == 0.5
    assert normal_cdf(1.959963984540054) == pytest.approx(0.975, rel=1e-14)
    assert normal_cdf(-1.0) == pytest.approx(0.15865525393145707, rel=1e-14)
    assert normal_pdf(0.0) == pytest.approx(1 / math.sqrt(2 * math.pi), rel=1e-15)
    assert normal_pdf(2.0) == pytest.approx(math.exp(-2.0) / math.sqrt(2 * math.pi), rel=1e-14)


def test_model_codes_are_distinct_small_integers() -> None:
    # the compiled kernel dispatches on these integers; sigmoid is another name for logistic
    from sentencing_cli.engine.models import LINEAR, LOGISTIC, RELU, SATURATED, TANH

    assert (LINEAR, SATURATED, LOGISTIC, TANH, RELU) == (0, 1, 2, 3, 4)
    assert MODELS == {"linear": 0, "saturated": 1, "logistic": 2, "sigmoid": 2, "tanh": 3,
                      "relu": 4}  # fmt: skip


def test_sigmoid_is_the_logistic_model() -> None:
    assert model_code("sigmoid") == model_code("logistic")


def test_unknown_model_names_the_choices() -> None:
    with pytest.raises(ValueError, match="unknown model 'probit'; choose one of"):
        model_code("probit")
    with pytest.raises(ValueError, match=r"of linear, logistic, relu, saturated, sigmoid, tanh$"):
        model_code("probit")


def test_kron_lift_turns_the_quadratic_network_into_a_linear_model() -> None:
    # Example 4: y = sum_i a_i (sum_j b_ij (c_ij' phi)^2)^2 = theta*' (phi x phi x phi x phi)
    d, m1, m2 = 3, 2, 2
    a = RNG.normal(size=m1)
    b = RNG.normal(size=(m1, m2))
    c = RNG.normal(size=(m1, m2, d))
    theta_i = [sum(b[i, j] * np.kron(c[i, j], c[i, j]) for j in range(m2)) for i in range(m1)]
    theta_star = sum(a[i] * np.kron(theta_i[i], theta_i[i]) for i in range(m1))
    phi = RNG.normal(size=(5, d))
    direct = np.array(
        [
            sum(a[i] * sum(b[i, j] * (c[i, j] @ p) ** 2 for j in range(m2)) ** 2 for i in range(m1))
            for p in phi
        ]
    )
    lifted = kron_lift(phi, times=2)
    assert lifted.shape == (5, d**4)
    np.testing.assert_allclose(lifted @ theta_star, direct, rtol=1e-10)
    np.testing.assert_array_equal(kron_lift(phi[0], times=2), lifted[0])
