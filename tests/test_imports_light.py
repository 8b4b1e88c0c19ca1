"""Import weight: reading and validating a table never loads numba or matplotlib, replaying never
loads matplotlib (``sentencing validate`` and ``replay`` start in a fraction of a second more).

Each check runs in a fresh interpreter, so that modules imported by other tests do not count.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import pytest


def _loaded(module: str, heavy: tuple[str, ...]) -> list[str]:
    code = (
        f"import json, sys, {module}; "
        f"print(json.dumps([m for m in {list(heavy)!r} if m in sys.modules]))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


@pytest.mark.parametrize(
    "module",
    ["sentencing_cli", "sentencing_cli.data.validate", "sentencing_cli.data.stream"],
)
def test_reading_and_validating_load_neither_numba_nor_matplotlib(module: str) -> None:
    assert _loaded(module, ("numba", "matplotlib")) == []


def test_replaying_does_not_load_matplotlib() -> None:
    names = ("sentencing_cli.pipeline.replay", "sentencing_cli.pipeline.replaying")
    module = next(n for n in names if importlib.util.find_spec(n) is not None)
    assert _loaded(module, ("matplotlib",)) == []
    assert _loaded("sentencing_cli.report.render", ("matplotlib",)) == []
