"""Replay commands: ``sentencing replay``, ``fit``, ``report`` and ``run``.

Each command parses its options, calls one library function (:mod:`sentencing_cli.pipeline`,
:mod:`sentencing_cli.report.render`) and prints a short summary (``--json`` for a machine-readable
one). The library is imported inside each command, so that ``--help`` loads none of it. Defaults
are the paper's sentencing configuration (:mod:`sentencing_cli.engine.presets`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from sentencing_cli.cli._app import app, handle_errors
from sentencing_cli.cli.options import (
    DEFAULT_BATCH_SIZE,
    AsJson,
    BatchSize,
    Cases,
    Encoding,
    EngineOptions,
    Features,
    Force,
    Quiet,
    References,
    engine_options,
    progress_on,
)

__all__ = ["fit_cmd", "predict_cmd", "replay_cmd", "report_cmd", "run_cmd"]


def _rows_line(rows: dict[str, Any]) -> str:
    not_learned = rows.get("not_learned_from", {})
    reasons = ", ".join(f"{k} {v:,}" for k, v in not_learned.items())
    tail = f" (not learned from: {reasons})" if reasons else ""
    n, learned = rows["replayed"], rows["learned_from"]
    return f"replayed {n:,} case{'s' if n != 1 else ''}, learned from {learned:,}{tail}"


def _criterion_line(metrics: dict[str, Any]) -> str:
    parts = []
    for name, m in metrics["algorithms"].items():
        c = m.get("criterion")
        parts.append(f"{name} {c:.4f}" if c is not None else f"{name} -")
    return "criterion (1/T) sum |y - y_hat| / y: " + ", ".join(parts)


def _warn(manifest: dict[str, Any]) -> None:
    """The replay's "no silent defaults" warnings, one ``warning:`` line each on stderr."""
    for message in manifest.get("warnings", []):
        typer.echo(f"warning: {message}", err=True)


def _emit(as_json: bool, quiet: bool, summary: dict[str, Any], lines: list[str]) -> None:
    if as_json:
        typer.echo(json.dumps(summary, indent=2, sort_keys=True, ensure_ascii=False))
    elif not quiet:
        for line in lines:
            typer.echo(line)


@app.command("replay")
@handle_errors
@engine_options
def replay_cmd(
    cases: Cases,
    *,
    out: Annotated[Path, typer.Option("--out", help="Output folder (created if missing).")],
    features: Features = None,
    encoding: Encoding = None,
    engine: EngineOptions,
    references: References = True,
    batch_size: BatchSize = DEFAULT_BATCH_SIZE,
    force: Force = False,
    quiet: Quiet = False,
    as_json: AsJson = False,
) -> None:
    """Replay cases in judgment-date order through each algorithm: predict, then learn.

    Writes DIR/predictions.parquet (one row per case, predicted before learning from it),
    DIR/state_<algorithm>.json and DIR/manifest.json.

    Example: sentencing replay cases.parquet --out runs/cases
    """
    from sentencing_cli.io.progress import command_progress  # (rich.progress: not for --help)
    from sentencing_cli.pipeline.replay import replay_to_dir

    with command_progress(progress_on(quiet, as_json)):
        manifest = replay_to_dir(
            cases,
            out,
            engine.configs(),
            features=features,
            batch_size=batch_size,
            force=force,
            show_progress=progress_on(quiet, as_json),
            encoding=encoding,
            references=references,
        )
    _warn(manifest)
    summary = {"out": str(out), "rows": manifest["rows"], "final_state": manifest["final_state"]}
    _emit(as_json, quiet, summary, [f"{_rows_line(manifest['rows'])} -> {out}"])


@app.command("fit")
@handle_errors
@engine_options
def fit_cmd(
    cases: Cases,
    *,
    out: Annotated[Path, typer.Option("--out", help="Model file to write (JSON).")],
    resume: Annotated[
        Path | None,
        typer.Option("--resume", help="Continue from this model file (from an earlier fit)."),
    ] = None,
    allow_older: Annotated[
        bool,
        typer.Option(
            "--allow-older", help="With --resume, accept cases dated before the model's last case."
        ),
    ] = False,
    features: Features = None,
    encoding: Encoding = None,
    engine: EngineOptions,
    batch_size: BatchSize = DEFAULT_BATCH_SIZE,
    force: Force = False,
    quiet: Quiet = False,
    as_json: AsJson = False,
) -> None:
    """Fit the algorithms on a table without per-case output and save their states.

    With --resume, continue an earlier fit on newer cases (with the model file's options);
    two resumed parts give exactly the states of one pass.

    Example: sentencing fit cases-2023.csv --resume model.json --out model-2023.json
    """
    from sentencing_cli.errors import ConfigError
    from sentencing_cli.pipeline.fit import fit

    if resume is not None and engine.given():
        raise ConfigError(
            "--resume continues the model file's own configuration;"
            " drop --model, --algorithms and the hyper-parameter options"
        )
    from sentencing_cli.io.progress import command_progress  # (rich.progress: not for --help)

    with command_progress(progress_on(quiet, as_json)):
        summary = fit(
            cases,
            out,
            None if resume is not None else engine.configs(),
            resume=resume,
            features=features,
            allow_older=allow_older,
            batch_size=batch_size,
            force=force,
            show_progress=progress_on(quiet, as_json),
            encoding=encoding,
        )
    ks = ", ".join(f"{a} k = {s['k']:,}" for a, s in summary["algorithms"].items())
    _emit(as_json, quiet, summary, [f"{_rows_line(summary['rows'])}; {ks} -> {out}"])


