"""The whole-folder commit of :class:`~sentencing_cli.io.atomic.StagedDir`, with injected faults.

A fault (an ``OSError`` or a Ctrl-C) is injected at every step of the commit, through the swap
with ``renameat2(RENAME_EXCHANGE)`` and through the two-rename fallback. Before the swap the
folder must be exactly the old one; after it, exactly the new one; never a mixture, and nothing
left beside it but what the next command removes.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from sentencing_cli.errors import OutputExistsError
from sentencing_cli.io import atomic
from sentencing_cli.io.atomic import StagedDir, clean_leftovers, write_text

OLD = {"metrics.json": "old metrics\n", "tables/a.csv": "old a\n", "tables/b.csv": "old b\n"}
NEW = {"metrics.json": "new metrics\n", "tables/a.csv": "new a\n", "tables/b.csv": "new b\n"}
EXCHANGE_STEPS = ["plan", "carry", "sync", "exchange", "remove-old"]
FALLBACK_STEPS = [*EXCHANGE_STEPS[:4], "move-old-aside", "move-new-in", "remove-old"]
AFTER_SWAP = {"remove-old"}


def _tree(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): p.read_text()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _make(folder: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text)


def _write_new(final: Path, files: dict[str, str] = NEW, **kw: object) -> None:
    with StagedDir(final, list(files), **kw) as stage:  # type: ignore[arg-type]
        _make(stage.path, files)


def _beside(final: Path) -> list[str]:
    return sorted(p.name for p in final.parent.iterdir() if p.name != final.name)


@pytest.fixture(params=["exchange", "fallback"])
def swap_mode(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    if request.param == "fallback":
        monkeypatch.setattr(atomic, "_exchange", lambda a, b: False)
    elif atomic._RENAMEAT2 is None:  # pragma: no cover - not Linux
        pytest.skip("renameat2 is not available here")
    return str(request.param)


def _steps(mode: str) -> list[str]:
    return EXCHANGE_STEPS if mode == "exchange" else FALLBACK_STEPS


def test_the_steps_listed_are_the_steps_taken(
    swap_mode: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    final = tmp_path / "out"
    _make(final, OLD)
    seen: list[str] = []
    monkeypatch.setattr(atomic, "_checkpoint", seen.append)
    _write_new(final, force=True)
    assert seen == _steps(swap_mode)
    assert _tree(final) == NEW


@pytest.mark.parametrize("fault", [OSError(5, "injected I/O error"), KeyboardInterrupt()])
@pytest.mark.parametrize("step", sorted(set(EXCHANGE_STEPS + FALLBACK_STEPS)))
def test_a_fault_at_any_step_leaves_the_old_folder_or_the_new_one(
    swap_mode: str,
    step: str,
    fault: BaseException,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    if step not in _steps(swap_mode):
        pytest.skip(f"no step {step!r} in the {swap_mode} swap")
    final = tmp_path / "out"
    _make(final, OLD)
    (final / "notes.txt").write_text("the user's own notes\n")  # not an output: carried over

    def inject(at: str) -> None:
        if at == step:
            raise fault

    monkeypatch.setattr(atomic, "_checkpoint", inject)
    if step in AFTER_SWAP and isinstance(fault, OSError):
        _write_new(final, force=True)  # committed: the failed clean-up is only reported
        assert "the previous version could not be removed" in capsys.readouterr().err
        assert _tree(final) == {**NEW, "notes.txt": "the user's own notes\n"}
    elif step in AFTER_SWAP:  # Ctrl-C after the swap: committed, so not a failure
        _write_new(final, force=True)
        err = capsys.readouterr().err
        assert "is complete; interrupted while the previous version was being removed" in err
        assert _tree(final) == {**NEW, "notes.txt": "the user's own notes\n"}
    else:
        with pytest.raises(type(fault)):
            _write_new(final, force=True)
        assert _tree(final) == {**OLD, "notes.txt": "the user's own notes\n"}
    monkeypatch.setattr(atomic, "_checkpoint", lambda at: None)
    clean_leftovers(final)
    assert _beside(final) == []  # no staging folder, no old copy, no lock file


def test_old_folder_is_put_back_when_a_swap_was_interrupted_between_its_renames(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # what a power cut between the two renames of the fallback leaves: no folder, an old copy
    final = tmp_path / "out"
    old = tmp_path / ".out.old-abcd1234"
    _make(old, OLD)
    staging = tmp_path / ".out.staging-wxyz9876"
    _make(staging, {"metrics.json": "half"})
    _write_new(final, {"report.md": "new\n"}, owns=["metrics.json", "tables"], force=True)
    err = capsys.readouterr().err
    assert "restored" in err
    assert ".out.staging-wxyz9876 (4 bytes), left by an interrupted run" in err
    assert _tree(final) == {"report.md": "new\n"}  # the old outputs it owns were dropped
    assert _beside(final) == []


def test_replay_force_into_a_report_folder_drops_the_old_report(tmp_path: Path) -> None:
    final = tmp_path / "run"
    _make(final, {"predictions.parquet": "old", "metrics.json": "old", "figures/a.png": "old"})
    (final / ".gitignore").write_text("*.parquet\n")
    owns = ["predictions.parquet", "metrics.json", "figures"]
    with pytest.raises(OutputExistsError, match=r"run/figures is an output of an earlier run"):
        _write_new(final, {"predictions.parquet": "new"}, owns=owns)
    assert _tree(final)["metrics.json"] == "old"  # refused before any work, nothing changed
    _write_new(final, {"predictions.parquet": "new"}, owns=owns, force=True)
    assert _tree(final) == {".gitignore": "*.parquet\n", "predictions.parquet": "new"}


def test_a_figure_not_rewritten_is_an_earlier_output(tmp_path: Path) -> None:
    final = tmp_path / "rep"
    _make(final, {"figures/a.png": "same", "figures/old.png": "gone"})
    with pytest.raises(OutputExistsError, match=r"figures/old\.png is an output of an earlier"):
        _write_new(final, {"figures/a.png": "same"})
    _write_new(final, {"figures/a.png": "same"}, force=True)
    assert _tree(final) == {"figures/a.png": "same"}


def test_identical_outputs_leave_the_folder_untouched(tmp_path: Path) -> None:
    final = tmp_path / "rep"
    _make(final, NEW)
    inode = final.stat().st_ino
    _write_new(final)
    assert final.stat().st_ino == inode  # not even swapped
    assert _beside(final) == []


def test_new_folder_keeps_the_old_folders_permissions(tmp_path: Path) -> None:
    final = tmp_path / "rep"
    _make(final, OLD)
    final.chmod(0o750)
    _write_new(final, force=True)
    assert stat.S_IMODE(final.stat().st_mode) == 0o750
    fresh = tmp_path / "fresh"
    _write_new(fresh)
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(fresh.stat().st_mode) == 0o777 & ~umask


def test_the_current_folder_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputExistsError, match="is the current folder"):
        _write_new(Path("."))
    with pytest.raises(OutputExistsError, match="is the current folder"):
        _write_new(tmp_path.parent)


def test_a_symbolic_link_is_followed_and_kept(tmp_path: Path) -> None:
    real = tmp_path / "real"
    _make(real, OLD)
    link = tmp_path / "link"
    link.symlink_to(real)
    _write_new(link, force=True)
    assert link.is_symlink()
    assert _tree(real) == NEW


def test_a_failed_write_names_the_final_path_not_the_staging_one(tmp_path: Path) -> None:
    final = tmp_path / "out"
    with pytest.raises(OSError, match="injected") as info, StagedDir(final, ["a.txt"]) as stage:
        raise OSError(28, "injected", str(stage.path / "a.txt"))
    assert info.value.filename == str(final / "a.txt")
    assert not final.exists()
    assert _beside(final) == []


def test_write_text_names_the_file_on_a_write_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left") as info:
        write_text(tmp_path / "m.json", "{}")
    assert info.value.filename == str(tmp_path / "m.json")
    assert list(tmp_path.iterdir()) == []  # no temporary file left


def test_a_file_into_a_missing_folder_names_the_file_not_a_temporary_one(tmp_path: Path) -> None:
    target = tmp_path / "missing" / "spec.toml"
    with pytest.raises(FileNotFoundError) as info:
        write_text(target, "x\n")
    assert info.value.filename == str(target)
    assert info.value.strerror == f"the folder {tmp_path / 'missing'} does not exist"
    with pytest.raises(FileNotFoundError) as info, atomic.staged_file(target):
        pass
    assert info.value.filename == str(target)
    assert list(tmp_path.iterdir()) == []


def test_a_file_onto_a_folder_names_the_file_not_a_temporary_one(tmp_path: Path) -> None:
    target = tmp_path / "spec.toml"
    target.mkdir()
    with pytest.raises(IsADirectoryError) as info:
        write_text(target, "x\n", force=True)
    assert info.value.filename == str(target)
    with pytest.raises(IsADirectoryError) as info, atomic.staged_file(target, force=True):
        pass
    assert info.value.filename == str(target)
    assert [p.name for p in tmp_path.iterdir()] == ["spec.toml"]  # no temporary file left
    assert list(target.iterdir()) == []


def test_the_run_folder_families_match_what_the_commands_write() -> None:
    from fnmatch import fnmatchcase

    from sentencing_cli.io.runfolder import REPLAY_OWNS, REPORT_OWNS, replay_outputs
    from sentencing_cli.report.render import report_outputs

    assert set(REPORT_OWNS) == {rel.split("/")[0] for rel in report_outputs()}
    for rel in replay_outputs(["proposed", "classical"]):
        assert any(fnmatchcase(rel, pattern) for pattern in REPLAY_OWNS), rel


def test_a_report_refuses_a_folder_swapped_while_it_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sentencing_cli.data.paths import sample_dir
    from sentencing_cli.engine.config import engine_configs
    from sentencing_cli.engine.state import EngineState
    from sentencing_cli.errors import DataError
    from sentencing_cli.io.runfolder import MANIFEST
    from sentencing_cli.pipeline.replay import replay_to_dir
    from sentencing_cli.report import render

    head = (sample_dir() / "cases.csv").read_text(encoding="utf-8").splitlines()[:31]
    cases = tmp_path / "cases.csv"
    cases.write_text("\n".join(head) + "\n", encoding="utf-8")
    run = tmp_path / "run"
    replay_to_dir(cases, run, engine_configs())
    render.compute(run)  # undisturbed: fine
    load = EngineState.load

    def swapped_meanwhile(path: Path) -> EngineState:  # another replay finishes into run/
        doc = json.loads((run / MANIFEST).read_text())
        doc["finished_at"] = "later"
        (run / MANIFEST).write_text(json.dumps(doc))
        return load(path)

    monkeypatch.setattr(EngineState, "load", staticmethod(swapped_meanwhile))
    with pytest.raises(DataError, match="rewritten by another command while the report read it"):
        render.compute(run)


def test_an_unstaged_replay_creates_its_folder(tmp_path: Path) -> None:
    # staged=False (for a caller that stages itself) into a folder that does not exist yet: the
    # writers used to fail on the missing folder (FileNotFoundError on references.parquet)
    from sentencing_cli.engine.config import EngineConfig
    from sentencing_cli.pipeline.replay import replay_to_dir

    cases = tmp_path / "c.csv"
    cases.write_text(
        "case_id,judgment_date,sentence_months,sentence_type\n"
        "a,2020-01-02,12,fixed_term\nb,2020-01-03,8,fixed_term\n",
        encoding="utf-8",
    )
    out = tmp_path / "deep" / "run"
    replay_to_dir(cases, out, {"proposed": EngineConfig()}, staged=False)
    assert {p.name for p in out.iterdir()} == {
        "manifest.json", "predictions.parquet", "references.parquet", "state_proposed.json",
    }  # fmt: skip


def _fsync_recorder(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Record the path of every file ``os.fsync`` flushes (then flush it)."""
    seen: list[str] = []
    real = os.fsync

    def record(fd: int) -> None:
        seen.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(os, "fsync", record)
    return seen


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd")
def test_a_staged_file_is_flushed_once_by_the_commit_and_a_plain_one_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen = _fsync_recorder(monkeypatch)
    final = tmp_path / "out"
    with StagedDir(final, ["m.json", "tables/a.csv"]) as stage:
        (stage.path / "tables").mkdir()
        write_text(stage.path / "m.json", "{}\n")
        write_text(stage.path / "tables" / "a.csv", "x\n")
        assert seen == []  # not while it is staged: the commit flushes the folder
        staging = Path(os.path.realpath(stage.path))
    flushed = sorted(Path(p).relative_to(staging).as_posix() for p in seen)
    assert flushed == ["m.json", "tables/a.csv"]  # each once, before the swap
    assert _tree(final) == {"m.json": "{}\n", "tables/a.csv": "x\n"}
    seen.clear()
    write_text(tmp_path / "plain.txt", "y\n")  # outside any staging folder: flushed at once
    assert len(seen) == 1
    assert Path(seen[0]).name.startswith(".plain.txt.")  # (the temporary file, before rename)
    assert not atomic._STAGING  # the block has ended


def test_a_full_disk_found_by_the_commit_names_the_final_file_and_changes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    final = tmp_path / "out"
    _make(final, OLD)

    def full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    def write_new() -> None:
        with StagedDir(final, list(NEW), force=True) as stage:
            for rel, text in NEW.items():
                (stage.path / rel).parent.mkdir(parents=True, exist_ok=True)
                write_text(stage.path / rel, text)
            monkeypatch.setattr(os, "fsync", full)  # (a delayed write failing at the flush)

    with pytest.raises(OSError, match="No space left") as info:
        write_new()
    assert info.value.filename is not None
    assert Path(info.value.filename).parent in (final, final / "tables")
    assert Path(info.value.filename).relative_to(final).as_posix() in NEW
    monkeypatch.undo()
    assert _tree(final) == OLD  # the old folder, untouched
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out.staging")] == []
