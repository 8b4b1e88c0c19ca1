"""The hindsight fit's exact ``phi'phi`` (integer rows summed in int64) against the BLAS path.

The expected sums are formed here with plain numpy, the way the fit summed before the exact path
existed: the learned rows, in chunks of ``CHUNK`` counted from the first, ``x.T @ x`` added to a
float64 matrix of zeros. Every case must agree bit for bit, on exact data (where any order gives
the same bits) and on data that is not (fractions, large or non-finite entries, sums of squares
at the limit), where the exact path must hand over to BLAS at the right chunk.
"""

from __future__ import annotations

import numpy as np
import pytest

from sentencing_cli.engine import references
from sentencing_cli.engine.references import NormalEquations

CHUNK = 7


def blas_sums(
    x: np.ndarray, y: np.ndarray, learn: np.ndarray, off: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``phi'phi`` and ``phi'(y - o)`` chunk by chunk by BLAS, as the fit did before."""
    xl, tl = x[learn], (y - off)[learn]
    xtx, xty = np.zeros((x.shape[1],) * 2), np.zeros(x.shape[1])
    for a in range(0, xl.shape[0], CHUNK):
        xtx += xl[a : a + CHUNK].T @ xl[a : a + CHUNK]
        xty += xl[a : a + CHUNK].T @ tl[a : a + CHUNK]
    return xtx, xty


def fitted(
    x: np.ndarray, y: np.ndarray, learn: np.ndarray, off: np.ndarray, cuts: list[int]
) -> NormalEquations:
    ne = NormalEquations(x.shape[1])
    start = 0
    for size in cuts:
        ne.add(x[start : start + size], y[start : start + size], learn[start : start + size],
               off[start : start + size])  # fmt: skip
        start += size
    if np.isfinite(x).all():
        ne.solve()
    else:  # (no solution to non-finite sums: only the last chunk summed)
        ne._sum(final=True)
    return ne


def integer_rows(rng: np.random.Generator, n: int) -> np.ndarray:
    """Rows shaped like the bundled spec's: an intercept, counts, 0/1 flags, a one-hot block."""
    x = np.zeros((n, 9))
    x[:, 0] = 1.0
    x[:, 1:3] = rng.poisson(1.5, size=(n, 2))
    x[:, 3:5] = rng.uniform(size=(n, 2)) < 0.3
    x[np.arange(n), 5 + rng.integers(0, 4, n)] = 1.0
    return x


@pytest.fixture(autouse=True)
def small_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(NormalEquations, "CHUNK", CHUNK)


@pytest.mark.parametrize("cuts", [[60], [5, 9, 0, 46], [1] * 60, [13, 47]])
def test_integer_rows_are_summed_exactly_with_the_bits_of_blas(cuts: list[int]) -> None:
    rng = np.random.default_rng(3)
    x = integer_rows(rng, 60)
    x[4, 1] = 2.0**16  # large, but within the exact path's limit (at most 2**16)
    y = rng.normal(10.0, 4.0, size=60)  # fractional targets: phi'(y - o) keeps BLAS's order
    off = rng.integers(0, 5, 60).astype(float)
    learn = rng.uniform(size=60) > 0.2
    ne = fitted(x, y, learn, off, cuts)
    xtx, xty = blas_sums(x, y, learn, off)
    assert ne.exact
    assert np.array_equal(ne.xtx, xtx)
    assert np.array_equal(ne.xty, xty)
    assert ne.xtx.tobytes() == xtx.tobytes()  # (signed zeros too)
    # and the exact sums are the integer sums (hand check of one entry: the intercept's count)
    assert ne.xtx[0, 0] == learn.sum()


@pytest.mark.parametrize(
    ("row", "col", "value"),
    [
        (30, 1, 2.5),  # a fraction
        (30, 2, 65537.0),  # an integer above 2**16
        (30, 3, np.inf),
        (30, 3, np.nan),
        (0, 1, -0.25),  # in the first chunk
        (59, 4, 1e-300),  # in the last (shorter) chunk
    ],
)
def test_a_row_the_exact_path_cannot_take_hands_over_to_blas(
    row: int, col: int, value: float
) -> None:
    rng = np.random.default_rng(4)
    x = integer_rows(rng, 60)
    x[row, col] = value
    y = rng.normal(10.0, 4.0, size=60)
    off = np.zeros(60)
    learn = np.ones(60, bool)
    with np.errstate(invalid="ignore"):  # (inf times 0 in the products: NaN, in both)
        ne = fitted(x, y, learn, off, [11, 49])
        xtx, xty = blas_sums(x, y, learn, off)
    assert not ne.exact
    np.testing.assert_array_equal(ne.xtx, xtx)  # (NaN where BLAS has NaN)
    assert ne.xtx.tobytes() == xtx.tobytes()
    assert ne.xty.tobytes() == xty.tobytes()


@pytest.mark.parametrize(("limit", "exact_chunks"), [(40, 1), (56, 1), (57, 2), (60, 2), (113, 4)])
def test_sums_of_squares_at_the_limit_hand_over_to_blas(
    monkeypatch: pytest.MonkeyPatch, limit: int, exact_chunks: int
) -> None:
    # with the limit lowered, the first chunk whose running sum of squares (column 1: 28 per
    # chunk of 7 rows, summed over the chunks so far) reaches it goes to BLAS, and every chunk
    # after it, onto the exact sums before it (here all sums are small, so both are exact
    # anyway); 56 = 2 x 28 reaches the limit of 56, and 3 x 28 = 84 the limit of 60
    monkeypatch.setattr(references, "EXACT_TOTAL", limit)
    x = np.ones((30, 2))
    x[:, 1] = 2.0
    y = np.arange(30.0)
    ne = NormalEquations(2)
    seen = []
    for start in range(0, 30, CHUNK):
        part = slice(start, start + CHUNK)
        ne.add(x[part], y[part], np.ones(len(y[part]), bool), 0.0)
        seen.append(ne.exact)
    ne.solve()
    assert seen == [k < exact_chunks for k in range(4)] + [exact_chunks >= 4]  # (5th: pending)
    xtx, _ = blas_sums(x, y, np.ones(30, bool), np.zeros(30))
    assert ne.xtx.tobytes() == xtx.tobytes()
    assert ne.xtx.tolist() == [[30.0, 60.0], [60.0, 120.0]]  # by hand


def test_a_fraction_after_exact_chunks_keeps_their_sums() -> None:
    # chunks 0 and 1 exact, a fraction in chunk 2: the BLAS sum of chunk 2 is added onto the
    # exact sums of chunks 0 and 1, as BLAS would have added it onto its own
    rng = np.random.default_rng(6)
    x = integer_rows(rng, 35) * 3.0
    x[16, 2] = 1.0 / 3.0
    y = rng.normal(size=35)
    ne = fitted(x, y, np.ones(35, bool), np.zeros(35), [35])
    xtx, _ = blas_sums(x, y, np.ones(35, bool), np.zeros(35))
    assert not ne.exact
    assert ne.xtx.tobytes() == xtx.tobytes()


def test_random_rows_of_every_kind_agree_with_blas() -> None:
    rng = np.random.default_rng(7)
    for trial in range(40):
        n, d = int(rng.integers(1, 80)), int(rng.integers(1, 6))
        kind = trial % 4
        if kind == 0:  # small integers, negatives too
            x = rng.integers(-3, 4, size=(n, d)).astype(float)
        elif kind == 1:  # halves: fractions
            x = rng.integers(-6, 7, size=(n, d)) / 2.0
        elif kind == 2:  # normal reals
            x = rng.normal(size=(n, d))
        else:  # integers near the entry limit
            x = rng.integers(-(2**16), 2**16 + 1, size=(n, d)).astype(float)
        x[rng.uniform(size=(n, d)) < 0.1] = -0.0
        y = rng.normal(size=n)
        off = rng.normal(size=n)
        learn = rng.uniform(size=n) > 0.3
        cuts = np.diff(np.r_[0, np.sort(rng.integers(0, n + 1, 3)), n]).tolist()
        ne = fitted(x, y, learn, off, cuts)
        xtx, xty = blas_sums(x, y, learn, off)
        assert ne.xtx.tobytes() == xtx.tobytes(), (trial, kind)
        assert ne.xty.tobytes() == xty.tobytes(), (trial, kind)
        if kind in (0, 3):
            assert ne.exact


def test_the_fit_runs_numpys_blas_on_one_thread_with_one_controller(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Inside the fit's sums numpy's BLAS (what ``x.T @ x`` calls) has one thread, and the
    libraries are looked up once per process, not once per batch."""
    import json
    import subprocess
    import sys

    from threadpoolctl import ThreadpoolController, threadpool_info

    code = (  # the BLAS libraries a fresh interpreter has loaded once numpy is imported
        "import json, numpy, threadpoolctl; print(json.dumps("
        "[i['filepath'] for i in threadpoolctl.threadpool_info() if i['user_api'] == 'blas']))"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    numpys = json.loads(run.stdout)
    made: list[int] = []
    real_init = ThreadpoolController.__init__

    def counting_init(self: ThreadpoolController) -> None:
        made.append(1)
        real_init(self)

    monkeypatch.setattr(ThreadpoolController, "__init__", counting_init)
    monkeypatch.setattr(references, "_BLAS_CONTROLLER", None)
    seen: list[dict[str, int]] = []
    real_sum_chunks = NormalEquations._sum_chunks

    def spying(self: NormalEquations, final: bool) -> None:
        seen.append({i["filepath"]: i["num_threads"] for i in threadpool_info()})
        real_sum_chunks(self, final)

    monkeypatch.setattr(NormalEquations, "_sum_chunks", spying)
    ne = NormalEquations(3)
    x = np.arange(12.0).reshape(4, 3)
    for _ in range(3):
        ne.add(x, np.ones(4), np.ones(4, bool), 0.0)
    ne.solve()
    assert numpys
    assert seen
    assert all(threads[path] == 1 for threads in seen for path in numpys)
    assert len(made) - len(seen) == 1  # (each threadpool_info above makes one too)


def test_a_chunk_of_the_real_length_is_summed_exactly(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the fit's own chunk length (8,192 learned rows), integer rows stay on the exact
    path: chunks of thousands of rows are what it is for, and its bits are BLAS's."""
    monkeypatch.setattr(NormalEquations, "CHUNK", 8192)
    rng = np.random.default_rng(8)
    x = integer_rows(rng, 9000)
    y = rng.normal(size=9000)
    ne = NormalEquations(x.shape[1])
    ne.add(x, y, np.ones(9000, bool), 0.0)
    assert ne.exact  # the first chunk, 8,192 rows, summed exactly
    ne.solve()
    assert ne.exact
    assert ne.xtx[0, 0] == 9000.0  # the intercept's count, by hand
    full = x.T @ x  # integer sums: exact in any order
    assert np.array_equal(ne.xtx, full)
