"""Regression baseline: a 200,000-case replay and its report, byte for byte.

The hashes below are **regression baselines**: they were pinned from the code *before* the fast
data path (issue #10) on this project's reference platform (x86-64 Linux, Python 3.11, numpy 2.4,
numba 0.68, pyarrow 26.0.1), by running the same three commands with that code. They are not
computed by the code under test; a change that moves any output byte fails here. Re-pinned once
for #13, whose changes move these bytes on purpose: generator version 2 (no term below a tier's
floor without a statutory ground), the feature spec saved with the featuriser in the states, and
the report's new sections and figure legends (report.md, report.html, figures; the metrics and
the tables unchanged).
The Parquet files carry the writing library's version string, so their bytes are compared only
under the pyarrow version they were pinned with (the states, tables, metrics and report text
always are).

``metrics.json``, ``report.md`` and ``report.html`` were re-pinned when issue #9 added the
league table: content was added only (a ``diff`` against the outputs pinned before removes no
line of ``metrics.json`` or ``report.md``; in ``report.html`` the one line ``</ul><h2>Figures</h2>``
is split to let the league's section in); every other file keeps its hash. ``metrics.json`` was
re-pinned once more for #10's paired tests in numpy (no arch or statsmodels at run time): two
p-values below 1e-40 move in their 12th significant digit (1.05700694457e-73 to ...456e-73,
4.08465258454e-41 to ...453e-41; the DM statistic's last bits), nothing else; with #13's
``bias`` record below, the file pinned is ``61f7449d...`` (#13 alone) with these two lines changed.

Re-pinned for #13's bias and learning sections: ``predictions.parquet`` carries the 16 circumstance
flags (``flag:<name>`` columns, added between ``learned`` and the predictions), ``metrics.json``
gains a ``bias`` record (with that record removed, the file is byte for byte the one pinned
before: ``ca5913e9...``), and ``report.md``/``report.html`` gain the new sections and the
circumstances column of the worst predictions. The states, tables and figures pinned here keep
their hashes.

``metrics.json`` was re-pinned once more when OpenBLAS's kernels were pinned to ``Haswell``
(``engine/codegen.py``): the baseline had been made with AVX-512 kernels, which round the
hindsight fit differently from the 256-bit ones every x86-64-v3 machine now runs. Only the
hindsight fit's numbers can move with the kernels: run under ``OPENBLAS_CORETYPE=Sandybridge``
against ``Haswell``, the file differs in three values, all of ``hindsight_ols`` (its bias, its
mean difference from ``proposed`` in the 12th digit, and that difference's p-value), and every
other output is byte-identical.

``report.html`` was re-pinned when long column names were made to break (the ninth session of
round two): its one ``<style>`` line gains the rule
``h1,h2,h3,p,li,td:first-child,th:first-child{overflow-wrap:anywhere}``; with that rule removed,
the file is byte for byte the one pinned before (``f8656fb8...``), and every other output keeps
its hash.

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
        "501d9263f920129c367b016e6536b039cadf868d5d2f952aff75966375413451"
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
        "e4a8890efd4abe1528c44de9eecafab9b96aa49a80c6f8a31479ab107fc6debe"
    ),
    "rep200k_report/report.md": (
        "55c39d2442a2950dcda26437adaa9044f39e92e67e47503efc3a64ca84fb81d6"
    ),
    "rep200k_report/report.html": (
        "4b69c7c14ac941993cf30fa6a82db2563ac92f9a06d3ed71ad98df8f12ff413a"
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
        "40f3d086054adfee803bc5b19ed055cf35df411924cace86c894be2ab6f38de2"
    ),
    "rep200k_report/figures/coefficients.svg": (
        "0cb4a27c2db1413ec06c42d4abbe52105bfe4c170a8bea15b06fcfcf6144ce9f"
    ),
    "rep200k_report/figures/criterion_by_tier.png": (
        "72f1e7cb76578dce0dbb4094ebd58eab2d2cb694787d3c102c579db63cb97d91"
    ),
    "rep200k_report/figures/criterion_by_tier.svg": (
        "36c646ca87d5ec330f6816a92ca0a024f255fa402eab99f1a2aee7f74650fd2f"
    ),
    "rep200k_report/figures/criterion_by_year.png": (
        "9296ef22a598218e583999e4d1c21572fa149dca1b4da80d07497f37b02ce30b"
    ),
    "rep200k_report/figures/criterion_by_year.svg": (
        "f5f65b884b45b1bbfbfcfc3593c8117c037d01ba1605c4e39b48c4f8018c8601"
    ),
    "rep200k_report/figures/running_criterion.png": (
        "4ecf17fac7e67d91fbe25b43cc5218f447af46fb527e275a422881ee35d0344e"
    ),
    "rep200k_report/figures/running_criterion.svg": (
        "46b43970487f90daeb5f62ceae0003e88b95d7db2041c355f579c168b15c98a2"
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
