"""``sentencing simulate control`` and ``sentencing simulate examples``.

Each command parses its options, calls one job of :mod:`sentencing_cli.simulate.runner` and
prints a short table (nothing with ``--quiet``). Defaults come from
:mod:`sentencing_cli.simulate.presets`; the checks are the library's. Outputs are never
overwritten without ``--force``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from sentencing_cli.cli._app import app, handle_errors
from sentencing_cli.cli.options import Force
from sentencing_cli.simulate.presets import CONTROL_PRESET as C
from sentencing_cli.simulate.presets import EXAMPLE_NAMES
from sentencing_cli.simulate.presets import EXAMPLES_PRESET as E

simulate_app = typer.Typer(
    help="Simulations of the paper's second half: adaptive control and Examples 1-4.",
    no_args_is_help=True,
)
app.add_typer(simulate_app, name="simulate")

# Options shared by both commands, defined once.
NOpt = Annotated[int, typer.Option("--n", help="Steps (cases) per run.")]
SeedOpt = Annotated[int, typer.Option("--seed", help="First random seed.")]
SeedsOpt = Annotated[
    int, typer.Option("--seeds", help="Monte Carlo: run seeds seed .. seed+N-1 (mean, 5-95% band).")
]
MuOpt = Annotated[float, typer.Option("--mu", help="Step-size scalar mu (both algorithms).")]
B1Opt = Annotated[float, typer.Option("--beta1", help="Proposed rule: exponent beta1.")]
B2Opt = Annotated[float, typer.Option("--beta2", help="Proposed rule: log exponent beta2.")]
B3Opt = Annotated[float, typer.Option("--beta3", help="Proposed rule: r_0 = beta3.")]
R0Opt = Annotated[float, typer.Option("--r0", help="Classical rule: r_0.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing on success.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print summary.json instead of the table.")]


def _print_table(title: str, rows: list[tuple[str, ...]], header: tuple[str, ...]) -> None:
    table = Table(title=title)
    for h in header:
        table.add_column(h, justify="left" if h == header[0] else "right")
    for row in rows:
        table.add_row(*row)
    Console().print(table)


def _printed_json(as_json: bool, summary: dict[str, Any]) -> bool:
    """Print ``summary`` (the content of summary.json) as JSON if asked; whether it was."""
    if as_json:
        from sentencing_cli.io.jsonio import dumps, jsonable

        typer.echo(dumps(jsonable(summary)), nl=False)
    return as_json


def _fmt(value: Any) -> str:
    return "-" if value is None else f"{value:.4g}"


@simulate_app.command("control")
@handle_errors
def control_cmd(
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("reports/control"),
    n: NOpt = C["n"],
    seed: SeedOpt = 0,
    seeds: SeedsOpt = 1,
    target: Annotated[float, typer.Option("--target", help="Constant target y*, |y*| < 1.")] = C[
        "target"
    ],
    noise_sd: Annotated[float, typer.Option("--noise-sd", help="Std of w_{k+1}.")] = C["noise_sd"],
    mu: MuOpt = C["mu"],
    beta1: B1Opt = C["beta1"],
    beta2: B2Opt = C["beta2"],
    beta3: B3Opt = C["beta3"],
    r0: R0Opt = C["r0"],
    theta0: Annotated[float, typer.Option("--theta0", help="Every entry of theta_0.")] = C[
        "theta0"
    ],
    gain_floor: Annotated[
        float,
        typer.Option("--gain-floor", help="Safeguard: floor on |theta_4| in the control law."),
    ] = C["gain_floor"],
    force: Force = False,
    quiet: QuietOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Closed-loop tracking with certainty-equivalence control (paper, Section 4.2).

    Example: sentencing simulate control --n 5000 --seed 0 --out reports/control
    """
    from sentencing_cli.io.progress import command_progress
    from sentencing_cli.simulate.control import ControlConfig
    from sentencing_cli.simulate.runner import control_job, seed_list

    config = ControlConfig(
        n=n,
        target=target,
        noise_sd=noise_sd,
        mu=mu,
        beta1=beta1,
        beta2=beta2,
        beta3=beta3,
        r0=r0,
        theta0=theta0,
        gain_floor=gain_floor,
    )
    with command_progress(not quiet and not as_json):
        summary = control_job(config, seed_list(seed, seeds), out, force)
    if _printed_json(as_json, summary) or quiet:
        return
    rows = []
    for alg, s in summary["algorithms"].items():
        rows.append(
            (
                alg,
                _fmt(s["average_regret_final"]),
                _fmt(s["tracking_mse_last_1000"]),
                _fmt(s["theorem1_ratio_final"]),
                _fmt(s["theta_error_final"]),
                f"{s['safeguard_steps']:.0f}",
            )
        )
    header = ("algorithm", "avg regret", "tracking MSE", "Thm-1 ratio", "|θ-θ*|", "guarded")
    n_seeds = len(summary["seeds"])
    note = f"{n_seeds} seed(s), n = {n}" + (", means" if n_seeds > 1 else "")
    _print_table(f"simulate control ({note})", rows, header)
    typer.echo(f"wrote {out}/ (trajectory.parquet, summary.json, figures/)")


@simulate_app.command("examples")
@handle_errors
def examples_cmd(
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("reports/examples"),
    n: NOpt = C["n"],
    seed: SeedOpt = 0,
    seeds: SeedsOpt = 1,
    only: Annotated[
        list[str] | None,
        typer.Option(
            "--only",
            help=f"Run only these examples (repeatable): {', '.join(EXAMPLE_NAMES)}.",
        ),
    ] = None,
    labels: Annotated[
        str,
        typer.Option("--labels", help="Example 3 labels: bernoulli, or paper (p* + N(0, 1))."),
    ] = E["labels"],
    mu: MuOpt = E["mu"],
    beta1: B1Opt = E["beta1"],
    beta2: B2Opt = E["beta2"],
    beta3: B3Opt = E["beta3"],
    r0: R0Opt = E["r0"],
    force: Force = False,
    quiet: QuietOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Prediction-only streams of Examples 1-4 and a feedback loop, proposed vs classical.

    Example: sentencing simulate examples --n 5000 --seed 0 --out reports/examples
    """
    from sentencing_cli.io.progress import command_progress
    from sentencing_cli.simulate.examples import ExampleSettings
    from sentencing_cli.simulate.runner import examples_job, seed_list

    settings = ExampleSettings(mu=mu, beta1=beta1, beta2=beta2, beta3=beta3, r0=r0, labels=labels)
    with command_progress(not quiet and not as_json):
        summary = examples_job(n, seed_list(seed, seeds), settings, out, only, force)
    if _printed_json(as_json, summary) or quiet:
        return
    rows = []
    for name, ex in summary["examples"].items():
        p, c = ex["algorithms"]["proposed"], ex["algorithms"]["classical"]
        rows.append(
            (
                name,
                _fmt(p["average_regret_final"]),
                _fmt(c["average_regret_final"]),
                _fmt(p["theorem1_ratio_final"]),
                _fmt(c["theorem1_ratio_final"]),
            )
        )
    header = ("example", "regret prop.", "regret class.", "Thm-1 prop.", "Thm-1 class.")
    _print_table(f"simulate examples ({len(summary['seeds'])} seed(s), n = {n})", rows, header)
    typer.echo(f"wrote {out}/ (summary.json, summary.md, trajectory.parquet, figures/)")
