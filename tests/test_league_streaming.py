"""The streaming league (#10) against the whole-column numpy and matplotlib it replaces.

Each helper of ``report/_sums.py`` that the league uses in place of a line of numpy, and each
figure drawn from counts in place of ``ax.hexbin`` / ``ax.hist`` of the cases, is compared bit
for bit (values with ``tobytes``, figures by their PNG and SVG bytes) with that line or call on
small random tables with NaN, infinite and negative values, ties and points outside the grid.
"""

from __future__ import annotations

import io
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from sentencing_cli.report import _sums
from sentencing_cli.report.league import _percentiles_of_union, log_ratio_error
from sentencing_cli.report.metrics import RunningCurve

SAMPLE = Path(__file__).resolve().parent.parent / "data" / "sample" / "cases.csv"


def _table(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(y, p)``: months with NaN (no month term), zeros (exemption), a few huge values; and
    predictions with negatives, NaN and infinities, some equal to ``y``."""
    rng = np.random.default_rng(seed)
    y = np.round(rng.gamma(2.0, 12.0, n), 1)
    y[rng.random(n) < 0.05] = np.nan
    y[rng.random(n) < 0.03] = 0.0
    y[rng.random(n) < 0.002] = 1e6
    p = y + rng.normal(0.0, 6.0, n)
    neg = rng.random(n) < 0.04
    p[neg] = -rng.uniform(0.0, 5.0, int(neg.sum()))
    p[rng.random(n) < 0.01] = np.nan
    p[rng.random(n) < 0.005] = np.inf
    same = rng.random(n) < 0.02
    p[same] = y[same]
    return y, p


def _bits(a: object) -> bytes:
    return np.asarray(a, dtype=np.float64).tobytes()


@pytest.mark.parametrize(("seed", "n"), [(0, 0), (1, 1), (2, 7), (3, 1000), (4, 20_011)])
def test_the_column_helpers_give_numpys_bits(seed: int, n: int) -> None:
    y, p = _table(seed, n)
    m = np.isfinite(y)
    buf = np.empty(n)
    assert _bits(_sums.month_differences(y, p, buf)) == _bits(p[m] - y[m])
    assert _bits(_sums.month_values(y, p, buf)) == _bits(p[m])
    scored = y > 0
    want = np.where(scored, np.abs(y - p) / np.where(scored, y, 1.0), np.nan)
    assert _bits(_sums.criterion_errors(y, p)) == _bits(want)
    e_b = want[::-1].copy()
    keep = np.isfinite(want) & np.isfinite(e_b)
    assert _bits(_sums.criterion_differences(y, p, e_b)) == _bits(want[keep] - e_b[keep])
    assert _bits(_sums.criterion_differences(y, p, e_b, out=buf)) == _bits(want[keep] - e_b[keep])
    for stride in (1, 3, 1000):
        curve = RunningCurve(stride)
        curve.add(y, p)  # the whole column at once, as the league used to
        k, v = curve.points()
        k2, v2 = _sums.running_points(y, p, stride)
        assert k2.tolist() == k.tolist()
        assert _bits(v2) == _bits(v)


@pytest.mark.parametrize(
    ("seed", "n", "batch"),
    [(0, 0, 5), (1, 1, 1), (2, 1000, 7), (3, 20_011, 4096), (4, 20_011, 65_536)],
)
def test_the_reports_compiled_running_curve_is_running_curves_bits(
    seed: int, n: int, batch: int
) -> None:
    # compute's curves (render._Curve): each batch added by the compiled pass, the points and
    # the carried sum those of RunningCurve.add (the sum so far plus the batch's cumsum)
    from sentencing_cli.report.render import _Curve

    y, p = _table(seed, n)
    y[: n // 3] = np.where(np.isfinite(p[: n // 3]), y[: n // 3], 0.0)  # a stretch without inf
    for stride in (1, 3, 1000):
        want, got = RunningCurve(stride), _Curve(stride)
        for i in range(0, max(n, 1), batch):
            want.add(y[i : i + batch], p[i : i + batch])
            got.add(y[i : i + batch], p[i : i + batch])
            assert (got._n, _bits(got._sum)) == (want._n, _bits(want._sum))
        k, v = want.points()
        k2, v2 = got.points()
        assert k2.tolist() == k.tolist()
        assert _bits(v2) == _bits(v)


@pytest.mark.parametrize(("seed", "n"), [(5, 3), (6, 999), (7, 30_000)])
def test_histogram_counts_are_numpys(seed: int, n: int) -> None:
    y, p = _table(seed, n)
    m = np.isfinite(y)
    e = p[m] - y[m]
    for lo, hi in [(-10.0, 10.0), (np.float64(-3.3), np.float64(7.1)), (0.0, 1e-9)]:
        edges = np.linspace(lo, hi, 61)
        want = np.histogram(np.clip(e, lo, hi), bins=edges)[0]
        assert _sums.histogram_counts(y, p, edges).tolist() == want.tolist()


@pytest.mark.parametrize(("seed", "n"), [(8, 2), (9, 500), (10, 40_000)])
def test_hexbin_counts_are_matplotlibs(seed: int, n: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    y, p = _table(seed, n)
    m = np.isfinite(y)
    for extent, gridsize in [((-5.0, 60.0, -5.0, 60.0), 40), ((0.0, 1.0, 0.0, 1.0), 7)]:
        fig, ax = plt.subplots()
        pc = ax.hexbin(y[m], p[m], gridsize=gridsize, extent=extent)  # mincnt=None: all cells
        plt.close(fig)
        got = _sums.hexbin_counts(y, p, _sums.hexbin_grid(extent, gridsize))
        assert got.astype(float).tolist() == np.asarray(pc.get_array()).tolist()


def _figure_bytes(fig: object) -> tuple[bytes, bytes]:
    import matplotlib.pyplot as plt

    out = []
    for fmt, meta in (("png", {"Software": None}), ("svg", {"Date": None, "Creator": None})):
        buf = io.BytesIO()
        with plt.rc_context({"svg.hashsalt": "sentencing-cli"}):
            fig.savefig(buf, format=fmt, metadata=meta)  # type: ignore[attr-defined]
        out.append(buf.getvalue())
    plt.close(fig)  # type: ignore[arg-type]
    return out[0], out[1]


def _plain_hexbin_figure(y: np.ndarray, preds: dict[str, np.ndarray]) -> object:
    """The predicted-against-actual figure as it was drawn before #10: ``ax.hexbin`` of the
    cases themselves (the old ``figures.predicted_actual_figure``, written out)."""
    import matplotlib.pyplot as plt

    from sentencing_cli.report.figures import _STYLE

    m = np.isfinite(y)
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(1, max(1, len(preds)), figsize=(7.0, 3.6), dpi=100, squeeze=False)
        finite = [v for v in (y[m], *(p[m] for p in preds.values())) if v.size]
        hi = max((float(np.percentile(v, 99.5)) for v in finite), default=1.0)
        lo = min([0.0, *(float(np.percentile(v, 0.5)) for v in finite)])
        if not hi > lo:
            lo, hi = lo - 1.0, lo + 1.0
        for ax, (name, p) in zip(axes[0], preds.items(), strict=False):
            ax.hexbin(y[m], p[m], gridsize=40, extent=(lo, hi, lo, hi), bins="log", mincnt=1,
                      cmap="viridis")  # fmt: skip
            ax.plot([lo, hi], [lo, hi], color="0.3", lw=0.8)
            ax.set_xlim(lo, hi)
            ax.set_ylim(lo, hi)
            ax.set_title(name)
            ax.set_xlabel("actual y (months)")
        axes[0][0].set_ylabel("predicted y_hat (months)")
        fig.subplots_adjust(left=0.1, right=0.98, bottom=0.14, top=0.9, wspace=0.25)
    return fig, (lo, hi)


def _plain_error_figure(y: np.ndarray, preds: dict[str, np.ndarray]) -> object:
    """The error histograms as drawn before #10: ``ax.hist`` of each row's clipped errors."""
    import matplotlib.pyplot as plt

    from sentencing_cli.io.plotstyle import colour
    from sentencing_cli.report.figures import _STYLE

    m = np.isfinite(y)
    errs = [p[m] - y[m] for p in preds.values()]
    allv = np.concatenate([e[np.isfinite(e)] for e in errs])
    lo, hi = np.percentile(allv, [1, 99])
    bins = np.linspace(lo, hi, 61)
    with plt.rc_context(_STYLE):
        fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=100)
        for i, (name, e) in enumerate(zip(preds, errs, strict=True)):
            ax.hist(np.clip(e, lo, hi), bins=bins, histtype="step", lw=1.3,
                    color=colour(name, i), label=name)  # fmt: skip
        ax.axvline(0, color="0.3", lw=0.8)
        ax.set_xlabel("y_hat - y (months)")
        ax.set_ylabel("cases")
        ax.set_title("Distribution of errors (clipped to the middle 98%)")
        ax.legend(frameon=False, fontsize=8, ncol=2)
        fig.subplots_adjust(left=0.11, right=0.98, bottom=0.13, top=0.91)
    return fig, bins


