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


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        # whole messages: nothing added or lost around the part that matters
        (lambda d: d.update(version=3),
         "model.json: unsupported state version 3 (this sentencing-cli reads versions 1, 2)"),
        (lambda d: d.update(format="pickle"),
         "model.json: not a sentencing-cli engine state (format != 'sentencing-cli/engine-state')"),
        (lambda d: d.update(theta=[1.0, float("nan")]),
         "model.json: theta must be a non-empty list of finite numbers"),
        (lambda d: d.update(theta=[[1.0], [2.0]]),
         "model.json: theta must be a non-empty list of finite numbers"),
        (lambda d: d.update(r=0.0), "model.json: r must be finite and > 0, and 0 <= k <= n_seen"),
        (lambda d: d.update(r=float("inf")),
         "model.json: r must be finite and > 0, and 0 <= k <= n_seen"),
        (lambda d: d.update(k=-1, n_seen=0),
         "model.json: r must be finite and > 0, and 0 <= k <= n_seen"),
        (lambda d: d.update(k=5, n_seen=4),
         "model.json: r must be finite and > 0, and 0 <= k <= n_seen"),
        (lambda d: d.update(r="x"), "model.json: malformed state (could not convert string to"
         " float: 'x')"),
    ],
)  # fmt: skip
def test_refusal_messages_in_full(mutate, message: str) -> None:
    data = _trained_state().to_dict()
    data["feature_names"] = None
    mutate(data)
    with pytest.raises(StateError) as info:
        EngineState.from_dict(data, "model.json")
    assert str(info.value) == message


def test_accepted_edges_and_defaults() -> None:
    data = _trained_state().to_dict()
    # k = n_seen, and k = 0, are fine; a missing n_seen means "every case was learned from"
    data.update(k=7, n_seen=7)
    assert EngineState.from_dict(data).n_seen == 7
    data.update(k=0, n_seen=0)
    assert EngineState.from_dict(data).k == 0
    del data["n_seen"]
    data["k"] = 3
    assert EngineState.from_dict(data).n_seen == 3
    # feature names and meta are optional
    del data["feature_names"], data["meta"]
    back = EngineState.from_dict(data)
    assert (back.feature_names, back.meta) == (None, {})
    assert back.coefficients() == {f"x{i}": float(v) for i, v in enumerate(back.theta)}


def test_initial_state_by_hand_and_its_refusals() -> None:
    from sentencing_cli import ConfigError

    s = EngineState.initial(EngineConfig(theta0=0.25, beta3=3.0), 2)
    assert (s.theta.tolist(), s.r, s.k, s.n_seen, s.dim) == ([0.25, 0.25], 3.0, 0, 0, 2)
    c = EngineState.initial(EngineConfig(rule="classical", r0=4.0), 1, theta0=np.array([1.5]))
    assert (c.theta.tolist(), c.r) == ([1.5], 4.0)
    with pytest.raises(ConfigError) as info:
        EngineState.initial(EngineConfig(), 0)
    assert str(info.value) == "the parameter dimension must be >= 1, got 0"
    with pytest.raises(ConfigError) as info:
        EngineState.initial(EngineConfig(), 3, theta0=np.zeros(2))
    assert str(info.value) == "theta0 has 2 entries, expected 3"
    with pytest.raises(ConfigError) as info:
        EngineState.initial(EngineConfig(), 1, theta0=np.array([np.inf]))
    assert str(info.value) == "theta0 must be finite"
    with pytest.raises(StateError) as sinfo:
        EngineState.initial(EngineConfig(), 2, feature_names=["a"])
    assert str(sinfo.value) == "state has 2 coefficients but 1 feature names"


def test_copy_shares_nothing_and_json_layout() -> None:
    state = _trained_state()
    state.meta["vocabulary"] = {"province": ["Henan"]}
    twin = state.copy()
    assert twin == state
    twin.theta[0] += 1.0
    twin.meta["vocabulary"]["province"].append("Hebei")
    assert twin != state
    assert state.meta == {"vocabulary": {"province": ["Henan"]}}
    text = state.to_json()
    assert text.endswith("}\n")
    assert text.startswith('{\n  "format": "sentencing-cli/engine-state",\n  "version": 1,\n')
    assert (state == "not a state") is False


def test_a_file_that_is_not_utf8_is_named(tmp_path) -> None:
    path = tmp_path / "model.json"
    path.write_bytes(b"\xff\xfe{}")
    with pytest.raises(StateError) as info:
        EngineState.load(path)
    assert str(info.value) == f"{path}: not a UTF-8 JSON state file"
