"""Replay commands: ``sentencing replay``, ``fit``, ``report`` and ``run``.

Each command parses its options, calls one library function
(:mod:`sentencing_cli.pipeline.replaying`,
:mod:`sentencing_cli.report.render`) and prints a short summary (``--json`` for a machine-readable
one).
Defaults are the paper's sentencing configuration (Liu, Zheng, Liu and Guo, Section 4.1).
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer

from sentencing_cli.cli._app import app, handle_errors
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.errors import TheoremWarning
from sentencing_cli.io.atomic import StagedDir
from sentencing_cli.pipeline.replaying import (
    DEFAULT_BATCH_SIZE,
    DEFAULTS,
    engine_configs,
    fit,
    parse_algorithms,
    replay_outputs,
    replay_to_dir,
)

# ------------------------------------------------------------------------------ shared options
Cases = Annotated[Path, typer.Argument(help="Case table: .csv, .parquet or .jsonl.")]
Features = Annotated[
    Path | None,
    typer.Option("--features", help="TOML feature spec (default: the bundled one)."),
]
Model = Annotated[
    str | None,
    typer.Option(
        "--model",
        help="Predictor: saturated, linear, logistic, tanh, relu. (default: saturated)",
        show_default=False,
    ),
]
Loss = Annotated[
    str | None,
    typer.Option(
        "--loss",
        help=(
            "Loss: squared (dL/dx = 2(x - y)), absolute, huber, quantile, cross_entropy (logistic"
            " model), squared_hinge. (default: squared)"
        ),
        show_default=False,
    ),
]
HuberDelta = Annotated[
    float | None, typer.Option("--huber-delta", help="Huber loss threshold. (default: 1)")
]
QuantileTau = Annotated[
    float | None,
    typer.Option("--quantile-tau", help="Quantile (pinball) loss level. (default: 0.5)"),
]
Algorithms = Annotated[
    str | None,
    typer.Option(
        "--algorithms",
        help="Comma-separated step-size rules to run side by side. (default: proposed,classical)",
        show_default=False,
    ),
]


def _num(flag: str, what: str) -> Any:
    return Annotated[
        float | None,
        typer.Option(flag, help=f"{what} (default: {DEFAULTS[flag[2:].replace('-', '_')]:g})"),
    ]


Mu = _num("--mu", "Step-size scalar mu.")
Beta1 = _num("--beta1", "Proposed rule: exponent b1 of r_k.")
Beta2 = _num("--beta2", "Proposed rule: exponent b2 of log r_k.")
Beta3 = _num("--beta3", "Proposed rule: r_0 = b3.")
R0 = _num("--r0", "Classical rule: r_0.")
NoiseSd = _num("--noise-sd", "Saturated model: noise standard deviation sigma (months).")
Theta0 = _num("--theta0", "Initial value of every coefficient.")
Force = Annotated[bool, typer.Option("--force", help="Overwrite existing outputs.")]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar, no summary.")]
AsJson = Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")]
BatchSize = Annotated[
    int,
    typer.Option("--batch-size", min=1, help="Cases per record batch (memory vs overhead)."),
]


def _configs(
    algorithms: str | None, model: str | None, **params: float | None
) -> dict[str, EngineConfig]:
    """Engine configurations from the options; a TheoremWarning becomes one ``warning:`` line."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TheoremWarning)
        configs = engine_configs(
            parse_algorithms(algorithms or "proposed,classical"), model=model, **params
        )
        for cfg in configs.values():
            cfg.warn_if_outside_theorem()
    seen: set[str] = set()
    for w in caught:
        msg = str(w.message)
        if issubclass(w.category, TheoremWarning) and msg not in seen:
            seen.add(msg)
            typer.echo(f"warning: {msg}", err=True)
    return configs


def _engine_given(**params: Any) -> bool:
    return any(v is not None for v in params.values())


def _progress_on(quiet: bool, as_json: bool) -> bool:
    return not quiet and not as_json


def _rows_line(rows: dict[str, Any]) -> str:
    not_learned = rows.get("not_learned_from", {})
    reasons = ", ".join(f"{k} {v:,}" for k, v in not_learned.items())
    tail = f" (not learned from: {reasons})" if reasons else ""
    return f"replayed {rows['replayed']:,} cases, learned from {rows['learned_from']:,}{tail}"


def _criterion_line(metrics: dict[str, Any]) -> str:
    parts = []
    for name, m in metrics["algorithms"].items():
        c = m.get("criterion")
        parts.append(f"{name} {c:.4f}" if c is not None else f"{name} -")
    return "criterion (1/T) sum |y - y_hat| / y: " + ", ".join(parts)


def _emit(as_json: bool, quiet: bool, summary: dict[str, Any], lines: list[str]) -> None:
    if as_json:
        typer.echo(json.dumps(summary, indent=2, sort_keys=True, ensure_ascii=False))
    elif not quiet:
        for line in lines:
            typer.echo(line)


