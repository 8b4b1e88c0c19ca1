"""A table that changes while a command reads it is refused, not replayed under a stale hash.

A command hashes the table before it reads it, and may read it more than once (the key scan,
the check, the replay): rows appended in between would be replayed (and, on the key scan's
path, skip the order and duplicate checks) while the manifest recorded the hash of the file
as it was. Each test appends to the file right after the hash, as a writer still exporting
the table would.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from sentencing_cli.data import generic, validate
from sentencing_cli.data.features import load_feature_spec
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.validate import validate_cases
from sentencing_cli.engine.config import engine_configs
from sentencing_cli.errors import DataError
from sentencing_cli.pipeline.replay import replay_to_dir

CHANGED = "changed while it was read"


def _grows_after_hashing(monkeypatch: pytest.MonkeyPatch, module: object, line: str) -> None:
    """Make ``module``'s ``scan_table`` append ``line`` to the file once it has hashed it."""
    original = module.scan_table  # type: ignore[attr-defined]

    def scan_then_append(path: Path, *args: object, **kwargs: object) -> object:
        out = original(path, *args, **kwargs)
        with Path(path).open("a", encoding="utf-8") as fh:
            fh.write(line)
        return out

    monkeypatch.setattr(module, "scan_table", scan_then_append)


def _sample_copy(tmp_path: Path) -> tuple[Path, str]:
    cases = tmp_path / "cases.csv"
    shutil.copy(sample_dir() / "cases.csv", cases)
    last = cases.read_text(encoding="utf-8").splitlines()[-1]
    # the last case again under a new id: a valid row, in replay order (same date)
    return cases, "zz-appended" + last[last.index(",") :] + "\n"


@pytest.mark.parametrize("references", [True, False])  # the fit's pass / the key scan first
def test_a_table_appended_to_while_replayed_is_refused(
    references: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cases, line = _sample_copy(tmp_path)
    assert cases.read_text(encoding="utf-8").splitlines()[0].startswith("case_id,")
    _grows_after_hashing(monkeypatch, validate, line)
    out = tmp_path / "run"
    with pytest.raises(DataError, match=CHANGED) as info:
        replay_to_dir(cases, out, engine_configs(), references=references)
    assert str(info.value).startswith(f"{cases}:header:-: {CHANGED}")
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases.csv"]  # no staging left


def test_validate_reports_a_table_changed_while_checked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cases, line = _sample_copy(tmp_path)
    _grows_after_hashing(monkeypatch, validate, line)
    report = validate_cases(cases, load_feature_spec(None))
    assert [p.message for p in report.problems if CHANGED in p.message] == [
        f"{CHANGED} (its size, time of last change or identity moved): run the command again"
        " once the file is complete"
    ]


def test_a_generic_table_appended_to_while_replayed_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    table = tmp_path / "parole.csv"
    rows = ["ref,heard,months,priors"]
    rows += [f"P{i:03d},2021-01-{i % 28 + 1:02d},{i % 9 + 1},{i % 4}" for i in range(60)]
    table.write_text("\n".join(rows) + "\n", encoding="utf-8")
    spec = tmp_path / "parole.toml"
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "ref"\ndate = "heard"\n'
        'target = "months"\n[features]\nnumeric = ["priors"]\n',
        encoding="utf-8",
    )
    _grows_after_hashing(monkeypatch, generic, "P999,2021-02-01,3,1\n")
    out = tmp_path / "run"
    with pytest.raises(DataError, match=CHANGED):
        replay_to_dir(table, out, engine_configs(), features=spec)
    assert not out.exists()


def test_an_unchanged_table_replays_as_before(tmp_path: Path) -> None:
    cases, _line = _sample_copy(tmp_path)
    manifest = replay_to_dir(cases, tmp_path / "run", engine_configs())
    assert manifest["rows"]["read"] == 5000
