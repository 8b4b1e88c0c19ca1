"""How the ``sentencing`` process ends: at once (``os._exit``) once a command is done, with the
exit status, the output and the ``atexit`` handlers of an ordinary exit.

Each case runs the command line in a fresh interpreter and compares it with the ordinary exit
(``SENTENCING_ORDINARY_EXIT=1``), byte for byte.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import write_csv

PRELUDE = """
import atexit, sys, threading, time
from pathlib import Path

marker = Path(sys.argv[1])
atexit.register(lambda: marker.write_text("atexit ran"))


class TornDown:  # says so when the interpreter frees the module's objects
    def __del__(self):
        sys.stderr.write("torn down\\n")


keep = TornDown()
sys.stdout.write("written before the command\\n")  # buffered: a pipe
if sys.argv[2] == "thread":  # a thread still running when the command is done, however
    def late():  # slow the machine: it ends only once the interpreter is shutting down
        while threading.main_thread().is_alive():
            time.sleep(0.01)
        Path(str(marker) + ".thread").write_text("joined")

    threading.Thread(target=late).start()
sys.argv = ["sentencing", *sys.argv[3:]]
from sentencing_cli.cli import main

main()
"""


def _run(tmp_path: Path, argv: list[str], *, ordinary: bool, thread: bool = False) -> tuple:
    marker = tmp_path / ("ordinary" if ordinary else "fast")
    drop = ("SENTENCING_ORDINARY_EXIT", "PYTHONUNBUFFERED")  # (buffered streams, as by default)
    env = {k: v for k, v in os.environ.items() if k not in drop}
    if ordinary:
        env["SENTENCING_ORDINARY_EXIT"] = "1"
    done = subprocess.run(
        [sys.executable, "-c", PRELUDE, str(marker), "thread" if thread else "-", *argv],
        capture_output=True,
        env=env,
        cwd=tmp_path,
    )
    ran = marker.read_text() if marker.exists() else None
    joined = Path(str(marker) + ".thread").exists()
    return done.returncode, done.stdout, done.stderr, ran, joined


@pytest.fixture
def bad_table(tmp_path: Path) -> Path:
    rows = [f"c{i},2020-01-0{1 + i % 9},oops,{i % 3},0" for i in range(300)]  # 300 bad cells
    return write_csv(
        tmp_path / "bad.csv",
        rows,
        header="case_id,judgment_date,sentence_months,victims_minor,victims_dead",
    )


@pytest.mark.parametrize(
    ("argv", "status"),
    [
        (["--version"], 0),
        (["--no-such-option"], 2),
        (["validate", "{bad}"], 1),
        (["validate", "{bad}", "--json"], 1),
    ],
)
def test_a_finished_command_leaves_at_once_with_the_same_status_and_output(
    tmp_path: Path, bad_table: Path, argv: list[str], status: int
) -> None:
    argv = [a.format(bad=bad_table) for a in argv]
    fast = _run(tmp_path, argv, ordinary=False)
    ordinary = _run(tmp_path, argv, ordinary=True)
    assert fast[0] == ordinary[0] == status
    assert fast[1] == ordinary[1]  # every byte of standard output, flushed
    assert fast[2] + b"torn down\n" == ordinary[2]  # and of standard error; no teardown
    assert fast[3] == ordinary[3] == "atexit ran"


def test_a_thread_still_running_gets_the_ordinary_exit(tmp_path: Path) -> None:
    status, _out, err, ran, joined = _run(tmp_path, ["--version"], ordinary=False, thread=True)
    assert status == 0
    assert joined  # the thread was waited for, not killed
    assert ran == "atexit ran"
    assert err.endswith(b"torn down\n")
