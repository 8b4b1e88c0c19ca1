"""``sentencing sweep CASES`` and ``sentencing sweep simulate control|examples``.

Each command parses its options and calls one library function
(:func:`sentencing_cli.pipeline.sweep.sweep_cases`,
:func:`~sentencing_cli.pipeline.sweep.sweep_simulation`); notices (Theorem 1, resuming) are
printed as ``warning:`` or plain lines on standard error, the summary on standard output
(``--json`` for all of ``summary.json``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from sentencing_cli.cli._app import app, handle_errors
from sentencing_cli.cli.options import (
    DEFAULT_BATCH_SIZE,
    AsJson,
    BatchSize,
    Cases,
    EngineOptions,
    Features,
    Force,
    Quiet,
    engine_options,
    option_group,
    progress_on,
)


class _CasesByDefault(TyperGroup):
    """``sentencing sweep CASES ...`` runs the ``cases`` command; ``sweep simulate ...`` the
    simulation group."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h"):
            args = ["cases", *args]
        return super().parse_args(ctx, args)


sweep_app = typer.Typer(
    cls=_CasesByDefault,
    help=(
        "Sweep a grid of settings over many orders (and subsets) of a table, or over seeds of"
        " the paper's simulations; on local processes or a Dask cluster.\n\n"
        "Example: sentencing sweep cases.parquet --out sweeps/mu --grid mu=0.1,0.3,0.5"
        " --orders 20"
    ),
    no_args_is_help=True,
)
app.add_typer(sweep_app, name="sweep")
simulate_sweep = typer.Typer(
    help="Sweep the paper's simulations over a grid and seeds.", no_args_is_help=True
)
sweep_app.add_typer(simulate_sweep, name="simulate")

Out = Annotated[Path, typer.Option("--out", help="Sweep folder (created; a rerun resumes).")]
Grid = Annotated[
    list[str] | None,
    typer.Option(
        "--grid",
        help=(
            "NAME=V1,V2,... (repeatable; the cross product is the set of cells). Any engine"
            " option (mu, beta1, beta2, beta3, r0, noise-sd, model, loss, huber-delta, ...)"
            " or algorithms (sets joined by +: proposed+classical,proposed)."
        ),
    ),
]
Heatmap = Annotated[
    str | None,
    typer.Option(
        "--heatmap",
        help="X,Y: the two swept parameters of the heatmap (default: the"
        " first two with several values).",
    ),
]
Workers = Annotated[
    int | None,
    typer.Option(
        "--workers",
        help="Local worker processes (default: the number of cores; 0 runs in this process)."
        " With --scheduler dask-local: the LocalCluster's workers.",
        show_default=False,
    ),
]
Scheduler = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        help="tcp://HOST:PORT of a Dask scheduler, or dask-local for a LocalCluster started and"
        " stopped here (needs the dask extra: pip install 'sentencing-cli\\[dask]').",
    ),
]


