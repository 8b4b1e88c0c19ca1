"""What :func:`sentencing_cli.engine.online.replay` does with its inputs before the kernel runs,
and after it stops.

The messages are checked whole (``^...$``): they are what a user reads when a table or a call is
wrong, and a partial match let every change of their wording pass (the mutation run of
``engine/online.py``, docs/development.md). The expected values are written out by hand.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from sentencing_cli.engine import online
from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.kernel import LINEAR_BLOCK_MAX_DIM
from sentencing_cli.engine.online import _bounds, _offset, replay
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import ConfigError, DivergenceError

SATURATED = EngineConfig(model="saturated")


def _refused(message: str, *args: object, **kwargs: object) -> None:
    with pytest.raises(ConfigError, match=f"^{re.escape(message)}$"):
        replay(*args, **kwargs)  # type: ignore[arg-type]


# ------------------------------------------------------------------------ messages, whole
def test_a_regressor_array_that_is_not_2_d_is_refused_in_these_words() -> None:
    _refused("phi must be a 2-d array (n, d), got shape (3,)", np.ones(3), np.ones(3))
    state = EngineState.initial(EngineConfig(), 2)
    _refused("phi must be a 2-d array (n, d), got shape (3,)", np.ones(3), np.ones(3), state)


def test_regressors_of_another_width_than_the_state_are_refused() -> None:
    state = EngineState.initial(EngineConfig(), 3)
    _refused(
        "phi has 2 columns but the state has 3 coefficients", np.ones((4, 2)), np.ones(4), state
    )


def test_a_state_with_a_different_config_is_refused_and_the_same_config_accepted() -> None:
    state = EngineState.initial(EngineConfig(), 2)
    _refused(
        "give either a state or a config, not a different config for a state",
        np.ones((3, 2)),
        np.ones(3),
        state,
        config=EngineConfig(mu=0.1),
    )
    same = replay(np.ones((3, 2)), np.ones(3), state, config=EngineConfig())
    assert same.state.n_seen == 3


def test_targets_and_masks_of_the_wrong_length_are_refused() -> None:
    _refused("y must have shape (4,), got (2,)", np.ones((4, 2)), np.ones(2))
    _refused("learn must have shape (4,), got (3,)", np.ones((4, 2)), np.ones(4), learn=[1, 1, 0])


def test_a_case_to_learn_from_without_a_target_is_named() -> None:
    y = np.array([1.0, 2.0, np.nan, np.nan])
    _refused(
        "case 2 is to be learned from but y is not finite",
        np.ones((4, 2)),
        y,
        learn=np.array([True, True, True, False]),
    )
    # not learned from: accepted, and predicted
    res = replay(np.ones((4, 2)), y, learn=np.array([True, True, False, False]))
    assert res.state.k == 2


def test_the_saturated_model_without_both_bounds_is_refused() -> None:
    for lower, upper in ((None, None), (0.0, None), (None, 1.0)):
        _refused(
            "the saturated model needs lower and upper bounds",
            np.ones((3, 2)),
            np.ones(3),
            config=SATURATED,
            lower=lower,
            upper=upper,
        )
    ok = replay(np.ones((3, 2)), np.ones(3), config=SATURATED, lower=0.0, upper=2.0)
    assert ok.state.n_seen == 3


def test_bounds_out_of_order_name_the_case_only_when_they_are_per_case() -> None:
    phi, y = np.ones((3, 2)), np.ones(3)
    _refused("saturation bounds need lower < upper, got 2.0 >= 1.0", phi, y, config=SATURATED,
             lower=2.0, upper=1.0)  # fmt: skip
    lo, hi = np.array([0.0, 0.0, 5.0]), np.array([1.0, 1.0, 5.0])
    _refused("case 2: saturation bounds need lower < upper, got 5.0 >= 5.0", phi, y,
             config=SATURATED, lower=lo, upper=hi)  # fmt: skip
    # one bound per case against a shared one: the first case out of order is named
    _refused("case 1: saturation bounds need lower < upper, got 0.0 >= -1.0", phi, y,
             config=SATURATED, lower=0.0, upper=np.array([1.0, -1.0, -2.0]))  # fmt: skip
    two = np.ones((2, 2))
    _refused("case 0: saturation bounds need lower < upper, got 1.0 >= 1.0", two, np.ones(2),
             config=SATURATED, lower=np.array([1.0, 0.0]), upper=np.ones(2))  # fmt: skip
    # a single case: there is no other case to tell it from
    _refused("saturation bounds need lower < upper, got 3.0 >= 1.0", np.ones((1, 2)), np.ones(1),
             config=SATURATED, lower=np.array([3.0]), upper=np.array([1.0]))  # fmt: skip


def test_bounds_and_offsets_of_the_wrong_length_are_refused() -> None:
    phi, y = np.ones((4, 2)), np.ones(4)
    _refused("lower must have shape (4,), got (3,)", phi, y, config=SATURATED,
             lower=np.zeros(3), upper=1.0)  # fmt: skip
    _refused("upper must have shape (4,), got (2,)", phi, y, config=SATURATED,
             lower=np.zeros(4), upper=np.ones(2))  # fmt: skip
    _refused("offset must have shape (4,), got (3,)", phi, y, offset=np.zeros(3))


def test_a_non_finite_offset_names_its_first_case() -> None:
    _refused("the offset is not finite at case 2", np.ones((4, 2)), np.ones(4),
             offset=np.array([0.0, 1.0, np.inf, np.nan]))  # fmt: skip
    _refused("the offset is not finite at case 0", np.ones((4, 2)), np.ones(4), offset=np.nan)


def test_a_non_finite_regressor_names_the_case_in_the_stream_and_the_column() -> None:
    first = replay(np.ones((5, 3)), np.ones(5))
    phi = np.ones((4, 3))
    phi[1, 2] = np.nan
    _refused("phi has a non-finite value at case 6 (0-based), column 2", phi, np.ones(4),
             first.state)  # fmt: skip


# ------------------------------------------------------------------------ shapes for the kernel
def test_shared_bounds_and_offsets_stay_single_values_and_per_case_ones_are_vectors() -> None:
    lo, hi = _bounds(None, None, 5)
    assert (lo.tolist(), hi.tolist()) == ([-np.inf], [np.inf])
    lo, hi = _bounds(1.0, 2.0, 5)
    assert (lo.tolist(), hi.tolist()) == ([1.0], [2.0])
    lo, hi = _bounds(1.0, np.array([2.0, 3.0, 4.0]), 3)  # one per case: both become vectors
    assert (lo.tolist(), hi.tolist()) == ([1.0, 1.0, 1.0], [2.0, 3.0, 4.0])
    lo, hi = _bounds(np.array([0.0, 1.0]), 5.0, 2)
    assert (lo.tolist(), hi.tolist()) == ([0.0, 1.0], [5.0, 5.0])
    assert _offset(None, 4).tolist() == [0.0]
    assert _offset(2.5, 4).tolist() == [2.5]
    assert _offset(np.array([1.0, 2.0]), 2).tolist() == [1.0, 2.0]
    shared = np.array([7.0])
    out = _offset(shared, 3)
    out[0] = 0.0
    assert shared[0] == 7.0  # (a copy: the kernel's array is not the caller's)


# ------------------------------------------------------------------------ which kernel runs
@pytest.mark.parametrize(
    ("config", "dim", "blocked"),
    [
        (EngineConfig(model="linear"), LINEAR_BLOCK_MAX_DIM, True),
        (EngineConfig(model="linear"), 1, True),
        (EngineConfig(model="linear"), LINEAR_BLOCK_MAX_DIM + 1, False),
        (EngineConfig(model="linear", rule="classical"), 4, False),
        (EngineConfig(model="saturated"), 4, False),
        (EngineConfig(model="tanh"), 4, False),
    ],
)
def test_the_blocked_linear_kernel_runs_exactly_where_it_applies(
    config: EngineConfig, dim: int, blocked: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The proposed rule's gain does not depend on theta for the linear model, so
    ``replay_linear`` computes it block-wise; it is valid for that case alone and up to
    ``LINEAR_BLOCK_MAX_DIM`` regressors (its block buffers)."""
    used: list[str] = []
    for name in ("replay_linear", "replay_kernel"):
        real = getattr(online, name)

        def spy(*args: object, _real: object = real, _name: str = name) -> object:
            used.append(_name)
            return _real(*args)  # type: ignore[operator]

        monkeypatch.setattr(online, name, spy)
    rng = np.random.default_rng(dim)
    phi = rng.normal(size=(6, dim))
    kw = {"lower": -10.0, "upper": 10.0} if config.model == "saturated" else {}
    replay(phi, rng.normal(size=6), config=config, **kw)
    assert used == ["replay_linear" if blocked else "replay_kernel"]


