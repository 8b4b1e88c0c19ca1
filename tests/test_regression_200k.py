"""Regression baseline: a 200,000-case replay and its report, byte for byte.

The hashes below are **regression baselines**: they were pinned from the code *before* the fast
data path (issue #10) on this project's reference platform (x86-64 Linux, Python 3.11, numpy 2.4,
numba 0.68, pyarrow 26.0.1), by running the same three commands with that code. They are not
computed by the code under test; a change that moves any output byte fails here. Re-pinned once
for #13, whose changes move these bytes on purpose: generator version 2 (no term below a tier's
floor without a statutory ground) and the feature spec saved with the featuriser in the states.
The Parquet files carry the writing library's version string, so their bytes are compared only
under the pyarrow version they were pinned with (the states, tables, metrics and report text
always are).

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
    "c200k.parquet": "6d77b8764b89fcd9494f503d12bdebcafded0a8bb1c96cbd37a968dadd73e2bd",
    "rep200k/predictions.parquet": (
        "41649c957e02ad82c7ecb31b5b7b46312e12c384598dde88e3d75b88823f5265"
    ),
}
OUTPUTS = {
    "rep200k/state_classical.json": (
        "9b27dea923af995ac2658a9dc08454d05602f6a49819dc3f1d0b50ec6e966572"
    ),
    "rep200k/state_proposed.json": (
        "4325e35e8465a459303b7612720ac7351943485351eb157b2bf2d092fece40c6"
    ),
    "rep200k_report/metrics.json": (
        "7897ab521dc6e2833c477124861cf2f5d38ef848b91c302db652bf4653275b2b"
    ),
    "rep200k_report/report.md": (
        "08ffebac2e4d2c82a553f76f6d97885860753c769f418e31c5278e0e7a202b91"
    ),
    "rep200k_report/report.html": (
        "f5b2ab8ebd37c7ff4f50e35ff30e54d797c6cab0fd90408e359711d9c30cd591"
    ),
    "rep200k_report/tables/by_province.csv": (
        "2555852b9a4201457e593f7017c7204e3b9b2088f66fe7c806f3ea24d24697d6"
    ),
    "rep200k_report/tables/by_tier.csv": (
        "c17a296f8cbe712639a95cdd656b38b476d71a07ac2a4e43af5b079554f448cf"
    ),
    "rep200k_report/tables/by_year.csv": (
        "360adf74c9a58d35107c2ec98fb147fa57b990f07ea6941d4872b1f488771c1f"
    ),
    "rep200k_report/tables/coefficients.csv": (
        "32f4f6c20eec18850a92fcc89a320a748a5c3ebe36344034ea69ec614f064ab6"
    ),
    "rep200k_report/tables/overall.csv": (
        "3f7c514a9ba744c687dacd764998428c47ce70f4ab3e5100d17666d1aeeee87b"
    ),
    "rep200k_report/figures/coefficients.png": (
        "c44511edb834ea3224c9842278fa8e930a1567bf2a2f74caa10758b65c563847"
    ),
    "rep200k_report/figures/coefficients.svg": (
        "6a080a0005f2918967de62440dd8bd31fa01e733d2bec4809091c56b25b4797a"
    ),
    "rep200k_report/figures/criterion_by_tier.png": (
        "4bb07da4f995017a447e27b30b0d7c4c48c62603e68da0e12c7ba35069724b7b"
    ),
    "rep200k_report/figures/criterion_by_tier.svg": (
        "9f0fe7f1af8f4686e46ab49ab6ec71c7e6fbece964629c1ee43361ab4cb560e6"
    ),
    "rep200k_report/figures/criterion_by_year.png": (
        "d52c0051adb920566f11b57220b7ad7fe90addc80d125a2076d3d45ecffbbdd9"
    ),
    "rep200k_report/figures/criterion_by_year.svg": (
        "b94925f84abc7cacc51ff4789d223758910418894205bf5318f5f1be0a7f7629"
    ),
    "rep200k_report/figures/running_criterion.png": (
        "0fc5d1c307f6757657b990816e6305c907250b040c5a236fb814cafb1617a9c6"
    ),
    "rep200k_report/figures/running_criterion.svg": (
        "12786397570fc2e6f0210f4898e487e6b631dceb06924b1eea9dfaa3de25b534"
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