@dataclass(frozen=True)
class SweepRun:
    """The options every sweep command shares: where the cells run, and what is printed."""

    heatmap: str | None = None
    workers: int | None = None
    scheduler: str | None = None
    force: bool = False
    quiet: bool = False
    as_json: bool = False

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments of :func:`~sentencing_cli.pipeline.sweep.sweep_cases` and
        :func:`~sentencing_cli.pipeline.sweep.sweep_simulation` that these options give."""
        return {
            "heatmap": None if self.heatmap is None else self.heatmap.split(","),
            "workers": self.workers,
            "scheduler": self.scheduler,
            "force": self.force,
            "show_progress": progress_on(self.quiet, self.as_json),
            "notify": self.notify,
        }

    def notify(self, message: str) -> None:
        """A notice on standard error: warnings always, the rest unless --quiet or --json."""
        if message.startswith("warning:") or (not self.quiet and not self.as_json):
            typer.echo(message, err=True)

    def report(self, summary: dict[str, Any], out: Path) -> None:
        """The best configuration of each algorithm (per subset), or all of ``summary.json``."""
        if self.as_json:
            typer.echo(json.dumps(summary, indent=2, sort_keys=True, ensure_ascii=False))
            return
        if self.quiet:
            return
        metric = summary["study"]["metrics"]["primary"]
        for label, s in summary["subsets"].items():
            prefix = f"{label}: " if len(summary["subsets"]) > 1 else ""
            for alg, best in s["best"].items():
                if best is None:
                    typer.echo(f"{prefix}{alg}: diverged in every configuration")
                    continue
                q = best[metric]
                params = ", ".join(f"{k} = {v}" for k, v in best["params"].items()) or "defaults"
                typer.echo(
                    f"{prefix}best {alg}: {params}; median {metric} {q['median']:.4g}"
                    f" (5-95% {q['p5']:.4g} - {q['p95']:.4g})"
                )
        n = summary["n_rows"]
        typer.echo(
            f"{n:,} cell{'s' if n != 1 else ''} -> {out / 'report.html'}"
            " (best figures are optimistic)"
        )


#: ``--heatmap``, ``--workers``, ``--scheduler``, ``--force``, ``--quiet``, ``--json`` as one
#: ``run: SweepRun``.
sweep_run_options = option_group(
    "run",
    SweepRun,
    {
        "heatmap": (Heatmap, None),
        "workers": (Workers, None),
        "scheduler": (Scheduler, None),
        "force": (Force, False),
        "quiet": (Quiet, False),
        "as_json": (AsJson, False),
    },
)


@sweep_app.command("cases")
@handle_errors
@engine_options
@sweep_run_options
def sweep_cases_cmd(
    cases: Cases,
    *,
    out: Out,
    grid: Grid = None,
    orders: Annotated[
        int, typer.Option("--orders", help="Random orders besides the table's own.")
    ] = 0,
    order_seed: Annotated[int, typer.Option("--order-seed", help="Seed of the orders.")] = 0,
    order_scheme: Annotated[
        str | None,
        typer.Option(
            "--order-scheme",
            help="within-date: shuffle the cases of each date, dates in order; shuffle: every"
            " case anywhere. Default: within-date for a table with dates, shuffle without.",
            show_default=False,
        ),
    ] = None,
    subsets: Annotated[
        str | None,
        typer.Option(
            "--subsets",
            help="A column (province, tier, year, ...; any column of a generic table): one"
            " sweep per value.",
        ),
    ] = None,
    features: Features = None,
    engine: EngineOptions,
    batch_size: BatchSize = DEFAULT_BATCH_SIZE,
    run: SweepRun,
) -> None:
    """Run a grid of engine settings over the table's order and random orders of its cases.

    Writes DIR/cells.parquet (one row per cell x order x subset), DIR/summary.json,
    DIR/report.md and DIR/report.html; finished cells are kept in DIR/cells/, so an interrupted
    sweep resumes when rerun with the same arguments.

    Example: sentencing sweep cases.parquet --out sweeps/mu --grid mu=0.1,0.3 --grid
    beta1=0.5,0.75 --orders 20
    """
    from sentencing_cli.engine.presets import PAPER_ALGORITHMS
    from sentencing_cli.pipeline.sweep import sweep_cases

    base = {f.name: getattr(engine, f.name) for f in fields(engine) if f.name != "algorithms"}
    summary = sweep_cases(
        cases,
        out,
        grid=grid or [],
        base=base,
        algorithms=engine.algorithms or PAPER_ALGORITHMS,
        orders=orders,
        order_seed=order_seed,
        order_scheme=order_scheme,
        subsets=subsets,
        features=features,
        batch_size=batch_size,
        **run.kwargs(),
    )
    run.report(summary, out)


def _simulate(kind: str, out: Path, run: SweepRun, **kwargs: Any) -> None:
    from sentencing_cli.pipeline.sweep import sweep_simulation

    run.report(sweep_simulation(kind, out, **kwargs, **run.kwargs()), out)


SimGrid = Annotated[
    list[str] | None,
    typer.Option(
        "--grid",
        help="NAME=V1,V2,... (repeatable) over the simulation's settings:"
        " mu, beta1, beta2, beta3, r0, theta0, n, and for control target, noise_sd,"
        " gain_floor; for examples labels, checkpoints.",
    ),
]
SimN = Annotated[int | None, typer.Option("--n", help="Steps per run. (default: 5000)")]
Seed = Annotated[int, typer.Option("--seed", help="First seed.")]
Seeds = Annotated[int, typer.Option("--seeds", help="Seeds per cell: seed .. seed+N-1.")]


@simulate_sweep.command("control")
@handle_errors
@sweep_run_options
def sweep_control_cmd(
    *,
    out: Out,
    grid: SimGrid = None,
    n: SimN = None,
    seed: Seed = 0,
    seeds: Seeds = 20,
    run: SweepRun,
) -> None:
    """Sweep the closed-loop tracking example over a grid and seeds (average regret).

    Example: sentencing sweep simulate control --out sweeps/control --grid mu=0.1,0.3,0.6
    --seeds 20
    """
    _simulate("control", out, run, grid=grid or [], n=n, seed=seed, seeds=seeds)


@simulate_sweep.command("examples")
@handle_errors
@sweep_run_options
def sweep_examples_cmd(
    *,
    out: Out,
    grid: SimGrid = None,
    examples: Annotated[
        str | None,
        typer.Option(
            "--examples", help="Comma-separated examples (default: all); one subset each."
        ),
    ] = None,
    n: SimN = None,
    seed: Seed = 0,
    seeds: Seeds = 20,
    run: SweepRun,
) -> None:
    """Sweep the paper's Examples 1-4 (and the feedback stream) over a grid and seeds.

    Example: sentencing sweep simulate examples --out sweeps/examples --grid mu=0.1,0.3
    --grid beta1=0.5,0.75 --grid beta2=0,0.6 --seeds 10
    """
    names = [e.strip() for e in examples.split(",") if e.strip()] if examples else None
    _simulate("examples", out, run, grid=grid or [], examples=names, n=n, seed=seed, seeds=seeds)


__all__ = ["SweepRun", "sweep_cases_cmd", "sweep_control_cmd", "sweep_examples_cmd"]
