"""The report's bias by circumstance and by group, learning per group, and the circumstances of
the worst predictions (issue #13).

Expected values come from hand computation on tiny tables, or from pandas on the *input* table's
own flag columns (an independent path: the report reads the ``flag:`` columns the replay wrote).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from sentencing_cli.io.runfolder import FLAG_PREFIX
from sentencing_cli.pipeline.replay import replay_to_dir
from sentencing_cli.report import render
from sentencing_cli.report.circumstances import _Rolling, _Sums, circumstances, flag_words
from sentencing_cli.report.league import league_table


def test_sums_by_hand() -> None:
    # errors 2, 3 with the flag, -2 without: means 2.5 and -2; se with = sd(2, 3) / sqrt(2)
    s = _Sums(1, 1)
    s.add(np.array([[1.0], [0.0]]), np.array([[2.0], [-2.0]]))
    s.add(np.array([[1.0]]), np.array([[3.0]]))
    assert s.mean(s.s1_with, s.n_with)[0, 0] == pytest.approx(2.5)
    assert s.mean(s.s1_all - s.s1_with, s.n_all - s.n_with)[0, 0] == pytest.approx(-2.0)
    assert s.se(s.s1_with, s.s2_with, s.n_with)[0, 0] == pytest.approx(
        math.sqrt(0.5) / math.sqrt(2)
    )
    assert math.isnan(s.se(s.s1_all - s.s1_with, s.s2_all - s.s2_with, s.n_all - s.n_with)[0, 0])


def test_group_error_sums_are_the_bits_of_bincount() -> None:
    # the compiled per-group sums against np.bincount (the reference): counts, and each
    # series' sums of the errors and of their squares, bit for bit
    from sentencing_cli.report._sums import group_error_sums

    rng = np.random.default_rng(7)
    gid = rng.integers(0, 5, 4001)
    gid[gid == 3] = 2  # a group with no case
    err = rng.normal(0, 10, (4001, 3))
    n, s1, s2 = group_error_sums(gid, err, 6)
    np.testing.assert_array_equal(n, np.bincount(gid, minlength=6))
    for j in range(3):
        np.testing.assert_array_equal(s1[:, j], np.bincount(gid, weights=err[:, j], minlength=6))
        want = np.bincount(gid, weights=err[:, j] ** 2, minlength=6)
        np.testing.assert_array_equal(s2[:, j], want)
    with pytest.raises(ValueError, match="outside"):
        group_error_sums(gid, err, 4)


def test_rolling_window_by_hand_across_batches() -> None:
    # values 1..6, window 2: the means of (1,2), (2,3), ..., (5,6) = 1.5 ... 5.5, ends at 2..6
    r = _Rolling(6, 2, 1)
    for vals in ([1.0, 2.0], [3.0, 4.0, 5.0], [6.0]):
        start = r.seen
        r.add(np.array(vals)[:, None], np.arange(start, start + len(vals)) * 10)
    k, v = r.curve(0)
    assert v.tolist() == [1.5, 2.5, 3.5, 4.5, 5.5]
    assert k.tolist() == [10, 20, 30, 40, 50]  # the replay index of each window's last case


def test_flag_words() -> None:
    words = flag_words(["accessory", "elderly_offender"], generic=False)
    assert words == {
        "accessory": "accessory (从犯)",
        "elderly_offender": "elderly offender (defendant_age >= 75)",
    }


# ---------------------------------------------------------------------------- built-in profile
def _table(path: Path, n: int = 400, seed: int = 3) -> pd.DataFrame:
    """A table of my own, unlike the bundled sample: two provinces, one flag that shortens the
    term a lot, one rare flag, Chinese province names."""
    rng = np.random.default_rng(seed)
    surrender = rng.random(n) < 0.4
    weapon = rng.random(n) < 0.05
    serious = rng.random(n) < 0.3
    months = np.where(serious, 48, 12) - 6 * surrender + 10 * weapon + rng.normal(0, 2, n)
    df = pd.DataFrame(
        {
            "case_id": [f"Q{i:04d}" for i in range(n)],
            "judgment_date": pd.date_range("2021-01-01", periods=n, freq="D").strftime("%Y-%m-%d"),
            "sentence_months": np.clip(months.round(), 6, 120).astype(int),
            "victims_minor": (~serious).astype(int),
            "victims_serious": serious.astype(int),
            "province": np.where(rng.random(n) < 0.5, "广东", "河南"),
            "surrender": np.where(surrender, "true", "false"),
            "weapon": np.where(weapon, "true", "false"),
        }
    )
    df.loc[5, "sentence_months"] = None  # one case without a term: predicted, not scored
    df.to_csv(path, index=False)
    return df


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame]:
    folder = tmp_path_factory.mktemp("circ")
    df = _table(folder / "own.csv")
    spec = folder / "own.toml"
    spec.write_text(
        'spec_version = 1\n[features]\nnumeric = ["victims_minor", "victims_serious"]\n'
        'flags = ["tier_serious", "surrender", "weapon"]\ncategorical = ["province"]\n'
        '[bounds]\noffset = "lower"\n',
        encoding="utf-8",
    )
    from sentencing_cli.engine.config import engine_configs

    configs = engine_configs(("proposed", "classical"))
    replay_to_dir(folder / "own.csv", folder / "rep", configs, features=spec)
    render.write_report(folder / "rep")
    return folder / "rep", df


def test_flags_are_carried_as_in_the_input(run: tuple[Path, pd.DataFrame]) -> None:
    rep, df = run
    t = pq.read_table(rep / "predictions.parquet").to_pandas()
    assert [c for c in t.columns if c.startswith(FLAG_PREFIX)] == ["flag:surrender", "flag:weapon"]
    src = df.set_index("case_id").loc[t["case_id"]]
    assert (t["flag:surrender"].to_numpy() == (src["surrender"] == "true").to_numpy()).all()
    assert (t["flag:weapon"].to_numpy() == (src["weapon"] == "true").to_numpy()).all()


def test_bias_by_circumstance_and_group_match_pandas(run: tuple[Path, pd.DataFrame]) -> None:
    rep, df = run
    metrics = json.loads((rep / "metrics.json").read_text(encoding="utf-8"))
    bias = metrics["bias"]
    assert bias["series"][:2] == ["proposed", "classical"]
    t = pq.read_table(rep / "predictions.parquet").to_pandas()
    src = df.set_index("case_id").loc[t["case_id"]]  # the flags as the input has them
    m = t["y"].notna().to_numpy()
    for s in ("proposed", "classical"):
        err = (t[f"pred_{s}"] - t["y"]).to_numpy()[m]
        for flag in ("surrender", "weapon"):
            on = (src[flag] == "true").to_numpy()[m]
            got = bias["by_circumstance"][flag][s]
            assert got["n_with"] == on.sum()
            assert got["n_without"] == (~on).sum()
            assert got["bias_with"] == pytest.approx(err[on].mean(), rel=1e-9)
            assert got["bias_without"] == pytest.approx(err[~on].mean(), rel=1e-9)
            sd = err[on].std(ddof=1)
            assert got["se_with"] == pytest.approx(sd / math.sqrt(on.sum()), rel=1e-9)
        prov = src["province"].to_numpy()[m]
        for key in ("广东", "河南"):
            got = bias["by_group"]["province"][key][s]
            assert got["n"] == (prov == key).sum()
            assert got["bias"] == pytest.approx(err[prov == key].mean(), rel=1e-9)
    # the references are in the league's series too (read from references.parquet)
    ref = bias["series"][2]
    refs = pq.read_table(rep / "references.parquet").to_pandas()
    err = (refs[f"pred_{ref}"] - t["y"]).to_numpy()[m]
    on = (src["surrender"] == "true").to_numpy()[m]
    assert bias["by_circumstance"]["surrender"][ref]["bias_with"] == pytest.approx(
        err[on].mean(), rel=1e-9
    )


def test_learning_windows_match_pandas(run: tuple[Path, pd.DataFrame]) -> None:
    rep, _ = run
    data = render.compute(rep)
    circ = circumstances(rep, data, league_table(rep, data.manifest))
    t = pq.read_table(rep / "predictions.parquet").to_pandas()
    t["k"] = np.arange(1, len(t) + 1)
    for tier, curves in circ.learning.items():
        w = circ.windows[tier]
        g = t[(t["tier"] == tier) & (t["y"] > 0)]
        rel = (g["pred_proposed"] - g["y"]).abs() / g["y"]
        expect = rel.rolling(w).mean().to_numpy()[w - 1 :]
        k, v = curves["proposed"]
        ends = np.searchsorted(g["k"].to_numpy(), k)  # position of each window's last case
        assert np.allclose(v, expect[ends - (w - 1)], rtol=1e-9)
        assert k[-1] == g["k"].iloc[-1]
    assert circ.learning_series[0] == "proposed"
    assert len(circ.learning_series) == 2


def test_worst_table_names_the_circumstances(run: tuple[Path, pd.DataFrame]) -> None:
    rep, df = run
    rows = pd.read_csv(rep / "tables" / "worst_predictions.csv", dtype=str)
    assert "circumstances (flags set)" in rows.columns
    src = df.set_index("case_id")
    for _, r in rows.iterrows():
        want = [w for f, w in (("surrender", "surrender (自首)"), ("weapon", "weapon (持械)"))
                if src.loc[r["case_id"], f] == "true"]  # fmt: skip
        assert r["circumstances (flags set)"] == ("; ".join(want) or "none")


def test_report_sections_and_files(run: tuple[Path, pd.DataFrame]) -> None:
    rep, _ = run
    md = (rep / "report.md").read_text(encoding="utf-8")
    assert "## Bias by circumstance and by group" in md
    assert "## Learning over time per tier" in md
    assert "rolling window" in md.lower()
    for stem in ("bias_by_circumstance", "bias_by_group", "learning_by_group"):
        assert (rep / "figures" / f"{stem}.png").stat().st_size > 0
    html = (rep / "report.html").read_text(encoding="utf-8")
    assert "<script" not in html
    assert "Bias by circumstance" in html
    table = pd.read_csv(rep / "tables" / "bias_by_province.csv")
    assert set(table["province"]) == {"广东", "河南"}


def test_old_run_folder_without_flags_still_reports(
    run: tuple[Path, pd.DataFrame], tmp_path: Path
) -> None:
    import shutil

    old = tmp_path / "old"
    shutil.copytree(run[0], old)
    for name in ("metrics.json", "report.md", "report.html"):
        (old / name).unlink()
    shutil.rmtree(old / "figures")
    shutil.rmtree(old / "tables")
    p = old / "predictions.parquet"
    t = pq.read_table(p)
    t = t.drop([c for c in t.column_names if c.startswith(FLAG_PREFIX)])
    pq.write_table(t, p)
    render.write_report(old)
    md = (old / "report.md").read_text(encoding="utf-8")
    assert "does not carry the circumstance flags" in md
    assert "## Learning over time per tier" in md  # (the tier is in every old file)
    assert not (old / "figures" / "bias_by_circumstance.png").exists()
    assert (old / "figures" / "bias_by_group.png").exists()
    worst = pd.read_csv(old / "tables" / "worst_predictions.csv")
    assert "circumstances (flags set)" not in worst.columns


# ---------------------------------------------------------------------------- generic profile
def test_generic_table_gets_the_same_sections(tmp_path: Path) -> None:
    # (a log target without [bounds]: log(-inf) is an absent floor, not NaN)
    rng = np.random.default_rng(11)
    n = 300
    df = pd.DataFrame(
        {
            "file": [f"F{i}" for i in range(n)],
            "decided": pd.date_range("2020-03-01", periods=n, freq="D").strftime("%Y-%m-%d"),
            "days": rng.integers(5, 200, n),
            "priors": rng.integers(0, 5, n),
            "violent": rng.choice(["Y", "N"], n),
            "drugs": rng.choice(["yes", "no"], n, p=[0.2, 0.8]),
            "court": rng.choice(["north", "south", "east"], n),
        }
    )
    df.to_csv(tmp_path / "custody.csv", index=False)
    (tmp_path / "custody.toml").write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "file"\ndate = "decided"\n'
        'target = "days"\ntarget_unit = "days"\ntarget_transform = "log"\n'
        '[features]\nnumeric = ["priors"]\n'
        'flags = ["violent", "drugs"]\ncategorical = ["court"]\n[report]\ngroup = "court"\n',
        encoding="utf-8",
    )
    from sentencing_cli.engine.config import engine_configs

    rep = tmp_path / "rep"
    # the saturated model (the default) with no bounds: G is the identity
    replay_to_dir(tmp_path / "custody.csv", rep, engine_configs(("proposed", "classical"),
                  noise_sd=0.3), features=tmp_path / "custody.toml")  # fmt: skip
    render.write_report(rep)
    md = (rep / "report.md").read_text(encoding="utf-8")
    assert "## Bias by circumstance and by group" in md
    assert "## Learning over time per court" in md
    assert "mean y\\_hat - y, days" in md
    bias = json.loads((rep / "metrics.json").read_text(encoding="utf-8"))["bias"]
    t = pq.read_table(rep / "predictions.parquet").to_pandas()
    src = df.set_index("file").loc[t["case_id"]]
    err = (t["pred_proposed"] - t["y"]).to_numpy()
    on = (src["violent"] == "Y").to_numpy()
    got = bias["by_circumstance"]["violent"]["proposed"]
    assert got["bias_with"] == pytest.approx(err[on].mean(), rel=1e-9)
    assert got["bias_without"] == pytest.approx(err[~on].mean(), rel=1e-9)
    court = src["court"].to_numpy()
    for key in ("north", "south", "east"):
        assert bias["by_group"]["court"][key]["proposed"]["bias"] == pytest.approx(
            err[court == key].mean(), rel=1e-9
        )
    worst = pd.read_csv(rep / "tables" / "worst_predictions.csv", dtype=str)
    r = worst.iloc[0]
    want = [f for f, yes in (("violent", "Y"), ("drugs", "yes")) if src.loc[r["case_id"], f] == yes]
    assert r["circumstances (flags set)"] == ("; ".join(want) or "none")
    assert (rep / "figures" / "learning_by_group.png").exists()
    assert (rep / "tables" / "bias_by_court.csv").exists()


def test_generic_table_without_flags_or_group_says_so(tmp_path: Path) -> None:
    n = 60
    pd.DataFrame({"v": np.arange(n) % 7 + 1.0, "x": np.arange(n) % 3}).to_csv(
        tmp_path / "t.csv", index=False
    )
    (tmp_path / "t.toml").write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\ntarget = "v"\norder = "row"\n'
        '[features]\nnumeric = ["x"]\n',
        encoding="utf-8",
    )
    from sentencing_cli.engine.config import engine_configs

    rep = tmp_path / "rep"
    replay_to_dir(tmp_path / "t.csv", rep, engine_configs(("proposed",), model="linear"),
                  features=tmp_path / "t.toml")  # fmt: skip
    render.write_report(rep)
    md = (rep / "report.md").read_text(encoding="utf-8")
    assert "declares no `[features] flags`" in md
    assert "declares no `[report] group`" in md
    assert not (rep / "figures" / "bias_by_circumstance.png").exists()
    assert not (rep / "figures" / "learning_by_group.png").exists()


def test_the_report_and_league_figures_are_drawn_while_the_bias_pass_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # they need nothing of the bias pass: a bias pass that returns only once the league's and
    # the report's figures are on disk must not hold the report up (drawn after it, they never
    # would be), and the report is the one written without the wait
    import time

    from sentencing_cli.engine.config import engine_configs
    from sentencing_cli.report import circumstances as circ_mod

    sample = Path(__file__).resolve().parent.parent / "data" / "sample" / "cases.csv"
    rep = tmp_path / "rep"
    replay_to_dir(sample, rep, engine_configs())
    plain = tmp_path / "plain"
    render.write_report(rep, plain)
    real = circ_mod.circumstances
    out = tmp_path / "out"
    seen: list[str] = []

    def waiting(*args: object, **kwargs: object) -> object:
        want = [
            out / "figures" / f"{s}.png" for s in ("running_criterion", "league_running_criterion")
        ]
        deadline = time.monotonic() + 60
        while not all(p.exists() for p in want) and time.monotonic() < deadline:
            time.sleep(0.05)
        seen.extend(p.name for p in want if p.exists())
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(circ_mod, "circumstances", waiting)
    out.mkdir()
    render.write_report(rep, out, staged=False)
    assert seen == ["running_criterion.png", "league_running_criterion.png"]
    for p in sorted(plain.rglob("*")):
        if p.is_file():
            assert (out / p.relative_to(plain)).read_bytes() == p.read_bytes(), p.name
