"""Every JSON reader, fed arbitrary JSON: it succeeds or raises a one-line library error.

The readers: engine state files, model files (``fit --resume``), replay manifests (``report``)
and JSON Lines case tables. Hypothesis generates whole documents and, more usefully, valid
documents with one field replaced by an arbitrary JSON value; the property is that nothing but a
:class:`~sentencing_cli.errors.SentencingError` ever escapes (no ``TypeError``, ``KeyError``,
``RecursionError``, ``OverflowError``...).
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.validate import validate_cases
from sentencing_cli.engine.config import EngineConfig, engine_configs
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import SentencingError
from sentencing_cli.io.jsonio import loads
from sentencing_cli.io.runfolder import MANIFEST
from sentencing_cli.pipeline.fit import fit
from sentencing_cli.pipeline.fitted import FittedModel, load_fitted
from sentencing_cli.pipeline.replay import replay_to_dir
from sentencing_cli.report import render

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4)
    ),
    max_leaves=12,
)
SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path into a JSON document (dict keys and list indices)."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):
            out += _paths(v, (*prefix, i))
    return out


def _replace(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    doc = json.loads(json.dumps(doc))
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


def _mutations(doc: Any) -> st.SearchStrategy[Any]:
    paths = _paths(doc)
    return st.builds(_replace, st.just(doc), st.sampled_from(paths), json_values)


def _dumps(doc: Any) -> str:
    return json.dumps(doc, allow_nan=True)


def _outcome(run: Callable[[], Any]) -> SentencingError | None:
    """The library error ``run`` raised, or None; any other exception propagates (the bug)."""
    try:
        run()
    except SentencingError as exc:
        return exc
    return None


def _assert_clean(outcome: SentencingError | None) -> None:
    assert outcome is None or (str(outcome) and "\n" not in str(outcome))


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def small_cases(tmp_path_factory: pytest.TempPathFactory) -> Path:
    lines = (sample_dir() / "cases.csv").read_text(encoding="utf-8").splitlines()[:41]
    path = tmp_path_factory.mktemp("cases") / "cases.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def replay_folder(small_cases: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run") / "run"
    replay_to_dir(small_cases, out, engine_configs())
    return out


@pytest.fixture(scope="module")
def model_doc(small_cases: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("model") / "model.json"
    fit(small_cases, out)
    return json.loads(out.read_text(encoding="utf-8"))


STATE_DOC = EngineState.initial(EngineConfig(), 3, feature_names=["a", "b", "c"]).to_dict()


# ------------------------------------------------------------------------------ state files
@SETTINGS
@given(doc=json_values | _mutations(STATE_DOC))
def test_state_reader_raises_only_library_errors(doc: Any) -> None:
    def read() -> None:
        state = EngineState.from_json(_dumps(doc), "state.json")
        state.coefficients()
        EngineState.from_json(state.to_json())

    _assert_clean(_outcome(read))


# ------------------------------------------------------------------------------ model files
@SETTINGS
@given(data=st.data())
def test_model_reader_and_resume_raise_only_library_errors(
    data: st.DataObject, model_doc: dict[str, Any], small_cases: Path, tmp_path: Path
) -> None:
    doc = data.draw(json_values | _mutations(model_doc))
    path = tmp_path / "old.json"
    path.write_text(_dumps(doc), encoding="utf-8")

    def resume() -> None:
        load_fitted(path)
        fit(small_cases, tmp_path / "new.json", resume=path, allow_older=False, force=True)

    _assert_clean(_outcome(resume))


# ------------------------------------------------------------------------------ manifests
@SETTINGS
@given(data=st.data())
def test_manifest_reader_and_report_raise_only_library_errors(
    data: st.DataObject, replay_folder: Path, tmp_path: Path
) -> None:
    manifest = json.loads((replay_folder / MANIFEST).read_text(encoding="utf-8"))
    doc = data.draw(json_values | _mutations(manifest))
    folder = tmp_path / "run"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(replay_folder, folder)
    (folder / MANIFEST).write_text(_dumps(doc), encoding="utf-8")

    def report() -> None:
        data = render.compute(folder)
        render._summary_lines(data)
        render._config_line(data)

    _assert_clean(_outcome(report))


# ------------------------------------------------------------------------------ JSON Lines
RECORD = {"case_id": "A-1", "judgment_date": "2020-05-01", "sentence_months": 12}


@SETTINGS
@given(doc=json_values | _mutations(RECORD))
def test_jsonl_reader_reports_problems_and_never_raises(doc: Any, tmp_path: Path) -> None:
    path = tmp_path / "cases.jsonl"
    path.write_text(_dumps(doc) + "\n" + _dumps(RECORD | {"case_id": "A-2"}) + "\n")
    report = validate_cases(path)  # never raises: every problem is in the report
    for problem in report.problems:
        assert "\n" not in str(problem)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[" * 5000 + "]" * 5000, "not usable JSON (values nested too deeply)"),
        ('{"n": ' + "7" * 5000 + "}", "not usable JSON (a number with too many digits)"),
    ],
)
def test_state_and_model_readers_refuse_deep_or_huge_documents(text: str, message: str) -> None:
    with pytest.raises(SentencingError, match=re.escape(message)):
        EngineState.from_json(text, "state.json")
    with pytest.raises(SentencingError, match=re.escape(message)):
        FittedModel.from_json(text, "model.json")


def test_model_and_manifest_readers_refuse_values_nested_beyond_64_levels() -> None:
    text = '{"a": ' + "[" * 65 + "]" * 65 + "}"
    with pytest.raises(SentencingError, match=r"deeper than 64 levels"):
        FittedModel.from_json(text, "model.json")
    assert loads("[" * 64 + "]" * 64, "m.json") == json.loads("[" * 64 + "]" * 64)  # the limit
    with pytest.raises(SentencingError, match=r"m\.json: not usable JSON \(values nested deeper"):
        loads("[" * 65 + "]" * 65, "m.json")
