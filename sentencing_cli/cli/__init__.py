"""The ``sentencing`` command line: a thin layer over the library.

Each command parses its options, calls one library function and turns a
:class:`~sentencing_cli.errors.SentencingError` into one line on standard error and a non-zero exit
code. ``--debug`` (before the command) shows the traceback instead.

Commands live in one module per group and register themselves on :data:`app` here.
"""

from __future__ import annotations

from sentencing_cli.cli._app import app, main

__all__ = ["app", "main"]
