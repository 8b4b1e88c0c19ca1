"""The synthetic generator: determinism, the oracle, realism of the mechanism."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest

from sentencing_cli.data.generator import (
    PROVINCES,
    _case_ids,
    _choice,
    _clip_round_mean,
    _clip_round_mean_sum,
    _normal_sf,
    generate,
    write_sample,
)
from sentencing_cli.data.stream import read_cases
from sentencing_cli.data.validate import validate_cases
from sentencing_cli.errors import DataError, OutputExistsError

# Regression baseline: sha256 of `sentencing sample --n 300 --seed 7 --out x.csv`, pinned from the
# generator itself (version 2). Changing it is a change of the generator's output: bump
# GENERATOR_VERSION, regenerate data/sample and say so in the changelog.
PINNED_SHA256 = "095f5cbef0aac9b328b106800306ea329c9b7888770654165a718db42465e3e9"


def test_csv_output_is_pinned(tmp_path: Path) -> None:
    assert write_sample(tmp_path / "x.csv", 300, 7).sha256 == PINNED_SHA256


def test_same_seed_same_bytes_parquet_and_csv(tmp_path: Path) -> None:
    for ext in ("csv", "parquet"):
        a = write_sample(tmp_path / f"a.{ext}", 2500, 3, chunk_size=1000)
        b = write_sample(tmp_path / f"b.{ext}", 2500, 3, chunk_size=1000)
        assert a.path.read_bytes() == b.path.read_bytes()
    c = write_sample(tmp_path / "c.csv", 2500, 4, chunk_size=1000)
    assert c.path.read_bytes() != (tmp_path / "a.csv").read_bytes()


def test_parquet_and_csv_hold_the_same_table(tmp_path: Path) -> None:
    write_sample(tmp_path / "a.csv", 1200, 5, chunk_size=500)
    write_sample(tmp_path / "a.parquet", 1200, 5, chunk_size=500)
    assert (
        read_cases(tmp_path / "a.csv")
        .read_all()
        .equals(read_cases(tmp_path / "a.parquet").read_all())
    )


def test_refuses_to_overwrite_and_leaves_no_temp_file(tmp_path: Path) -> None:
    out = tmp_path / "x.parquet"
    write_sample(out, 10, 0)
    with pytest.raises(OutputExistsError, match="already exists; pass --force"):
        write_sample(out, 10, 0)
    write_sample(out, 20, 0, force=True)
    assert [p.name for p in tmp_path.iterdir()] == ["x.parquet"]
    with pytest.raises(DataError, match="--n must be at least 1"):
        write_sample(tmp_path / "y.csv", 0, 0)


def _brute_mean(m: float, s: float, a: int, b: int) -> float:
    """sum_r clip(r, a, b) P(R = r), R = floor(m + e + 0.5), straight from the definition."""
    phi = lambda x: 0.5 * math.erfc(-x / math.sqrt(2.0))  # noqa: E731
    total = 0.0
    for r in range(int(m - 12 * s) - 2, int(m + 12 * s) + 3):
        p = phi((r + 0.5 - m) / s) - phi((r - 0.5 - m) / s)  # m + e in [r - 0.5, r + 0.5)
        total += min(max(r, a), b) * p
    return total


@pytest.mark.parametrize(
    ("m", "s", "a", "b"),
    [(10.0, 2.5, 1, 36), (0.3, 1.5, 1, 36), (37.0, 5.2, 36, 120), (150.0, 16.5, 120, 180),
     (300.0, 31.5, 120, 180), (20.0, 3.5, 6, 120)],
)  # fmt: skip
def test_oracle_equals_the_mean_of_the_integer_outcomes(m: float, s: float, a: int, b: int) -> None:
    got = _clip_round_mean(np.array([m]), np.array([s]), np.array([a]), np.array([b]))[0]
    assert got == pytest.approx(_brute_mean(m, s, a, b), abs=1e-9)


def test_normal_tail_matches_math_erfc_on_a_dense_grid() -> None:
    z = np.linspace(-10.0, 10.0, 40_001)
    want = np.array([0.5 * math.erfc(x / math.sqrt(2.0)) for x in z])
    got = _normal_sf(z)
    assert np.max(np.abs(got - want)) < 5e-16
    inner = np.abs(z) <= 8.0  # relatively too, down to a tail of 6e-16
    assert np.max(np.abs(got - want)[inner] / want[inner]) < 1e-12


@pytest.mark.parametrize(("a", "b"), [(1, 36), (36, 120), (120, 180), (6, 120), (36, 180)])
def test_closed_form_oracle_equals_the_definition_on_a_grid(a: int, b: int) -> None:
    # every mean from near 0 to far beyond the ceiling, with the generator's s = 1.5 + 0.1 m and
    # wider and narrower noise (s from 1.5 up); reference: the sum over the outcomes
    m = np.concatenate([np.linspace(0.0, 260.0, 521), a + np.linspace(-3.0, 3.0, 25)])
    for s in (1.5 + 0.1 * m, np.full_like(m, 1.5), 1.6 + 0.2 * m):
        got = _clip_round_mean(m, s, np.full_like(m, a), np.full_like(m, b))
        want = np.array([_brute_mean(mi, si, a, b) for mi, si in zip(m, s, strict=True)])
        assert np.max(np.abs(got - want)) < 1e-11


def test_narrow_noise_is_summed_directly() -> None:
    m = np.array([0.4, 1.2, 5.5, 35.7, 36.2])
    s = np.array([0.3, 0.8, 1.49, 1.0, 0.05])
    a, b = np.full(5, 1.0), np.full(5, 36.0)
    want = [_brute_mean(*x) for x in zip(m, s, a.astype(int), b.astype(int), strict=True)]
    assert _clip_round_mean(m, s, a, b) == pytest.approx(want, abs=1e-11)
    assert _clip_round_mean_sum(m, s, a, b) == pytest.approx(want, abs=1e-11)


def test_oracle_by_monte_carlo() -> None:
    rng = np.random.default_rng(1)
    m, s, a, b = 30.0, 4.5, 36, 120
    y = np.clip(np.floor(m + s * rng.standard_normal(400_000) + 0.5), a, b)
    got = _clip_round_mean(np.array([m]), np.array([s]), np.array([a]), np.array([b]))[0]
    assert got == pytest.approx(y.mean(), abs=4 * y.std() / math.sqrt(y.size))


def test_generated_table_is_valid_sorted_and_plausible() -> None:
    table = pa.concat_tables(list(generate(30_000, seed=11)))
    d = table.to_pandas()
    y, mean = d["sentence_months"], d["true_mean_months"]
    # oracle is unbiased: residual mean within 4 standard errors of zero
    resid = (y - mean).dropna()
    assert abs(resid.mean()) < 4 * resid.std() / math.sqrt(len(resid))
    # sorted, dates in range
    assert d["judgment_date"].is_monotonic_increasing
    assert str(d["judgment_date"].min()) >= "2019-01-01"
    assert str(d["judgment_date"].max()) <= "2024-12-31"
    # rising plea leniency
    year = d["judgment_date"].map(lambda x: x.year)
    share = d.groupby(year)["plea_leniency"].mean()
    assert share[2019] < 0.35 < 0.8 < share[2023]
    # a few life, death, exempt; detention and suspended at the low end
    kinds = d["sentence_type"].value_counts()
    assert {"life", "death", "exempt", "detention", "surveillance", "fixed_term"} <= set(
        kinds.index
    )
    assert (d.loc[d["sentence_type"] == "detention", "sentence_months"] <= 6).all()
    assert (
        d.loc[d["suspended"] & (d["sentence_type"] == "fixed_term"), "sentence_months"] <= 36
    ).all()
    assert y[d["sentence_type"].isin(["life", "death", "exempt"])].isna().all()
    # within tier bounds except a few below the floor
    below = (y < d["statutory_min_months"]).mean()
    assert 0.0 < below < 0.03
    assert not (y > d["statutory_max_months"]).any()
    # regional differences
    by_prov = d[d["statutory_min_months"] == 1].groupby("province")["sentence_months"].mean()
    assert by_prov.max() - by_prov.min() > 0.5


def test_chunked_output_validates(tmp_path: Path) -> None:
    r = write_sample(tmp_path / "x.parquet", 2345, 2, chunk_size=1000)
    report = validate_cases(r.path)
    assert report.ok
    assert report.sorted
    assert report.n_rows == 2345


def test_output_does_not_depend_on_the_number_of_threads() -> None:
    one = pa.concat_tables(generate(2500, seed=9, chunk_size=400, threads=1))
    many = pa.concat_tables(generate(2500, seed=9, chunk_size=400, threads=3))
    assert one.equals(many)
    # closing the generator early stops the workers
    it = generate(2500, seed=9, chunk_size=400, threads=2)
    assert next(it).equals(one.slice(0, 400))
    it.close()


def test_case_ids_equal_the_padded_decimal_ids() -> None:
    for first, n in ((1, 2500), (99_999_990, 20), (999_999_995, 10)):
        want = [f"SYN-{i:09d}" for i in range(first, first + n)]
        assert _case_ids(first, n).to_pylist() == want
    assert pc.min_max(pc.utf8_length(_case_ids(1, 100))).as_py() == {"min": 13, "max": 13}


def test_sample_loads_neither_numba_nor_pandas(tmp_path: Path) -> None:
    # fresh interpreter: their imports and start-up took about a second of every `sample`
    code = (
        "import json, sys; from sentencing_cli.data.generator import write_sample; "
        f"write_sample({str(tmp_path / 'a.parquet')!r}, 300, 1); "
        f"write_sample({str(tmp_path / 'a.csv')!r}, 300, 1); "
        "print(json.dumps([m for m in ('numba', 'pandas', 'scipy') if m in sys.modules]))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(done.stdout) == []


@pytest.mark.parametrize(
    "p",
    [(0.80, 0.16, 0.03, 0.01), (0.05, 0.08, 0.12, 0.15, 0.25, 0.35), (1.0,), (0.5, 0.0, 0.5),
     tuple(w for _, w in PROVINCES), tuple(np.full(40, 1 / 40))],
)  # fmt: skip
def test_choice_draws_what_numpy_choice_draws(p: tuple[float, ...]) -> None:
    probs = np.array(p) / np.sum(p)
    for seed in range(3):
        want = np.random.default_rng(seed).choice(len(p), size=300_000, p=probs)
        rng = np.random.default_rng(seed)
        assert np.array_equal(_choice(rng, probs, 300_000), want)
        assert rng.random() == np.random.default_rng(seed).random(300_001)[-1]  # same stream
