"""Any algorithm of the engine as an online regressor: scikit-learn's and River's interfaces.

:class:`OnlineRegressor` wraps :func:`sentencing_cli.engine.online.replay`. scikit-learn style:
``fit(X, y)`` starts afresh and makes one predict-then-learn pass over the rows in order,
``partial_fit(X, y)`` continues from the current state (fitting in parts equals one ``fit``, bit
for bit), ``predict(X)`` predicts without learning, and ``get_params``/``set_params`` follow
scikit-learn's conventions (scikit-learn itself is not needed). River style: ``learn_one(x, y)``
and ``predict_one(x)`` on dicts of feature values, the feature set being fixed by the first dict
(a missing feature counts as 0; a new one is refused).

A column of ones is prepended to ``X`` (the intercept) unless ``fit_intercept=False``.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = rng.normal(size=(3000, 2))
>>> y = 1.0 + X @ np.array([2.0, -1.0]) + 0.1 * rng.normal(size=3000)
>>> reg = OnlineRegressor(algorithm="rls").fit(X, y)
>>> np.round(reg.intercept_, 2), np.round(reg.coef_, 2)
(np.float64(1.0), array([ 2., -1.]))
>>> float(np.round(reg.score(X, y), 3))
0.998

River's style, one dict at a time (a notebook-sized example):

>>> model = OnlineRegressor(algorithm="nlms", mu=0.5)
>>> for xi, yi in zip(X[:500], y[:500]):
...     x = {"age": xi[0], "priors": xi[1]}
...     y_hat = model.predict_one(x)  # predict first ...
...     model = model.learn_one(x, yi)  # ... then learn
>>> abs(model.predict_one({"age": 1.0, "priors": 0.0}) - 3.0) < 0.2  # the truth: 1 + 2
True
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

import numpy as np

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.online import replay
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import ConfigError

__all__ = ["OnlineRegressor"]


class OnlineRegressor:
    """An online regressor running one algorithm of :mod:`sentencing_cli.engine.algorithms`.

    Parameters are those of :class:`~sentencing_cli.engine.config.EngineConfig` (``algorithm``
    is its ``rule``), plus ``lower``/``upper`` (the saturated model's bounds, scalars) and
    ``fit_intercept``. They are stored as given and validated at ``fit``.

    Attributes (after fitting):
        state_: the :class:`~sentencing_cli.engine.state.EngineState`.
        coef_: ``theta`` without the intercept, shape ``(n_features_in_,)``.
        intercept_: the intercept's coefficient (0.0 without ``fit_intercept``).
        n_features_in_: the number of columns of ``X``.
        feature_names_in_: the column names, when ``X`` had string column names.
    """

    def __init__(
        self,
        algorithm: str = EngineConfig.rule,
        model: str = EngineConfig.model,
        loss: str = EngineConfig.loss,
        *,
        # the defaults are EngineConfig's (one home for them: engine/config.py)
        mu: float = EngineConfig.mu,
        beta1: float = EngineConfig.beta1,
        beta2: float = EngineConfig.beta2,
        beta3: float = EngineConfig.beta3,
        r0: float = EngineConfig.r0,
        noise_sd: float = EngineConfig.noise_sd,
        huber_delta: float = EngineConfig.huber_delta,
        quantile_tau: float = EngineConfig.quantile_tau,
        theta0: float = EngineConfig.theta0,
        eps: float = EngineConfig.eps,
        forgetting: float = EngineConfig.forgetting,
        rls_delta: float = EngineConfig.rls_delta,
        lower: float | None = None,
        upper: float | None = None,
        fit_intercept: bool = True,
    ) -> None:
        self.algorithm = algorithm
        self.model = model
        self.loss = loss
        self.mu = mu
        self.beta1 = beta1
        self.beta2 = beta2
        self.beta3 = beta3
        self.r0 = r0
        self.noise_sd = noise_sd
        self.huber_delta = huber_delta
        self.quantile_tau = quantile_tau
        self.theta0 = theta0
        self.eps = eps
        self.forgetting = forgetting
        self.rls_delta = rls_delta
        self.lower = lower
        self.upper = upper
        self.fit_intercept = fit_intercept

    # ------------------------------------------------------------ scikit-learn conventions
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor's parameters, by name."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> OnlineRegressor:
        """Set constructor parameters; an unknown name is a ``ValueError``."""
        valid = set(self._param_names())
        for name, value in params.items():
            if name not in valid:
                raise ValueError(f"invalid parameter {name!r} for OnlineRegressor")
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        defaults = type(self)()
        changed = [f"{k}={v!r}" for k, v in self.get_params().items() if v != getattr(defaults, k)]
        return f"OnlineRegressor({', '.join(changed)})"

    def __sklearn_tags__(self) -> Any:
        """Tags for scikit-learn's checks (imported only when scikit-learn asks for them)."""
        from sklearn.utils import InputTags, RegressorTags, Tags, TargetTags

        return Tags(
            estimator_type="regressor",
            target_tags=TargetTags(required=True, single_output=True),
            regressor_tags=RegressorTags(poor_score=True),  # one online pass, untuned
            input_tags=InputTags(),
        )

    def config(self) -> EngineConfig:
        """The engine configuration of the parameters (validated)."""
        return EngineConfig(
            model=self.model, loss=self.loss, rule=self.algorithm, mu=self.mu, beta1=self.beta1,
            beta2=self.beta2, beta3=self.beta3, r0=self.r0, noise_sd=self.noise_sd,
            huber_delta=self.huber_delta, quantile_tau=self.quantile_tau, theta0=self.theta0,
            eps=self.eps, forgetting=self.forgetting, rls_delta=self.rls_delta,
        )  # fmt: skip

    # ------------------------------------------------------------ arrays
    def _design(self, X: Any, *, reset: bool) -> np.ndarray:
        names = _column_names(X)
        if hasattr(X, "toarray") or hasattr(X, "tocsr"):
            raise TypeError("OnlineRegressor does not accept sparse input; pass a dense array")
        raw = np.asarray(X)
        if raw.dtype.kind == "c":
            raise ValueError("Complex data not supported")
        arr = raw.astype(np.float64)  # a TypeError or ValueError names the bad value
        if arr.ndim != 2:
            raise ValueError(
                f"Expected 2D array, got {arr.ndim}D array instead. Reshape your data, e.g."
                " with X.reshape(-1, 1) for one feature or X.reshape(1, -1) for one sample"
            )
        if arr.shape[0] == 0:
            raise ValueError(
                f"Found array with 0 sample(s) (shape={arr.shape}) while a minimum of 1 is"
                " required."
            )
        if arr.shape[1] == 0:
            raise ValueError(
                f"Found array with 0 feature(s) (shape={arr.shape}) while a minimum of 1 is"
                " required."
            )
        if not np.isfinite(arr).all():
            raise ValueError("Input X contains NaN or infinity")
        if reset:
            self.n_features_in_ = arr.shape[1]
            if names is not None:
                self.feature_names_in_ = np.asarray(names, dtype=object)
            elif hasattr(self, "feature_names_in_"):
                del self.feature_names_in_
        else:
            if arr.shape[1] != self.n_features_in_:
                raise ValueError(
                    f"X has {arr.shape[1]} features, but OnlineRegressor is expecting"
                    f" {self.n_features_in_} features as input"
                )
            _check_names(getattr(self, "feature_names_in_", None), names)
        if self.fit_intercept:
            arr = np.column_stack([np.ones(arr.shape[0]), arr])
        return np.ascontiguousarray(arr)

    @staticmethod
    def _target(y: Any, n: int) -> np.ndarray:
        if y is None:
            raise ValueError("requires y to be passed, but the target y is None")
        arr = np.asarray(y, dtype=np.float64)
        if arr.ndim == 2 and arr.shape[1] == 1:
            import warnings

            try:
                from sklearn.exceptions import DataConversionWarning as Category
            except ImportError:  # pragma: no cover - without scikit-learn
                Category = UserWarning  # type: ignore[assignment]
            warnings.warn(
                "A column-vector y was passed when a 1d array was expected; it is raveled",
                Category,
                stacklevel=4,
            )
            arr = arr.ravel()
        if arr.ndim != 1:
            raise ValueError(f"y must be 1-d, got shape {arr.shape}")
        if arr.shape[0] != n:
            raise ValueError(f"X has {n} samples but y has {arr.shape[0]}")
        if not np.isfinite(arr).all():
            raise ValueError("Input y contains NaN or infinity")
        return arr

    def _bounds(self) -> dict[str, Any]:
        return {"lower": self.lower, "upper": self.upper}

    # ------------------------------------------------------------ learning
    def fit(self, X: Any, y: Any) -> OnlineRegressor:
        """Start afresh and learn from the rows of ``X`` in order (predict, then learn)."""
        for attr in ("state_", "coef_", "intercept_"):
            self.__dict__.pop(attr, None)
        return self.partial_fit(X, y, _reset=True)

    def partial_fit(self, X: Any, y: Any, _reset: bool = False) -> OnlineRegressor:
        """Continue learning from the rows of ``X`` (starts afresh if never fitted)."""
        reset = _reset or not hasattr(self, "state_")
        phi = self._design(X, reset=reset)
        target = self._target(y, phi.shape[0])
        if reset:
            try:
                state = EngineState.initial(self.config(), phi.shape[1])
            except ConfigError as exc:
                raise ValueError(str(exc)) from None
        else:
            state = self.state_
        res = replay(phi, target, state, **self._bounds())
        self._set_state(res.state)
        return self

    def _set_state(self, state: EngineState) -> None:
        self.state_ = state
        theta = state.theta
        self.intercept_ = float(theta[0]) if self.fit_intercept else 0.0
        self.coef_ = theta[1:].copy() if self.fit_intercept else theta.copy()

    def predict(self, X: Any) -> np.ndarray:
        """Predictions for the rows of ``X`` with the current estimate (nothing is learned)."""
        if not hasattr(self, "state_"):
            raise _not_fitted_error()
        phi = self._design(X, reset=False)
        return _predict_state(self.state_, phi, self._bounds())

    def score(self, X: Any, y: Any) -> float:
        """The coefficient of determination ``R^2`` of :meth:`predict` on ``(X, y)``."""
        pred = self.predict(X)
        t = self._target(y, pred.shape[0])
        ss_res = float(np.sum((t - pred) ** 2))
        ss_tot = float(np.sum((t - t.mean()) ** 2))
        if ss_tot == 0.0:
            return 1.0 if ss_res == 0.0 else 0.0
        return 1.0 - ss_res / ss_tot

    # ------------------------------------------------------------ River conventions
    def learn_one(self, x: Mapping[str, float], y: float) -> OnlineRegressor:
        """Learn from one case given as a dict of feature values (River's ``learn_one``)."""
        row = self._row(x, learning=True)
        self.partial_fit(row, [y], _reset=not hasattr(self, "state_"))
        return self

    def predict_one(self, x: Mapping[str, float]) -> float:
        """Predict one case (a dict); before any learning, the prediction from ``theta_0``."""
        row = self._row(x, learning=False)
        if not hasattr(self, "state_"):
            cfg = self.config()
            phi = self._design(row, reset=True)
            state = EngineState.initial(cfg, phi.shape[1])
            del self.n_features_in_
            self.__dict__.pop("feature_names_in_", None)
            return float(_predict_state(state, phi, self._bounds())[0])
        return float(self.predict(row)[0])

    def _row(self, x: Mapping[str, float], *, learning: bool) -> Any:
        keys = getattr(self, "_one_keys", None)
        if keys is None:
            keys = [str(k) for k in x]
            if learning:
                self._one_keys = keys
        unknown = [k for k in x if str(k) not in keys]
        if unknown:
            raise ValueError(f"feature {unknown[0]!r} was not in the first case learned from")
        return _Frame([[float(x.get(k, 0.0)) for k in keys]], keys)


def _predict_state(state: EngineState, phi: np.ndarray, bounds: dict[str, Any]) -> np.ndarray:
    """Predictions of ``state`` without learning: a replay with nothing to learn."""
    res = replay(phi, np.full(phi.shape[0], np.nan), state, learn=np.zeros(phi.shape[0], bool),
                 **bounds)  # fmt: skip
    return res.predictions


class _Frame(list):  # a one-row table with column names, for learn_one/predict_one
    def __init__(self, rows: list[list[float]], columns: list[str]) -> None:
        super().__init__(rows)
        self.columns = columns


def _column_names(X: Any) -> list[str] | None:
    cols = getattr(X, "columns", None)
    if cols is None:
        return None
    names = list(cols)
    return names if names and all(isinstance(c, str) for c in names) else None


def _check_names(fitted: np.ndarray | None, given: list[str] | None) -> None:
    import warnings

    if fitted is None and given is not None:
        warnings.warn(
            "X has feature names, but OnlineRegressor was fitted without feature names",
            UserWarning,
            stacklevel=4,
        )
    elif fitted is not None and given is None:
        warnings.warn(
            "X does not have valid feature names, but OnlineRegressor was fitted with feature"
            " names",
            UserWarning,
            stacklevel=4,
        )
    elif fitted is not None and given is not None and list(fitted) != list(given):
        raise ValueError(
            "The feature names should match those that were passed during fit.\n"
            f"Fitted: {list(fitted)}; given: {given}"
        )


def _not_fitted_error() -> Exception:
    """scikit-learn's ``NotFittedError`` when it is installed (it is a ``ValueError`` and an
    ``AttributeError``), else an equivalent."""
    try:
        from sklearn.exceptions import NotFittedError
    except ImportError:  # pragma: no cover - without scikit-learn

        class NotFittedError(ValueError, AttributeError):  # type: ignore[no-redef]
            pass

    return NotFittedError(
        "This OnlineRegressor instance is not fitted yet; call fit or partial_fit first"
    )
