"""The paired comparison's numpy formulas against the libraries they replace (test-only
references): arch's moving-block bootstrap, statsmodels' HAC variance, scipy's normal tail."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from sentencing_cli.report.significance import (
    LEVEL,
    REPS,
    SEED,
    block_bootstrap_means,
    block_length,
    hac_variance,
    newey_west_lags,
    normal_two_sided_p,
    paired_comparison,
)

arch_bootstrap = pytest.importorskip("arch.bootstrap")
sm_linear = pytest.importorskip("statsmodels.regression.linear_model")
scipy_stats = pytest.importorskip("scipy.stats")


def _ar1(n: int, rho: float, mean: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.normal(size=n)
    d = np.empty(n)
    d[0] = e[0]
    for t in range(1, n):
        d[t] = rho * d[t - 1] + e[t]
    return d + mean


# sizes where T / b is whole, where the last block is cut to one case, odd block counts, tiny T
SIZES = [3, 4, 10, 27, 64, 100, 101, 999, 1000, 5000, 12_345]


@pytest.mark.parametrize("n", SIZES)
def test_block_bootstrap_means_are_arch_resample_means(n: int) -> None:
    d = _ar1(n, 0.5, 0.1, n)
    b = block_length(n)
    reps = 57
    bs = arch_bootstrap.MovingBlockBootstrap(b, d, seed=SEED)
    want = np.array([np.mean(pos[0]) for pos, _ in bs.bootstrap(reps)])
    got = block_bootstrap_means(d, b, reps, SEED)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("n", [50, 1000, 5000, 20_000])
def test_interval_is_arch_conf_int(n: int) -> None:
    d = _ar1(n, 0.3, 0.02, 7 + n)
    out = paired_comparison(d, np.zeros(n))
    bs = arch_bootstrap.MovingBlockBootstrap(block_length(n), d, seed=SEED)
    ci = bs.conf_int(np.mean, reps=REPS, method="percentile", size=LEVEL)
    assert out["ci_low"] == pytest.approx(float(ci[0, 0]), rel=1e-12, abs=1e-15)
    assert out["ci_high"] == pytest.approx(float(ci[1, 0]), rel=1e-12, abs=1e-15)


def test_draws_in_one_call_are_draws_one_resample_at_a_time() -> None:
    # block_bootstrap_means draws k resamples of m starts in one call; arch draws m per call
    for m in (1, 5, 6, 46_417):
        one = np.random.default_rng(SEED).integers(1000, size=(4, m), dtype=np.int64)
        g = np.random.default_rng(SEED)
        each = np.stack([g.integers(1000, size=m, dtype=np.int64) for _ in range(4)])
        assert (one == each).all()


def test_many_resamples_in_several_draws_equal_arch(monkeypatch: pytest.MonkeyPatch) -> None:
    # a small draw budget forces several chunks of resamples: the stream must not change
    import sentencing_cli.report.significance as sig

    d = _ar1(3000, 0.4, 0.0, 3)
    whole = block_bootstrap_means(d, 15, 101, SEED)
    monkeypatch.setattr(sig, "_DRAW_CELLS", 7 * 200)
    np.testing.assert_array_equal(block_bootstrap_means(d, 15, 101, SEED), whole)


@pytest.mark.parametrize(("n", "rho"), [(5, 0.0), (100, 0.6), (2000, 0.6), (5000, -0.3)])
def test_hac_variance_and_dm_are_statsmodels(n: int, rho: float) -> None:
    d = _ar1(n, rho, 0.05, 100 + n)
    lags = newey_west_lags(n)
    fit = sm_linear.OLS(d, np.ones(n)).fit(
        cov_type="HAC", cov_kwds={"maxlags": lags, "use_correction": False}
    )
    assert hac_variance(d, lags) == pytest.approx(float(fit.cov_params()[0, 0]), rel=1e-12)
    out = paired_comparison(d, np.zeros(n), reps=19)
    se = math.sqrt(float(fit.cov_params()[0, 0]))
    assert out["dm_statistic"] == pytest.approx(float(fit.params[0]) / se, rel=1e-12)
    want_p = float(2.0 * scipy_stats.norm.sf(abs(out["dm_statistic"])))
    assert out["p_value"] == pytest.approx(want_p, rel=1e-13, abs=1e-300)


@pytest.mark.parametrize("z", [0.0, 1e-8, 0.3, -0.7071, 0.99, 1.0, 1.5, -1.96, 3.0, 8.0, 30.0])
def test_normal_two_sided_p_is_scipy(z: float) -> None:
    want = float(2.0 * scipy_stats.norm.sf(abs(z)))
    # (far in the tail the relative error of erfc grows with z^2 times that of its argument)
    assert normal_two_sided_p(z) == pytest.approx(want, rel=1e-14 * max(1.0, z * z / 10), abs=0)


def test_hac_variance_by_hand() -> None:
    # d = 1..6: u = (-2.5, -1.5, -0.5, 0.5, 1.5, 2.5); sum u^2 = 17.5; lag-1 products sum to
    # 3.75 + 0.75 - 0.25 + 0.75 + 3.75 = 8.75; lag-2 products: 1.25 - 0.75 - 0.75 + 1.25 = 1.0
    d = np.arange(1.0, 7.0)
    assert hac_variance(d, 0) == pytest.approx(17.5 / 36, rel=1e-15)
    assert hac_variance(d, 1) == pytest.approx((17.5 + 2 * 0.5 * 8.75) / 36, rel=1e-15)
    w1, w2 = 1 - 1 / 3, 1 - 2 / 3
    assert hac_variance(d, 2) == pytest.approx((17.5 + 2 * (w1 * 8.75 + w2 * 1.0)) / 36)


def test_block_means_by_hand() -> None:
    # T = 7, b = 2: 4 blocks, the last cut to 1 case; default_rng(5) draws the starts
    d = np.array([1.0, 10.0, 100.0, 1000.0, 1e4, 1e5, 1e6])
    starts = np.random.default_rng(5).integers(6, size=(3, 4))
    want = [sum(d[s] + d[s + 1] for s in row[:3]) + d[row[3]] for row in starts]
    np.testing.assert_allclose(block_bootstrap_means(d, 2, 3, 5), np.array(want) / 7, rtol=1e-15)


@pytest.mark.parametrize("typed", [True, False])
@pytest.mark.parametrize("with_oracle", [True, False])
def test_compiled_case_sums_are_the_bits_of_bincount_of_case_terms(
    typed: bool, with_oracle: bool
) -> None:
    # the report's one-pass kernel against the plain numpy terms summed by np.bincount (the
    # reference): every sum of every group, bit for bit, including NaN predictions (the oracle
    # series), negative predictions, exemptions without a term and life sentences
    from sentencing_cli.report._sums import case_sums
    from sentencing_cli.report.metrics import (
        CAIL_THRESHOLDS,
        SUMS,
        WITHIN,
        cail_scores_masked,
        case_terms,
    )

    rng = np.random.default_rng(4)
    n = 5001
    y = rng.gamma(2.0, 10.0, n)
    y[rng.random(n) < 0.05] = np.nan
    y[rng.random(n) < 0.02] = 0.0
    p = y * rng.uniform(0.5, 1.5, n) + rng.normal(0, 3, n)
    p[np.isnan(p)] = rng.normal(5, 5, int(np.isnan(p).sum()))
    p[rng.random(n) < 0.01] = np.nan
    special = rng.random(n) < 0.02 if typed else None
    exempt = (~special & (rng.random(n) < 0.03)) if typed else None
    oracle = np.where(rng.random(n) < 0.9, y * 0.9, np.nan) if with_oracle else None
    ids = np.stack([np.zeros(n, np.int64), rng.integers(0, 7, n), rng.integers(0, 3, n)])
    names = list(SUMS if with_oracle else SUMS[:-2])
    got = np.zeros((3, len(names), 7))
    case_sums(y, p, special, exempt, oracle, ids, got, WITHIN, CAIL_THRESHOLDS)
    terms = case_terms(y, p, cail_scores_masked(y, p, special, exempt), oracle)
    assert list(terms) == names
    for g in range(3):
        for j, name in enumerate(names):
            want = np.bincount(ids[g], weights=terms[name], minlength=7)
            np.testing.assert_array_equal(got[g, j], want, err_msg=f"{name}, grouping {g}")
    # without ids: every case in one group, the bits of the first grouping
    one = np.zeros((1, len(names), 1))
    case_sums(y, p, special, exempt, oracle, None, one, WITHIN, CAIL_THRESHOLDS)
    np.testing.assert_array_equal(one[0, :, 0], got[0, :, 0])
    # the targets' logs computed once (for several prediction columns) and handed in, in two
    # calls that add to the same sums: still np.bincount of all the cases in order
    from sentencing_cli.report._sums import target_logs

    # the log CAIL2018 takes of y, by hand: C's log1p (math.log1p; numpy's own log1p differs
    # in the last bit for a few percent of values, so the kernel never mixes the two)
    yc = np.where(np.isfinite(y), y, 0.0)  # a missing y (with or without an exemption): 0
    np.testing.assert_array_equal(target_logs(y, exempt), [math.log1p(v) for v in yc])
    two = np.zeros((3, len(names), 7))
    for part in (slice(0, 1234), slice(1234, n)):

        def cut(a: np.ndarray | None, part: slice = part) -> np.ndarray | None:
            return None if a is None else a[part]

        logs = target_logs(y[part], cut(exempt))
        case_sums(y[part], p[part], cut(special), cut(exempt), cut(oracle), ids[:, part], two,
                  WITHIN, CAIL_THRESHOLDS, logs)  # fmt: skip
    np.testing.assert_array_equal(two, got)


def test_comparisons_sharing_their_draws_equal_each_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    import sentencing_cli.report.significance as sig

    rng = np.random.default_rng(9)
    base = rng.uniform(size=3000)
    others = {
        "shift": base + 0.05 + rng.normal(0, 0.1, 3000),
        "noise": base + rng.normal(0, 0.2, 3000),
        "same": base.copy(),  # settled without a bootstrap
        "fewer": np.where(rng.random(3000) < 0.1, np.nan, base + _ar1(3000, 0.5, 0.0, 1)),
        "ar": base + _ar1(3000, 0.7, 0.01, 2),
    }
    alone = {k: paired_comparison(v, base) for k, v in others.items()}
    assert sig.paired_comparisons(base, others) == alone
    monkeypatch.setattr(sig, "_GROUP_BYTES", 24 * 3000 * 2)  # groups of two
    assert sig.paired_comparisons(base, others) == alone
    assert list(sig.paired_comparisons(base, others)) == list(others)


def test_compiled_helpers_against_numpy() -> None:
    from sentencing_cli.report._sums import lagged_products, resample_sums

    rng = np.random.default_rng(2)
    u = rng.normal(size=10_000)
    want = [float(u @ u)] + [float(u[lag:] @ u[:-lag]) for lag in range(1, 12)]
    np.testing.assert_allclose(lagged_products(u, 11), want, rtol=1e-12)
    F, L = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    s = rng.integers(0, 50, size=(7, 9))
    want2 = F[s[:, :-1]].sum(axis=1).T + L[s[:, -1]].T
    np.testing.assert_allclose(resample_sums(F, L, s), want2, rtol=1e-13)


def test_the_report_imports_no_test_only_reference() -> None:
    # arch, statsmodels and scipy.stats are the tests' references, not the report's dependencies
    # (numba imports scipy itself where it is installed; pandas is Accumulator's only)
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from sentencing_cli.report import league, metrics, render, significance\n"
        "e = np.random.default_rng(0).uniform(size=500)\n"
        "significance.paired_comparisons(e, {'x': e + 0.1})\n"
        "bad = [m for m in ('arch', 'statsmodels', 'scipy.stats', 'pandas') if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_scratch_given_as_a_function_is_asked_for_when_a_group_is_drawn() -> None:
    # the league lends its column buffer only once the column's metrics are summed: as a
    # function, called when the bootstrap needs it; the numbers are those without a scratch
    import sentencing_cli.report.significance as sig

    rng = np.random.default_rng(5)
    base = rng.uniform(size=2000)
    ds = [("a", sig.differential(base + 0.1 + rng.normal(0, 0.1, 2000), base)),
          ("b", sig.differential(base + rng.normal(0, 0.2, 2000), base))]  # fmt: skip
    asked: list[int] = []
    buf = np.full(4000, np.nan)

    def scratch() -> np.ndarray:
        asked.append(1)
        return buf

    got = sig.paired_differentials(iter(ds), reps=99, scratch=scratch)
    assert got == sig.paired_differentials(iter(ds), reps=99)
    assert asked == [1]  # one group (both on 2,000 cases), drawn once
    assert np.isfinite(buf[:1999]).all()  # the block sums went into it


def test_dm_beside_the_bootstrap_sees_its_own_differential(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # the DM statistic's HAC sums run in a second thread beside the bootstrap; a caller that
    # reuses one buffer for every d (the league) must get each pair's own statistic, even when
    # the HAC sums are slow: the same numbers as each pair alone, and as the formula by hand
    import time

    import sentencing_cli.report.significance as sig

    rng = np.random.default_rng(11)
    base = rng.uniform(size=1500)
    others = [base + 0.05 + rng.normal(0, 0.1, 1500), base + rng.normal(0, 0.3, 1500)]
    alone = [sig.paired_comparison(o, base, reps=49) for o in others]
    slow = sig.hac_variance

    def late(d: np.ndarray, lags: int) -> float:
        time.sleep(0.3)
        return slow(d, lags)

    monkeypatch.setattr(sig, "hac_variance", late)
    monkeypatch.setattr(sig, "_GROUP_BYTES", 1)  # each pair drawn at once (the 10 M case)
    buf = np.empty(1500)

    def pairs() -> Iterator[tuple[str, np.ndarray]]:
        for i, o in enumerate(others):
            buf[:] = o - base  # the same buffer each time
            yield str(i), buf

    got = sig.paired_differentials(pairs(), reps=49)
    for i, want in enumerate(alone):
        assert got[str(i)] == want
        d = others[i] - base
        lags = newey_west_lags(d.size)
        u = d - d.mean()
        s = u @ u + sum(2 * (1 - k / (lags + 1)) * (u[k:] @ u[:-k]) for k in range(1, lags + 1))
        assert got[str(i)]["dm_statistic"] == pytest.approx(d.mean() / math.sqrt(s) * d.size)
