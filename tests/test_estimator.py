"""OnlineRegressor: scikit-learn's estimator checks (when scikit-learn is installed), chunked
fitting bit for bit, River-style learning one dict at a time, parameters."""

from __future__ import annotations

import numpy as np
import pytest

import sentencing_cli as sc
from sentencing_cli import OnlineRegressor

RNG = np.random.default_rng(0)
X = RNG.normal(size=(400, 3))
Y = 2.0 + X @ np.array([1.0, -2.0, 0.5]) + 0.1 * RNG.normal(size=400)


def _sklearn_checks():
    try:
        from sklearn.utils.estimator_checks import estimator_checks_generator
    except ImportError:
        return []
    import warnings

    out = []
    for est in (OnlineRegressor(),):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "does not inherit from BaseEstimator": by design
            for e, check in estimator_checks_generator(est):
                out.append(pytest.param(e, check, id=f"{e.algorithm}-{_name(check)}"))
    return out


def _name(check) -> str:
    return getattr(check, "func", check).__name__


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize(("estimator", "check"), _sklearn_checks())
def test_sklearn_estimator_checks(estimator, check) -> None:
    pytest.importorskip("sklearn")
    check(estimator)


def test_sklearn_is_checked_when_installed() -> None:
    pytest.importorskip("sklearn")
    assert len(_sklearn_checks()) > 40  # the checks were collected, not silently empty


@pytest.mark.parametrize("algorithm", ["proposed", "classical", "nlms", "adagrad", "rls", "median"])
def test_partial_fit_in_parts_equals_fit_bit_for_bit(algorithm: str) -> None:
    one = OnlineRegressor(algorithm=algorithm).fit(X, Y)
    parts = OnlineRegressor(algorithm=algorithm)
    for a, b in ((0, 1), (1, 150), (150, 400)):
        parts.partial_fit(X[a:b], Y[a:b])
    assert parts.state_ == one.state_
    assert np.array_equal(parts.predict(X), one.predict(X))


def test_learn_one_equals_partial_fit_and_predict_one_comes_first() -> None:
    a = OnlineRegressor(algorithm="adagrad")
    preds = []
    for xi, yi in zip(X[:50], Y[:50], strict=True):
        x = {"a": xi[0], "b": xi[1], "c": xi[2]}
        preds.append(a.predict_one(x))
        a.learn_one(x, yi)
    b = OnlineRegressor(algorithm="adagrad").fit(X[:50], Y[:50])
    assert a.state_.to_dict()["theta"] == b.state_.to_dict()["theta"]
    # predict-then-learn: the predictions are those of the replay itself
    res = sc.replay(np.column_stack([np.ones(50), X[:50]]), Y[:50],
                    config=b.config())  # fmt: skip
    assert preds == res.predictions.tolist()
    assert a.predict_one({"a": 1.0}) == pytest.approx(a.intercept_ + a.coef_[0])
    with pytest.raises(ValueError, match="not in the first case"):
        a.learn_one({"z": 1.0}, 0.0)


def test_rls_recovers_the_coefficients() -> None:
    reg = OnlineRegressor(algorithm="rls").fit(X, Y)
    assert reg.intercept_ == pytest.approx(2.0, abs=0.03)
    np.testing.assert_allclose(reg.coef_, [1.0, -2.0, 0.5], atol=0.03)


def test_params_round_trip_and_refusals() -> None:
    reg = OnlineRegressor(algorithm="nlms", eps=0.5)
    assert reg.get_params()["eps"] == 0.5
    assert reg.set_params(mu=0.1).mu == 0.1
    assert repr(reg) == "OnlineRegressor(algorithm='nlms', mu=0.1, eps=0.5)"
    with pytest.raises(ValueError, match="invalid parameter"):
        reg.set_params(nope=1)
    with pytest.raises(ValueError, match="mu must be > 0"):
        OnlineRegressor(mu=-1.0).fit(X, Y)
    with pytest.raises(ValueError, match="not fitted"):
        OnlineRegressor().predict(X)
