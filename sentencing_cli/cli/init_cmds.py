"""``sentencing init``: write a commented starter spec (generic profile) for any table.

The command parses its options and calls one library function,
:func:`sentencing_cli.data.infer.starter_spec`; the library is imported inside the command, so that
``--help`` loads none of it.
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Annotated

import typer

from sentencing_cli.cli._app import app, handle_errors
from sentencing_cli.cli.options import Cases, Encoding, Force, Quiet

__all__ = ["init_cmd"]

INIT_HELP = (
    "Write a starter feature spec (generic profile) for any table, a comment on every line.\n\n"
    "Each column gets an inferred type and a guessed role (id, date, numeric, flag, categorical;"
    " free text and near-unique columns are left out with the reason); standardisation is on and"
    " bounds from the target's observed range are left commented out. Read it, then run it.\n\n"
    "Example: sentencing init custody.csv --target days_held --out custody.toml"
    " && sentencing run custody.csv --features custody.toml"
)


@app.command("init", help=INIT_HELP)
@handle_errors
def init_cmd(
    cases: Cases,
    *,
    target: Annotated[str, typer.Option("--target", help="The numeric column to predict.")],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Spec file to write, its folder created if missing (default: print it on"
            " standard output).",
        ),
    ] = None,
    encoding: Encoding = None,
    force: Force = False,
    quiet: Quiet = False,
) -> None:
    """``sentencing init``: see :data:`INIT_HELP`."""
    from sentencing_cli.data.infer import starter_spec
    from sentencing_cli.io.atomic import output_lock, write_text

    text = starter_spec(cases, target, encoding=encoding)
    if out is None:
        typer.echo(text, nl=False)
        return
    with output_lock(out):  # (creates a missing folder, as `fit --out` and `sample --out` do)
        write_text(out, text, force=force)
    if quiet:
        return
    typer.echo(f"wrote a starter spec for {cases.name} -> {out}; read it, then:")
    typer.echo(f"  sentencing run {shlex.quote(str(cases))} --features {shlex.quote(str(out))}")
    import tomllib

    missing = tomllib.loads(text).get("source", {}).get("missing", [])
    if missing:
        cells = " or ".join(repr(m) for m in missing)
        typer.echo(f"  cells written {cells} are read as empty, in every column ([source] missing)")
