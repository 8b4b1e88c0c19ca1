"""OnlineRegressor: scikit-learn's estimator checks (when scikit-learn is installed), chunked
fitting bit for bit, River-style learning one dict at a time, parameters."""

from __future__ import annotations

import math
import re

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


def test_defaults_are_the_documented_ones() -> None:
    # docs/algorithms.md's table of options (the paper's mu, beta1, beta2, beta3; r0 1; eps 1;
    # lambda 1; delta 100) and EngineConfig's other defaults, written out by hand
    assert OnlineRegressor().get_params() == {
        "algorithm": "proposed", "model": "linear", "loss": "squared", "mu": 0.3,
        "beta1": 0.5, "beta2": 0.51, "beta3": 2.0, "r0": 1.0, "noise_sd": 1.0,
        "huber_delta": 1.0, "quantile_tau": 0.5, "theta0": 0.0, "eps": 1.0, "forgetting": 1.0,
        "rls_delta": 100.0, "lower": None, "upper": None, "fit_intercept": True,
    }  # fmt: skip


def test_saturated_model_uses_the_bounds_given() -> None:
    # At z = 0 (a zero row, no intercept) the saturated link is E[clip(Z, L, U)], Z ~ N(0, 1):
    # L Phi(L) + phi(L) - phi(U) + U (1 - Phi(U)); with L = 0, U = 10 that is phi(0) - phi(10)
    # + 10 (1 - Phi(10)) = 1 / sqrt(2 pi) to 1e-20.
    reg = OnlineRegressor(model="saturated", lower=0.0, upper=10.0, fit_intercept=False)
    reg.fit(X, np.clip(Y, 0.0, 10.0))
    assert reg.predict(np.zeros((1, 3)))[0] == pytest.approx(1 / math.sqrt(2 * math.pi), rel=1e-12)
    # and the bounds are the ones given: with U = 1 the same row gives
    # phi(0) - phi(1) + 1 - Phi(1) = 0.39894228 - 0.24197072 + 0.15865525
    reg.set_params(upper=1.0)
    assert reg.predict(np.zeros((1, 3)))[0] == pytest.approx(0.31562681, abs=1e-8)
    with pytest.raises(ValueError, match="needs lower and upper bounds"):
        OnlineRegressor(model="saturated").fit(X, Y)  # no bounds


def test_params_round_trip_and_refusals() -> None:
    reg = OnlineRegressor(algorithm="nlms", eps=0.5)
    assert reg.get_params()["eps"] == 0.5
    assert reg.set_params(mu=0.1).mu == 0.1
    assert repr(reg) == "OnlineRegressor(algorithm='nlms', mu=0.1, eps=0.5)"
    with pytest.raises(ValueError, match=r"^invalid parameter 'nope' for OnlineRegressor$"):
        reg.set_params(nope=1)
    with pytest.raises(ValueError, match="mu must be > 0"):
        OnlineRegressor(mu=-1.0).fit(X, Y)
    with pytest.raises(ValueError, match="not fitted"):
        OnlineRegressor().predict(X)


def test_input_errors_name_the_problem() -> None:
    # the messages a user reads (scikit-learn's wording, so that its checks recognise them)
    reg = OnlineRegressor()
    cases = [
        (X[:, 0], ValueError, "Expected 2D array, got 1D array instead. Reshape your data, e.g."
         " with X.reshape(-1, 1) for one feature or X.reshape(1, -1) for one sample"),
        (X[:0], ValueError, "Found array with 0 sample(s) (shape=(0, 3)) while a minimum of 1 is"
         " required."),
        (np.where(X > 2.5, np.nan, X), ValueError, "Input X contains NaN or infinity"),
        (X + 0j, ValueError, "Complex data not supported"),
    ]  # fmt: skip
    for bad, kind, message in cases:
        with pytest.raises(kind) as info:
            reg.fit(bad, Y[: len(bad)])
        assert str(info.value) == message
    with pytest.raises(ValueError, match=r"^requires y to be passed, but the target y is None$"):
        reg.fit(X, None)
    for bad_y, message in (
        (np.ones((400, 2)), "y must be 1-d, got shape (400, 2)"),
        (Y[:10], "X has 400 samples but y has 10"),
        (np.where(Y > 3.0, np.inf, Y), "Input y contains NaN or infinity"),
    ):
        with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
            reg.fit(X, bad_y)
    scipy_sparse = pytest.importorskip("scipy.sparse")
    with pytest.raises(TypeError) as info:
        reg.fit(scipy_sparse.csr_matrix(X), Y)
    assert str(info.value) == "OnlineRegressor does not accept sparse input; pass a dense array"


def test_feature_names_follow_the_last_fit() -> None:
    pd = pytest.importorskip("pandas")
    frame = pd.DataFrame(X, columns=["age", "priors", "amount"])
    reg = OnlineRegressor().fit(frame, Y)
    assert reg.feature_names_in_.tolist() == ["age", "priors", "amount"]
    with pytest.raises(ValueError, match="The feature names should match"):
        reg.predict(frame.rename(columns={"age": "years"}))
    reg.fit(X, Y)  # refitted on an array: no names any more
    assert not hasattr(reg, "feature_names_in_")


def test_it_is_a_regressor_for_scikit_learn() -> None:
    base = pytest.importorskip("sklearn.base")
    reg = OnlineRegressor()
    assert base.is_regressor(reg)
    tags = reg.__sklearn_tags__()
    assert tags.target_tags.required
    assert tags.target_tags.single_output
    assert tags.regressor_tags.poor_score


def test_score_on_a_constant_target_follows_scikit_learns_r2() -> None:
    # R^2 is undefined when y is constant; scikit-learn's r2_score (force_finite) gives 1.0 for a
    # perfect prediction and 0.0 otherwise: the expected values come from it, not from the code.
    r2_score = pytest.importorskip("sklearn.metrics").r2_score
    reg = OnlineRegressor().fit(X, Y)
    rows = np.repeat(X[:1], 5, axis=0)  # the same case five times: the same prediction
    c = float(reg.predict(rows)[0])
    for target in (np.full(5, c), np.full(5, c + 1.0)):
        assert reg.score(rows, target) == r2_score(target, reg.predict(rows))
    assert reg.score(rows, np.full(5, c)) == 1.0
    assert reg.score(rows, np.full(5, c + 1.0)) == 0.0
    # and the usual case against the same reference
    assert math.isclose(reg.score(X, Y), r2_score(Y, reg.predict(X)), rel_tol=1e-12)


class _OnlyToarray:
    def toarray(self) -> np.ndarray:
        return X


class _OnlyTocsr:
    def tocsr(self) -> object:
        return self


@pytest.mark.parametrize("sparse", [_OnlyToarray(), _OnlyTocsr()], ids=["toarray", "tocsr"])
def test_sparse_like_input_is_refused_by_either_method(sparse: object) -> None:
    with pytest.raises(TypeError, match="does not accept sparse input; pass a dense array"):
        OnlineRegressor().fit(sparse, Y)
