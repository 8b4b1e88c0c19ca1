"""The standing check: every hostile input gives its exit code and one line, nothing else.

One parametrised test over the inputs of the fault campaigns (issues #14 and #15) and the usual
malformed tables. For each: the exit code, exactly one line on standard error (``error: ...``,
with the expected fragment), no traceback, no Python warning, and nothing at the final output
paths (no folder, no model file, no report beside the predictions, no staging folder or lock).
"""

from __future__ import annotations

import csv
import json
import shutil
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data import readers
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.readers import raw_batches
from sentencing_cli.data.validate import validate_cases

runner = CliRunner()
N_ROWS = 30


@dataclass(frozen=True)
class Case:
    """One hostile input: how to make it, the command, the exit code and the message."""

    name: str
    make: Callable[[Path], list[str]]  # builds the input in a folder, returns the arguments
    code: int
    fragment: str


# ------------------------------------------------------------------------------ materials
def _records() -> list[dict[str, str]]:
    with (sample_dir() / "cases.csv").open(encoding="utf-8") as fh:
        return [r for _, r in zip(range(N_ROWS), csv.DictReader(fh), strict=False)]


def _csv(path: Path, records: list[dict[str, str]]) -> Path:
    with path.open("w", encoding="utf-8", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(records[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(records)
    return path


def _jsonl(path: Path, first_line: str) -> Path:
    rest = [json.dumps(r) for r in _records()[1:]]
    path.write_text("\n".join([first_line, *rest]) + "\n", encoding="utf-8")
    return path


def _with(record: dict[str, str], key: str, raw_json: str) -> str:
    """``record`` as a JSON line whose ``key`` holds ``raw_json`` verbatim."""
    text = json.dumps({k: v for k, v in record.items() if k != key})
    return text[:-1] + f', "{key}": {raw_json}}}'


def _without(record: dict[str, str], key: str) -> dict[str, str]:
    return {k: v for k, v in record.items() if k != key}


def _parquet(path: Path, column: str, values: pa.Array) -> Path:
    recs = _records()
    cols = {k: pa.array([r[k] for r in recs]) for k in recs[0]}
    cols[column] = values
    pq.write_table(pa.table(cols), path)
    return path


def _replay(d: Path, src: Path) -> list[str]:
    return ["replay", str(src), "--out", str(d / "out"), "--quiet"]


def _cells(**changes: str) -> Callable[[Path], list[str]]:
    def make(d: Path) -> list[str]:
        recs = _records()
        recs[4] = {**recs[4], **changes}
        return _replay(d, _csv(d / "cases.csv", recs))

    return make


DEEP = "[" * 5000 + "]" * 5000


def _model(d: Path, edit: Callable[[dict], object] | None = None, text: str | None = None) -> Path:
    """A model file from a real fit, edited (or replaced by ``text``)."""
    cases = _csv(d / "cases.csv", _records())
    model = d / "old.json"
    res = runner.invoke(app, ["fit", str(cases), "--out", str(model), "--quiet"])
    assert res.exit_code == 0, res.output
    if text is not None:
        model.write_text(text, encoding="utf-8")
    elif edit is not None:
        doc = json.loads(model.read_text(encoding="utf-8"))
        edit(doc)
        model.write_text(json.dumps(doc), encoding="utf-8")
    return model


def _resume(edit: Callable[[dict], object] | None = None, text: str | None = None):
    def make(d: Path) -> list[str]:
        model = _model(d, edit, text)
        return ["fit", str(d / "cases.csv"), "--resume", str(model), "--out", str(d / "out")]

    return make


def _run_folder(d: Path) -> Path:
    run = d / "out"
    cases = _csv(d / "cases.csv", _records())
    res = runner.invoke(app, ["replay", str(cases), "--out", str(run), "--quiet"])
    assert res.exit_code == 0, res.output
    return run


def _report(damage: Callable[[Path], object]) -> Callable[[Path], list[str]]:
    def make(d: Path) -> list[str]:
        run = _run_folder(d)
        damage(run)
        return ["report", str(run), "--quiet"]

    return make


def _manifest(edit: Callable[[dict], object] | None = None, text: str | None = None):
    def damage(run: Path) -> None:
        path = run / "manifest.json"
        if text is not None:
            path.write_text(text)
            return
        doc = json.loads(path.read_text())
        edit(doc)  # type: ignore[misc]
        path.write_text(json.dumps(doc))

    return _report(damage)


def _predictions(value: float, row: int) -> Callable[[Path], list[str]]:
    def damage(run: Path) -> None:
        path = run / "predictions.parquet"
        t = pq.read_table(path)
        col = t.column("pred_classical").to_numpy().copy()
        col[row - 1] = value
        i = t.schema.get_field_index("pred_classical")
        pq.write_table(t.set_column(i, t.schema.field(i), pa.array(col)), path)

    return _report(damage)


CASES = [
    # JSON Lines (#14)
    Case(
        "jsonl-deep",
        lambda d: _replay(d, _jsonl(d / "c.jsonl", _with(_records()[0], "province", DEEP))),
        1,
        "c.jsonl:1:-: not valid JSON: values nested too deeply",
    ),
    Case(
        "jsonl-huge-integer",
        lambda d: _replay(
            d, _jsonl(d / "c.jsonl", _with(_records()[0], "victims_minor", "9" * 5000))
        ),
        1,
        "c.jsonl:1:-: not valid JSON: a number with more than",
    ),
    Case(
        "jsonl-lone-surrogate",
        lambda d: _replay(d, _jsonl(d / "c.jsonl", _with(_records()[0], "province", '"\\ud800"'))),
        1,
        "c.jsonl:1:province: invalid text: a lone surrogate escape (\\ud800)",
    ),
    Case(
        "jsonl-empty-first-record",
        lambda d: _replay(d, _jsonl(d / "c.jsonl", "{}")),
        1,
        "c.jsonl:header:case_id: missing required column",
    ),
    Case(
        "jsonl-key-missing-from-the-first-record",
        lambda d: _replay(
            d, _jsonl(d / "c.jsonl", json.dumps(_without(_records()[0], "province")))
        ),
        1,
        "c.jsonl:2:province: key 'province' is not in the first record",
    ),
    # Parquet (#14)
    Case(
        "parquet-list-column",
        lambda d: _replay(d, _parquet(d / "c.parquet", "province", pa.array([["a"]] * N_ROWS))),
        1,
        "c.parquet:1:province: expected a string, got a value of type list<element: string>",
    ),
    Case(
        "parquet-struct-months",
        lambda d: _replay(
            d, _parquet(d / "c.parquet", "sentence_months", pa.array([{"m": 1.0}] * N_ROWS))
        ),
        1,
        "c.parquet:1:sentence_months: expected a number, got a value of type struct<m: double>",
    ),
    # CSV cells (#14, #15)
    Case(
        "csv-months-1e308",
        _cells(sentence_months="1e308"),
        1,
        "cases.csv:6:sentence_months: must be <= 1200, got 1e+308",
    ),
    Case("csv-bad-date", _cells(judgment_date="2023-02-30"), 1, "impossible date '2023-02-30'"),
    Case("csv-negative-months", _cells(sentence_months="-3"), 1, "must be >= 0, got -3"),
    Case("csv-duplicate-id", _cells(case_id="SYN-000000001"), 1, "duplicate case_id"),
    Case(
        "csv-missing-column",
        lambda d: _replay(
            d,
            _csv(
                d / "cases.csv",
                [{k: v for k, v in r.items() if k != "judgment_date"} for r in _records()],
            ),
        ),
        1,
        "cases.csv:header:judgment_date: missing required column",
    ),
    Case(
        "csv-binary",
        lambda d: _replay(d, (d / "cases.csv").write_bytes(b"a,b\n\0\0\0\n") and d / "cases.csv"),
        1,
        "binary data (NUL byte",
    ),
    Case(
        "parquet-not-parquet",
        lambda d: _replay(d, (d / "c.parquet").write_text("case_id\n") and d / "c.parquet"),
        1,
        "not a Parquet file",
    ),
    Case(
        "unknown-extension",
        lambda d: _replay(d, (d / "c.xlsx").write_text("x") and d / "c.xlsx"),
        1,
        "unknown file type '.xlsx'",
    ),
    Case(
        "features-deep-toml",
        lambda d: [
            *_replay(d, _csv(d / "cases.csv", _records())),
            "--features",
            str((d / "f.toml").write_text("a = " + "[" * 3000 + "]" * 3000) and d / "f.toml"),
        ],
        1,
        "f.toml: invalid TOML: values nested too deeply",
    ),
    Case(
        "features-folder",
        lambda d: [*_replay(d, _csv(d / "cases.csv", _records())), "--features", str(d)],
        1,
        "is a folder, expected a feature spec (.toml)",
    ),
    # divergence (#14)
    Case(
        "absurd-predictions",
        lambda d: [
            *_replay(d, _csv(d / "cases.csv", _records())),
            "--model",
            "linear",
            "--mu",
            "1e9",
        ],
        3,
        "diverged at case 1",
    ),
    # model files for fit --resume (#14)
    Case(
        "model-deep", _resume(text=DEEP), 1, "old.json: not usable JSON (values nested too deeply)"
    ),
    Case(
        "model-deep-field",
        _resume(lambda m: m.update(featuriser=json.loads("[" * 80 + "]" * 80))),
        1,
        "values nested deeper than 64 levels",
    ),
    Case(
        "model-last-case-id-number",
        _resume(lambda m: m.update(last_case_id=17)),
        1,
        "old.json:last_case_id: expected a string or null",
    ),
    Case(
        "model-last-date-number",
        _resume(lambda m: m.update(last_judgment_date=20200101)),
        1,
        "old.json:last_judgment_date: expected a string or null",
    ),
    Case(
        "model-n-cases-digits",
        _resume(
            text='{"format": "sentencing-cli/model", "version": 1, "n_cases": ' + "9" * 5000 + "}"
        ),
        1,
        "a number with too many digits",
    ),
    # report folders (#14, #15)
    Case(
        "manifest-config-string",
        _manifest(lambda m: m.update(config="saturated")),
        1,
        'manifest.json:config: expected an object, got "saturated"',
    ),
    Case("manifest-deep", _manifest(text=DEEP), 1, "manifest.json: not usable JSON (values nested"),
    Case(
        "state-deep",
        _report(lambda run: (run / "state_proposed.json").write_text(DEEP)),
        1,
        "state_proposed.json: not usable JSON (values nested too deeply)",
    ),
    Case(
        "predictions-nan",
        _predictions(float("nan"), 7),
        1,
        "predictions.parquet:7:pred_classical: prediction nan is not finite",
    ),
    Case(
        "predictions-inf",
        _predictions(float("inf"), 12),
        1,
        "predictions.parquet:12:pred_classical: prediction inf is not finite",
    ),
]


def _mixed(run: Path) -> None:
    """Predictions of another run (fewer cases) beside this run's manifest."""
    t = pq.read_table(run / "predictions.parquet")
    pq.write_table(t.slice(0, 20), run / "predictions.parquet")


CASES.append(
    Case(
        "report-mixed-runs",
        _report(_mixed),
        1,
        "predictions.parquet: 20 rows, but manifest.json says 30 cases were replayed",
    )
)


def _columns(edit: Callable[[pa.Table], pa.Table]) -> Callable[[Path], list[str]]:
    def damage(run: Path) -> None:
        path = run / "predictions.parquet"
        pq.write_table(edit(pq.read_table(path)), path)

    return _report(damage)


CASES += [
    Case(
        "predictions-without-y",
        _columns(lambda t: t.drop(["y"])),
        1,
        "predictions.parquet: missing column y",
    ),
    Case(
        "predictions-text-y",
        _columns(lambda t: t.set_column(4, "y", pa.array(["x"] * t.num_rows))),
        1,
        "predictions.parquet: column y has type string, which the report cannot read",
    ),
]

REPORT_FILES = ("metrics.json", "report.md", "report.html", "figures", "tables")


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_hostile_input(case: Case, tmp_path: Path) -> None:
    args = case.make(tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with np.errstate(all="warn"):
            result = runner.invoke(app, args)
    assert result.exit_code == case.code, result.output
    lines = result.stderr.splitlines()
    if case.name == "absurd-predictions":  # the Theorem 1 warning of --mu 1e9 comes first
        assert lines[0].startswith("warning: Theorem 1 does not cover")
        lines = lines[1:]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    assert case.fragment in lines[0], lines[0]
    assert "Traceback" not in result.output
    assert not [w for w in caught if not issubclass(w.category, DeprecationWarning)]
    after = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert after == before  # nothing new: no output, no report, no staging folder, no lock
    if args[0] == "report":
        assert not any((tmp_path / "out" / name).exists() for name in REPORT_FILES)
    else:
        assert not (tmp_path / "out").exists()
    shutil.rmtree(tmp_path, ignore_errors=True)


def test_a_csv_row_larger_than_the_read_block_is_read(tmp_path: Path) -> None:
    """Arrow's reader fails on a row much larger than its block ("straddling object"): the block
    grows and the rows already read are skipped, without reporting a bad row twice."""
    recs = _records()
    recs[2] = {**recs[2], "province": "x" * (9 << 20)}  # more than twice the 4 MiB block
    path = _csv(tmp_path / "cases.csv", recs)
    lines = path.read_text(encoding="utf-8").splitlines()
    lines.insert(2, "only,three,fields")  # data row 2: skipped, reported once
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    report = validate_cases(path)
    errors = [str(p) for p in report.problems if p.severity == "error"]
    assert errors == [f"{path}:3:-: expected 30 fields, got 3; row skipped"]  # line 3 of the file
    rows = np.concatenate([r for _, r, _ in raw_batches(path, batch_size=7)])
    assert rows.tolist() == [1, *range(3, N_ROWS + 2)]  # true data-row numbers after the skip
    provinces = next(t.column("province").to_pylist() for t, _, _ in raw_batches(path, 1000))
    assert len(provinces[2]) == 9 << 20


def test_a_csv_row_beyond_the_largest_block_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(readers, "_CSV_BLOCK_MAX", readers._CSV_BLOCK)  # no growing
    recs = _records()
    recs[3] = {**recs[3], "province": "x" * (9 << 20)}
    path = _csv(tmp_path / "cases.csv", recs)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 1
    assert "cases.csv:5:-: a row larger than 4 MiB, the largest CSV row accepted" in result.output


def test_a_table_without_any_month_term_reports_without_warnings(tmp_path: Path) -> None:
    recs = [{**r, "sentence_months": ""} for r in _records()]
    path = _csv(tmp_path / "cases.csv", recs)
    out = tmp_path / "run"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = runner.invoke(app, ["run", str(path), "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    assert [str(w.message) for w in caught] == []
    for name in ("running_criterion", "criterion_by_year", "criterion_by_tier"):
        assert "no scored cases" in (out / "figures" / f"{name}.svg").read_text(), name


def test_dates_far_outside_a_courts_range_are_warned_about(tmp_path: Path) -> None:
    recs = _records()
    recs[0] = {**recs[0], "judgment_date": "0001-01-01"}
    recs[1] = {**recs[1], "judgment_date": "9999-12-31"}
    path = _csv(tmp_path / "cases.csv", recs)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 0  # warnings do not fail
    assert (
        "cases.csv:2:judgment_date: warning: date 0001-01-01 is outside the plausible range"
        " 1900-01-01 to 2100-12-31"
    ) in result.output
    assert "cases.csv:3:judgment_date: warning: date 9999-12-31 is outside" in result.output


def test_every_breakdown_is_capped_at_the_models_levels_plus_other(tmp_path: Path) -> None:
    # 300 cases, each with its own province: the model keeps 34 slots (features.toml), filled by
    # the first 34 provinces in replay order (date, then case id); the other 266 share <other>
    with (sample_dir() / "cases.csv").open(encoding="utf-8") as fh:
        recs = [r for _, r in zip(range(300), csv.DictReader(fh), strict=False)]
    recs = [{**r, "province": f"P{i:03d}"} for i, r in enumerate(reversed(recs))]
    path = _csv(tmp_path / "cases.csv", recs)
    order = sorted(recs, key=lambda r: (r["judgment_date"], r["case_id"]))
    kept = []
    for r in order:
        if r["province"] not in kept and len(kept) < 34:
            kept.append(r["province"])
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(path), "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    by = metrics["by_province"]
    assert set(by) == {*kept, "<other>"}
    assert by["<other>"]["proposed"]["n_cases"] == 300 - 34
    assert metrics["counts"]["levels_folded_into_other"] == {"province": 266}
    table = (out / "tables" / "by_province.csv").read_text(encoding="utf-8")
    assert "\n<other> (266 levels),266," in table


TABLE_CASES = [c for c in CASES if c.name.split("-")[0] in ("jsonl", "parquet", "csv")]
TABLE_CASES += [c for c in CASES if c.name == "unknown-extension"]


@pytest.mark.parametrize("case", TABLE_CASES, ids=[c.name for c in TABLE_CASES])
def test_validate_reports_the_same_problem_without_a_traceback(case: Case, tmp_path: Path) -> None:
    args = case.make(tmp_path)
    result = runner.invoke(app, ["validate", args[1]])
    assert result.exit_code == 1, result.output
    assert case.fragment in result.output
    assert "Traceback" not in result.output


def test_a_newline_in_a_column_name_stays_on_one_line(tmp_path: Path) -> None:
    # found by the property test of test_json_readers.py: a key "\n" printed a broken line
    recs = [{**r, "note\nx": "1"} for r in _records()]
    path = _csv(tmp_path / "cases.csv", recs)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 0, result.output
    assert f"{path}:header:note\\nx: warning: column is not in the schema; ignored" in (
        result.output.splitlines()
    )


@pytest.mark.parametrize("batch_size", [1, 7, 29, 1000])
def test_validate_reads_a_table_of_several_batches(batch_size: int, tmp_path: Path) -> None:
    # every table larger than one batch (65,536 rows by default) crashed `validate` with a
    # pyarrow TypeError in the replay-order check, from the second batch on
    recs = _records()
    path = _csv(tmp_path / "cases.csv", recs)
    report = validate_cases(path, batch_size=batch_size)
    assert (report.n_rows, report.n_errors, report.sorted) == (N_ROWS, 0, True)
    swapped = [*recs[:6], recs[7], recs[6], *recs[8:]]  # out of order across 7-row batches
    swapped[6] = {**swapped[6], "judgment_date": "2030-01-01"}
    report = validate_cases(_csv(tmp_path / "swapped.csv", swapped), batch_size=batch_size)
    assert report.sorted is False
    twice = [*recs[:-1], {**recs[-1], "case_id": recs[0]["case_id"]}]
    report = validate_cases(_csv(tmp_path / "twice.csv", twice), batch_size=batch_size)
    assert [str(p) for p in report.problems if p.severity == "error"] == [
        f"{tmp_path / 'twice.csv'}:{N_ROWS + 1}:case_id: duplicate case_id"
        f" '{recs[0]['case_id']}' (first at line 2)"
    ]
