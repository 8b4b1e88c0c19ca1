"""Where the bundled files live: the schema, the default feature spec and the sample table.

In a source checkout they are in the top-level ``data/`` folder; in an installed wheel the same
folder is shipped as ``sentencing_cli/_data`` (see ``pyproject.toml``).
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent.parent  # sentencing_cli/


def data_dir() -> Path:
    """The folder holding ``schema/`` and ``sample/``.

    >>> (data_dir() / "schema").is_dir()
    True
    """
    installed = _PACKAGE / "_data"
    if installed.is_dir():
        return installed
    return _PACKAGE.parent / "data"


def schema_dir() -> Path:
    """``data/schema``: the case-table schema and the default feature spec."""
    return data_dir() / "schema"


def sample_dir() -> Path:
    """``data/sample``: the bundled synthetic sample."""
    return data_dir() / "sample"
