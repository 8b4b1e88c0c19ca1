"""Report: metrics from predictions.parquet, determinism, escaping, CSV guard, figures."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from sentencing_cli.data.generator import write_sample
from sentencing_cli.engine import config as engine_config
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import DataError, OutputExistsError
from sentencing_cli.io import runfolder as rf
from sentencing_cli.io.atomic import write_text
from sentencing_cli.pipeline import replay as rp
from sentencing_cli.report import render as rep
from sentencing_cli.report.metrics import cail_term_scores

SCRIPT = "<script>alert(1)</script>"
FORMULA = '=HYPERLINK("http://x","y")'


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("rep")
    write_sample(root / "g.parquet", 300, seed=5)
    table = pq.read_table(root / "g.parquet")
    prov = table.column("province").to_pylist()
    prov = [SCRIPT if i % 7 == 0 else FORMULA if i % 11 == 0 else p for i, p in enumerate(prov)]
    table = table.set_column(table.schema.get_field_index("province"), "province", pa.array(prov))
    pacsv.write_csv(table, root / "cases.csv")
    out = root / "run"
    rp.replay_to_dir(root / "cases.csv", out, engine_config.engine_configs(), batch_size=64)
    rep.write_report(out)
    return out


def test_report_files(run_dir: Path) -> None:
    for rel in rep.report_outputs():
        assert (run_dir / rel).is_file(), rel


def test_criterion_equals_direct_computation_from_predictions(run_dir: Path) -> None:
    df = pd.read_parquet(run_dir / rf.PREDICTIONS)
    metrics = json.loads((run_dir / rep.METRICS).read_text())
    scored = df[df["y"] > 0]
    for alg in ("proposed", "classical", "oracle"):
        direct = (np.abs(scored["y"] - scored[f"pred_{alg}"]) / scored["y"]).mean()
        assert metrics["algorithms"][alg]["criterion"] == pytest.approx(direct, rel=1e-10)
        month = df[df["y"].notna()]
        mae = np.abs(month["y"] - month[f"pred_{alg}"]).mean()
        assert metrics["algorithms"][alg]["mae_months"] == pytest.approx(mae, rel=1e-10)
    assert metrics["counts"]["n_cases"] == len(df)
    assert metrics["counts"]["n_scored"] == len(scored)
    reg = ((df["pred_oracle"] - df["pred_proposed"]) ** 2)[df["pred_oracle"].notna()].mean()
    assert metrics["algorithms"]["proposed"]["average_regret"] == pytest.approx(reg, rel=1e-10)
    for year, grp in scored.groupby("year"):
        direct = (np.abs(grp["y"] - grp["pred_proposed"]) / grp["y"]).mean()
        got = metrics["by_year"][str(year)]["proposed"]["criterion"]
        assert got == pytest.approx(direct, rel=1e-10)


def test_metrics_json_is_byte_identical(run_dir: Path, tmp_path: Path) -> None:
    rep.write_report(run_dir, tmp_path / "again")
    assert (tmp_path / "again" / rep.METRICS).read_bytes() == (run_dir / rep.METRICS).read_bytes()
    for fig in ("running_criterion.png", "running_criterion.svg", "coefficients.svg"):
        a = (tmp_path / "again" / "figures" / fig).read_bytes()
        assert a == (run_dir / "figures" / fig).read_bytes(), fig


def test_html_escapes_every_data_string(run_dir: Path) -> None:
    page = (run_dir / "report.html").read_text()
    assert SCRIPT not in page
    assert "<script" not in page.lower()
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page  # shown as text, in the tables
    assert "Content-Security-Policy" in page
    md = (run_dir / "report.md").read_text()
    assert SCRIPT not in md
    assert "&lt;script&gt;" in md


def test_html_breaks_long_names_only_where_names_are(run_dir: Path) -> None:
    """A 120-character column name (seen in a court's export) pushed a table's numbers out of
    the page (checked in a browser): headings, paragraphs and a table's first column, the
    names, may break anywhere; the number columns keep their words and digits whole."""
    import re

    page = (run_dir / "report.html").read_text()
    style = re.search(r"<style>(.*?)</style>", page, re.S)
    assert style is not None
    rules = dict(re.findall(r"([^{}]+)\{([^{}]*)\}", style.group(1)))
    wrap = next(sel for sel, body in rules.items() if "overflow-wrap:anywhere" in body)
    assert set(wrap.split(",")) == {"h1", "h2", "h3", "p", "li", "td:first-child", "th:first-child"}
    assert not any("anywhere" in body for sel, body in rules.items() if sel != wrap)


def test_csv_tables_guard_against_formula_injection(run_dir: Path) -> None:
    text = (run_dir / "tables" / "by_province.csv").read_text()
    cells = [line.split(",")[0] for line in text.splitlines()]
    assert not any(c.lstrip('"').startswith(("=", "+", "-", "@")) for c in cells)
    assert any(c.lstrip('"').startswith("'=HYPERLINK") for c in cells)


def test_reports_show_no_case_level_text(run_dir: Path) -> None:
    """Only the case ids of the 20 worst predictions appear (computed here with pandas, apart
    from the report): every other case id stays out of the report."""
    df = pd.read_parquet(run_dir / rf.PREDICTIONS)
    page = (run_dir / "report.html").read_text() + (run_dir / "report.md").read_text()
    err = (df["y"] - df["pred_proposed"]).abs()
    ranked = df.assign(err=err).dropna(subset=["err"])
    ranked = ranked.sort_values(["err", "row"], ascending=[False, True])
    worst = set(ranked["case_id"].head(rep.WORST))
    shown = {cid for cid in df["case_id"] if cid in page}
    assert shown == worst


def test_the_worst_predictions_table(run_dir: Path) -> None:
    df = pd.read_parquet(run_dir / rf.PREDICTIONS)
    table = pd.read_csv(run_dir / "tables" / "worst_predictions.csv")
    assert len(table) == min(rep.WORST, int(df["y"].notna().sum()))
    joined = table.merge(df, on="case_id", suffixes=("", "_p"))
    assert (
        joined["error (months)"] - (joined["y"] - joined["pred_proposed"]).abs()
    ).abs().max() < 1e-9
    assert list(table["error (months)"]) == sorted(table["error (months)"], reverse=True)


def test_figure_metadata_has_no_date_or_software(run_dir: Path) -> None:
    png = (run_dir / "figures" / "running_criterion.png").read_bytes()
    assert b"Software" not in png
    assert b"matplotlib" not in png.lower()
    svg = (run_dir / "figures" / "running_criterion.svg").read_text()
    assert "<dc:date>" not in svg


def test_report_regenerated_identically_is_kept_and_a_different_one_refused(
    run_dir: Path,
) -> None:
    metrics = run_dir / "metrics.json"
    before = {p: p.stat().st_mtime_ns for p in run_dir.rglob("*") if p.is_file()}
    rep.write_report(run_dir)  # same bytes: nothing is overwritten, nothing refused
    assert {p: p.stat().st_mtime_ns for p in run_dir.rglob("*") if p.is_file()} == before
    original = metrics.read_bytes()
    report_md = (run_dir / "report.md").read_bytes()
    metrics.write_bytes(original.replace(b"{", b"{ ", 1))  # a user's edit
    with pytest.raises(OutputExistsError, match=r"metrics\.json already exists"):
        rep.write_report(run_dir)
    assert metrics.read_bytes() == original.replace(b"{", b"{ ", 1)  # the edit is kept
    assert (run_dir / "report.md").read_bytes() == report_md
    assert not list(run_dir.parent.glob(f".{run_dir.name}.staging-*"))
    metrics.write_bytes(original)


def test_report_on_a_folder_that_is_not_a_replay(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such replay folder"):
        rep.compute(tmp_path / "missing")
    with pytest.raises(DataError, match=r"manifest\.json: missing"):
        rep.compute(tmp_path)


def _hand_made(folder: Path) -> None:
    """A replay folder written by hand: four cases, known predictions."""
    folder.mkdir()
    w = rp.PredictionWriter(folder / rf.PREDICTIONS, ["proposed"])
    batch = SimpleNamespace(
        case_id=np.array(["c1", "c2", "c3", "c4"]),
        judgment_date=np.array(
            ["2020-01-01", "2020-06-01", "2021-01-01", "2021-02-01"], dtype="datetime64[D]"
        ),
        y=np.array([10.0, 20.0, np.nan, 40.0]),
        learn=np.array([True, True, False, True]),
        sentence_type=np.array(["fixed_term", "fixed_term", "life", "fixed_term"], object),
        tier=np.array(["minor", "minor", "grave", "serious"], object),
        province=np.array(["A", "B", "A", None], object),
        row=np.arange(1, 5),
        oracle=None,
    )
    w.write(batch, {"proposed": np.array([12.0, 15.0, 100.0, 40.0])})
    w.close()
    manifest = {
        "format": rf.MANIFEST_FORMAT, "version": rf.MANIFEST_VERSION,
        "input": {"path": "hand.csv", "sha256": "0" * 64},
        "config": {"algorithms": ["proposed"], "engine": {}}, "rows": {},
    }  # fmt: skip
    write_text(folder / rf.MANIFEST, json.dumps(manifest))
    from sentencing_cli.engine.config import EngineConfig

    st = EngineState.initial(EngineConfig(), 2, feature_names=["intercept", "x"])
    write_text(folder / rf.state_file("proposed"), st.to_json())


def test_report_on_a_hand_made_predictions_table(tmp_path: Path) -> None:
    _hand_made(tmp_path / "h")
    m = rep.write_report(tmp_path / "h")
    p = m["algorithms"]["proposed"]
    assert p["criterion"] == pytest.approx((0.2 + 0.25 + 0.0) / 3)
    assert p["mae_months"] == pytest.approx((2 + 5 + 0) / 3)
    want_cail = np.nanmean(
        cail_term_scores(
            np.array([10.0, 20.0, np.nan, 40.0]),
            np.array([12.0, 15.0, 100.0, 40.0]),
            ["fixed_term", "fixed_term", "life", "fixed_term"],
        )
    )
    assert p["cail_term_score"] == pytest.approx(want_cail)
    assert p["n_cail"] == 4
    assert p["n_scored"] == 3
    assert "oracle" not in m["algorithms"]
    assert "average_regret" not in p
    assert m["counts"]["not_scored"] == {"life": 1}
    assert list(m["by_year"]) == ["2020", "2021"]
    assert list(m["by_tier"]) == ["minor", "serious", "grave"]
    assert m["by_province"]["(none)"]["proposed"]["n_cases"] == 1
    assert m["coefficients"]["proposed"] == {"intercept": 0.0, "x": 0.0}


def test_what_this_report_says_follows_the_numbers(run_dir: Path) -> None:
    """The plain-language section names the best algorithm and its error as metrics.json has
    them; a 300-case table carries the small-table warning with its threshold."""
    import json

    m = json.loads((run_dir / "metrics.json").read_text())["algorithms"]
    md = (run_dir / "report.md").read_text()
    says = md.split("## What this report says\n\n", 1)[1].split("\n\n", 1)[0]
    best = min(("proposed", "classical"), key=lambda a: m[a]["criterion"])
    other = "classical" if best == "proposed" else "proposed"
    assert says.count("predicted best") == 1
    assert f"the {best} step size" in says.split("predicted best")[0]
    assert f"{m[best]['criterion']:.1%} of the actual term" in says
    assert f"{m[other]['criterion']:.1%}" in says
    rel = abs(m[other]["criterion"] - m[best]["criterion"]) / m[best]["criterion"]
    assert f"{rel:.0%} larger" in says
    assert "The table has 300 cases" in says
    assert md.index("**Small table.** Only") < md.index("## What this report says")
    assert f"Below {rep.SMALL_TABLE:,} the numbers" in md


def test_glossary_as_mathematics_without_scripts(run_dir: Path) -> None:
    page = (run_dir / "report.html").read_text()
    assert page.count('<math display="block">') == len(rep._GLOSSARY)
    assert "<script" not in page.lower()
    assert "default-src 'none'" in page  # the CSP is unchanged: MathML needs no script
    md = (run_dir / "report.md").read_text()
    assert r"$\frac{1}{T}\sum_{k=1}^{T} \frac{|y_k - \hat y_k|}{y_k}$" in md


def test_a_profile_that_does_not_fit_is_warned_about(tmp_path: Path) -> None:
    """A table without most of the profile's columns: their features never occur."""
    cases = tmp_path / "thin.csv"
    rows = ["case_id,judgment_date,sentence_months,victims_minor"]
    rows += [f"c{i},2020-01-{1 + i % 28:02d},{6 + i % 20},1" for i in range(60)]
    cases.write_text("\n".join(rows) + "\n")
    out = tmp_path / "run"
    rp.replay_to_dir(cases, out, engine_config.engine_configs())
    rep.write_report(out)
    md = (out / "report.md").read_text()
    assert "**The feature profile may not fit this table.**" in md
    assert "never occur in a case learned from (`victims_slight`" in md


def test_beside_runs_both_and_the_error_here_wins() -> None:
    # the bias pass beside the league's second read (render._beside): both run, the task's
    # result comes back; an error of the league's side is raised only once the task has ended
    import threading
    import time

    ran: list[str] = []
    both = threading.Barrier(2, timeout=10)  # only passes if the two run at the same time

    def task() -> int:
        both.wait()
        ran.append("task")
        return 7

    assert rep._beside(task, lambda: (both.wait(), ran.append("here"))) == 7
    assert sorted(ran) == ["here", "task"]

    ended: list[str] = []

    def slow() -> None:
        time.sleep(0.2)
        ended.append("task")
        raise ValueError("the task's error")

    def fails() -> None:
        raise DataError("the league's error")

    with pytest.raises(DataError, match="league"):
        rep._beside(slow, fails)
    assert ended == ["task"]  # waited for
    with pytest.raises(ValueError, match="task"):
        rep._beside(slow, lambda: None)


@pytest.mark.parametrize("workers", ["0", "2"])
def test_labels_in_a_script_no_font_has_raise_no_warning(tmp_path: Path, workers: str) -> None:
    # Thai court names: no bundled font has the glyphs; the bias-by-group figure measures its
    # tick labels (to fit its margin) outside save()'s filter, and Matplotlib warned there, on
    # the terminal, once per glyph. In a child process, so that stderr is what a user sees.
    courts = ["กรุงเทพ", "เชียงใหม่"]
    rows = [
        f"G{i},2021-{1 + i // 28:02d}-{1 + i % 28:02d},{1 + i % 7},{courts[i % 2]},"
        + ("yes" if i % 3 else "no")
        for i in range(40)
    ]
    (tmp_path / "thai.csv").write_text(
        "id,when,months,court,fl\n" + "\n".join(rows) + "\n", encoding="utf-8"
    )
    (tmp_path / "thai.toml").write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "id"\ndate = "when"\n'
        'target = "months"\n[features]\ncategorical = ["court"]\nflags = ["fl"]\n'
        '[report]\nby = ["court"]\n',
        encoding="utf-8",
    )
    env = {**os.environ, "SENTENCING_FIGURE_WORKERS": workers}
    cmd = [sys.executable, "-m", "sentencing_cli", "run", str(tmp_path / "thai.csv"),
           "--features", str(tmp_path / "thai.toml"), "--out", str(tmp_path / "r"),
           "--quiet"]  # fmt: skip
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert (tmp_path / "r" / "figures" / "bias_by_group.png").is_file()
