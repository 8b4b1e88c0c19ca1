"""The engine state: JSON round trips exactly; malformed or unknown versions are refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sentencing_cli import EngineConfig, EngineState, StateError, replay


def _trained_state() -> EngineState:
    rng = np.random.default_rng(3)
    phi = rng.normal(size=(300, 4))
    y = phi @ np.array([1.0, -1.0, 0.5, 2.0]) + rng.normal(size=300)
    names = ["intercept", "a", "b", "c"]
    state = EngineState.initial(EngineConfig(), 4, feature_names=names)
    return replay(phi, y, state).state


def test_json_round_trip_is_exact(tmp_path) -> None:
    state = _trained_state()
    state.meta["last_judgment_date"] = "2024-12-31"
    path = tmp_path / "state.json"
    path.write_text(state.to_json(), encoding="utf-8")
    back = EngineState.load(path)
    assert back == state
    assert np.array_equal(back.theta, state.theta)  # bit for bit
    assert back.r == state.r
    assert back.coefficients()["intercept"] == state.theta[0]
    assert json.loads(state.to_json())["format"] == "sentencing-cli/engine-state"


def test_resumed_state_continues_exactly() -> None:
    rng = np.random.default_rng(4)
    phi = rng.normal(size=(500, 3))
    y = phi.sum(axis=1)
    one = replay(phi, y, config=EngineConfig(rule="classical"))
    half = replay(phi[:250], y[:250], config=EngineConfig(rule="classical"))
    reloaded = EngineState.from_json(half.state.to_json())
    rest = replay(phi[250:], y[250:], reloaded)
    assert np.array_equal(rest.state.theta, one.state.theta)
    assert rest.state.r == one.state.r
    assert (rest.state.k, rest.state.n_seen) == (500, 500)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(version=3), "unsupported state version 3"),
        (lambda d: d.update(format="pickle"), "not a sentencing-cli engine state"),
        (lambda d: d.update(theta=[]), "theta must be a non-empty list"),
        (lambda d: d.pop("r"), "malformed state"),
        (lambda d: d.update(r=-1.0), "r must be finite and > 0"),
        (lambda d: d["config"].update(mu=-1), "mu must be > 0"),
        (lambda d: d.update(feature_names=["x"]), "feature names"),
    ],
)
def test_bad_states_are_refused(mutate, message: str) -> None:
    data = _trained_state().to_dict()
    mutate(data)
    with pytest.raises(StateError) as info:
        EngineState.from_dict(data, "model.json")
    assert message in str(info.value)


def test_not_json_names_the_file_and_position(tmp_path) -> None:
    path = tmp_path / "model.json"
    path.write_text('{"format": ', encoding="utf-8")
    with pytest.raises(StateError, match=r"model.json:1:12: not valid JSON"):
        EngineState.load(path)
    with pytest.raises(StateError, match="no such state file"):
        EngineState.load(tmp_path / "missing.json")
