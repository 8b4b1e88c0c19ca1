"""The typer application, the global options and the error-to-exit-code translation."""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from functools import wraps
from typing import Annotated, Any, TypeVar

import typer
from typer.core import TyperGroup

from sentencing_cli import __version__
from sentencing_cli.errors import SentencingError


def _click_exception() -> type[Exception]:
    """Click's ``ClickException`` (typer vendors click in recent releases: reach it through the
    public ``typer.BadParameter``, one of its subclasses, instead of a private module)."""
    for klass in typer.BadParameter.__mro__:
        if klass.__name__ == "ClickException":
            return klass
    raise RuntimeError("typer.BadParameter is not a ClickException")  # pragma: no cover


_ClickException = _click_exception()


class _OneLineErrors(TyperGroup):
    """The root group: a usage error (unknown option or command, bad value) is one line,
    ``error: <message> (see '<command> --help')``, exit code 2, instead of a framed panel."""

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            code = super().main(*args, standalone_mode=False, **kwargs)
        except _ClickException as exc:
            ctx = getattr(exc, "ctx", None)
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            message = " ".join(exc.format_message().split())  # type: ignore[attr-defined]
            if message:  # (no message: the help was asked for by giving no arguments)
                typer.echo(f"error: {message}{hint}", err=True)
            sys.exit(exc.exit_code)  # type: ignore[attr-defined]
        except typer.Abort:
            typer.echo("error: aborted", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    name="sentencing",
    cls=_OneLineErrors,
    help=(
        "Online, case-by-case sentence prediction with the adaptive stochastic-gradient algorithms"
        " of Liu, Zheng, Liu and Guo."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)

_DEBUG = {"on": False}

F = TypeVar("F", bound=Callable[..., Any])


def _version(value: bool) -> None:
    if value:
        typer.echo(f"sentencing-cli {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: Annotated[
        bool, typer.Option("--debug", help="Show the full traceback when a command fails.")
    ] = False,
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
) -> None:
    _DEBUG["on"] = debug


class Terminated(KeyboardInterrupt):
    """SIGTERM (sent by ``timeout``, container stops, batch schedulers), raised like Ctrl-C so
    that every staging folder and lock is cleaned up on the way out; exit code 143."""

    exit_code = 128 + signal.SIGTERM


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated


def fail(message: str, code: int = 1) -> typer.Exit:
    """Print ``error: message`` on standard error and return the ``typer.Exit`` to raise.

    The message stays on one line: control characters from the data (a newline in a column
    name or a file name) are escaped.
    """
    if not message.isprintable():
        message = "".join(
            c if c.isprintable() else c.encode("unicode_escape").decode() for c in message
        )
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=code)


def handle_errors(func: F) -> F:
    """Decorator for commands: a library error becomes one line and its exit code."""

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except SentencingError as exc:
            if _DEBUG["on"]:
                raise
            raise fail(str(exc), exc.exit_code) from None
        except KeyboardInterrupt as exc:
            if _DEBUG["on"]:
                raise
            if isinstance(exc, Terminated):
                raise fail("terminated; outputs written so far are intact", exc.exit_code) from None
            raise fail("interrupted; outputs written so far are intact", 130) from None
        except OSError as exc:
            if _DEBUG["on"]:
                raise
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            raise fail(f"{where}{exc.strerror or exc}", 1) from None

    return wrapper  # type: ignore[return-value]


def _register_commands() -> None:
    """Import the command modules so that they attach their commands to :data:`app`."""
    import importlib

    for name in ("data_cmds", "init_cmds", "replay_cmds", "simulate_cmds", "sweep_cmds"):
        try:
            importlib.import_module(f"sentencing_cli.cli.{name}")
        except ModuleNotFoundError as exc:  # a command group not written yet
            if exc.name != f"sentencing_cli.cli.{name}":
                raise


def main() -> None:
    """Entry point of the ``sentencing`` console script (SIGTERM is handled like Ctrl-C)."""
    signal.signal(signal.SIGTERM, _on_sigterm)
    app(prog_name="sentencing")


_register_commands()

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
