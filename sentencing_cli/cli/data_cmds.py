"""Data commands: ``sentencing validate`` and ``sentencing sample``.

The library is imported inside each command, so that ``--help`` loads none of it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from sentencing_cli.cli._app import app, handle_errors
from sentencing_cli.cli.options import AsJson, Cases, Encoding, Force

VALIDATE_HELP = (
    "Check a case table against the schema; exit code 1 if it has errors.\n\n"
    "Every problem is one line `file:line:column: message` (line `header` for the header or the"
    " file as a whole). Warnings, such as a sentence below its tier's floor, do not fail.\n\n"
    "Example: sentencing validate cases.csv --features my-headers.toml --max-problems 20"
)
SAMPLE_HELP = (
    "Write a synthetic case table (three-stage sentencing mechanism) with its oracle mean.\n\n"
    "The same seed gives byte-identical output; see data/schema/README.md for every default.\n\n"
    "Example: sentencing sample --n 87588 --seed 0 --out cases.parquet"
)


@app.command("validate", help=VALIDATE_HELP)
@handle_errors
def validate_cmd(
    cases: Cases,
    *,
    features: Annotated[
        Path | None,
        typer.Option(
            "--features", help="TOML feature spec (column mapping, bounds); default bundled."
        ),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print a machine-readable JSON report.")
    ] = False,
    max_problems: Annotated[
        int, typer.Option("--max-problems", min=0, help="Show at most this many problems.")
    ] = 20,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="Print nothing; the exit code tells.")
    ] = False,
    encoding: Encoding = None,
) -> None:
    """``sentencing validate``: see :data:`VALIDATE_HELP`."""
    from sentencing_cli.data.features import load_feature_spec, with_encoding
    from sentencing_cli.data.validate import validate_cases
    from sentencing_cli.io.progress import command_progress

    spec = with_encoding(load_feature_spec(features), encoding)
    for note in getattr(spec, "notes", ()):  # what a partial spec leaves to its defaults
        typer.echo(f"warning: {note}", err=True)
    with command_progress(not quiet and not as_json):
        if getattr(spec, "profile", "") == "generic":  # any table (docs/tables.md)
            from sentencing_cli.data.generic import validate_generic

            report = validate_generic(cases, spec, limit=max(max_problems, 1000))
        else:
            report = validate_cases(cases, spec, limit=max(max_problems, 1000))
    if quiet and not as_json:
        pass
    elif as_json:
        typer.echo(json.dumps(report.to_dict(max_problems), ensure_ascii=False, indent=2))
    else:
        typer.echo(report.format(max_problems))
    if not report.ok:
        raise typer.Exit(code=1)


@app.command("sample", help=SAMPLE_HELP)
@handle_errors
def sample_cmd(
    *,
    n: Annotated[int, typer.Option("--n", min=1, help="Number of cases.")] = 5000,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed.")] = 0,
    out: Annotated[Path, typer.Option("--out", help="Output file: .csv or .parquet.")] = Path(
        "cases.csv"
    ),
    force: Force = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing on success.")] = False,
    as_json: AsJson = False,
) -> None:
    """``sentencing sample``: see :data:`SAMPLE_HELP`."""
    from sentencing_cli.data.generator import write_sample  # numpy, Arrow: only when needed

    result = write_sample(out, n, seed, force=force)
    if as_json:
        summary = {"out": str(result.path), "n_rows": result.n_rows, "sha256": result.sha256}
        typer.echo(json.dumps(summary, indent=2, sort_keys=True))
    elif not quiet:
        typer.echo(
            f"wrote {result.n_rows} case{'s' if result.n_rows != 1 else ''} to {result.path}"
            f" in {result.seconds:.2f} s"
            f" (sha256 {result.sha256})"
        )
