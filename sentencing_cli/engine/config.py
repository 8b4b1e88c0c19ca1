"""The engine configuration: model, loss, step-size rule and hyper-parameters, validated; and
the paper's presets, in one place.

The presets live in :mod:`sentencing_cli.engine.presets` (free of compiled code, so that the
CLI's help can show them without loading numba):

* :data:`PAPER_HYPERPARAMETERS`: the step-size hyper-parameters of the paper's sentencing
  experiment (Liu, Zheng, Liu and Guo, Section 4.1): ``mu = 0.3``, ``beta1 = 0.5``,
  ``beta2 = 0.51``, ``beta3 = 2``, ``theta_0 = 0``; the classical rule starts at ``r0 = 1``.
  They are :class:`EngineConfig`'s field defaults.
* :data:`SENTENCING_PRESET`: those plus the sentencing model, the saturated predictor with
  noise ``N(0, 5^2)``: what ``sentencing replay``, ``fit`` and ``run`` use unless told otherwise
  (:func:`engine_configs`). :class:`EngineConfig` itself defaults to the plain linear model
  with ``noise_sd = 1`` (the paper's Example 2), the neutral choice for arrays from a notebook.
* :data:`PAPER_ALGORITHMS`: the paper's two step-size rules, compared by default everywhere.

The simulations' presets (the tanh tracking example, Examples 1-4) are the defaults of
:class:`~sentencing_cli.simulate.control.ControlConfig` and
:class:`~sentencing_cli.simulate.examples.ExampleSettings`.

Values that make no sense (``mu <= 0``, ``beta3 <= 0``, NaN, ...) raise
:class:`~sentencing_cli.errors.ConfigError`. Values outside the conditions of Theorem 1
(``beta1`` in ``[1/2, 1]``; ``beta1 = 1/2`` needs ``beta2 > 1/2``; ``beta1 > 1/2`` needs
``beta2 = 0``; ``beta3 > 1``; ``0 < mu < 1``) are accepted with a
:class:`~sentencing_cli.errors.TheoremWarning`.

>>> cfg = EngineConfig(model="saturated", noise_sd=5.0)
>>> cfg.rule, cfg.mu, cfg.beta2
('proposed', 0.3, 0.51)
>>> EngineConfig.from_dict(cfg.to_dict()) == cfg
True
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from sentencing_cli.engine.algorithms import ALGORITHMS, PROPOSED
from sentencing_cli.engine.kernel import Hyper
from sentencing_cli.engine.losses import loss_code
from sentencing_cli.engine.models import LOGISTIC, model_code
from sentencing_cli.engine.presets import (
    LEARNER_DEFAULTS,
    PAPER_ALGORITHMS,
    PAPER_HYPERPARAMETERS,
    SENTENCING_PRESET,
)
from sentencing_cli.engine.stepsize import rule_code
from sentencing_cli.errors import ConfigError, TheoremWarning

#: Fields only some algorithms use, with those algorithms: :meth:`EngineConfig.to_dict` writes
#: them only for these, so that the configuration (and state) files of the paper's two rules are
#: the same bytes as before the fields existed.
ALGORITHM_FIELDS: dict[str, tuple[str, ...]] = {
    "eps": ("nlms", "adagrad"),
    "forgetting": ("rls",),
    "rls_delta": ("rls",),
}


@dataclass(frozen=True)
class EngineConfig:
    """Everything that defines one SG algorithm, apart from the data and the initial ``theta``.

    Attributes:
        model: predictor family, a key of :data:`sentencing_cli.engine.models.MODELS`.
        loss: a key of :data:`sentencing_cli.engine.losses.LOSSES`.
        rule: the algorithm, a key of :data:`sentencing_cli.engine.algorithms.ALGORITHMS`
            (``"proposed"``, ``"classical"``, ``"nlms"``, ``"adagrad"``, ``"rls"`` or a reference).
        mu: the step-size scalar ``mu``.
        beta1, beta2, beta3: the proposed rule's exponents and ``r_0 = beta3``.
        r0: the classical rule's ``r_0``.
        noise_sd: ``sigma`` of the saturated model's noise (the paper's Example 2 has 1; its
            sentencing experiment ``N(0, 25)``, i.e. 5).
        huber_delta: Huber threshold ``delta``.
        quantile_tau: pinball level ``tau`` in ``(0, 1)``.
        theta0: the scalar every coordinate of the initial ``theta`` is set to.
        eps: the regulariser of ``nlms`` (``mu / (eps + |g|^2)``) and ``adagrad``
            (``mu / sqrt(eps + G_j)``).
        forgetting: ``rls``'s forgetting factor ``lambda`` in ``(0, 1]`` (1: no forgetting).
        rls_delta: ``rls``'s ``P_0 = delta I`` (large: a vague start).
    """

    model: str = "linear"
    loss: str = "squared"
    rule: str = "proposed"
    mu: float = PAPER_HYPERPARAMETERS["mu"]
    beta1: float = PAPER_HYPERPARAMETERS["beta1"]
    beta2: float = PAPER_HYPERPARAMETERS["beta2"]
    beta3: float = PAPER_HYPERPARAMETERS["beta3"]
    r0: float = PAPER_HYPERPARAMETERS["r0"]
    noise_sd: float = 1.0
    huber_delta: float = 1.0
    quantile_tau: float = 0.5
    theta0: float = PAPER_HYPERPARAMETERS["theta0"]
    eps: float = LEARNER_DEFAULTS["eps"]
    forgetting: float = LEARNER_DEFAULTS["forgetting"]
    rls_delta: float = LEARNER_DEFAULTS["rls_delta"]

    def __post_init__(self) -> None:
        for name, to_code in (("model", model_code), ("loss", loss_code), ("rule", rule_code)):
            try:
                to_code(getattr(self, name))
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
        for f in fields(self):
            if f.type == "float":
                value = getattr(self, f.name)
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ConfigError(f"{f.name} must be a number, got {value!r}")
                if not math.isfinite(value):
                    raise ConfigError(f"{f.name} must be finite, got {value!r}")
                object.__setattr__(self, f.name, float(value))
        if self.mu <= 0:
            raise ConfigError(f"mu must be > 0, got {self.mu:g}")
        if self.beta3 <= 0:
            raise ConfigError(
                f"beta3 must be > 0 (it is r_0 of the proposed rule), got {self.beta3:g}"
            )
        if self.rule == "proposed" and self.beta3 <= 1 and self.beta2 != 0:
            raise ConfigError(
                f"beta3 = {self.beta3:g} <= 1 with beta2 = {self.beta2:g} != 0: log(r_k)^beta2 is"
                " undefined while r_k < 1; use beta3 > 1 (Theorem 1) or beta2 = 0"
            )
        if self.beta1 < 0 or self.beta2 < 0:
            raise ConfigError("beta1 and beta2 must be >= 0")
        if self.r0 <= 0:
            raise ConfigError(f"r0 must be > 0, got {self.r0:g}")
        if self.noise_sd <= 0:
            raise ConfigError(f"noise_sd must be > 0, got {self.noise_sd:g}")
        if self.huber_delta <= 0:
            raise ConfigError(f"huber_delta must be > 0, got {self.huber_delta:g}")
        if not 0 < self.quantile_tau < 1:
            raise ConfigError(f"quantile_tau must be in (0, 1), got {self.quantile_tau:g}")
        if self.eps <= 0:
            raise ConfigError(f"eps must be > 0, got {self.eps:g}")
        if not 0 < self.forgetting <= 1:
            raise ConfigError(f"the forgetting factor must be in (0, 1], got {self.forgetting:g}")
        if self.rls_delta <= 0:
            raise ConfigError(f"rls_delta must be > 0, got {self.rls_delta:g}")
        if self.loss == "cross_entropy" and model_code(self.model) != LOGISTIC:
            raise ConfigError("the cross_entropy loss needs the logistic (sigmoid) model")

    # ----------------------------------------------------------------------------------------
    @property
    def codes(self) -> tuple[int, int, int]:
        """``(model, loss, rule)`` integer codes for the kernel."""
        return model_code(self.model), loss_code(self.loss), rule_code(self.rule)

    @property
    def algorithm(self) -> str:
        """The algorithm's name (the same as :attr:`rule`)."""
        return self.rule

    @property
    def hyper(self) -> Hyper:
        """The kernel's typed parameter record (:class:`sentencing_cli.engine.kernel.Hyper`).

        >>> EngineConfig().hyper.mu
        0.3
        """
        model, loss, rule = self.codes
        return Hyper(
            model, loss, rule, self.mu, self.beta1, self.beta2, self.noise_sd, self.loss_param,
            self.eps, self.forgetting,
        )  # fmt: skip

    @property
    def loss_param(self) -> float:
        """The loss's own parameter: Huber ``delta`` or quantile ``tau`` (0 otherwise)."""
        return {"huber": self.huber_delta, "quantile": self.quantile_tau}.get(self.loss, 0.0)

    @property
    def r_initial(self) -> float:
        """``r_0``: ``beta3`` for the proposed rule, ``r0`` for the classical one."""
        return self.beta3 if rule_code(self.rule) == PROPOSED else self.r0

    def theorem_violations(self) -> list[str]:
        """Reasons why Theorem 1 does not cover this configuration (empty if it does).

        >>> EngineConfig(beta1=0.7).theorem_violations()
        ['beta1 > 1/2 needs beta2 = 0 (got beta2 = 0.51)']
        """
        out: list[str] = []
        if not 0 < self.mu < 1:
            out.append(f"mu must be in (0, 1) (got {self.mu:g})")
        if self.rule not in ("proposed", "classical"):
            return []  # Theorem 1 is about the paper's two rules only
        if self.rule != "proposed":
            return out
        if not 0.5 <= self.beta1 <= 1:
            out.append(f"beta1 must be in [1/2, 1] (got {self.beta1:g})")
        elif self.beta1 == 0.5 and not self.beta2 > 0.5:
            out.append(f"beta1 = 1/2 needs beta2 > 1/2 (got beta2 = {self.beta2:g})")
        elif self.beta1 > 0.5 and self.beta2 != 0:
            out.append(f"beta1 > 1/2 needs beta2 = 0 (got beta2 = {self.beta2:g})")
        if not self.beta3 > 1:
            out.append(f"beta3 must be > 1 (got {self.beta3:g})")
        return out

    def warn_if_outside_theorem(self, stacklevel: int = 2) -> None:
        """Emit one :class:`TheoremWarning` listing every violated condition of Theorem 1."""
        problems = self.theorem_violations()
        if problems:
            warnings.warn(
                "Theorem 1 does not cover this configuration: " + "; ".join(problems),
                TheoremWarning,
                stacklevel=stacklevel + 1,
            )

    def with_(self, **changes: Any) -> EngineConfig:
        """A copy with some fields changed (validated again).

        >>> EngineConfig().with_(rule="classical").rule
        'classical'
        """
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of every field the algorithm uses (see :data:`ALGORITHM_FIELDS`).

        >>> "eps" in EngineConfig().to_dict(), EngineConfig(rule="nlms").to_dict()["eps"]
        (False, 1.0)
        """
        out = asdict(self)
        for name, users in ALGORITHM_FIELDS.items():
            if self.rule not in users:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EngineConfig:
        """Rebuild from :meth:`to_dict` output; unknown keys are a :class:`ConfigError`."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown engine configuration keys: {', '.join(unknown)}")
        return cls(**data)