@pytest.mark.parametrize(("seed", "n"), [(11, 300), (12, 25_000)])
def test_figures_from_counts_are_byte_identical_to_plain_matplotlib(seed: int, n: int) -> None:
    from sentencing_cli.report import figures

    y, _ = _table(seed, n)
    rng = np.random.default_rng(seed + 100)
    preds = {
        "proposed": np.where(np.isfinite(y), y, 10.0) + rng.normal(0, 4, n),
        "classical": np.where(np.isfinite(y), y, 10.0) * 0.8 + rng.normal(0, 8, n),
        "median": np.full(n, 18.5),
    }
    best = {k: preds[k] for k in ("proposed", "classical")}
    plain, (lo, hi) = _plain_hexbin_figure(y, best)
    grid = _sums.hexbin_grid((lo, hi, lo, hi), 40)
    counts = {k: _sums.hexbin_counts(y, v, grid) for k, v in best.items()}
    ours = figures.predicted_actual_figure(counts, (lo, hi), 40, True)
    assert _figure_bytes(ours) == _figure_bytes(plain)

    plain, bins = _plain_error_figure(y, preds)
    hist = {k: _sums.histogram_counts(y, v, bins) for k, v in preds.items()}
    ours = figures.error_distribution_figure(hist, bins, True)
    assert _figure_bytes(ours) == _figure_bytes(plain)


