"""Validation of the engine configuration: nonsense refused, Theorem 1's conditions warned."""

from __future__ import annotations

import math
import warnings

import pytest

from sentencing_cli import ConfigError, EngineConfig, TheoremWarning


def test_defaults_are_the_papers() -> None:
    cfg = EngineConfig()
    assert (cfg.mu, cfg.beta1, cfg.beta2, cfg.beta3, cfg.theta0, cfg.r0) == (
        0.3,
        0.5,
        0.51,
        2.0,
        0.0,
        1.0,
    )
    assert cfg.theorem_violations() == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cfg.warn_if_outside_theorem()


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"mu": 0.0}, "mu must be > 0, got 0"),
        ({"mu": -1.0}, "mu must be > 0, got -1"),
        ({"mu": math.nan}, "mu must be finite, got nan"),
        ({"beta3": 0.0}, "beta3 must be > 0"),
        ({"beta3": math.inf}, "beta3 must be finite"),
        ({"beta2": math.nan}, "beta2 must be finite"),
        ({"beta3": 0.5}, "log(r_k)^beta2 is undefined while r_k < 1"),
        ({"r0": 0.0}, "r0 must be > 0"),
        ({"noise_sd": 0.0}, "noise_sd must be > 0"),
        ({"quantile_tau": 1.0}, "quantile_tau must be in (0, 1)"),
        ({"huber_delta": -1.0}, "huber_delta must be > 0"),
        ({"model": "probit"}, "unknown model 'probit'"),
        ({"loss": "l3"}, "unknown loss 'l3'"),
        ({"rule": "adam"}, "unknown step-size rule 'adam'"),
        ({"loss": "cross_entropy"}, "cross_entropy loss needs the logistic"),
        ({"mu": "0.3"}, "mu must be a number"),
        ({"beta1": -0.5}, "beta1 and beta2 must be >= 0"),
    ],
)
def test_nonsense_is_refused(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        EngineConfig(**changes)
    assert message in str(info.value)


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"mu": 1.5}, "mu must be in (0, 1) (got 1.5)"),
        ({"beta1": 0.4}, "beta1 must be in [1/2, 1] (got 0.4)"),
        ({"beta2": 0.5}, "beta1 = 1/2 needs beta2 > 1/2 (got beta2 = 0.5)"),
        ({"beta1": 0.75}, "beta1 > 1/2 needs beta2 = 0 (got beta2 = 0.51)"),
        ({"beta3": 1.0, "beta2": 0.0, "beta1": 0.75}, "beta3 must be > 1 (got 1)"),
    ],
)
def test_outside_theorem_1_is_accepted_with_a_warning(changes: dict, reason: str) -> None:
    cfg = EngineConfig(**changes)
    assert reason in cfg.theorem_violations()
    with pytest.warns(TheoremWarning, match="Theorem 1 does not cover this configuration"):
        cfg.warn_if_outside_theorem()


def test_inside_theorem_variants_do_not_warn() -> None:
    for cfg in (
        EngineConfig(beta1=0.75, beta2=0.0),
        EngineConfig(beta1=1.0, beta2=0.0),
        EngineConfig(rule="classical", beta1=0.1),  # the proposed-rule exponents are not used
    ):
        assert cfg.theorem_violations() == []


def test_round_trip_and_unknown_keys() -> None:
    cfg = EngineConfig(model="logistic", loss="cross_entropy", rule="classical", mu=0.1)
    assert EngineConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="unknown engine configuration keys: gamma"):
        EngineConfig.from_dict({**cfg.to_dict(), "gamma": 1})


def test_r_initial_depends_on_the_rule() -> None:
    assert EngineConfig(beta3=3.0).r_initial == 3.0
    assert EngineConfig(rule="classical", r0=5.0).r_initial == 5.0