# ------------------------------------------------------------------------ after a divergence
def test_the_last_state_after_a_divergence_uses_the_cases_own_offsets_and_bounds() -> None:
    """The last finite state is recomputed from the cases before the failing one, with their own
    per-case offsets, bounds and mask (not the whole arrays' nor the first case's)."""
    n = 12
    rng = np.random.default_rng(5)
    phi = rng.normal(size=(n, 3))
    phi[8] = 1e150  # |phi|^2 stays finite, phi' theta overflows: the prediction is not finite
    y = rng.uniform(1.0, 9.0, size=n)
    lo, hi = np.linspace(0.0, 1.0, n), np.linspace(10.0, 12.0, n)
    off = np.linspace(-1.0, 1.0, n)
    learn = np.ones(n, bool)
    learn[[2, 5]] = False
    state = EngineState.initial(SATURATED, 3, theta0=np.full(3, 1e160))
    with pytest.raises(DivergenceError) as info:
        replay(phi, y, state, lower=lo, upper=hi, offset=off, learn=learn)
    stop = info.value.case_index
    assert stop == 8
    last = info.value.last_state
    again = replay(phi[:stop], y[:stop], state, lower=lo[:stop], upper=hi[:stop],
                   offset=off[:stop], learn=learn[:stop]).state  # fmt: skip
    assert (last.n_seen, last.k) == (8, 6)  # 8 cases seen, 6 learned from
    np.testing.assert_array_equal(last.theta, again.theta)
    assert last.r == again.r
    message = str(info.value)
    assert message.startswith(
        "the recursion diverged at case 8 (0-based, in replay order): prediction or estimate"
        " not finite; last finite state after 8 cases (k = 6, r = "
    )
    assert message.endswith(f", max |theta| = {np.abs(last.theta).max():.6g})")
    assert f"r = {last.r:.6g}," in message


