"""Options shared by several commands, declared once.

The engine options (``--model``, ``--loss``, ``--algorithms``, ``--mu`` ... ``--theta0``) are
added to a command by :func:`engine_options`, which hands the command one :class:`EngineOptions`;
their defaults and help texts come from the library's presets
(:mod:`sentencing_cli.engine.presets`), never retyped here. This module imports no compiled code,
so that ``--help`` stays fast.
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Callable
from dataclasses import dataclass, fields
from functools import wraps
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer

from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.engine.presets import LEARNER_DEFAULTS, PAPER_ALGORITHMS, SENTENCING_PRESET

if TYPE_CHECKING:
    from sentencing_cli.engine.config import EngineConfig

F = TypeVar("F", bound=Callable[..., Any])


Cases = Annotated[Path, typer.Argument(help="Case table: .csv, .parquet or .jsonl.")]
Features = Annotated[
    Path | None,
    typer.Option("--features", help="TOML feature spec (default: the bundled one)."),
]
Force = Annotated[bool, typer.Option("--force", help="Overwrite existing outputs.")]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar, no summary.")]
AsJson = Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")]
Encoding = Annotated[
    str | None,
    typer.Option(
        "--encoding",
        help="Text encoding of a CSV or JSON Lines table, e.g. gb18030 or gbk for many Chinese"
        " exports. (default: the feature spec's, UTF-8)",
        show_default=False,
    ),
]
BatchSize = Annotated[
    int,
    typer.Option("--batch-size", min=1, help="Cases per record batch (memory vs overhead)."),
]


def _number(flag: str, what: str) -> Any:
    default = SENTENCING_PRESET[flag[2:].replace("-", "_")]
    return Annotated[float | None, typer.Option(flag, help=f"{what} (default: {default:g})")]


#: name -> annotation of every engine option, in the order ``--help`` lists them.
_ENGINE: dict[str, Any] = {
    "model": Annotated[
        str | None,
        typer.Option(
            "--model",
            help="Predictor: saturated, linear, logistic, tanh, relu."
            f" (default: {SENTENCING_PRESET['model']})",
            show_default=False,
        ),
    ],
    "loss": Annotated[
        str | None,
        typer.Option(
            "--loss",
            help="Loss: squared (dL/dx = 2(x - y)), absolute, huber, quantile, cross_entropy"
            " (logistic model), squared_hinge, relative (|y - x| / y, the criterion's)."
            " (default: squared)",
            show_default=False,
        ),
    ],
    "huber_delta": Annotated[
        float | None, typer.Option("--huber-delta", help="Huber loss threshold. (default: 1)")
    ],
    "quantile_tau": Annotated[
        float | None,
        typer.Option("--quantile-tau", help="Quantile (pinball) loss level. (default: 0.5)"),
    ],
    "algorithms": Annotated[
        str | None,
        typer.Option(
            "--algorithms",
            help="Comma-separated algorithms to run side by side: learners proposed, classical,"
            " nlms, adagrad, rls; references mean, median, group_median, hindsight_ols (not"
            f" online). (default: {','.join(PAPER_ALGORITHMS)})",
            show_default=False,
        ),
    ],
    "mu": _number("--mu", "Step-size scalar mu."),
    "beta1": _number("--beta1", "Proposed rule: exponent b1 of r_k."),
    "beta2": _number("--beta2", "Proposed rule: exponent b2 of log r_k."),
    "beta3": _number("--beta3", "Proposed rule: r_0 = b3."),
    "r0": _number("--r0", "Classical rule: r_0."),
    "noise_sd": _number("--noise-sd", "Saturated model: noise standard deviation sigma (months)."),
    "theta0": _number("--theta0", "Initial value of every coefficient."),
    "eps": Annotated[
        float | None,
        typer.Option(
            "--eps",
            help="nlms and adagrad: regulariser eps of mu / (eps + |g|^2), mu / sqrt(eps + G_j)."
            f" (default: {LEARNER_DEFAULTS['eps']:g})",
        ),
    ],
    "forgetting": Annotated[
        float | None,
        typer.Option(
            "--forgetting",
            help="rls: forgetting factor lambda in (0, 1]."
            f" (default: {LEARNER_DEFAULTS['forgetting']:g})",
        ),
    ],
    "rls_delta": Annotated[
        float | None,
        typer.Option(
            "--rls-delta",
            help=f"rls: P_0 = delta I. (default: {LEARNER_DEFAULTS['rls_delta']:g})",
        ),
    ],
}
#: ``--references/--no-references`` of the commands that replay into a folder.
References = Annotated[
    bool,
    typer.Option(
        "--references/--no-references",
        help="Also replay the references (mean, median, group_median, hindsight_ols) for the"
        " report's league table; hindsight_ols costs one more pass over the table.",
    ),
]


@dataclass(frozen=True)
class EngineOptions:
    """The engine options as given on the command line (``None``: not given)."""

    model: str | None = None
    loss: str | None = None
    huber_delta: float | None = None
    quantile_tau: float | None = None
    algorithms: str | None = None
    mu: float | None = None
    beta1: float | None = None
    beta2: float | None = None
    beta3: float | None = None
    r0: float | None = None
    noise_sd: float | None = None
    theta0: float | None = None
    eps: float | None = None
    forgetting: float | None = None
    rls_delta: float | None = None

    def given(self) -> bool:
        """Whether any engine option was given."""
        return any(getattr(self, f.name) is not None for f in fields(self))

    def configs(self) -> dict[str, EngineConfig]:
        """One engine configuration per algorithm; a configuration outside Theorem 1 prints one
        ``warning:`` line per distinct reason (and runs)."""
        from sentencing_cli.engine.config import engine_configs
        from sentencing_cli.errors import TheoremWarning

        params = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "algorithms"}
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", TheoremWarning)
            configs = engine_configs(self.algorithms or PAPER_ALGORITHMS, **params)
            for cfg in configs.values():
                cfg.warn_if_outside_theorem()
        seen: set[str] = set()
        for w in caught:
            msg = str(w.message)
            if issubclass(w.category, TheoremWarning) and msg not in seen:
                seen.add(msg)
                typer.echo(f"warning: {msg}", err=True)
        return configs


def option_group(
    param: str, make: Callable[..., Any], options: dict[str, tuple[Any, Any]]
) -> Callable[[F], F]:
    """A decorator giving a command the options ``{name: (annotation, default)}`` in the place of
    its keyword parameter ``param``, which receives them as one ``make(**values)``.

    ``--help`` shows the options where ``param`` is declared.
    """

    def decorate(func: F) -> F:
        sig = inspect.signature(func, eval_str=True)
        params = list(sig.parameters.values())
        at = [p.name for p in params].index(param)
        added = [
            inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=dflt, annotation=ann)
            for name, (ann, dflt) in options.items()
        ]

        @wraps(func)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            group = make(**{name: kwargs.pop(name, options[name][1]) for name in options})
            return func(*args, **{param: group}, **kwargs)

        wrapper.__signature__ = sig.replace(  # type: ignore[attr-defined]
            parameters=[*params[:at], *added, *params[at + 1 :]]
        )
        return wrapper  # type: ignore[return-value]

    return decorate


#: Give a command every engine option; it receives them as one ``engine: EngineOptions``.
engine_options = option_group(
    "engine", EngineOptions, {name: (ann, None) for name, ann in _ENGINE.items()}
)


def progress_on(quiet: bool, as_json: bool) -> bool:
    """Whether to draw a progress bar: not with ``--quiet`` or ``--json``."""
    return not quiet and not as_json


__all__ = [
    "DEFAULT_BATCH_SIZE",
    "AsJson",
    "BatchSize",
    "Cases",
    "Encoding",
    "EngineOptions",
    "Features",
    "Force",
    "Quiet",
    "engine_options",
    "option_group",
    "progress_on",
]
