"""The theory code against hand-computed values: Theorem 1's ratio and ``d_n``, Theorem 2's ratio,
the regret of each example (the KL divergence for the logistic one) and the average regret.

Every expected value below is written out by hand (or from the paper's formula evaluated with
``math`` in the test itself), never taken from the function under test. The points are chosen so
that a plausible slip gives a different number: ``beta1 != 1/2`` wherever ``1 - beta1`` could be
confused with ``beta1``, a gradient sequence that *decreases* so that ``d_n`` (a running maximum)
differs from the current ``|grad f|^2``, and predictions where the KL divergence differs from the
squared error. Paper: Liu, Zheng, Liu and Guo, Theorem 1 and Theorem 2 (Section 3).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from sentencing_cli.simulate.control import ControlConfig
from sentencing_cli.simulate.diagnostics import (
    classical_ratio,
    running_average_regret,
    theorem1_denominator,
    theorem1_ratio,
    theorem2_ratio,
)
from sentencing_cli.simulate.examples import (
    ExampleSettings,
    ExampleStream,
    logistic_stream,
    make_stream,
    regret_terms,
    run_example,
)
from sentencing_cli.simulate.runner import control_summary, run_control_experiment

E = math.e

# --------------------------------------------------------------------------- Theorem 1, d_n


def test_d_n_is_the_running_maximum_of_the_squared_gradient() -> None:
    # beta1 = 3/4, beta2 = 0: r^(3/4) = 1, 8, 27, 64 at r = 1, 16, 81, 256;
    # |grad f|^2 = 3, 1, 5, 2 -> d_n = max_{k<=n} = 3, 3, 5, 5
    r = np.array([1.0, 16.0, 81.0, 256.0])
    grad_sq = np.array([3.0, 1.0, 5.0, 2.0])
    got = theorem1_denominator(r, grad_sq, 0.75, 0.0)
    np.testing.assert_allclose(got, [1 + 3, 8 + 3, 27 + 5, 64 + 5], rtol=1e-14)


def test_theorem1_ratio_without_log_term() -> None:
    # sum_{k<=n} L_k = 1, 3, 6, 10 over r_n^(3/4) + d_n = 4, 11, 32, 69
    loss = np.array([1.0, 2.0, 3.0, 4.0])
    r = np.array([1.0, 16.0, 81.0, 256.0])
    grad_sq = np.array([3.0, 1.0, 5.0, 2.0])
    got = theorem1_ratio(loss, r, grad_sq, 0.75, 0.0)
    np.testing.assert_allclose(got, [1 / 4, 3 / 11, 6 / 32, 10 / 69], rtol=1e-14)


def test_theorem1_ratio_with_log_term() -> None:
    # beta1 = 1/2, beta2 = 1, r = e^2, e^4, e^4, e^6: r^(1/2) log r = 2e, 4e^2, 4e^2, 6e^3;
    # |grad f|^2 = 0.5, 0.1, 2, 0 -> d_n = 0.5, 0.5, 2, 2;  sum L = 0.3, 0.5, 0.6, 1.6
    loss = np.array([0.3, 0.2, 0.1, 1.0])
    r = np.exp([2.0, 4.0, 4.0, 6.0])
    grad_sq = np.array([0.5, 0.1, 2.0, 0.0])
    want = [
        0.3 / (2 * E + 0.5),
        0.5 / (4 * E**2 + 0.5),
        0.6 / (4 * E**2 + 2.0),
        1.6 / (6 * E**3 + 2.0),
    ]
    np.testing.assert_allclose(theorem1_ratio(loss, r, grad_sq, 0.5, 1.0), want, rtol=1e-13)


def test_theorem1_ratio_paper_exponents() -> None:
    # beta1 = 1/2, beta2 = 2/3 (the paper's control experiment), written out from Theorem 1
    loss = np.array([0.4, 0.0, 0.25])
    r = np.array([2.5, 3.0, 7.0])
    grad_sq = np.array([0.5, 0.25, 0.75])
    d = [0.5, 0.5, 0.75]
    cum = [0.4, 0.4, 0.65]
    pairs = zip(cum, r, d, strict=True)
    want = [c / (math.sqrt(x) * math.log(x) ** (2 / 3) + dn) for c, x, dn in pairs]
    np.testing.assert_allclose(theorem1_ratio(loss, r, grad_sq, 0.5, 2 / 3), want, rtol=1e-13)


def test_d_n_runs_along_each_seed_separately() -> None:
    # a (seeds, n) matrix: the running maximum is taken along n, one row per seed
    grad_sq = np.array([[1.0, 3.0, 2.0], [5.0, 0.0, 4.0]])
    r = np.ones((2, 3))
    got = theorem1_denominator(r, grad_sq, 0.5, 0.0)  # r^(1/2) = 1
    np.testing.assert_allclose(got, [[2.0, 4.0, 4.0], [6.0, 6.0, 6.0]], rtol=1e-15)


def test_log_r_is_floored_at_zero() -> None:
    # r_n < 1 (a classical r_0 < 1): log r < 0 is floored, so r^beta1 log^beta2 r = 0
    got = theorem1_denominator(np.array([0.25, 0.5]), np.array([2.0, 1.0]), 0.5, 1.0)
    np.testing.assert_allclose(got, [2.0, 2.0], rtol=1e-15)


def test_zero_over_zero_is_nan_without_a_warning() -> None:
    # r = 1 (log r = 0) and no gradient yet: 0 / 0, reported as NaN, silently
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = theorem1_ratio(np.array([0.0, 1.0]), np.array([1.0, E**2]), np.zeros(2), 0.5, 1.0)
    assert math.isnan(got[0])
    assert got[1] == pytest.approx(1.0 / (2 * E), rel=1e-14)


def test_classical_ratio_hand_values() -> None:
    # sum_{k<=n} L_k / r_n: 2/4, 3/5, 7/10
    got = classical_ratio(np.array([2.0, 1.0, 4.0]), np.array([4.0, 5.0, 10.0]))
    np.testing.assert_allclose(got, [0.5, 0.6, 0.7], rtol=1e-15)


def test_average_regret_hand_values() -> None:
    # (1/(k+1)) sum_{i<=k}: one curve per row
    got = running_average_regret(np.array([[3.0, 1.0, 2.0, 6.0], [0.0, 4.0, 2.0, 2.0]]))
    np.testing.assert_allclose(got, [[3.0, 2.0, 2.0, 3.0], [0.0, 2.0, 2.0, 2.0]], rtol=1e-15)


# --------------------------------------------------------------------------- Theorem 2


def test_theorem2_ratio_without_log_term() -> None:
    # beta1 = 3/4, beta2 = 0: rate n^-(1 - 3/4) = n^(-1/4), so ratio = avg * n^(1/4):
    # n = 1 -> 1, n = 16 -> 2, n = 81 -> 3 (with avg = 1); and avg = 0.5 at n = 16 -> 1
    avg = np.ones(81)
    avg[15] = 0.5
    got = theorem2_ratio(avg, 0.75, 0.0)
    assert got[0] == pytest.approx(1.0, rel=1e-15)
    assert got[15] == pytest.approx(1.0, rel=1e-14)
    assert got[80] == pytest.approx(3.0, rel=1e-14)
    assert got[1] == pytest.approx(2**0.25, rel=1e-14)


def test_theorem2_ratio_beta1_one_is_the_average_itself() -> None:
    # beta1 = 1, beta2 = 0: the rate log^0 n / n^0 = 1
    avg = np.array([0.7, 0.2, 0.05])
    np.testing.assert_allclose(theorem2_ratio(avg, 1.0, 0.0), avg, rtol=1e-15)


@pytest.mark.parametrize(("beta1", "beta2"), [(0.5, 2 / 3), (0.5, 0.51), (0.6, 1.0)])
def test_theorem2_ratio_with_log_term(beta1: float, beta2: float) -> None:
    # avg / (log^beta2 n / n^(1 - beta1)) at n = k + 1; n = 1 (log 1 = 0) is NaN
    avg = np.array([0.9, 0.6, 0.3, 0.2, 0.1])
    got = theorem2_ratio(avg, beta1, beta2)
    assert math.isnan(got[0])
    for k in range(1, 5):
        n = k + 1
        assert got[k] == pytest.approx(avg[k] * n ** (1 - beta1) / math.log(n) ** beta2, rel=1e-13)
    # one literal point: beta1 = 1/2, beta2 = 2/3, n = 4: 0.2 * 2 / (log 4)^(2/3) = 0.4 / 1.243290
    if (beta1, beta2) == (0.5, 2 / 3):
        assert got[3] == pytest.approx(0.4 / 1.3862943611198906 ** (2 / 3), rel=1e-13)
        assert got[3] == pytest.approx(0.321729, abs=1e-6)  # log 4 = 1.386294, ^(2/3) = 1.243290


def test_theorem2_ratio_first_entry_nan_for_every_seed() -> None:
    got = theorem2_ratio(np.ones((3, 4)), 0.5, 1.0)
    assert np.isnan(got[:, 0]).all()
    np.testing.assert_allclose(got[:, 3], 2.0 / math.log(4.0), rtol=1e-14)  # sqrt(4) / log 4


def test_control_summary_theorem2_ratio_is_the_papers_rate() -> None:
    """The control summary's Theorem 2 ratio: (1/n) sum (E[y_{k+1}|F_k] - y*)^2 at n over
    log^beta2 n / n^(1 - beta1), with beta1 = 0.75 so that 1 - beta1 != beta1."""
    config = ControlConfig(n=300, beta1=0.75, beta2=0.0)
    exp = run_control_experiment(config, [0])
    summary = control_summary(exp)
    for alg, run in exp.runs[0].items():
        want = float(np.mean(run.regret)) * 300**0.25
        got = summary["algorithms"][alg]["theorem2_ratio_final"]
        assert got == pytest.approx(want, rel=1e-12)


# --------------------------------------------------------------------------- regret terms


def _stream(kind: str, oracle: list[float], y: list[float] | None = None) -> ExampleStream:
    n = len(oracle)
    return ExampleStream(
        kind,
        kind,
        np.zeros((n, 1)),
        np.asarray(y if y is not None else oracle, dtype=np.float64),
        np.zeros(1),
        "linear",
        "squared",
        np.asarray(oracle, dtype=np.float64),
        kind,
    )


def test_kl_regret_hand_values() -> None:
    # KL(p || q) = p log(p/q) + (1-p) log((1-p)/(1-q)):
    #   p = 0.5, q = 0.25: 0.5 log 2 + 0.5 log(2/3) = 0.5 log(4/3) = 0.143841...
    #   p = 0.2, q = 0.5:  0.2 log 0.4 + 0.8 log 1.6 = 0.192745...
    #   p = 0.9, q = 0.9:  0
    #   p = 0.7, q = 0.1:  0.7 log 7 + 0.3 log(1/3) = 1.032553...
    # (the squared errors would be 0.0625, 0.09, 0, 0.36)
    s = _stream("kl", [0.5, 0.2, 0.9, 0.7])
    got = regret_terms(s, np.array([0.25, 0.5, 0.9, 0.1]))
    np.testing.assert_allclose(got, [0.143841036, 0.192744757, 0.0, 1.032553418], atol=1e-9)
    assert got[0] == pytest.approx(0.5 * math.log(4 / 3), rel=1e-14)


def test_kl_regret_is_cross_entropy_minus_entropy() -> None:
    # the paper's J_k = CE(p*, q); the regret is its excess over theta*, CE(p*, q) - CE(p*, p*)
    p, q = 0.35, 0.8
    ce = -p * math.log(q) - (1 - p) * math.log(1 - q)
    h = -p * math.log(p) - (1 - p) * math.log(1 - p)
    got = regret_terms(_stream("kl", [p]), np.array([q]))[0]
    assert got == pytest.approx(ce - h, rel=1e-13)


def test_kl_regret_of_a_saturated_probability_is_finite() -> None:
    # q = 0 or 1 exactly (the sigmoid rounds to 1 for z > 37): clipped to the nearest float
    got = regret_terms(_stream("kl", [0.5, 0.5]), np.array([0.0, 1.0]))
    tiny = np.finfo(np.float64).tiny
    eps = np.finfo(np.float64).epsneg
    want0 = 0.5 * math.log(0.5 / tiny) + 0.5 * math.log(0.5 / 1.0)
    want1 = 0.5 * math.log(0.5 / (1 - eps)) + 0.5 * math.log(0.5 / eps)
    np.testing.assert_allclose(got, [want0, want1], rtol=1e-12)


def test_hinge_and_squared_regret_hand_values() -> None:
    # hinge: max(0, 1 - y x)^2 with y = 1, -1, 1, x = 0.25, 0.5, 2 -> 0.5625, 2.25, 0
    hinge = _stream("hinge", [1.0, -1.0, 1.0])
    got = regret_terms(hinge, np.array([0.25, 0.5, 2.0]))
    np.testing.assert_allclose(got, [0.5625, 2.25, 0.0], rtol=1e-15)
    # squared: (f* - f)^2 with f* = 1, 2 and f = 0.5, 4 -> 0.25, 4
    sq = _stream("squared", [1.0, 2.0])
    np.testing.assert_allclose(regret_terms(sq, np.array([0.5, 4.0])), [0.25, 4.0], rtol=1e-15)


def _kl(p: float, q: float) -> float:
    return p * math.log(p / q) + (1 - p) * math.log((1 - p) / (1 - q))


def test_logistic_example_regret_is_the_kl_divergence() -> None:
    """Example 3's regret is KL(p* || p_k), computed here case by case from the run's own
    predictions; the squared error would be smaller by a factor of about 2-8 here."""
    stream = logistic_stream(300, np.random.default_rng(5))
    assert stream.regret_kind == "kl"
    runs = run_example(stream, ExampleSettings(checkpoints=3))
    for run in runs.values():
        want = [_kl(p, q) for p, q in zip(stream.oracle, run.predictions, strict=True)]
        np.testing.assert_allclose(run.regret, want, rtol=1e-10, atol=1e-15)
        sq = (stream.oracle - run.predictions) ** 2
        assert run.regret.sum() > 1.5 * sq.sum()  # KL ~ (p - q)^2 / (2 p (1 - p)) >= 2 (p - q)^2


def test_example_runs_theorem1_ratio_from_the_papers_formula() -> None:
    """``run.theorem1`` written out by hand from a run's regret, r and |grad f|^2 (a loop for the
    running maximum d_n), with the settings' exponents."""
    settings = ExampleSettings(checkpoints=2, beta1=0.75, beta2=0.0)
    runs = run_example(make_stream("saturated", 200, 1), settings)
    for run in runs.values():
        d = 0.0
        total = 0.0
        for n in range(200):
            d = max(d, run.grad_sq[n])
            total += run.regret[n]
            assert run.theorem1[n] == pytest.approx(total / (run.r[n] ** 0.75 + d), rel=1e-12)
        # the gradient does shrink somewhere, so the running maximum matters on this stream
        assert (np.diff(run.grad_sq) < 0).any()


def test_theta_error_is_measured_at_the_checkpoints() -> None:
    """``|theta_n - theta*|`` at n = 1, 4, 7, 10 (``linspace(1, n, count)``), each from a one-pass
    replay of the first n cases (chunked replay is exact)."""
    from sentencing_cli.engine.online import replay

    stream = make_stream("saturated", 10, 3)
    settings = ExampleSettings(checkpoints=4)
    run = run_example(stream, settings)["proposed"]
    assert run.checkpoint_k.tolist() == [1, 4, 7, 10]
    cfg = settings.engine_config("saturated", "squared", "proposed")
    for n, err in zip(run.checkpoint_k, run.theta_error, strict=True):
        res = replay(stream.phi[:n], stream.y[:n], config=cfg, lower=-1.0, upper=2.0)
        assert err == pytest.approx(float(np.linalg.norm(res.state.theta - stream.theta_star)))
    # more checkpoints than cases: one per case
    assert run_example(make_stream("feedback", 3, 0), ExampleSettings(checkpoints=9))[
        "classical"
    ].checkpoint_k.tolist() == [1, 2, 3]
