"""Replay library: outputs, prediction-before-learning, causality, chunking, determinism,
resume, interruption and divergence."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from sentencing_cli.data.features import Featuriser, load_feature_spec
from sentencing_cli.data.generator import write_sample
from sentencing_cli.data.stream import read_cases
from sentencing_cli.engine import config as engine_config
from sentencing_cli.engine.online import replay
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import DataError, DivergenceError, OutputExistsError
from sentencing_cli.io import runfolder as rf
from sentencing_cli.pipeline import fit as fitting
from sentencing_cli.pipeline import replay as rp
from sentencing_cli.pipeline.fitted import load_fitted

N = 400


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cases") / "cases.parquet"
    write_sample(path, N, seed=3)
    return path


@pytest.fixture(scope="module")
def replayed(cases: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "run"
    rp.replay_to_dir(cases, out, engine_config.engine_configs(), batch_size=97)
    return out


def _preds(folder: Path) -> dict[str, np.ndarray]:
    t = pq.read_table(folder / rf.PREDICTIONS)
    return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


def test_outputs_and_columns(replayed: Path) -> None:
    names = sorted(p.name for p in replayed.iterdir())
    assert names == ["manifest.json", "predictions.parquet", "references.parquet",
                     "state_classical.json", "state_proposed.json"]  # fmt: skip
    t = pq.read_table(replayed / rf.PREDICTIONS)
    assert t.num_rows == N
    for col in ("case_id", "judgment_date", "y", "pred_proposed", "pred_classical",
                "pred_oracle", "tier", "province", "year", "learned"):  # fmt: skip
        assert col in t.column_names
    dates = t.column("judgment_date").to_pylist()
    ids = t.column("case_id").to_pylist()
    assert list(zip(dates, ids, strict=True)) == sorted(zip(dates, ids, strict=True))
    y = t.column("y").to_pylist()
    learned = t.column("learned").to_pylist()
    assert all((v is None) == (not lrn) for v, lrn in zip(y, learned, strict=True))


def test_manifest(replayed: Path, cases: Path) -> None:
    import hashlib

    m = json.loads((replayed / rf.MANIFEST).read_text())
    assert m["input"]["sha256"] == hashlib.sha256(cases.read_bytes()).hexdigest()
    assert m["rows"]["read"] == m["rows"]["replayed"] == N
    assert m["rows"]["learned_from"] + sum(m["rows"]["not_learned_from"].values()) == N
    assert m["config"]["engine"]["proposed"]["mu"] == 0.3
    assert m["config"]["engine"]["proposed"]["noise_sd"] == 5.0
    assert m["config"]["engine"]["classical"]["rule"] == "classical"
    assert {"numpy", "pyarrow", "python", "sentencing-cli"} <= set(m["versions"])
    assert m["started_at"] <= m["finished_at"]


def _one_pass(cases: Path, rule: str) -> tuple[np.ndarray, EngineState]:
    spec = load_feature_spec(None)
    feat = Featuriser(spec)
    batch = feat.transform(read_cases(cases, spec, batch_size=10 * N).read_all())
    cfg = engine_config.engine_configs((rule,))[rule]
    res = replay(batch.phi, batch.y, config=cfg, lower=batch.lower, upper=batch.upper,
                 learn=batch.learn, offset=batch.offset)  # fmt: skip
    return res.predictions, res.state


@pytest.mark.parametrize("rule", ["proposed", "classical"])
def test_batched_replay_equals_one_engine_pass(replayed: Path, cases: Path, rule: str) -> None:
    preds, state = _one_pass(cases, rule)
    np.testing.assert_array_equal(_preds(replayed)[f"pred_{rule}"], preds)
    saved = EngineState.load(replayed / rf.state_file(rule))
    np.testing.assert_array_equal(saved.theta, state.theta)
    assert saved.r == state.r
    assert saved.k == state.k


def test_first_prediction_is_made_before_learning(replayed: Path, cases: Path) -> None:
    from sentencing_cli.engine.models import predict

    p = _preds(replayed)
    spec = load_feature_spec(None)
    batch = Featuriser(spec).transform(read_cases(cases, spec).read_all())
    # theta_0 = 0: case 0 is predicted by G(o_0) = E[clip(o_0 + 5 Z, L_0, U_0)], whatever the
    # rule, with the default spec's offset o_0 = L_0 (the floor of the case's tier)
    assert batch.offset is not None
    assert batch.offset[0] == batch.lower[0]
    g0 = predict(batch.phi[0], np.zeros(batch.phi.shape[1]), "saturated",
                 lower=batch.lower[0], upper=batch.upper[0], sigma=5.0,
                 offset=batch.offset[0])  # fmt: skip
    assert p["pred_proposed"][0] == p["pred_classical"][0] == pytest.approx(float(g0))
    assert (p["pred_proposed"] != p["pred_classical"]).any()


def test_causality_truncated_table_gives_same_first_predictions(
    replayed: Path, cases: Path, tmp_path: Path
) -> None:
    full = _preds(replayed)
    table = pq.read_table(cases)
    # the generator writes replay order, so a prefix of the file is the first k cases
    for k in (1, 57, 250):
        part = tmp_path / f"first{k}.csv"
        pacsv.write_csv(table.slice(0, k), part)
        out = tmp_path / f"r{k}"
        rp.replay_to_dir(part, out, engine_config.engine_configs(), batch_size=64)
        got = _preds(out)
        assert got["case_id"].tolist() == full["case_id"][:k].tolist()
        for a in engine_config.PAPER_ALGORITHMS:
            np.testing.assert_array_equal(got[f"pred_{a}"], full[f"pred_{a}"][:k])


def test_same_input_gives_byte_identical_predictions(cases: Path, tmp_path: Path) -> None:
    for name in ("a", "b"):
        rp.replay_to_dir(cases, tmp_path / name, engine_config.engine_configs(), batch_size=97)
    a = (tmp_path / "a" / rf.PREDICTIONS).read_bytes()
    assert a == (tmp_path / "b" / rf.PREDICTIONS).read_bytes()
    for alg in engine_config.PAPER_ALGORITHMS:
        f = rf.state_file(alg)
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()


def test_existing_outputs_refused_without_force(replayed: Path, cases: Path) -> None:
    before = (replayed / rf.PREDICTIONS).read_bytes()
    with pytest.raises(OutputExistsError, match="already exists"):
        rp.replay_to_dir(cases, replayed, engine_config.engine_configs())
    assert (replayed / rf.PREDICTIONS).read_bytes() == before


def test_interrupted_replay_leaves_earlier_outputs_intact(
    cases: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run"
    rp.replay_to_dir(cases, out, engine_config.engine_configs(("proposed",)), batch_size=97)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    calls = {"n": 0}
    original = rp.PredictionWriter.write

    def interrupting(self: rp.PredictionWriter, batch: object, preds: dict) -> None:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        original(self, batch, preds)

    monkeypatch.setattr(rp.PredictionWriter, "write", interrupting)
    with pytest.raises(KeyboardInterrupt):
        rp.replay_to_dir(cases, out, engine_config.engine_configs(), batch_size=97, force=True)
    assert calls["n"] == 3
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing new, nothing half
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # staging folder removed


def test_divergence_writes_nothing(cases: Path, tmp_path: Path) -> None:
    out = tmp_path / "div"
    configs = engine_config.engine_configs(("proposed",), model="linear", mu=1e9)
    with pytest.raises(DivergenceError, match="diverged at case"):
        rp.replay_to_dir(cases, out, configs)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def _split(cases: Path, tmp_path: Path) -> tuple[Path, Path]:
    table = pq.read_table(cases)
    dates = table.column("judgment_date").to_pylist()
    cut = next(i for i in range(N // 2, N) if dates[i] != dates[i - 1])  # a date boundary
    a, b = tmp_path / "part1.parquet", tmp_path / "part2.parquet"
    pq.write_table(table.slice(0, cut), a)
    pq.write_table(table.slice(cut), b)
    return a, b


def test_fit_in_two_parts_equals_one_pass(cases: Path, tmp_path: Path) -> None:
    a, b = _split(cases, tmp_path)
    fitting.fit(cases, tmp_path / "whole.json", engine_config.engine_configs(), batch_size=50)
    fitting.fit(a, tmp_path / "m1.json", engine_config.engine_configs(), batch_size=50)
    fitting.fit(b, tmp_path / "m2.json", resume=tmp_path / "m1.json", batch_size=50)
    whole, parts = load_fitted(tmp_path / "whole.json"), load_fitted(tmp_path / "m2.json")
    for alg in engine_config.PAPER_ALGORITHMS:
        w, p = whole.states[alg], parts.states[alg]
        np.testing.assert_array_equal(w.theta, p.theta)
        assert (w.r, w.k, w.n_seen) == (p.r, p.k, p.n_seen)
    assert whole.featuriser == parts.featuriser
    assert parts.n_cases == N
    assert whole.last_case_id == parts.last_case_id


def test_fit_resume_refuses_older_cases_unless_allowed(cases: Path, tmp_path: Path) -> None:
    a, _ = _split(cases, tmp_path)
    fitting.fit(cases, tmp_path / "m.json", engine_config.engine_configs())
    with pytest.raises(DataError, match="not after the model's last case"):
        fitting.fit(a, tmp_path / "m2.json", resume=tmp_path / "m.json")
    assert not (tmp_path / "m2.json").exists()
    fitting.fit(a, tmp_path / "m2.json", resume=tmp_path / "m.json", allow_older=True)
    assert load_fitted(tmp_path / "m2.json").n_cases == N + pq.read_metadata(a).num_rows


def test_missing_table_and_folder(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such file"):
        rp.replay_to_dir(tmp_path / "nope.csv", tmp_path / "o", engine_config.engine_configs())
    with pytest.raises(DataError, match="is a folder"):
        rp.replay_to_dir(tmp_path, tmp_path / "o", engine_config.engine_configs())
