"""Every loss's derivative against central finite differences of the same loss, and the chain
rule of the update: ``update_scale * phi`` is the gradient in theta of ``L(y, f(phi, theta))``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.losses import (
    ABSOLUTE,
    CROSS_ENTROPY,
    HUBER,
    LOSSES,
    QUANTILE,
    RELATIVE,
    SQUARED,
    SQUARED_HINGE,
    loss_code,
    loss_derivative,
    loss_value,
    update_scale,
)
from sentencing_cli.engine.models import LINEAR, LOGISTIC, MODELS, link

RNG = np.random.default_rng(7)
PARAM = {"huber": 1.3, "quantile": 0.8}
LOSS_NAMES = sorted(set(LOSSES) - {"cross_entropy"})


def central(fun, x: float, h: float) -> float:
    return (-fun(x + 2 * h) + 8 * fun(x + h) - 8 * fun(x - h) + fun(x - 2 * h)) / (12 * h)


def kinks(loss: str, y: float) -> list[float]:
    if loss in ("absolute", "quantile", "relative"):
        return [y]
    if loss == "huber":
        return [y - PARAM["huber"], y + PARAM["huber"]]
    if loss == "squared_hinge":
        return [1.0 / y]
    return []


@pytest.mark.parametrize("loss", LOSS_NAMES)
def test_derivative_matches_finite_differences(loss: str) -> None:
    code = loss_code(loss)
    param = PARAM.get(loss, 0.0)
    ys = [-1.0, 1.0] if loss == "squared_hinge" else list(RNG.normal(scale=3.0, size=4))
    for y in ys:
        for x in [*list(RNG.normal(scale=3.0, size=12)), y + 0.5, y - 0.5, 0.0]:
            if any(abs(x - kk) < 1e-3 for kk in kinks(loss, y)):
                continue
            fd = central(lambda t, y=y: loss_value(code, y, t, 0.0, param), x, 1e-5)
            assert loss_derivative(code, y, x, param) == pytest.approx(fd, rel=1e-7, abs=1e-8), (
                y,
                x,
            )


def test_squared_loss_convention_is_two_x_minus_y() -> None:
    # dL/dx = 2 (x - y): the convention under which the paper's Remark gives delta = 2, c1 = 4
    assert loss_derivative(loss_code("squared"), 5.0, 2.0, 0.0) == -6.0
    assert loss_value(loss_code("squared"), 5.0, 2.0, 0.0, 0.0) == 9.0


@pytest.mark.parametrize(
    ("loss", "param", "y", "x", "value", "derivative"),
    [
        # L(y, x) and dL/dx written out by hand; r = x - y
        (SQUARED, 0.0, 3.0, 1.0, 4.0, -4.0),  # (3 - 1)^2, 2 (1 - 3)
        (ABSOLUTE, 0.0, 3.0, 1.0, 2.0, -1.0),
        (ABSOLUTE, 0.0, 1.0, 3.5, 2.5, 1.0),
        (ABSOLUTE, 0.0, 2.0, 2.0, 0.0, 0.0),  # sign(0) = 0
        (HUBER, 1.3, 3.0, 1.0, 1.755, -1.3),  # |r| = 2 > 1.3: 1.3 (2 - 0.65); clip(-2) = -1.3
        (HUBER, 2.5, 3.0, 1.0, 2.0, -2.0),  # |r| = 2 <= 2.5: r^2 / 2
        (HUBER, 1.0, 0.0, 0.5, 0.125, 0.5),
        (QUANTILE, 0.8, 3.0, 1.0, 1.6, -0.8),  # under-prediction: (3 - 1) 0.8; 0 - 0.8
        (QUANTILE, 0.8, 1.0, 3.0, 0.4, 0.2),  # over-prediction: (1 - 3)(0.8 - 1); 1 - 0.8
        (QUANTILE, 0.3, 1.0, 3.0, 1.4, 0.7),
        (QUANTILE, 0.8, 2.0, 2.0, 0.0, -0.8),  # at x = y: the subgradient 1[x > y] - tau
        (SQUARED_HINGE, 0.0, 1.0, 0.25, 0.5625, -1.5),  # m = 0.75: m^2, -2 y m
        (SQUARED_HINGE, 0.0, -1.0, 0.5, 2.25, 3.0),  # m = 1.5
        (SQUARED_HINGE, 0.0, 1.0, 2.0, 0.0, 0.0),  # margin reached
        (SQUARED_HINGE, 0.0, 0.5, 1.0, 0.25, -0.5),  # the formula for any y: m = 0.5
    ],
)
def test_loss_values_and_derivatives_by_hand(
    loss: int, param: float, y: float, x: float, value: float, derivative: float
) -> None:
    assert loss_value(loss, y, x, 0.0, param) == pytest.approx(value, rel=1e-14, abs=1e-15)
    assert loss_derivative(loss, y, x, param) == pytest.approx(derivative, rel=1e-14, abs=1e-15)
    # away from cross-entropy the update multiplies dL/dx by h'(z)
    assert update_scale(loss, LINEAR, y, x, 0.5, param) == pytest.approx(0.5 * derivative)


def test_cross_entropy_by_hand() -> None:
    # y = 1/4, x = s(log 3) = 3/4: L = -(1/4) log(3/4) - (3/4) log(1/4) = 1.1116413...,
    # dL/dx = (x - y) / (x (1 - x)) = 0.5 / 0.1875 = 8/3, and the update scale x - y = 1/2
    z = math.log(3.0)
    assert loss_value(CROSS_ENTROPY, 0.25, 0.75, z, 0.0) == pytest.approx(1.1116413, abs=1e-7)
    assert loss_derivative(CROSS_ENTROPY, 0.25, 0.75, 0.0) == pytest.approx(8 / 3, rel=1e-14)
    assert update_scale(CROSS_ENTROPY, LOGISTIC, 0.25, 0.75, 0.1875, 0.0) == 0.5
    # with another model the ratio is multiplied by the slope as for any loss
    assert update_scale(CROSS_ENTROPY, LINEAR, 0.25, 0.75, 0.5, 0.0) == pytest.approx(4 / 3)


@pytest.mark.parametrize("y", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("z", [-745.0, -40.0, -3.0, 0.0, 2.5, 40.0, 745.0])
def test_cross_entropy_is_stable_and_its_update_is_the_gradient(y: float, z: float) -> None:
    x, slope = link(LOGISTIC, z, 0.0, 0.0, 1.0)
    value = loss_value(CROSS_ENTROPY, y, x, z, 0.0)
    scale = update_scale(CROSS_ENTROPY, LOGISTIC, y, x, slope, 0.0)
    assert math.isfinite(value)
    assert value >= -1e-12
    assert math.isfinite(scale)
    # d/dz [ -y log s(z) - (1-y) log(1 - s(z)) ] = s(z) - y
    fd = central(
        lambda t: loss_value(CROSS_ENTROPY, y, link(LOGISTIC, t, 0, 0, 1)[0], t, 0.0), z, 1e-4
    )
    assert scale == pytest.approx(fd, abs=1e-7)
    assert scale == pytest.approx(x - y, abs=1e-15)


@pytest.mark.parametrize("y", [0.0, 0.25, 1.0])
def test_cross_entropy_derivative_in_x_matches_finite_differences(y: float) -> None:
    for x in (0.05, 0.3, 0.5, 0.9):
        z = math.log(x / (1 - x))
        fd = central(lambda t: loss_value(CROSS_ENTROPY, y, t, math.log(t / (1 - t)), 0.0), x, 1e-6)
        assert loss_derivative(CROSS_ENTROPY, y, x, 0.0) == pytest.approx(fd, rel=1e-6)
        assert loss_value(CROSS_ENTROPY, y, x, z, 0.0) == pytest.approx(
            -(y * math.log(x) if y else 0.0) - ((1 - y) * math.log(1 - x) if y < 1 else 0.0),
            rel=1e-12,
        )


def _combinations() -> list[tuple[str, str]]:
    out = []
    for model in sorted(set(MODELS) - {"sigmoid"}):
        for loss in sorted(LOSSES):
            if loss == "cross_entropy" and model != "logistic":
                continue
            out.append((model, loss))
    return out


@pytest.mark.parametrize(("model", "loss"), _combinations())
def test_update_direction_is_the_gradient_of_its_own_loss(model: str, loss: str) -> None:
    """theta_{k+1} = theta_k - mu_k [dL/dx h'(z)] phi: the bracket times phi is grad_theta L."""
    cfg = EngineConfig(model=model, loss=loss, huber_delta=1.3, quantile_tau=0.8, noise_sd=1.5)
    mcode, lcode, _ = cfg.codes
    lo, hi = -1.0, 4.0
    for _ in range(8):
        phi = RNG.normal(size=3)
        theta = RNG.normal(scale=0.7, size=3)
        y = {
            "squared_hinge": float(RNG.choice([-1.0, 1.0])),
            "cross_entropy": float(RNG.uniform()),
        }.get(loss, float(RNG.normal(scale=2.0)))

        def total(t: np.ndarray, phi=phi, y=y) -> float:
            z = float(phi @ t)
            x, _ = link(mcode, z, lo, hi, cfg.noise_sd)
            return loss_value(lcode, y, x, z, cfg.loss_param)

        z = float(phi @ theta)
        x, slope = link(mcode, z, lo, hi, cfg.noise_sd)
        if model == "relu" and abs(z) < 1e-2:
            continue
        if loss in ("absolute", "quantile", "huber", "squared_hinge"):
            targets = {"absolute": [y], "quantile": [y], "huber": [y - 1.3, y + 1.3]}.get(
                loss, [1 / y]
            )
            if any(abs(x - t) < 1e-2 for t in targets):
                continue
        analytic = update_scale(lcode, mcode, y, x, slope, cfg.loss_param) * phi
        h = 1e-5
        numeric = np.array(
            [(total(theta + h * e) - total(theta - h * e)) / (2 * h) for e in np.eye(3)]
        )
        np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-7)


def test_loss_codes_are_distinct_small_integers() -> None:
    # the compiled kernel dispatches on these integers
    codes = (SQUARED, ABSOLUTE, HUBER, QUANTILE, CROSS_ENTROPY, SQUARED_HINGE, RELATIVE)
    assert codes == (0, 1, 2, 3, 4, 5, 6)
    names = ("squared", "absolute", "huber", "quantile", "cross_entropy", "squared_hinge",
             "relative")  # fmt: skip
    assert {name: LOSSES[name] for name in names} == dict(zip(names, codes, strict=True))
    assert sorted(LOSSES) == sorted(names)


def test_unknown_loss_names_the_choices() -> None:
    with pytest.raises(
        ValueError, match="unknown loss 'l3'; choose one of absolute, cross_entropy"
    ):
        loss_code("l3")
