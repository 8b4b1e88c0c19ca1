"""One writer per output, with real processes: the lock, SIGTERM, SIGKILL leftovers, a full disk.

A ``sitecustomize`` module (on ``PYTHONPATH`` of the child only) makes the child replay stop
after its first batch of predictions and wait, after touching a marker file: the test then acts
while the child certainly holds the lock and its staging folder. No sleeps decide an outcome;
the test only waits for the marker or for the child to exit.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sentencing_cli.data.paths import sample_dir
from sentencing_cli.errors import OutputLockedError
from sentencing_cli.io.atomic import output_lock

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals and flock")

HOOK = """
import os, pathlib, time
marker = os.environ.get("SENTENCING_TEST_PAUSE")
if marker:
    from sentencing_cli.pipeline import replay
    _write = replay.PredictionWriter.write
    def write(self, batch, preds):
        _write(self, batch, preds)
        pathlib.Path(marker).write_text(str(os.getpid()))
        while True:
            time.sleep(0.02)
    replay.PredictionWriter.write = write
"""


@pytest.fixture
def cases(tmp_path: Path) -> Path:
    lines = (sample_dir() / "cases.csv").read_text(encoding="utf-8").splitlines()[:201]
    path = tmp_path / "cases.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def hook_dir(tmp_path: Path) -> Path:
    d = tmp_path / "hook"
    d.mkdir()
    (d / "sitecustomize.py").write_text(HOOK)
    return d


def _cli(*args: str | Path) -> list[str]:
    return [sys.executable, "-m", "sentencing_cli", *map(str, args)]


def _paused(args: list[str], hook_dir: Path, marker: Path) -> subprocess.Popen[str]:
    """Start a command that pauses (holding its lock and staging folder) after one batch."""
    env = dict(os.environ, PYTHONPATH=str(hook_dir), SENTENCING_TEST_PAUSE=str(marker))
    proc = subprocess.Popen(
        args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    while not marker.exists():
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"the paused command exited early ({proc.returncode}): {err}")
        time.sleep(0.02)
    return proc


def _run(*args: str | Path, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(_cli(*args), capture_output=True, text=True, timeout=300, **kw)  # type: ignore[call-overload]


def _beside(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def test_a_second_writer_is_refused_while_the_first_runs(
    cases: Path, tmp_path: Path, hook_dir: Path
) -> None:
    out = tmp_path / "run"
    first = _paused(
        _cli("replay", cases, "--out", out, "--batch-size", "50", "-q"),
        hook_dir,
        tmp_path / "m",
    )
    try:
        lock = json.loads((tmp_path / ".run.lock").read_text())
        assert lock["pid"] == first.pid
        assert lock["host"] == socket.gethostname()
        second = _run("replay", cases, "--out", out, "--force", "-q")
        assert second.returncode == 1
        lines = second.stderr.splitlines()
        assert len(lines) == 1
        assert lines[0].startswith(f"error: {out} is being written by another command (pid")
        assert f"pid {first.pid} on {socket.gethostname()}" in lines[0]
        assert not out.exists()  # the second wrote nothing
    finally:
        first.terminate()
        first.communicate(timeout=60)
    assert first.returncode == 143


def test_sigterm_cleans_up_like_ctrl_c(cases: Path, tmp_path: Path, hook_dir: Path) -> None:
    out = tmp_path / "run"
    proc = _paused(
        _cli("replay", cases, "--out", out, "--batch-size", "50"), hook_dir, tmp_path / "m"
    )
    left = _beside(out)
    assert ".run.lock" in left
    assert any(n.startswith(".run.staging-") for n in left)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143
    assert err.splitlines()[-1] == "error: terminated; outputs written so far are intact"
    assert "Traceback" not in err
    assert _beside(out) == []  # staging folder and lock removed
    assert not out.exists()


def test_after_sigkill_the_next_command_removes_the_leftovers_and_says_so(
    cases: Path, tmp_path: Path, hook_dir: Path
) -> None:
    out = tmp_path / "run"
    proc = _paused(
        _cli("replay", cases, "--out", out, "--batch-size", "50"), hook_dir, tmp_path / "m"
    )
    proc.kill()
    proc.communicate(timeout=60)
    left = _beside(out)
    assert ".run.lock" in left
    staging = [n for n in left if n.startswith(".run.staging-")]
    assert len(staging) == 1
    size = sum(p.stat().st_size for p in (tmp_path / staging[0]).rglob("*") if p.is_file())
    assert size > 0
    again = _run("replay", cases, "--out", out, "-q")
    assert again.returncode == 0, again.stderr
    notes = again.stderr.splitlines()
    assert any(n.startswith("note: removed a stale lock") for n in notes), notes
    shown = f"{size} bytes" if size < 1000 else f"{size / 1000:.1f} kB"  # (size < 1 MB here)
    assert f"note: removed {tmp_path / staging[0]} ({shown}), left by an interrupted run" in notes
    assert _beside(out) == []
    assert (out / "predictions.parquet").is_file()


def test_a_lock_of_a_dead_process_is_stale(tmp_path: Path) -> None:
    target = tmp_path / "model.json"
    code = (
        "import os, sys; from sentencing_cli.io.atomic import output_lock\n"
        f"with output_lock({str(target)!r}): os._exit(0)\n"  # dies holding the lock
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    assert (tmp_path / ".model.json.lock").exists()
    with output_lock(target):  # taken over: the owner is gone
        pass
    assert list(tmp_path.iterdir()) == []


def test_a_lock_from_another_host_is_respected(tmp_path: Path) -> None:
    lock = tmp_path / ".out.lock"
    lock.write_text(json.dumps({"pid": 1, "host": "elsewhere.example", "started_at": "t"}))
    with (
        pytest.raises(OutputLockedError, match=r"pid 1 on elsewhere\.example since t"),
        output_lock(tmp_path / "out"),
    ):
        pass
    assert lock.exists()


def test_a_file_size_limit_gives_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    big = tmp_path / "cases.csv"
    big.write_bytes((sample_dir() / "cases.csv").read_bytes())
    out = tmp_path / "run"

    def limit() -> None:  # 64 kB per file: predictions.parquet of 5,000 cases is larger
        resource.setrlimit(resource.RLIMIT_FSIZE, (64_000, 64_000))

    res = subprocess.run(
        _cli("replay", big, "--out", out, "-q"),
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=limit,
    )
    assert res.returncode == 1
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0] == f"error: {out / 'predictions.parquet'}: File too large"
    assert not out.exists()
    assert _beside(out) == []