@pytest.mark.parametrize("at", [0, 1, 2])
def test_a_divergence_at_an_early_case_keeps_the_state_before_it(at: int) -> None:
    state = EngineState.initial(SATURATED, 2, theta0=np.full(2, 1e160))
    phi = np.ones((4, 2))
    phi[at:] = 1e150  # the prediction of case `at` overflows
    y = np.array([0.5, 0.25, 0.75, 0.5])
    with pytest.raises(DivergenceError) as info:
        replay(phi, y, state, lower=0.0, upper=1.0)
    assert info.value.case_index == at
    last = info.value.last_state
    assert last.n_seen == at
    before = state if at == 0 else replay(phi[:at], y[:at], state, lower=0.0, upper=1.0).state
    assert last.to_json() == before.to_json()


# ------------------------------------------------------------------------ the references' path
def test_group_median_without_a_label_per_case_is_refused_in_these_words() -> None:
    cfg = EngineConfig(rule="group_median")
    message = "group_median needs a group label for every case"
    _refused(message, np.ones((3, 2)), np.ones(3), config=cfg)
    _refused(message, np.ones((3, 2)), np.ones(3), config=cfg, groups=np.array(["a", "b"]))


def test_hindsight_ols_fits_once_and_a_later_chunk_predicts_with_that_fit() -> None:
    """One call fits the arrays it is given (y = 1 + 2 x exactly here) and marks its state
    fitted; a second chunk from that state predicts with the same theta, not a fit of its own."""
    cfg = EngineConfig(model="linear", rule="hindsight_ols")
    phi = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]])
    first = replay(phi, np.array([1.0, 3.0, 5.0]), config=cfg)
    np.testing.assert_allclose(first.state.theta, [1.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(first.predictions, [1.0, 3.0, 5.0], atol=1e-12)
    assert first.state.aux == {"fitted": True}
    # a later chunk whose own fit would be y = 10 - x: predicted with 1 + 2 x, and not refitted
    later_phi = np.array([[1.0, 3.0], [1.0, 4.0]])
    later = replay(later_phi, np.array([7.0, 6.0]), first.state)
    np.testing.assert_allclose(later.predictions, [7.0, 9.0], atol=1e-12)
    np.testing.assert_array_equal(later.state.theta, first.state.theta)
    assert later.state.aux == {"fitted": True}
    assert (later.state.n_seen, later.state.k) == (5, 5)


def test_hindsight_ols_adds_a_shared_or_a_per_case_offset() -> None:
    cfg = EngineConfig(model="linear", rule="hindsight_ols")
    state = online.fitted_ols_state(EngineState.initial(cfg, 2), np.array([1.0, 2.0]))
    phi = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]])
    shared = replay(phi, np.zeros(3), state, offset=10.0)
    np.testing.assert_allclose(shared.predictions, [11.0, 13.0, 15.0], atol=1e-12)
    each = replay(phi, np.zeros(3), state, offset=np.array([0.0, 10.0, 20.0]))
    np.testing.assert_allclose(each.predictions, [1.0, 13.0, 25.0], atol=1e-12)


