"""Validation of the engine configuration: nonsense refused, Theorem 1's conditions warned."""

from __future__ import annotations

import dataclasses
import inspect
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
    ("changes", "message"),
    [
        # the whole message, so that nothing is added or lost around the part that matters
        ({"mu": 0.0}, "mu must be > 0, got 0"),
        ({"mu": "0.3"}, "mu must be a number, got '0.3'"),
        ({"mu": True}, "mu must be a number, got True"),
        ({"beta2": math.nan}, "beta2 must be finite, got nan"),
        ({"beta3": 0.0}, "beta3 must be > 0 (it is r_0 of the proposed rule), got 0"),
        (
            {"beta3": 1.0},  # r_0 = 1 is refused too: log r_0 = 0 is the edge of the domain
            "beta3 = 1 <= 1 with beta2 = 0.51 != 0: log(r_k)^beta2 is undefined while r_k < 1;"
            " use beta3 > 1 (Theorem 1) or beta2 = 0",
        ),
        ({"beta1": -0.5}, "beta1 and beta2 must be >= 0"),
        ({"beta2": -0.1}, "beta1 and beta2 must be >= 0"),
        ({"r0": 0.0}, "r0 must be > 0, got 0"),
        ({"noise_sd": 0.0}, "noise_sd must be > 0, got 0"),
        ({"huber_delta": 0.0}, "huber_delta must be > 0, got 0"),
        ({"quantile_tau": 0.0}, "quantile_tau must be in (0, 1), got 0"),
        ({"quantile_tau": 1.0}, "quantile_tau must be in (0, 1), got 1"),
        ({"model": "probit"},
         "unknown model 'probit'; choose one of linear, logistic, relu, saturated, sigmoid, tanh"),
        ({"loss": "cross_entropy"}, "the cross_entropy loss needs the logistic (sigmoid) model"),
    ],
)  # fmt: skip
def test_refusal_messages_in_full(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        EngineConfig(**changes)
    assert str(info.value) == message


def test_boundaries_that_are_accepted() -> None:
    # beta1 = 0 and beta2 = 0 are allowed (outside Theorem 1, warned, not refused); so are a
    # classical rule with beta3 <= 1 (beta3 is not its r_0) and beta3 <= 1 with beta2 = 0
    EngineConfig(beta1=0.0, beta2=0.0)
    EngineConfig(rule="classical", beta3=0.5)
    EngineConfig(beta3=0.5, beta2=0.0)
    assert EngineConfig(huber_delta=1e-9).huber_delta == 1e-9
    assert EngineConfig(quantile_tau=1e-9).quantile_tau == 1e-9


def test_field_defaults() -> None:
    cfg = EngineConfig()
    assert (cfg.model, cfg.loss, cfg.rule) == ("linear", "squared", "proposed")
    assert (cfg.noise_sd, cfg.huber_delta, cfg.quantile_tau) == (1.0, 1.0, 0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.mu = 0.5  # type: ignore[misc]


def test_integer_values_become_floats() -> None:
    cfg = EngineConfig(mu=1, beta3=3)
    assert type(cfg.mu) is float
    assert type(cfg.beta3) is float


def test_codes_and_loss_param() -> None:
    assert EngineConfig().codes == (0, 0, 0)  # linear, squared, proposed
    cfg = EngineConfig(model="logistic", loss="cross_entropy", rule="classical")
    assert cfg.codes == (2, 4, 1)
    assert EngineConfig(loss="huber", huber_delta=0.7).loss_param == 0.7
    assert EngineConfig(loss="quantile", quantile_tau=0.3).loss_param == 0.3
    assert EngineConfig(loss="squared", huber_delta=0.7, quantile_tau=0.3).loss_param == 0.0


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"mu": 1.0}, "mu must be in (0, 1) (got 1)"),
        ({"beta1": 1.5, "beta2": 0.0}, "beta1 must be in [1/2, 1] (got 1.5)"),
    ],
)
def test_theorem_1_boundaries(changes: dict, reason: str) -> None:
    assert EngineConfig(**changes).theorem_violations() == [reason]


def test_theorem_warning_lists_every_violation_and_points_at_the_caller() -> None:
    cfg = EngineConfig(mu=1.5, beta1=0.4)

    def library_entry_point() -> None:  # e.g. replay(), which calls warn_if_outside_theorem()
        cfg.warn_if_outside_theorem()

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        library_entry_point()  # the line the warning must point at
        line = inspect.currentframe().f_lineno - 1
    assert len(caught) == 1
    assert str(caught[0].message) == (
        "Theorem 1 does not cover this configuration: mu must be in (0, 1) (got 1.5);"
        " beta1 must be in [1/2, 1] (got 0.4)"
    )
    assert caught[0].category is TheoremWarning
    assert (caught[0].filename, caught[0].lineno) == (__file__, line)


def test_unknown_keys_are_named_in_order() -> None:
    data = {**EngineConfig().to_dict(), "gamma": 1, "alpha": 2}
    with pytest.raises(ConfigError) as info:
        EngineConfig.from_dict(data)
    assert str(info.value) == "unknown engine configuration keys: alpha, gamma"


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


def test_parse_algorithms_messages_in_full() -> None:
    from sentencing_cli.engine.config import parse_algorithms

    assert parse_algorithms(["classical", " proposed "]) == ("classical", "proposed")
    assert parse_algorithms("proposed,,") == ("proposed",)
    with pytest.raises(ConfigError) as info:
        parse_algorithms(" , ")
    assert str(info.value).startswith("no algorithm given (choose from proposed, classical")
    assert str(info.value).endswith(")")
    with pytest.raises(ConfigError) as info:
        parse_algorithms("proposed,classical,proposed")
    assert str(info.value) == "an algorithm is listed twice: proposed,classical,proposed"
