"""The synthetic generator: determinism, the oracle, realism of the mechanism."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from sentencing_cli.data.generator import _clip_round_mean, generate, write_sample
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