def parse_algorithms(text: str | Iterable[str]) -> tuple[str, ...]:
    """``"proposed,classical"`` -> ``("proposed", "classical")``, validated, duplicates refused.

    >>> parse_algorithms("classical, proposed")
    ('classical', 'proposed')
    >>> parse_algorithms("adam")
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.ConfigError: unknown algorithm 'adam' (choose from proposed, ...)
    """
    names = [t.strip() for t in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    choices = ", ".join(ALGORITHMS)
    if not names:
        raise ConfigError(f"no algorithm given (choose from {choices})")
    for n in names:
        if n not in ALGORITHMS:
            raise ConfigError(f"unknown algorithm {n!r} (choose from {choices})")
    if len(set(names)) != len(names):
        raise ConfigError(f"an algorithm is listed twice: {','.join(names)}")
    return tuple(names)


def engine_configs(
    algorithms: str | Iterable[str] = PAPER_ALGORITHMS, **params: Any
) -> dict[str, EngineConfig]:
    """One :class:`EngineConfig` per algorithm: :data:`SENTENCING_PRESET` overridden by
    ``params`` (``None`` values are ignored), with the algorithm's step-size rule.

    >>> cfgs = engine_configs(mu=0.1)
    >>> cfgs["classical"].rule, cfgs["proposed"].mu, cfgs["proposed"].model
    ('classical', 0.1, 'saturated')
    """
    values = dict(SENTENCING_PRESET)
    values.update({k: v for k, v in params.items() if v is not None})
    return {a: EngineConfig(rule=a, **values) for a in parse_algorithms(algorithms)}


def reference_configs(configs: dict[str, EngineConfig]) -> dict[str, EngineConfig]:
    """A configuration for each reference not already among ``configs`` (same model and loss):
    what a replay runs beside the algorithms so that the report can rank them.

    >>> list(reference_configs(engine_configs()))
    ['mean', 'median', 'group_median', 'hindsight_ols']
    """
    from sentencing_cli.engine.algorithms import REFERENCES

    base = next(iter(configs.values()))
    return {r: base.with_(rule=r) for r in REFERENCES if r not in configs}