@pytest.mark.parametrize("seed", range(6))
def test_percentiles_of_the_union_are_numpys(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sizes = rng.integers(0, 3000, size=rng.integers(1, 8))
    sizes[0] = max(1, sizes[0])
    parts = [np.round(rng.normal(size=s) * 10, int(rng.integers(0, 3))) for s in sizes]
    n = int(sum(sizes))
    k = int(0.01 * n) + 3  # what the league keeps of each part
    lows = [np.sort(q)[:k] for q in parts]
    highs = [np.sort(q)[max(0, q.size - k) :] for q in parts]
    for qs in [(1, 99), (0.5, 99.5), (0, 100)]:
        got = _percentiles_of_union(lows, highs, n, qs)
        assert got.tobytes() == np.percentile(np.concatenate(parts), list(qs)).tobytes()


def test_log_ratio_in_place_is_the_whole_column_formula() -> None:
    from sentencing_cli.report.league import _log_ratio, _month_logs

    y, p = _table(13, 150_000)  # several slices
    n_month = int(np.isfinite(y).sum())
    got = _log_ratio(p, y, n_month, np.empty(n_month))
    assert np.float64(got).tobytes() == np.float64(log_ratio_error(y, p)).tobytes()
    # log(y + 1) of the month terms computed once for every column: the same values, and
    # the same error (of a column without NaN or infinities, so that it is a number)
    log_y = _month_logs(y, n_month)
    assert _bits(log_y) == _bits(np.log1p(y[np.isfinite(y)]))
    p = np.where(np.isfinite(p), p, 3.0)
    want = log_ratio_error(y, p)
    assert math.isfinite(want)
    for given in (None, log_y):
        got = _log_ratio(p, y, n_month, np.empty(n_month), given)
        assert np.float64(got).tobytes() == np.float64(want).tobytes()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_extremes_kept_slice_by_slice_are_those_of_the_whole(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the league keeps the k smallest and largest errors of all rows; past the first row, a
    # row's errors are merged a slice at a time (the bound tightening as it goes): the same
    # values as merging the row whole, here with ties and a row mostly beyond the bound
    from sentencing_cli.report import league

    monkeypatch.setattr(league, "_EXTREME_SLICE", 97)
    rng = np.random.default_rng(seed)
    first = np.round(rng.normal(size=3000), 2)
    k = 250
    for low in (True, False):
        kept = [np.sort(first)[:k] if low else np.sort(first)[-k:]]
        e = np.round(rng.normal(0.5 if low else -0.5, 2.0, size=5000), 2)
        e[:1000] = kept[0].max() if low else kept[0].min()  # ties with the bound
        whole = np.sort(np.concatenate([kept[0], e]))
        want = whole[:k] if low else whole[-k:]
        league._keep_beyond(kept, e, k, low)
        assert _bits(np.sort(kept[0])) == _bits(want)


def test_block_sums_are_the_numpy_prefix_sums() -> None:
    """The compiled block sums against the numpy form they replace (cumsum per chunk of b
    cases, then (C_q - P_s) + P_e or P_e - P_s), written out here."""

    def numpy_form(d: np.ndarray, b: int) -> tuple[np.ndarray, np.ndarray]:
        T = d.size
        m = -(-T // b)
        last = T - (m - 1) * b
        chunks = T // b + 1
        x = np.zeros((chunks, b))
        x.reshape(-1)[:T] = d
        np.cumsum(x, axis=1, out=x)
        C = x[:, -1].copy()
        P = np.empty((chunks, b))
        P[:, 0] = 0.0
        P[:, 1:] = x[:, :-1]
        P = P.reshape(-1)
        n = T - b + 1
        head = np.repeat(C, b)[:n] - P[:n]
        full = head + P[b : b + n]
        same = np.tile(np.arange(b) < b - last, chunks)[:n]
        tail = np.where(same, P[last : last + n] - P[:n], head + P[last : last + n])
        return full, tail

    rng = np.random.default_rng(14)
    for T in (1, 2, 5, 10, 97, 4001):
        for b in sorted({1, 2, 3, max(1, round(T ** (1 / 3))), T}):
            if b > T:
                continue
            d = rng.normal(size=T) * rng.choice([1e-8, 1.0, 1e8], size=T)
            full, tail = np.empty(T - b + 1), np.empty(T - b + 1)
            _sums.block_sums(d, b, full, tail)
            want_full, want_tail = numpy_form(d, b)
            assert _bits(full) == _bits(want_full)
            assert _bits(tail) == _bits(want_tail)
            starts = rng.integers(0, T - b + 1, size=50)
            assert _bits(_sums.tail_sums(d, b, starts)) == _bits(want_tail[starts])


def test_centred_lagged_products_and_threaded_resamples() -> None:
    rng = np.random.default_rng(15)
    d = rng.normal(size=9000) + 0.3
    mean = d.mean()
    got = _sums.centred_lagged_products(d, mean, 9)
    assert _bits(got) == _bits(_sums.lagged_products(d - mean, 9))
    F = rng.normal(size=(400, 2))
    tails = rng.normal(size=(2, 33))
    s = rng.integers(0, 400, size=(33, 12))
    one = _sums.resample_sums_with_tails(F, tails, s, threads=1)
    two = _sums.resample_sums_with_tails(F, tails, s, threads=2)
    assert _bits(one) == _bits(two)
    want = F[s[:, :-1]].sum(axis=1).T + tails
    np.testing.assert_allclose(one, want, rtol=1e-13)


@pytest.mark.parametrize(("n", "lags"), [(0, 3), (1, 0), (5, 7), (4096, 51), (9001, 51),
                                         (10_000, 4100), (12_300, 9)])  # fmt: skip
def test_centred_lagged_products_are_the_products_of_u_itself(n: int, lags: int) -> None:
    # the windowed kernel (u of a block kept reversed, every lag of a case read from one
    # window) against the plain double loop over u = d - mean: the same bits, over several
    # blocks of 4,096 cases, the table's first cases (fewer lags before them), lags longer
    # than a block, and values of very different sizes
    rng = np.random.default_rng(n + lags)
    d = rng.normal(size=n) * 10.0 ** rng.integers(-6, 7, size=n) + 0.3
    mean = float(d.mean()) if n else 0.0
    got = _sums.centred_lagged_products(d, mean, lags)
    assert _bits(got) == _bits(_sums.lagged_products(d - mean, lags))


def test_the_resample_sums_of_one_series_add_in_start_order() -> None:
    # one series (the league at ten million cases) has a kernel of its own: the same additions
    # in the same order as Python's floats adding one start's block sum after another, and
    # the bits of the same series summed beside another by the general kernel
    rng = np.random.default_rng(16)
    F = rng.normal(size=(500, 2)) * 10.0 ** rng.integers(-8, 9, size=(500, 2))
    tails = rng.normal(size=(2, 21))
    s = rng.integers(0, 500, size=(21, 40))
    want = []
    for r in range(21):
        acc = 0.0
        for i in range(39):
            acc += float(F[s[r, i], 0])
        want.append(acc + float(tails[0, r]))
    alone = np.ascontiguousarray(F[:, :1])
    for threads in (1, 2):
        got = _sums.resample_sums_with_tails(alone, tails[:1], s, threads=threads)
        assert _bits(got[0]) == _bits(want)
    both = _sums.resample_sums_with_tails(F, tails, s, threads=1)
    assert _bits(both[0]) == _bits(want)


def test_the_threaded_bootstrap_gives_the_same_means(monkeypatch: pytest.MonkeyPatch) -> None:
    from sentencing_cli.report import significance as sig

    rng = np.random.default_rng(16)
    ds = [rng.normal(size=5000), rng.normal(size=5000) + 0.1]
    alone = sig.block_bootstrap_means_many(ds, 18, 99, 7)
    monkeypatch.setattr(sig, "_THREADED_STARTS", 0)  # two threads, draws one chunk ahead
    monkeypatch.setattr(sig, "_DRAW_CELLS", 278 * 5)  # several chunks of resamples
    assert _bits(sig.block_bootstrap_means_many(ds, 18, 99, 7)) == _bits(alone)


def test_the_hexbin_extent_percentiles_in_one_call_are_the_separate_ones() -> None:
    from sentencing_cli.report.league import _extremes

    rng = np.random.default_rng(18)
    for n in (1, 2, 3, 199, 200, 201, 10_007):
        v = np.round(rng.normal(size=n) * 30, int(rng.integers(0, 3)))
        want = (float(np.percentile(v, 0.5)), float(np.percentile(v, 99.5)))
        got = _extremes(v.copy())
        assert np.array(got).tobytes() == np.array(want).tobytes()
    v = np.array([1.0, np.nan, 2.0])  # a NaN prediction: NaN, as np.percentile gives it
    assert all(np.isnan(_extremes(v)))


def test_the_bootstrap_in_a_scratch_buffer_gives_the_same_means() -> None:
    from sentencing_cli.report import significance as sig

    rng = np.random.default_rng(19)
    ds = [rng.normal(size=3000), rng.normal(size=3000) - 0.2]
    alone = sig.block_bootstrap_means_many(ds, 15, 49, 3)
    scratch = np.full(2 * 3000, np.nan)
    assert _bits(sig.block_bootstrap_means_many(ds, 15, 49, 3, scratch)) == _bits(alone)
    assert not np.isnan(scratch[: 2 * (3000 - 15 + 1)]).any()  # it was used


def test_metrics_summed_beside_the_column_work_are_each_columns_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # each column's metrics are summed in a second thread while the next steps run; a slow
    # metric pass must still see its own column (not the next one read into the same buffer):
    # every row's criterion and MAE against plain numpy on the Parquet columns
    import time

    import pyarrow.parquet as pq

    from sentencing_cli.engine.config import engine_configs
    from sentencing_cli.io.runfolder import PREDICTIONS, REFERENCES, read_manifest
    from sentencing_cli.pipeline.replay import replay_to_dir
    from sentencing_cli.report import league

    rep = tmp_path / "rep"
    replay_to_dir(SAMPLE, rep, engine_configs())
    slow = league._metrics

    def late(*args: object) -> dict[str, object]:
        time.sleep(0.3)  # (the main thread has moved on to the next column by then)
        return slow(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(league, "_metrics", late)
    lg = league.league_table(rep, read_manifest(rep))
    t = pq.read_table(rep / PREDICTIONS).to_pandas()
    refs = pq.read_table(rep / REFERENCES).to_pandas()
    y = t["y"].to_numpy(dtype=float)
    scored, month = y > 0, np.isfinite(y)
    assert len(lg.rows) >= 6
    for r in lg.rows:
        p = (t if f"pred_{r['name']}" in t else refs)[f"pred_{r['name']}"].to_numpy(dtype=float)
        want = np.mean(np.abs(y[scored] - p[scored]) / y[scored])
        assert r["criterion"] == pytest.approx(want, rel=1e-12), r["name"]
        assert r["mae_months"] == pytest.approx(np.mean(np.abs(y - p)[month]), rel=1e-12)


def test_case_sums_total_over_batches_is_one_pass_over_the_whole_column() -> None:
    # compute hands the league each algorithm's whole-column sums, added batch after batch
    # into one `total`: they must be the bits of the league's single call on the whole column
    # and of np.bincount of metrics.case_terms (one group: each term added in case order)
    from sentencing_cli.report.metrics import (
        CAIL_THRESHOLDS,
        SUMS,
        WITHIN,
        cail_scores_masked,
        case_terms,
    )

    y, p = _table(11, 20_011)
    bad = ~np.isfinite(p)  # (a replay's predictions are finite; NaN sums have no fixed bits)
    p[bad] = 3.0
    rng = np.random.default_rng(12)
    exempt = np.isnan(y) & (rng.random(y.size) < 0.5)
    special = np.isnan(y) & ~exempt
    oracle = y + rng.normal(0.0, 2.0, y.size)
    oracle[rng.random(y.size) < 0.1] = np.nan
    whole = np.zeros((1, len(SUMS), 1))
    _sums.case_sums(y, p, special, exempt, oracle, None, whole, WITHIN, CAIL_THRESHOLDS)
    total = np.zeros(len(SUMS))
    cuts = [0, 1, 5000, 5001, 12_345, y.size]
    for a, b in itertools.pairwise(cuts):
        ids = np.stack([np.zeros(b - a, np.int64), (np.arange(a, b) % 3).astype(np.int64)])
        out = np.zeros((2, len(SUMS), 3))
        sl = slice(a, b)
        _sums.case_sums(y[sl], p[sl], special[sl], exempt[sl], oracle[sl], ids, out, WITHIN,
                        CAIL_THRESHOLDS, _sums.target_logs(y[sl], exempt[sl]), total)  # fmt: skip
    assert _bits(total) == _bits(whole[0, :, 0])
    terms = case_terms(y, p, cail_scores_masked(y, p, special, exempt), oracle)
    zero = np.zeros(y.size, np.int64)
    want = [np.bincount(zero, weights=terms[k].astype(float), minlength=1)[0] for k in SUMS]
    assert _bits(total) == _bits(want)
    with pytest.raises(ValueError, match="total must be"):
        _sums.case_sums(y, p, None, None, None, None, whole, WITHIN, CAIL_THRESHOLDS, None,
                        np.zeros(3))  # fmt: skip


def test_the_reports_column_metrics_are_the_leagues_whole_column_pass(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the league takes the algorithms' metrics from compute's pass (ReportData.columns): read
    # in many batches, they must still be what the league's own pass gives on the whole column
    import pyarrow.parquet as pq

    from sentencing_cli.engine.config import engine_configs
    from sentencing_cli.io.runfolder import PREDICTIONS, read_manifest
    from sentencing_cli.pipeline.replay import replay_to_dir
    from sentencing_cli.report import league, render

    rep = tmp_path / "rep"
    replay_to_dir(SAMPLE, rep, engine_configs())
    monkeypatch.setattr(render, "READ_BATCH", 317)
    data = render.compute(rep)
    t = pq.read_table(rep / PREDICTIONS)
    y = t["y"].to_numpy(zero_copy_only=False).astype(float)
    types = t["sentence_type"].to_pylist()
    special = np.array([s in ("life", "death") for s in types])
    exempt = np.array([s == "exempt" for s in types])
    oracle = t["pred_oracle"].to_numpy(zero_copy_only=False).astype(float)
    algorithms = read_manifest(rep)["config"]["algorithms"]
    assert sorted(data.columns) == sorted([*algorithms, "oracle"])
    for a, got in data.columns.items():
        p = t[f"pred_{a}"].to_numpy(zero_copy_only=False).astype(float)
        want = league._metrics(y, p, special, exempt, None if a == "oracle" else oracle)
        assert list(got) == list(want)
        assert _bits(list(got.values())) == _bits(list(want.values())), a
        assert got != data.overall[a]  # (summed batch by batch, the last bits differ)

    # an infinite oracle prediction, which compute's own oracle series reads as NaN: the league
    # sums that column itself (the league's row is its whole-column pass on the raw values)
    import pyarrow as pa

    raw = oracle.copy()
    raw[3] = np.inf
    i = t.schema.get_field_index("pred_oracle")
    pq.write_table(t.set_column(i, "pred_oracle", pa.array(raw)), rep / PREDICTIONS)
    data = render.compute(rep)
    assert sorted(data.columns) == sorted(algorithms)
    given = {a: (lambda a=a: data.columns.get(a)) for a in [*algorithms, "oracle"]}
    lg, _ = league.league_parts(rep, data.manifest, given)
    row = next(r for r in lg.rows if r["name"] == "oracle")
    want = league._metrics(y, raw, special, exempt, None)
    assert _bits([row[k] for k in league._METRIC_KEYS]) == _bits(
        [want[k] for k in league._METRIC_KEYS]
    )
