"""Import weight: reading and validating a table never loads numba or matplotlib, replaying never
loads matplotlib (``sentencing validate`` and ``replay`` start in a fraction of a second more).

Each check runs in a fresh interpreter, so that modules imported by other tests do not count.
"""

from __future__ import annotations

import importlib.util
import json
import os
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


def _loaded_by_help(argv: list[str], heavy: tuple[str, ...]) -> list[str]:
    """The heavy modules in ``sys.modules`` after the CLI printed ``argv``'s help."""
    code = (
        "import contextlib, io, json, sys\n"
        f"sys.argv = ['sentencing', *{argv!r}]\n"
        "from sentencing_cli.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main()\n"
        f"print(json.dumps([m for m in {list(heavy)!r} if m in sys.modules]))\n"
    )
    env = {**os.environ, "SENTENCING_ORDINARY_EXIT": "1"}  # (main() returns, to print the list)
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    return json.loads(done.stdout)


@pytest.mark.parametrize("argv", [["--help"], ["validate", "--help"], ["replay", "--help"]])
def test_help_loads_no_engine_no_figures_no_progress_bar(argv: list[str]) -> None:
    # rich.progress is for a command that runs; pandas, pyarrow, numba and matplotlib for one
    # that reads a table or draws
    heavy = ("numba", "matplotlib", "pandas", "pyarrow", "rich.progress")
    assert _loaded_by_help(argv, heavy) == []


def test_help_does_not_build_typers_pydantic_coercion() -> None:
    # typer coerces a parameter through pydantic unless its value is a plain bool; the root's
    # --help left out of `sentencing validate --help` used to be None (cli/_app.py)
    bare = subprocess.run(
        [sys.executable, "-c", "import sys, typer; print('pydantic' in sys.modules)"],
        capture_output=True,
        text=True,
        check=True,
    )
    if bare.stdout.strip() == "True":
        pytest.skip("this typer imports pydantic on `import typer`")
    assert _loaded_by_help(["validate", "--help"], ("pydantic",)) == []