def test_fitted_ols_state_sets_the_fit_on_a_copy() -> None:
    cfg = EngineConfig(model="linear", rule="hindsight_ols")
    state = EngineState.initial(cfg, 2)
    theta = np.array([3.0, -1.0])
    fitted = online.fitted_ols_state(state, theta)
    theta[0] = 99.0  # (the caller's array is not the state's)
    assert fitted.theta.tolist() == [3.0, -1.0]
    assert fitted.aux == {"fitted": True}
    assert state.aux == {"fitted": False}
    assert state.theta.tolist() == [0.0, 0.0]
    assert fitted.config == cfg
    res = replay(np.array([[1.0, 2.0]]), np.array([0.0]), fitted)  # predicts, does not refit
    assert res.predictions.tolist() == [1.0]


@pytest.mark.parametrize(("loss", "expected"), [("squared", [9.0, 4.0]), ("absolute", [3.0, 2.0])])
def test_a_references_losses_are_its_configs_loss_of_each_prediction(
    loss: str, expected: list[float]
) -> None:
    """The running mean of the cases learned so far predicts 0 (none yet), 0 (case 0 is not
    learned from), 3, then (3 + 1) / 2 = 2; the losses of the learned cases 1 and 2 are the
    config's loss of (3 - 0) and (1 - 3); NaN where a case is not learned from."""
    cfg = EngineConfig(rule="mean", loss=loss)
    y = np.array([1.0, 3.0, 1.0, 2.0])
    learn = np.array([False, True, True, False])
    res = replay(np.ones((4, 1)), y, config=cfg, learn=learn)
    assert res.predictions.tolist() == [0.0, 0.0, 3.0, 2.0]
    got = res.losses.tolist()
    assert np.isnan(got[0])
    assert np.isnan(got[3])
    assert got[1:3] == expected
