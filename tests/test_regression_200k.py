"""Regression baseline: a 200,000-case replay and its report, byte for byte.

The hashes below are **regression baselines**: they were pinned from the code *before* the fast
data path (issue #10) on this project's reference platform (x86-64 Linux, Python 3.11, numpy 2.4,
numba 0.68, pyarrow 26.0.1), by running the same three commands with that code. They are not
computed by the code under test; a change that moves any output byte fails here. The Parquet
files carry the writing library's version string, so their bytes are compared only under the
pyarrow version they were pinned with (the states, tables, metrics and report text always are).

``metrics.json``, ``report.md`` and ``report.html`` were re-pinned when issue #9 added the
league table: content was added only (a ``diff`` against the outputs pinned before removes no
line of ``metrics.json`` or ``report.md``; in ``report.html`` the one line ``</ul><h2>Figures</h2>``
is split to let the league's section in); every other file keeps its hash.

Commands (the same as the test runs)::

    sentencing sample --n 200000 --seed 0 --out c200k.parquet
    sentencing replay c200k.parquet --out rep200k --quiet
    sentencing report rep200k --out rep200k_report --quiet
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pytest

N_CASES = 200_000
PINNED_PYARROW = "26.0.1"
#: Parquet outputs: bytes depend on the pyarrow version that wrote them.
PARQUET = {
    "c200k.parquet": "1a83ca4409c5d3482c0ebcceb42ffb6f487f0f3cb685943f49ac4ee9f71c1a96",
    "rep200k/predictions.parquet": (
        "505f2061bcf589816f157d863e74d725108f681dbdf960f320ef063743557d73"
    ),
}
OUTPUTS = {
    "rep200k/state_classical.json": (
        "d2b06c13b95a833bde15781b4eac0ca5d2b4aad313e593c9343f58e9616f6669"
    ),
    "rep200k/state_proposed.json": (
        "342b2864d2ef865a0d4287bbc835dea3c5391e78b1738f620e510e9de3eeb05f"
    ),
    "rep200k_report/metrics.json": (
        "c42ab6d2dfed19071b2ea793cbf229a4a9d480e15e1daa312449ae701aa9f57c"
    ),
    "rep200k_report/report.md": (
        "bd2e85a54c8f2da23e331cfaf9e315da893bce3036bc37ff2f3f24f2528cf66a"
    ),
    "rep200k_report/report.html": (
        "735fc17d07c6551d212c898254fbd251b5018a0af4813fc476e9200971a9edfc"
    ),
    "rep200k_report/tables/by_province.csv": (
        "a684e876a0adc8ff6f5a8e7d0b24cfd5f69b12b1823dff2c3b9b57702e865625"
    ),
    "rep200k_report/tables/by_tier.csv": (
        "9dfb53523544e909756dd100234d371e6a9073dbb64d8e3468faab1a36f015de"
    ),
    "rep200k_report/tables/by_year.csv": (
        "9851d89a5bbfa6529701ff88b9bbcb35c59a3fd51b4dd0174a49019240dc3c14"
    ),
    "rep200k_report/tables/coefficients.csv": (
        "ace439acd182a9408f037b47809da5b2ee9c552d61cc03517f09768b33297b19"
    ),
    "rep200k_report/tables/overall.csv": (
        "6402e9ffd2442ecc2efc9ea704c0e3a3cbbba67cb77e97a0c6bda9c57517ed44"
    ),
    "rep200k_report/figures/coefficients.png": (
        "bfcbd4b2bad7101c0821720efb4976032279720ef84701ccef348ef4d29db367"
    ),
    "rep200k_report/figures/coefficients.svg": (
        "a5293225024c5f86b0415ed3277fd8185798f5b5079d304fa7a860ebd8242d65"
    ),
    "rep200k_report/figures/criterion_by_tier.png": (
        "0a6d186e4a1bc796a563f59cefe97a2c02b5ef773ceb53b4d5081298da3abb9d"
    ),
    "rep200k_report/figures/criterion_by_tier.svg": (
        "0ec7ae48b8ee56a164ec420fd21b29f61fd841c2fc95f666602d3f82c00775ad"
    ),
    "rep200k_report/figures/criterion_by_year.png": (
        "7e2e7b73f4cc8005b4df68d8a3a133e6cb8652a7ba148f39b6a5a0d3c3266dea"
    ),
    "rep200k_report/figures/criterion_by_year.svg": (
        "4c53d93c16476c1a21cafeeca05af31a7b4b67097795f76e4a063a92f0a6ac7d"
    ),
    "rep200k_report/figures/running_criterion.png": (
        "6149d9088b8d3fcc2732d9760e5df3a62e3c5f7d0691539593499de0f066f918"
    ),
    "rep200k_report/figures/running_criterion.svg": (
        "adf8e71c7452cd2bcb151e8acea134aec2592eb593b3e8494cac478618c6833c"
    ),
}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("regression200k")
    cli = [sys.executable, "-m", "sentencing_cli"]
    for args in (
        ["sample", "--n", str(N_CASES), "--seed", "0", "--out", "c200k.parquet"],
        ["replay", "c200k.parquet", "--out", "rep200k", "--quiet"],
        ["report", "rep200k", "--out", "rep200k_report", "--quiet"],
    ):
        done = subprocess.run([*cli, *args], cwd=folder, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert "Traceback" not in done.stderr
    return folder


@pytest.mark.parametrize("rel", sorted(OUTPUTS))
def test_output_bytes_equal_the_baseline(work: Path, rel: str) -> None:
    assert _sha(work / rel) == OUTPUTS[rel], f"{rel} differs from the regression baseline"


@pytest.mark.parametrize("rel", sorted(PARQUET))
def test_parquet_bytes_equal_the_baseline(work: Path, rel: str) -> None:
    if pa.__version__ != PINNED_PYARROW:
        pytest.skip(f"Parquet bytes pinned with pyarrow {PINNED_PYARROW}, not {pa.__version__}")
    assert _sha(work / rel) == PARQUET[rel], f"{rel} differs from the regression baseline"