# ------------------------------------------------------------------------------ commands
@app.command("replay")
@handle_errors
def replay_cmd(
    cases: Cases,
    *,
    out: Annotated[Path, typer.Option("--out", help="Output folder (created if missing).")],
    features: Features = None,
    model: Model = None,
    loss: Loss = None,
    huber_delta: HuberDelta = None,
    quantile_tau: QuantileTau = None,
    algorithms: Algorithms = None,
    mu: Mu = None,
    beta1: Beta1 = None,
    beta2: Beta2 = None,
    beta3: Beta3 = None,
    r0: R0 = None,
    noise_sd: NoiseSd = None,
    theta0: Theta0 = None,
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
    configs = _configs(
        algorithms, model, mu=mu, beta1=beta1, beta2=beta2, beta3=beta3, r0=r0,
        noise_sd=noise_sd, theta0=theta0, loss=loss, huber_delta=huber_delta,
        quantile_tau=quantile_tau,
    )  # fmt: skip
    manifest = replay_to_dir(
        cases,
        out,
        configs,
        features=features,
        batch_size=batch_size,
        force=force,
        show_progress=_progress_on(quiet, as_json),
    )
    summary = {"out": str(out), "rows": manifest["rows"], "final_state": manifest["final_state"]}
    _emit(as_json, quiet, summary, [f"{_rows_line(manifest['rows'])} -> {out}"])


@app.command("fit")
@handle_errors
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
    model: Model = None,
    loss: Loss = None,
    huber_delta: HuberDelta = None,
    quantile_tau: QuantileTau = None,
    algorithms: Algorithms = None,
    mu: Mu = None,
    beta1: Beta1 = None,
    beta2: Beta2 = None,
    beta3: Beta3 = None,
    r0: R0 = None,
    noise_sd: NoiseSd = None,
    theta0: Theta0 = None,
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
    params = dict(
        mu=mu, beta1=beta1, beta2=beta2, beta3=beta3, r0=r0, noise_sd=noise_sd, theta0=theta0,
        loss=loss, huber_delta=huber_delta, quantile_tau=quantile_tau,
    )  # fmt: skip
    if resume is not None and (_engine_given(model=model, algorithms=algorithms, **params)):
        from sentencing_cli.errors import ConfigError

        raise ConfigError(
            "--resume continues the model file's own configuration;"
            " drop --model, --algorithms and the hyper-parameter options"
        )
    configs = None if resume is not None else _configs(algorithms, model, **params)
    summary = fit(
        cases,
        out,
        configs,
        resume=resume,
        features=features,
        allow_older=allow_older,
        batch_size=batch_size,
        force=force,
        show_progress=_progress_on(quiet, as_json),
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
    from sentencing_cli.report.render import write_report  # matplotlib only when a report is made

    metrics = write_report(replay_dir, out, force=force)
    target = out or replay_dir
    summary = {"out": str(target), "algorithms": metrics["algorithms"], "counts": metrics["counts"]}
    _emit(as_json, quiet, summary, [_criterion_line(metrics), f"report -> {target}"])


@app.command("run")
@handle_errors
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
    model: Model = None,
    loss: Loss = None,
    huber_delta: HuberDelta = None,
    quantile_tau: QuantileTau = None,
    algorithms: Algorithms = None,
    mu: Mu = None,
    beta1: Beta1 = None,
    beta2: Beta2 = None,
    beta3: Beta3 = None,
    r0: R0 = None,
    noise_sd: NoiseSd = None,
    theta0: Theta0 = None,
    batch_size: BatchSize = DEFAULT_BATCH_SIZE,
    force: Force = False,
    quiet: Quiet = False,
    as_json: AsJson = False,
) -> None:
    """Replay plus report in one go, with the paper's defaults (the main job).

    Without CASES, runs on the bundled 5,000-case synthetic sample into reports/sample/.

    Example: sentencing run            (then open reports/sample/report.html)
    """
    from sentencing_cli.report.render import report_outputs, write_report

    if cases is None:
        cases, name = sample_dir() / "cases.csv", "sample"
    else:
        name = cases.stem
    target = out if out is not None else Path("reports") / name
    configs = _configs(
        algorithms, model, mu=mu, beta1=beta1, beta2=beta2, beta3=beta3, r0=r0,
        noise_sd=noise_sd, theta0=theta0, loss=loss, huber_delta=huber_delta,
        quantile_tau=quantile_tau,
    )  # fmt: skip
    outputs = replay_outputs(configs) + report_outputs()
    with StagedDir(target, outputs, force=force) as stage:
        manifest = replay_to_dir(
            cases,
            stage.path,
            configs,
            features=features,
            batch_size=batch_size,
            show_progress=_progress_on(quiet, as_json),
            staged=False,
        )
        metrics = write_report(stage.path, stage.path, staged=False)
    summary = {
        "out": str(target),
        "rows": manifest["rows"],
        "algorithms": metrics["algorithms"],
    }
    _emit(
        as_json,
        quiet,
        summary,
        [
            _rows_line(manifest["rows"]),
            _criterion_line(metrics),
            f"report -> {target / 'report.html'}",
        ],
    )


__all__ = ["fit_cmd", "replay_cmd", "report_cmd", "run_cmd"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
