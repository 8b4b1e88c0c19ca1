"""The learners and references of issue #9: hand-computed steps, the compiled kernel against the
plain-Python reference, independent identities (RLS = ridge regression, medians = numpy's),
resumable states and chunked replay bit for bit."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sentencing_cli import ConfigError, EngineConfig, EngineState, StateError, replay
from sentencing_cli.engine.algorithms import (
    ALGORITHMS,
    LEARNERS,
    NOT_ONLINE,
    REFERENCES,
    algorithm_code,
    is_learner,
)
from sentencing_cli.engine.losses import LOSSES
from sentencing_cli.engine.presets import PAPER_ALGORITHMS
from sentencing_cli.engine.reference import reference_replay
from sentencing_cli.engine.references import (
    MedianState,
    NormalEquations,
    group_median,
    reference_losses,
    running_median,
)

NEW_LEARNERS = ("nlms", "adagrad", "rls")
D = 4


def _stream(model: str, loss: str, n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    phi = 0.7 * rng.normal(size=(n, D))
    phi[:, 0] = 1.0
    z = phi @ np.array([1.0, -0.8, 0.5, 1.2])
    lower = np.full(n, -1.0) + 0.1 * rng.uniform(size=n)
    upper = np.full(n, 3.0) + 0.1 * rng.uniform(size=n)
    if loss == "squared_hinge":
        y = np.where(z >= 0, 1.0, -1.0)
    elif loss == "cross_entropy":
        y = (rng.uniform(size=n) < 1 / (1 + np.exp(-z))).astype(float)
    elif model == "saturated":
        y = np.clip(z + rng.normal(size=n), lower, upper)
    else:
        y = z + 0.3 * rng.normal(size=n)
    if loss == "relative":  # the criterion's loss is for positive targets (months)
        y = np.abs(y) + 1.0
    learn = rng.uniform(size=n) > 0.1
    offset = 0.3 * rng.choice([0.0, 1.0, -1.0], size=n)
    return {"phi": phi, "y": y, "lower": lower, "upper": upper, "learn": learn, "offset": offset}


def test_one_registry_of_names() -> None:
    assert tuple(ALGORITHMS) == (*LEARNERS, *REFERENCES)
    assert set(PAPER_ALGORITHMS) <= set(LEARNERS)
    # the codes are the kernel's integer `rule` (a typed int field): distinct plain integers
    codes = list(ALGORITHMS.values())
    assert all(type(c) is int for c in codes)
    assert len(set(codes)) == len(codes)
    assert [algorithm_code(n) for n in ALGORITHMS] == codes
    # only the hindsight fit sees the future; every other name predicts online
    assert NOT_ONLINE == ("hindsight_ols",)
    assert [n for n in ALGORITHMS if is_learner(n)] == ["proposed", "classical", "nlms",
                                                         "adagrad", "rls"]  # fmt: skip
    with pytest.raises(ValueError, match=r"unknown algorithm 'sgd'; choose one of adagrad, "):
        algorithm_code("sgd")


# ---------------------------------------------------------------- hand-computed first steps
def test_nlms_first_two_steps_by_hand() -> None:
    # linear, squared loss (dL/dx = 2 (x - y)), mu = 0.5, eps = 1
    cfg = EngineConfig(model="linear", rule="nlms", mu=0.5, eps=1.0)
    phi = np.array([[1.0, 1.0], [2.0, 0.0]])
    res = replay(phi, np.array([3.0, 1.0]), config=cfg)
    # case 1: x = 0, |g|^2 = 2, mu_1 = 0.5 / 3, theta = 0 - mu_1 * 2 (0 - 3) [1, 1] = [1, 1]
    # case 2: x = 2, |g|^2 = 4, mu_2 = 0.5 / 5 = 0.1, theta = [1, 1] - 0.1 * 2 (2 - 1) [2, 0]
    assert res.gains.tolist() == pytest.approx([0.5 / 3, 0.1], rel=1e-15)
    assert res.predictions.tolist() == pytest.approx([0.0, 2.0], abs=1e-15)
    assert res.state.theta.tolist() == pytest.approx([0.6, 1.0], rel=1e-15)


def test_adagrad_first_two_steps_by_hand() -> None:
    cfg = EngineConfig(model="linear", rule="adagrad", mu=0.5, eps=1.0)
    phi = np.array([[1.0, 2.0], [1.0, 0.0]])
    res = replay(phi, np.array([1.0, 0.0]), config=cfg)
    # case 1: x = 0, s = 2 (0 - 1) = -2, G = [1, 4]; theta_j = 0.5 / sqrt(1 + G_j) * 2 * phi_j
    t1 = [0.5 / math.sqrt(2.0) * 2.0, 0.5 / math.sqrt(5.0) * 4.0]
    # case 2: x = t1[0], s = 2 t1[0], G = [2, 4]; theta_0 -= 0.5 / sqrt(3) * s
    t2 = [t1[0] - 0.5 / math.sqrt(3.0) * 2.0 * t1[0], t1[1]]
    assert res.predictions[1] == pytest.approx(t1[0], rel=1e-14)
    assert res.state.theta.tolist() == pytest.approx(t2, rel=1e-14)
    assert res.state.aux["G"] == [2.0, 4.0]


def test_rls_is_ridge_regression_in_closed_form() -> None:
    # With lambda = 1, theta_0 = 0 and P_0 = delta I, RLS after n cases is exactly the ridge fit
    # argmin |y - X theta|^2 + |theta|^2 / delta = (X'X + I / delta)^{-1} X'y (an identity of
    # linear algebra, computed here independently with numpy's solver).
    rng = np.random.default_rng(3)
    X = rng.normal(size=(300, 6))
    y = X @ rng.normal(size=6) + 0.1 * rng.normal(size=300)
    delta = 10.0
    res = replay(X, y, config=EngineConfig(model="linear", rule="rls", rls_delta=delta))
    ridge = np.linalg.solve(X.T @ X + np.eye(6) / delta, X.T @ y)
    np.testing.assert_allclose(res.state.theta, ridge, rtol=1e-9, atol=1e-11)
    # and P_n = (X'X + I / delta)^{-1}
    P = np.array(res.state.aux["P"])
    np.testing.assert_allclose(P, np.linalg.inv(X.T @ X + np.eye(6) / delta), atol=1e-12)
    assert np.array_equal(P, P.T)


def test_rls_with_forgetting_weights_the_past_geometrically() -> None:
    # lambda < 1: the fit minimises sum lambda^(n-i) (y_i - x_i' theta)^2 + lambda^n |theta|^2/delta
    rng = np.random.default_rng(4)
    X = rng.normal(size=(80, 3))
    y = X @ np.array([1.0, -2.0, 0.5]) + rng.normal(size=80)
    lam, delta = 0.95, 100.0
    res = replay(X, y, config=EngineConfig(model="linear", rule="rls", forgetting=lam,
                                          rls_delta=delta))  # fmt: skip
    w = lam ** np.arange(79, -1, -1)
    A = (X * w[:, None]).T @ X + lam**80 * np.eye(3) / delta
    np.testing.assert_allclose(res.state.theta, np.linalg.solve(A, (X * w[:, None]).T @ y),
                               rtol=1e-9)  # fmt: skip


# ---------------------------------------------------------------- kernel vs plain Python
COMBOS = [
    (model, loss)
    for model in ("linear", "saturated", "logistic", "tanh")
    for loss in sorted(LOSSES)
    if (loss != "cross_entropy" or model == "logistic") and loss != "squared_hinge"
]


@pytest.mark.parametrize("rule", NEW_LEARNERS)
@pytest.mark.parametrize(("model", "loss"), COMBOS)
def test_kernel_matches_reference(model: str, loss: str, rule: str) -> None:
    cfg = EngineConfig(model=model, loss=loss, rule=rule, huber_delta=0.5, quantile_tau=0.3,
                       forgetting=1.0)  # fmt: skip
    s = _stream(model, loss, 1000, seed=1)
    theta0 = np.full(D, 0.1)
    state = EngineState.initial(cfg, D, theta0=theta0)
    res = replay(s["phi"], s["y"], state, lower=s["lower"], upper=s["upper"], learn=s["learn"],
                 offset=s["offset"])  # fmt: skip
    ref = reference_replay(s["phi"].tolist(), s["y"].tolist(), cfg, theta0.tolist(),
                           cfg.r_initial, 0, s["lower"].tolist(), s["upper"].tolist(),
                           s["learn"].tolist(), s["offset"].tolist())  # fmt: skip
    tol = {"rtol": 1e-10 if rule == "rls" else 1e-12, "atol": 1e-12}
    for key, got in (("predictions", res.predictions), ("losses", res.losses),
                     ("gains", res.gains), ("r", res.r)):  # fmt: skip
        np.testing.assert_allclose(got, ref[key], equal_nan=True, err_msg=key, **tol)
    np.testing.assert_allclose(res.state.theta, ref["theta"], **tol)
    aux = res.state.aux["G"] if rule == "adagrad" else res.state.aux.get("P")
    if aux is not None:
        np.testing.assert_allclose(np.array(aux), np.array(ref["aux"]), **tol)
    assert np.abs(res.state.theta - theta0).max() > 0.01  # it learned something


@pytest.mark.parametrize("model", ["linear", "saturated"])
def test_adagrad_matches_reference_at_a_vectorised_width(model: str) -> None:
    # The compiled adagrad step runs its loop over j in SIMD lanes (kernel._adagrad_step): at
    # d = 37 (several full vectors and a remainder) with exact zeros in phi it must still agree
    # with the plain-Python reference to 1e-12, gains (a reassociated sum) included.
    rng = np.random.default_rng(11)
    n, d = 300, 37
    phi = rng.normal(size=(n, d)) * (rng.uniform(size=(n, d)) < 0.6)
    phi[:, 0] = 1.0
    y = phi @ rng.normal(size=d) + 0.2 * rng.normal(size=n)
    lower, upper = np.full(n, -2.0), np.full(n, 2.0)
    cfg = EngineConfig(model=model, rule="adagrad", mu=0.2, eps=0.5)
    res = replay(phi, y, config=cfg, lower=lower, upper=upper)
    ref = reference_replay(phi.tolist(), y.tolist(), cfg, [0.0] * d, cfg.r_initial, 0,
                           lower.tolist(), upper.tolist(), [True] * n, [0.0] * n)  # fmt: skip
    for key, got in (("predictions", res.predictions), ("gains", res.gains)):
        np.testing.assert_allclose(got, ref[key], rtol=1e-12, atol=1e-12, err_msg=key)
    np.testing.assert_allclose(res.state.theta, ref["theta"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.state.aux["G"], ref["aux"], rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------- references, independently
def _brute_running(y: np.ndarray, learn: np.ndarray, stat) -> list[float]:
    out, past = [], []
    for v, ok in zip(y, learn, strict=True):
        out.append(float(stat(past)) if past else 0.0)
        if ok:
            past.append(v)
    return out


@settings(max_examples=60, deadline=None)
@given(
    ys=st.lists(st.integers(min_value=0, max_value=40), min_size=1, max_size=80),
    cut=st.integers(min_value=0, max_value=80),
)
def test_running_median_equals_numpy_median_of_the_past(ys: list[int], cut: int) -> None:
    y = np.array(ys, dtype=float) / 2  # half-months too: repeated and distinct values
    learn = np.arange(len(y)) % 7 != 3
    expected = _brute_running(y, learn, np.median)
    cfg = EngineConfig(rule="median")
    one = replay(np.ones((len(y), 1)), y, config=cfg, learn=learn)
    assert one.predictions.tolist() == expected
    # chunked: the state carries the multiset exactly
    c = min(cut, len(y))
    first = replay(np.ones((c, 1)), y[:c], config=cfg, learn=learn[:c])
    state = EngineState.from_json(first.state.to_json())
    rest = replay(np.ones((len(y) - c, 1)), y[c:], state, learn=learn[c:])
    assert [*first.predictions.tolist(), *rest.predictions.tolist()] == expected
    assert rest.state == one.state


def test_running_mean_is_exact_on_large_and_small_targets() -> None:
    y = np.array([1e16, 1.0, -1e16, 3.0])
    res = replay(np.ones((4, 1)), y, config=EngineConfig(rule="mean"))
    # past sums 1e16, 1e16 + 1, 1: a naive float sum gives 0 for the last mean
    assert res.predictions.tolist() == [0.0, 1e16, (1e16 + 1.0) / 2, 1.0 / 3]
    # targets larger than the running sum (Neumaier's other branch), the small part carried
    # through several of them: past sums 3, 1e100 + 3, 3, 1e100 + 3, 3 (a naive float sum
    # loses the 3 for good at the second case); math.fsum is the exactly rounded reference
    y = [3.0, 1e100, -1e100, 1e100, -1e100, 0.0]
    res = replay(np.ones((6, 1)), np.array(y), config=EngineConfig(rule="mean"))
    assert res.predictions.tolist() == [0.0, *(math.fsum(y[:i]) / i for i in range(1, 6))]
    assert res.predictions[-1] == 0.6


def test_group_median_uses_the_group_and_falls_back_to_the_median() -> None:
    y = np.array([10.0, 30.0, 12.0, 50.0, 20.0, 14.0])
    g = np.array(["a", "b", "a", "c", "b", "a"], dtype=object)
    res = replay(np.ones((6, 1)), y, config=EngineConfig(rule="group_median"), groups=g)
    # a: -, 10, median(10, 12) = 11; b: median of all {10}, then 30; c: median {10, 30, 12} = 12
    assert res.predictions.tolist() == [0.0, 10.0, 10.0, 12.0, 30.0, 11.0]
    with pytest.raises(ConfigError, match="group label"):
        replay(np.ones((6, 1)), y, config=EngineConfig(rule="group_median"))


def test_group_median_puts_none_and_nan_groups_together_under_the_empty_label() -> None:
    """A case without a group (None or NaN) belongs to one group, labelled "" in the states."""
    y = np.array([10.0, 2.0, 20.0, 4.0])
    g = np.array([None, "a", np.nan, None], dtype=object)
    pred, states, overall = group_median(y, np.ones(4, bool), g, {}, MedianState())
    # by hand: case 0, nothing learned anywhere yet: 0; case 1, the first of "a": the median of
    # everything so far, {10}; case 2 (NaN, the group ""): its {10}; case 3 (None, ""): the
    # median of {10, 20}
    assert pred.tolist() == [0.0, 10.0, 10.0, 15.0]
    assert sorted(states) == ["", "a"]
    assert states[""].values.tolist() == [4.0, 10.0, 20.0]  # after the batch: cases 0, 2, 3
    assert states["a"].values.tolist() == [2.0]
    assert overall.values.tolist() == [2.0, 4.0, 10.0, 20.0]


def test_the_medians_without_a_learned_case_predict_from_the_states() -> None:
    """A batch whose cases are all unlearned (unknown outcomes): predictions from the states."""
    one_three = MedianState(np.array([1.0, 3.0]), np.array([1, 1]))
    pred, new = running_median(np.array([5.0, 6.0]), np.zeros(2, bool), one_three, empty=7.0)
    assert pred.tolist() == [2.0, 2.0]  # the median of {1, 3}, twice
    assert new.values.tolist() == [1.0, 3.0]
    assert new.counts.tolist() == [1, 1]
    pred, new = running_median(np.array([5.0]), np.zeros(1, bool), MedianState(), empty=7.0)
    assert pred.tolist() == [7.0]  # no past at all: `empty`
    assert new.size == 0
    states = {"a": MedianState(np.array([5.0]), np.array([1])), "c": MedianState()}
    g = np.array(["a", "b"], dtype=object)
    pred, new_states, _ = group_median(
        np.array([7.0, 9.0]), np.zeros(2, bool), g, states, one_three
    )
    assert pred.tolist() == [5.0, 2.0]  # a: its own {5}; b, no past: the overall {1, 3}
    assert sorted(new_states) == ["a", "c"]  # b learned nothing: no state; c given: kept


def test_hindsight_fit_of_a_single_case_is_its_minimum_norm_solution() -> None:
    ne = NormalEquations(2)
    ne.add(np.array([[1.0, 2.0]]), np.array([6.0]), np.ones(1, bool), 1.0)
    # by hand: x theta = y - o = 5 with x = (1, 2); the minimum-norm theta is x 5 / |x|^2 = (1, 2)
    np.testing.assert_allclose(ne.solve(), [1.0, 2.0], rtol=1e-12)


def test_hindsight_fit_gathers_a_later_larger_batch_of_learned_rows() -> None:
    """The learned rows are gathered into a buffer kept from batch to batch: a later batch with
    more learned rows than the buffer holds (here 4 against 2, with 4 features) must grow it."""
    rng = np.random.default_rng(11)
    x = rng.normal(size=(8, 4))
    y = rng.normal(size=8)
    learn = np.array([True, False, True, True, True, False, True, False])
    ne = NormalEquations(4)
    ne.add(x[:2], y[:2], learn[:2], 0.0)
    ne.add(x[2:], y[2:], learn[2:], 0.0)
    expected = np.linalg.lstsq(x[learn], y[learn], rcond=None)[0]
    np.testing.assert_allclose(ne.solve(), expected, rtol=1e-10)


def test_reference_losses_per_case_and_nan_where_not_learned() -> None:
    y, pred = np.array([3.0, 2.0, 4.0]), np.array([1.0, 5.0, 5.0])
    out = reference_losses(LOSSES["squared"], y, pred, np.array([True, False, True]), 0.0)
    assert out[[0, 2]].tolist() == [4.0, 1.0]  # (y - x)^2 by hand
    assert math.isnan(out[1])
    out = reference_losses(LOSSES["relative"], y, pred, np.ones(3, bool), 0.0)
    assert out.tolist() == [2 / 3, 1.5, 0.25]  # |y - x| / y by hand


def test_hindsight_ols_is_the_least_squares_fit_of_the_whole_table() -> None:
    rng = np.random.default_rng(5)
    X = rng.normal(size=(200, 3))
    off = rng.normal(size=200)
    y = X @ np.array([1.0, 2.0, -1.0]) + off + rng.normal(size=200)
    res = replay(X, y, config=EngineConfig(rule="hindsight_ols"), offset=off)
    beta = np.linalg.lstsq(X, y - off, rcond=None)[0]
    np.testing.assert_allclose(res.state.theta, beta, rtol=1e-10)
    np.testing.assert_allclose(res.predictions, X @ beta + off, rtol=1e-10)
    # a collinear design: the minimum-norm solution, as lstsq on the design itself
    Xc = np.column_stack([np.ones(50), np.ones(50), rng.normal(size=50)])
    yc = Xc @ np.array([1.0, 1.0, 3.0])
    ne = NormalEquations(3)
    ne.add(Xc[:20], yc[:20], np.ones(20, bool), 0.0)
    ne.add(Xc[20:], yc[20:], np.ones(30, bool), 0.0)
    np.testing.assert_allclose(ne.solve(), np.linalg.lstsq(Xc, yc, rcond=None)[0], atol=1e-10)


@pytest.mark.parametrize(
    "cuts", [[53], [7, 7, 7, 32], [0, 3, 0, 11, 1, 38], [6, 8, 13, 26], [1] * 53]
)
def test_normal_equations_sum_fixed_chunks_whatever_the_batches(monkeypatch, cuts) -> None:
    # X'X and X'(y - o) are summed over chunks of CHUNK learned rows counted from the first
    # learned case, so every cut of the table gives the same bits: the expected sums are formed
    # here chunk by chunk, in that order, from the learned rows themselves.
    monkeypatch.setattr(NormalEquations, "CHUNK", 7)
    rng = np.random.default_rng(8)
    X = rng.normal(size=(53, 4))
    y = rng.normal(size=53)
    off = rng.normal(size=53)
    learn = rng.uniform(size=53) > 0.25
    ne = NormalEquations(4)
    start = 0
    for size in cuts:
        end = start + size
        ne.add(X[start:end], y[start:end], learn[start:end], off[start:end])
        start = end
    theta = ne.solve()
    xl, tl = X[learn], (y - off)[learn]
    xtx, xty = np.zeros((4, 4)), np.zeros(4)
    for a in range(0, xl.shape[0], 7):
        xtx += xl[a : a + 7].T @ xl[a : a + 7]
        xty += xl[a : a + 7].T @ tl[a : a + 7]
    assert ne.n == int(learn.sum())
    assert np.array_equal(ne.xtx, xtx)
    assert np.array_equal(ne.xty, xty)
    np.testing.assert_allclose(theta, np.linalg.lstsq(xl, tl, rcond=None)[0], rtol=1e-10)
    assert NormalEquations(4).solve().tolist() == [0.0] * 4  # no case: 0


def test_median_state_round_trip_and_refusals() -> None:
    _, st_ = running_median(np.array([3.0, 1.0, 3.0]), np.ones(3, bool), MedianState())
    assert st_.to_dict() == {"values": [1.0, 3.0], "counts": [1, 2]}
    with pytest.raises(ValueError, match="sorted"):
        MedianState.from_dict({"values": [3.0, 1.0], "counts": [1, 1]})
    bad_shape = "median values and counts must be finite, positive and of one length"
    for data, message in (
        ({"values": [1.0, 2.0], "counts": [1]}, bad_shape),
        ({"values": [1.0, 2.0], "counts": [1, 0]}, bad_shape),
        ({"values": [1.0, float("inf")], "counts": [1, 1]}, bad_shape),
        ({"values": [1.0, 1.0], "counts": [1, 1]}, "median values must be sorted and distinct"),
    ):
        with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
            MedianState.from_dict(data)
    # a scalar or nested list is read as the flat list it holds
    st_ = MedianState.from_dict({"values": [[1.0], [2.5]], "counts": [[2], [1]]})
    assert (st_.values.tolist(), st_.counts.tolist(), st_.size) == ([1.0, 2.5], [2, 1], 3)


# ---------------------------------------------------------------- states and chunks
@pytest.mark.parametrize("rule", [*NEW_LEARNERS, "mean", "median", "group_median"])
def test_chunked_replay_through_json_equals_one_pass_bit_for_bit(rule: str) -> None:
    s = _stream("saturated", "squared", 600, seed=2)
    cfg = EngineConfig(model="saturated", rule=rule)
    groups = np.array(["low", "mid", "high"], dtype=object)[np.arange(600) % 3]
    kw = {"lower": s["lower"], "upper": s["upper"], "learn": s["learn"]}
    one = replay(s["phi"], s["y"], config=cfg, groups=groups, **kw)
    state = EngineState.initial(cfg, D)
    preds = []
    for a, b in ((0, 250), (250, 251), (251, 600)):
        part = {k: v[a:b] for k, v in kw.items()}
        res = replay(s["phi"][a:b], s["y"][a:b], state, groups=groups[a:b], **part)
        preds.append(res.predictions)
        state = EngineState.from_json(res.state.to_json())
    assert np.array_equal(np.concatenate(preds), one.predictions)
    assert state == one.state
    assert json.loads(state.to_json())["version"] == (1 if rule == "nlms" else 2)


def test_paper_rules_still_write_version_1_states_and_old_files_load() -> None:
    state = replay(np.ones((3, 2)), np.ones(3)).state
    data = json.loads(state.to_json())
    assert data["version"] == 1
    assert "aux" not in data
    assert "eps" not in data["config"]  # fields of other algorithms are not written
    assert EngineState.from_dict(data) == state


def test_malformed_aux_is_refused() -> None:
    data = EngineState.initial(EngineConfig(rule="rls"), 2).to_dict()
    data["aux"]["P"] = [[1.0]]
    with pytest.raises(StateError, match="malformed rls state"):
        EngineState.from_dict(data)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"eps": 0.0}, "eps must be > 0"),
        ({"forgetting": 1.5}, "forgetting factor must be in"),
        ({"rls_delta": -1.0}, "rls_delta must be > 0"),
    ],
)
def test_nonsense_hyper_parameters_are_refused(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        EngineConfig(rule="rls", **changes)