@app.command("report")
@handle_errors
def report_cmd(
    replay_dir: Annotated[Path, typer.Argument(help="A folder written by `sentencing replay`.")],
    *,
    out: Annotated[
        Path | None, typer.Option("--out", help="Report folder (default: the replay folder).")
    ] = None,
    force: Force = False,
    quiet: Quiet = False,
    as_json: AsJson = False,
) -> None:
    """Write metrics.json, figures, tables, report.md and report.html for a replay folder.

    Example: sentencing report runs/cases --out reports/cases
    """
    from sentencing_cli.io.progress import command_progress  # (rich.progress: not for --help)
    from sentencing_cli.report.figure_pool import figure_pool

    with command_progress(progress_on(quiet, as_json)), figure_pool():  # (as in `run`)
        from sentencing_cli.report.render import write_report

        metrics = write_report(replay_dir, out, force=force)
    target = out or replay_dir
    summary = {"out": str(target), "algorithms": metrics["algorithms"], "counts": metrics["counts"]}
    _emit(as_json, quiet, summary, [_criterion_line(metrics), f"report -> {target}"])


@app.command("run")
@handle_errors
@engine_options
def run_cmd(
    cases: Annotated[
        Path | None,
        typer.Argument(help="Case table (default: the bundled sample, data/sample/cases.csv)."),
    ] = None,
    *,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder (default: reports/<input name>/)."),
    ] = None,
    features: Features = None,
    encoding: Encoding = None,
    engine: EngineOptions,
    references: References = True,
    batch_size: BatchSize = DEFAULT_BATCH_SIZE,
    force: Force = False,
    quiet: Quiet = False,
    as_json: AsJson = False,
) -> None:
    """Replay plus report in one go, with the paper's defaults (the main job).

    Without CASES, runs on the bundled 5,000-case synthetic sample into reports/sample/.

    Example: sentencing run            (then open reports/sample/report.html)
    """
    # the report's figure workers start first: they import Matplotlib while this process
    # imports the pipeline (numba) and replays
    from sentencing_cli.io.progress import command_progress  # (rich.progress: not for --help)
    from sentencing_cli.report.figure_pool import figure_pool

    with command_progress(progress_on(quiet, as_json)), figure_pool():
        from sentencing_cli.pipeline.run import run

        result = run(
            cases,
            out,
            engine.configs(),
            features=features,
            batch_size=batch_size,
            force=force,
            show_progress=progress_on(quiet, as_json),
            encoding=encoding,
            references=references,
        )
    _warn(result["manifest"])
    target, rows, metrics = result["out"], result["manifest"]["rows"], result["metrics"]
    summary = {"out": str(target), "rows": rows, "algorithms": metrics["algorithms"]}
    lines = [_rows_line(rows), _criterion_line(metrics), f"report -> {target / 'report.html'}"]
    _emit(as_json, quiet, summary, lines)


@app.command("predict")
@handle_errors
def predict_cmd(
    model: Annotated[
        Path,
        typer.Argument(
            help="A model file from `sentencing fit`, a replay's state_<algorithm>.json, or a"
            " replay folder."
        ),
    ],
    cases: Cases,
    *,
    out: Annotated[Path, typer.Option("--out", help="Predictions to write: .parquet or .csv.")],
    interval: Annotated[
        float | None,
        typer.Option(
            "--interval",
            help="Add the central interval of this probability (e.g. 0.8) of the saturated"
            " model's predictive distribution clip(phi'theta + sigma Z, L, U).",
        ),
    ] = None,
    features: Annotated[
        Path | None,
        typer.Option(
            "--features", help="TOML feature spec (default: the one saved with the model)."
        ),
    ] = None,
    encoding: Encoding = None,
    batch_size: BatchSize = DEFAULT_BATCH_SIZE,
    force: Force = False,
    quiet: Quiet = False,
    as_json: AsJson = False,
) -> None:
    """Predict new cases with a fitted model, without learning from them.

    Uses the model's own featuriser (vocabulary, bounds, offset); every case is predicted from
    the same coefficients. CASES need no sentence columns.

    Example: sentencing predict model.json new-cases.csv --out predictions.parquet --interval 0.8
    """
    from sentencing_cli.io.progress import command_progress  # (rich.progress: not for --help)
    from sentencing_cli.pipeline.predict import predict_cases

    with command_progress(progress_on(quiet, as_json)):
        summary = predict_cases(
            model,
            cases,
            out,
            interval=interval,
            features=features,
            batch_size=batch_size,
            force=force,
            show_progress=progress_on(quiet, as_json),
            encoding=encoding,
        )
    _emit(as_json, quiet, summary, _predict_lines(summary, out))


def _predict_lines(summary: dict[str, Any], out: Path) -> list[str]:
    """What ``predict`` prints of its summary (singular for one case, level)."""
    n = summary["predicted"]
    with_algs = ", ".join(summary["algorithms"])
    lines = [f"predicted {n:,} case{'s' if n != 1 else ''} with {with_algs}"]
    for column, levels in summary["unseen_levels"].items():
        shown = ", ".join(levels[:5]) + (", ..." if len(levels) > 5 else "")
        level = "level" if len(levels) == 1 else "levels"
        lines.append(f"note: {len(levels)} {column} {level} the fit never met: {shown}")
    if old := summary["not_after_model"]:
        are, them = ("case is", "it") if old == 1 else ("cases are", "them")
        lines.append(
            f"note: {old:,} {are} dated on or before the model's last"
            f" case ({summary['model_last_judgment_date']}): the fit may have learned from {them}"
        )
    lines.append(f"-> {out}")
    return lines
