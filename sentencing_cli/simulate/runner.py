"""The two simulation experiments over seeds: tables, summaries, figures and their files.

``control``: the closed-loop tracking example (:mod:`sentencing_cli.simulate.control`), both
algorithms
driven by the *same* disturbance for each seed; ``examples``: the prediction-only streams
(:mod:`sentencing_cli.simulate.examples`), both algorithms on the *same* stream for each seed.
Seeds are
``seed, seed + 1, ..., seed + seeds - 1``; summaries give the mean over seeds, the 5-95 % band and
the per-seed values. Nothing here prints; the CLI (:mod:`sentencing_cli.cli.simulate_cmds`) does.

>>> exp = run_control_experiment(ControlConfig(n=300), seeds=[0, 1])
>>> s = control_summary(exp)
>>> sorted(s["algorithms"]["proposed"])[:3]
['average_regret_final', 'band_5_95', 'classical_ratio_final']
>>> control_table(exp).shape[0]  # 2 seeds x 2 algorithms x 300 steps
1200
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sentencing_cli import __version__
from sentencing_cli.engine.presets import PAPER_ALGORITHMS
from sentencing_cli.errors import ConfigError
from sentencing_cli.io.atomic import StagedDir, check_outputs, write_bytes, write_text
from sentencing_cli.io.jsonio import jsonable, write_json
from sentencing_cli.io.progress import phase
from sentencing_cli.io.simoutput import write_parquet
from sentencing_cli.simulate.control import ControlConfig, ControlRun, simulate_control
from sentencing_cli.simulate.diagnostics import (
    classical_ratio,
    running_average_regret,
    theorem1_ratio,
    theorem2_ratio,
)
from sentencing_cli.simulate.examples import (
    EXAMPLES,
    ExampleRun,
    ExampleSettings,
    ExampleStream,
    make_stream,
    run_example,
)

__all__ = [
    "CONTROL_FILES",
    "EXAMPLE_FILES",
    "ControlExperiment",
    "ExamplesExperiment",
    "control_job",
    "control_run_stats",
    "control_summary",
    "control_table",
    "example_run_stats",
    "examples_job",
    "examples_summary",
    "examples_summary_markdown",
    "examples_table",
    "run_control_experiment",
    "run_examples_experiment",
    "seed_list",
    "write_control",
    "write_examples",
]

TRACKING_WINDOW = 1000
_FIGURES = ("average_regret", "theorem1_ratio", "theta_error")
#: The folder of the figures inside a simulation's output folder (as in a report).
FIGURES_DIR = "figures"
CONTROL_FILES = (
    "trajectory.parquet",
    "summary.json",
    *(
        f"{FIGURES_DIR}/{name}.{ext}"
        for name in ("average_regret", "tracking", "theorem1_ratio", "theta_error")
        for ext in ("png", "svg")
    ),
)
EXAMPLE_FILES = (
    "trajectory.parquet",
    "theta_error.parquet",
    "summary.json",
    "summary.md",
    *(f"{FIGURES_DIR}/{name}.{ext}" for name in _FIGURES for ext in ("png", "svg")),
)


def seed_list(seed: int, seeds: int) -> list[int]:
    """``[seed, seed + 1, ..., seed + seeds - 1]``; ``seeds >= 1``, ``seed >= 0``.

    >>> seed_list(3, 2)
    [3, 4]
    """
    if seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {seeds}")
    if seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {seed}")
    return list(range(seed, seed + seeds))


def _stats(values: list[float]) -> tuple[float, list[float]]:
    arr = np.asarray(values, dtype=np.float64)
    lo, hi = np.percentile(arr, [5.0, 95.0])
    return float(arr.mean()), [float(lo), float(hi)]


def _aggregate(per_seed: list[dict[str, float]]) -> dict[str, Any]:
    """Mean over seeds, a ``band_5_95`` entry and the per-seed values of every statistic."""
    out: dict[str, Any] = {}
    bands: dict[str, list[float]] = {}
    for key in per_seed[0]:
        mean, bands[key] = _stats([s[key] for s in per_seed])
        out[key] = mean
    out["band_5_95"] = bands
    out["per_seed"] = {key: [s[key] for s in per_seed] for key in per_seed[0]}
    return out


# ---------------------------------------------------------------------------------------------
# control


@dataclass
class ControlExperiment:
    """The closed-loop runs of every seed: ``runs[i][algorithm]`` for ``seeds[i]``."""

    config: ControlConfig
    seeds: list[int]
    runs: list[dict[str, ControlRun]]

    def matrix(self, algorithm: str, attribute: str) -> np.ndarray:
        """One per-step quantity of one algorithm as a ``(seeds, n)`` matrix."""
        return np.stack([getattr(r[algorithm], attribute) for r in self.runs])

    def theorem1(self, run: ControlRun) -> np.ndarray:
        """The Theorem-1 ratio of one run (regret as ``L``, the proposed rule's exponents)."""
        return _theorem1(self.config, run)


def _theorem1(config: ControlConfig, run: ControlRun) -> np.ndarray:
    return theorem1_ratio(run.regret, run.r, run.grad_sq, config.beta1, config.beta2)


def run_control_experiment(config: ControlConfig, seeds: list[int]) -> ControlExperiment:
    """Simulate both algorithms for every seed."""
    runs = []
    with phase("simulating (seeds)", total=len(seeds)) as step:
        for s in seeds:
            runs.append(simulate_control(config, s))
            step.advance()
    return ControlExperiment(config, list(seeds), runs)


def control_run_stats(config: ControlConfig, run: ControlRun) -> dict[str, float]:
    """The statistics of one closed-loop run, as ``summary.json`` aggregates them over seeds
    (and as a sweep's ``cells.parquet`` records them per seed).

    Keys: ``average_regret_final``, ``tracking_mse_last_1000`` (over the last
    :data:`TRACKING_WINDOW` steps, or all when ``n`` is smaller), ``theta_error_final``, the final
    Theorem 1, classical and Theorem 2 ratios, ``r_final``, ``safeguard_steps`` and
    ``max_abs_input``.

    >>> from sentencing_cli.simulate.control import control_noise, run_algorithm
    >>> cfg = ControlConfig(n=200)
    >>> run = run_algorithm(cfg, "proposed", control_noise(cfg, 0))
    >>> st = control_run_stats(cfg, run)
    >>> st["r_final"] == float(run.r[-1]), st["tracking_mse_last_1000"] >= 0.0
    (True, True)
    """
    window = min(TRACKING_WINDOW, config.n)
    avg = running_average_regret(run.regret)
    return {
        # (1/k) sum_{i<=k} (f(phi_i, theta*) - f(phi_i, theta_i))^2 at the last k
        "average_regret_final": float(avg[-1]),
        # mean of (y_{k+1} - y*)^2 over the last 1000 steps
        "tracking_mse_last_1000": float(np.mean((run.y[-window:] - config.target) ** 2)),
        "theta_error_final": float(np.linalg.norm(run.theta_final - np.asarray(config.theta_star))),
        "theorem1_ratio_final": float(_theorem1(config, run)[-1]),
        "classical_ratio_final": float(classical_ratio(run.regret, run.r)[-1]),
        "theorem2_ratio_final": float(theorem2_ratio(avg, config.beta1, config.beta2)[-1]),
        "r_final": float(run.r[-1]),
        "safeguard_steps": float(run.guarded.sum()),
        "max_abs_input": float(np.abs(run.u).max()),
    }


def control_summary(exp: ControlExperiment) -> dict[str, Any]:
    """``summary.json`` of the control experiment (no timestamps: deterministic)."""
    algorithms: dict[str, Any] = {}
    per_alg: dict[str, list[dict[str, float]]] = {}
    for alg in PAPER_ALGORITHMS:
        per_alg[alg] = [control_run_stats(exp.config, r[alg]) for r in exp.runs]
        algorithms[alg] = _aggregate(per_alg[alg])
    prop = np.array([s["average_regret_final"] for s in per_alg["proposed"]])
    clas = np.array([s["average_regret_final"] for s in per_alg["classical"]])
    return {
        "experiment": "control",
        "sentencing_cli_version": __version__,
        "system": "y_{k+1} = tanh(phi_k' theta*) + w_{k+1}, phi_k = [y_k, y_{k-1}, y_{k-2}, u_k,"
        " u_{k-1}]; certainty-equivalence control tanh(phi_k' theta_k) = y*",
        "config": exp.config.to_dict(),
        "seeds": exp.seeds,
        "noise": "both algorithms see the same disturbance sequence for each seed",
        "safeguard": "if |theta_4| < gain_floor the control law divides by"
        " copysign(gain_floor, theta_4) (the paper gives no safeguard)",
        "tracking_window": min(TRACKING_WINDOW, exp.config.n),
        "algorithms": algorithms,
        "comparison": {
            "proposed_below_classical_fraction": float(np.mean(prop < clas)),
            "average_regret_ratio_proposed_over_classical": float(prop.mean() / clas.mean()),
        },
    }


def control_table(exp: ControlExperiment) -> pd.DataFrame:
    """``trajectory.parquet``: one row per seed, algorithm and step ``k``."""
    frames = []
    for seed, runs in zip(exp.seeds, exp.runs, strict=True):
        for alg in PAPER_ALGORITHMS:
            run = runs[alg]
            n = run.y.shape[0]
            data: dict[str, Any] = {
                "seed": np.full(n, seed, dtype=np.int64),
                "algorithm": [alg] * n,
                "k": np.arange(n, dtype=np.int64),
                "y": run.y,  # y_{k+1}
                "u": run.u,  # u_k
                "regret": run.regret,
                "average_regret": running_average_regret(run.regret),
                "theta_error": run.theta_error,
                "theorem1_ratio": exp.theorem1(run),
                "grad_sq": run.grad_sq,
                "r": run.r,
                "gain": run.gains,
                "residual": run.residual,
                "guarded": run.guarded,
            }
            for j in range(5):
                data[f"theta_{j + 1}"] = run.theta[:, j]
            frames.append(pd.DataFrame(data))
    table = pd.concat(frames, ignore_index=True)
    table["algorithm"] = table["algorithm"].astype("string")
    return table


#: The Theorem 1 ratio in mathtext (:func:`~sentencing_cli.simulate.diagnostics.theorem1_ratio`).
THEOREM1_TITLE = (
    "Theorem 1: $\\sum_{k \\leq n} L_k \\,/\\, (r_n^{\\beta_1} \\log^{\\beta_2} r_n + d_n)$"
)


def control_figures(exp: ControlExperiment) -> dict[str, Any]:
    """The four control figures: Figures 2 and 3 of the paper and two theory diagnostics."""
    from sentencing_cli.simulate import plots as simplots

    def curves(attr: str) -> dict[str, np.ndarray]:
        return {alg: exp.matrix(alg, attr) for alg in PAPER_ALGORITHMS}

    regret = {alg: running_average_regret(exp.matrix(alg, "regret")) for alg in PAPER_ALGORITHMS}
    ratio = {alg: np.stack([exp.theorem1(r[alg]) for r in exp.runs]) for alg in PAPER_ALGORITHMS}
    return {
        "average_regret": simplots.regret_figure(regret, "Comparison of average regret"),
        "tracking": simplots.tracking_figure(curves("y"), exp.config.target),
        "theorem1_ratio": simplots.series_figure(
            ratio,
            title=THEOREM1_TITLE,
            ylabel="ratio (Theorem 1: $\\to 0$)",
            logx=True,
            logy=True,
        ),
        "theta_error": simplots.series_figure(
            curves("theta_error"),
            title="Distance to the true parameter",
            ylabel="$|\\theta_k - \\theta^*|$",
        ),
    }


def _write_figures(out: Path, figures: dict[str, Any]) -> list[Path]:
    from sentencing_cli.simulate.plots import render

    written = []
    (out / FIGURES_DIR).mkdir(parents=True, exist_ok=True)
    with phase("drawing the figures", total=len(figures)) as step:
        for name, fig in figures.items():
            for ext, data in render(fig).items():
                path = out / FIGURES_DIR / f"{name}.{ext}"
                write_bytes(path, data, force=True)
                written.append(path)
            step.advance()
    return written


def write_control(
    exp: ControlExperiment,
    out: Path,
    force: bool = False,
    summary: dict[str, Any] | None = None,
) -> list[Path]:
    """Write every control output into ``out``; refuses to overwrite unless ``force``.

    ``summary`` is :func:`control_summary` of ``exp`` when the caller already has it.
    """
    with StagedDir(out, CONTROL_FILES, force=force, volatile=CONTROL_FILES) as stage:
        write_parquet(stage.path / "trajectory.parquet", control_table(exp))
        write_json(stage.path / "summary.json", jsonable(summary or control_summary(exp)))
        _write_figures(stage.path, control_figures(exp))
    return [Path(out) / name for name in CONTROL_FILES]


def control_job(
    config: ControlConfig, seeds: list[int], out: Path, force: bool = False
) -> dict[str, Any]:
    """``sentencing simulate control``: refuse existing outputs before computing anything, run
    every seed, write the folder, return ``summary.json``'s content."""
    check_outputs([Path(out) / name for name in CONTROL_FILES], force)
    exp = run_control_experiment(config, seeds)
    summary = control_summary(exp)
    write_control(exp, out, force, summary)
    return summary


# ---------------------------------------------------------------------------------------------
# examples


@dataclass
class ExamplesExperiment:
    """``runs[name][i][algorithm]`` and ``streams[name][i]`` for ``seeds[i]``."""

    n: int
    settings: ExampleSettings
    seeds: list[int]
    names: list[str]
    streams: dict[str, list[ExampleStream]]
    runs: dict[str, list[dict[str, ExampleRun]]]


def run_examples_experiment(
    n: int, seeds: list[int], settings: ExampleSettings, names: list[str] | None = None
) -> ExamplesExperiment:
    """Generate and run every selected example for every seed.

    >>> exp = run_examples_experiment(200, [0], ExampleSettings(), ["feedback"])
    >>> examples_summary(exp)["examples"]["feedback"]["d"]
    2
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"n must be a positive integer, got {n!r}")
    names = list(EXAMPLES) if not names else list(dict.fromkeys(names))
    for name in names:
        if name not in EXAMPLES:
            raise ConfigError(f"unknown example {name!r}; choose from {', '.join(EXAMPLES)}")
    streams: dict[str, list[Any]] = {name: [] for name in names}
    runs: dict[str, list[Any]] = {name: [] for name in names}
    with phase("simulating (examples x seeds)", total=len(names) * len(seeds)) as step:
        for name in names:
            for s in seeds:
                streams[name].append(make_stream(name, n, s, settings))
                runs[name].append(run_example(streams[name][-1], settings))
                step.advance()
    return ExamplesExperiment(n, settings, list(seeds), names, streams, runs)


_REGRET_TEXT = {
    "hinge": "J_k(theta_k) = max(0, 1 - y phi' theta_k)^2 (J_k(theta*) = 0 by the margin)",
    "kl": "KL(p* || p_k) = CE(p*, p_k) - CE(p*, p*)",
    "squared": "(f(phi_k, theta*) - f(phi_k, theta_k))^2",
}


def example_run_stats(run: ExampleRun) -> dict[str, float]:
    """The statistics of one run of an example, as ``summary.json`` aggregates them over seeds
    (and as a sweep's ``cells.parquet`` records them per seed): ``average_regret_final``,
    ``regret_last_1000`` (the mean regret over the last :data:`TRACKING_WINDOW` steps),
    ``theorem1_ratio_final``, ``theta_error_final`` and ``r_final``.

    >>> settings = ExampleSettings()
    >>> run = run_example(make_stream("feedback", 50, 0, settings), settings)["proposed"]
    >>> st = example_run_stats(run)
    >>> st["regret_last_1000"] == float(run.regret.mean()), st["r_final"] == float(run.r[-1])
    (True, True)
    """
    window = min(TRACKING_WINDOW, run.regret.shape[0])
    return {
        "average_regret_final": float(running_average_regret(run.regret)[-1]),
        "regret_last_1000": float(run.regret[-window:].mean()),
        "theorem1_ratio_final": float(run.theorem1[-1]),
        "theta_error_final": float(run.theta_error[-1]),
        "r_final": float(run.r[-1]),
    }


def examples_summary(exp: ExamplesExperiment) -> dict[str, Any]:
    """``summary.json`` of the examples experiment."""
    examples: dict[str, Any] = {}
    for name in exp.names:
        stream0 = exp.streams[name][0]
        algs: dict[str, Any] = {}
        finals: dict[str, np.ndarray] = {}
        for alg in PAPER_ALGORITHMS:
            per_seed = [example_run_stats(runs[alg]) for runs in exp.runs[name]]
            algs[alg] = _aggregate(per_seed)
            finals[alg] = np.array([s["average_regret_final"] for s in per_seed])
        examples[name] = {
            "title": stream0.title,
            "d": int(stream0.phi.shape[1]),
            "model": stream0.model,
            "loss": stream0.loss,
            "regret": _REGRET_TEXT[stream0.regret_kind],
            "algorithms": algs,
            "proposed_below_classical_fraction": float(
                np.mean(finals["proposed"] < finals["classical"])
            ),
        }
    return {
        "experiment": "examples",
        "sentencing_cli_version": __version__,
        "n": exp.n,
        "seeds": exp.seeds,
        "settings": exp.settings.to_dict(),
        "data": "both algorithms see the same stream for each seed and example",
        "examples": examples,
    }


def examples_summary_markdown(summary: dict[str, Any]) -> str:
    """``summary.md``: one table row per example (means over seeds)."""
    seeds = summary["seeds"]
    lines = [
        "# `sentencing simulate examples`",
        "",
        f"n = {summary['n']} cases per stream, {len(seeds)} seed(s) ({seeds[0]}..{seeds[-1]});"
        " means over seeds. Regret is against the true predictor f(phi_k, theta*).",
        "",
        "| example | d | avg regret, proposed | avg regret, classical | proposed lower"
        " (share of seeds) | Theorem-1 ratio, proposed | Theorem-1 ratio, classical"
        " | theta error, proposed | theta error, classical |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for ex in summary["examples"].values():
        p, c = ex["algorithms"]["proposed"], ex["algorithms"]["classical"]
        lines.append(
            f"| {ex['title']} | {ex['d']} | {p['average_regret_final']:.4g}"
            f" | {c['average_regret_final']:.4g} | {ex['proposed_below_classical_fraction']:.2f}"
            f" | {p['theorem1_ratio_final']:.3g} | {c['theorem1_ratio_final']:.3g}"
            f" | {p['theta_error_final']:.3g} | {c['theta_error_final']:.3g} |"
        )
    lines += ["", "Regret terms:", ""]
    lines += [f"- {ex['title']}: `{ex['regret']}`" for ex in summary["examples"].values()]
    return "\n".join(lines) + "\n"


def examples_table(exp: ExamplesExperiment) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``trajectory.parquet`` (per case) and ``theta_error.parquet`` (per checkpoint)."""
    rows, checkpoints = [], []
    for name in exp.names:
        for seed, stream, runs in zip(exp.seeds, exp.streams[name], exp.runs[name], strict=True):
            for alg in PAPER_ALGORITHMS:
                run = runs[alg]
                n = run.regret.shape[0]
                rows.append(
                    pd.DataFrame(
                        {
                            "example": [name] * n,
                            "seed": np.full(n, seed, dtype=np.int64),
                            "algorithm": [alg] * n,
                            "k": np.arange(n, dtype=np.int64),
                            "y": stream.y,
                            "oracle": stream.oracle,
                            "prediction": run.predictions,
                            "regret": run.regret,
                            "average_regret": running_average_regret(run.regret),
                            "theorem1_ratio": run.theorem1,
                            "grad_sq": run.grad_sq,
                            "r": run.r,
                        }
                    )
                )
                c = run.checkpoint_k.shape[0]
                checkpoints.append(
                    pd.DataFrame(
                        {
                            "example": [name] * c,
                            "seed": np.full(c, seed, dtype=np.int64),
                            "algorithm": [alg] * c,
                            "n": run.checkpoint_k,
                            "theta_error": run.theta_error,
                        }
                    )
                )
    tables = [pd.concat(rows, ignore_index=True), pd.concat(checkpoints, ignore_index=True)]
    for t in tables:
        for col in ("example", "algorithm"):
            t[col] = t[col].astype("string")
    return tables[0], tables[1]


def examples_figures(exp: ExamplesExperiment) -> dict[str, Any]:
    """Per-example panels of average regret, the Theorem-1 ratio and ``|theta_n - theta*|``."""
    from sentencing_cli.simulate import plots as simplots

    x = np.arange(1, exp.n + 1)
    regret, ratio, error = {}, {}, {}
    for name in exp.names:
        title = exp.streams[name][0].title
        runs = exp.runs[name]
        regret[title] = (
            x,
            {
                a: running_average_regret(np.stack([r[a].regret for r in runs]))
                for a in PAPER_ALGORITHMS
            },
        )
        ratio[title] = (x, {a: np.stack([r[a].theorem1 for r in runs]) for a in PAPER_ALGORITHMS})
        error[title] = (
            runs[0]["proposed"].checkpoint_k,
            {a: np.stack([r[a].theta_error for r in runs]) for a in PAPER_ALGORITHMS},
        )
    return {
        "average_regret": simplots.panel_figure(
            regret, title="Average regret against the true predictor", ylabel="average regret"
        ),
        "theorem1_ratio": simplots.panel_figure(
            ratio,
            title=THEOREM1_TITLE,
            ylabel="ratio (Theorem 1: $\\to 0$)",
            logx=True,
            logy=True,
        ),
        "theta_error": simplots.panel_figure(
            error, title="Distance to the true parameter", ylabel="$|\\theta_n - \\theta^*|$"
        ),
    }


def write_examples(
    exp: ExamplesExperiment,
    out: Path,
    force: bool = False,
    summary: dict[str, Any] | None = None,
) -> list[Path]:
    """Write every examples output into ``out``; refuses to overwrite unless ``force``.

    ``summary`` is :func:`examples_summary` of ``exp`` when the caller already has it.
    """
    with StagedDir(out, EXAMPLE_FILES, force=force, volatile=EXAMPLE_FILES) as stage:
        trajectory, errors = examples_table(exp)
        write_parquet(stage.path / "trajectory.parquet", trajectory)
        write_parquet(stage.path / "theta_error.parquet", errors)
        summary = summary or examples_summary(exp)
        write_json(stage.path / "summary.json", jsonable(summary))
        write_text(stage.path / "summary.md", examples_summary_markdown(summary), force=True)
        _write_figures(stage.path, examples_figures(exp))
    return [Path(out) / name for name in EXAMPLE_FILES]


def examples_job(
    n: int,
    seeds: list[int],
    settings: ExampleSettings,
    out: Path,
    names: list[str] | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """``sentencing simulate examples``: refuse existing outputs before computing anything, run
    every selected example for every seed, write the folder, return ``summary.json``'s content."""
    check_outputs([Path(out) / name for name in EXAMPLE_FILES], force)
    exp = run_examples_experiment(n, seeds, settings, names)
    summary = examples_summary(exp)
    write_examples(exp, out, force, summary)
    return summary
