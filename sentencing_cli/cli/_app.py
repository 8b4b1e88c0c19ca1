"""The typer application, the global options and the error-to-exit-code translation."""

from __future__ import annotations

import inspect
import os
import signal
import sys
from collections.abc import Callable
from functools import wraps
from pathlib import Path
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


def _flags_as_flags() -> None:
    """``--help`` lists an on/off flag as ``--force``, not ``--force <bool>``: recent typer
    releases print a type for every option, a flag included; give flags none."""
    from typer.core import TyperOption

    shown = getattr(TyperOption, "display_type_rich", None)
    if shown is None or getattr(shown, "_flags_as_flags", False):
        return  # an older typer (no type column), or already done

    def display_type_rich(self: Any, ctx: Any) -> str | None:
        if getattr(self, "is_flag", False) and not getattr(self, "count", False):
            return None
        return shown(self, ctx)

    display_type_rich._flags_as_flags = True  # type: ignore[attr-defined]
    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]


_flags_as_flags()


class _OneLineErrors(TyperGroup):
    """The root group: a usage error (unknown option or command, bad value) is one line,
    ``error: <message> (see '<command> --help')``, exit code 2, instead of a framed panel."""

    def get_help_option(self, ctx: Any) -> Any:
        """The root's ``--help``, defaulting to ``False`` rather than ``None``.

        typer coerces every parameter whose value is not a plain ``bool`` through a pydantic
        ``TypeAdapter``; a ``--help`` left out of ``sentencing validate --help`` is ``None``, so
        merely asking a command for its help imported pydantic (about 70 ms, a quarter of the
        0.3 s the help may take). With a ``False`` default the flag is a plain ``bool`` and skips
        the adapter; what ``--help`` does is unchanged.
        """
        option = super().get_help_option(ctx)
        if option is not None and option.default is None:
            option.default = False
        return option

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
#: ``--quiet`` and ``--json`` given before the command (``sentencing --json run``).
_ROOT: dict[str, bool] = {"quiet": False, "as_json": False}

DEBUG_HELP = "Show the full traceback when a command fails."
Debug = Annotated[bool, typer.Option("--debug", help=DEBUG_HELP)]

F = TypeVar("F", bound=Callable[..., Any])


def _version(value: bool) -> None:
    if value:
        typer.echo(f"sentencing-cli {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: Debug = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="Like the command's own --quiet.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Like the command's own --json.")] = False,
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
) -> None:
    _DEBUG["on"] = debug
    _ROOT["quiet"], _ROOT["as_json"] = quiet, as_json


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


def _not_utf8(value: Any) -> str | None:
    """The first path in ``value`` (a path or a list of paths) whose name is not valid UTF-8.

    Python keeps such a name's bytes as lone surrogates (``e\\udcffq.csv``); Arrow, which reads
    and writes every table, cannot open it and raised a ``UnicodeEncodeError`` traceback.

    Returned as it is on disk, each byte that is not UTF-8 written ``\\xNN``.

    >>> from pathlib import Path
    >>> _not_utf8(Path("cases.csv")), _not_utf8([Path("a"), Path("b\\udcff")])
    (None, 'b\\\\xff')
    """
    for path in value if isinstance(value, list | tuple) else [value]:
        if isinstance(path, Path):
            try:
                str(path).encode("utf-8")
            except UnicodeEncodeError:
                return os.fsencode(path).decode("utf-8", "backslashreplace")
    return None


def handle_errors(func: F) -> F:
    """Decorator for commands: a library error becomes one line and its exit code.

    It also gives the command ``--debug`` (so that it works after the command name as well as
    before it) and applies ``--quiet`` / ``--json`` given before the command name to the
    command's own ``quiet`` / ``as_json`` parameters.
    """
    sig = inspect.signature(func, eval_str=True)
    own = set(sig.parameters)
    debug_param = inspect.Parameter(
        "debug", inspect.Parameter.KEYWORD_ONLY, default=False, annotation=Debug
    )

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if kwargs.pop("debug", False):
            _DEBUG["on"] = True
        for name in ("quiet", "as_json"):
            if name in own and _ROOT[name]:
                kwargs[name] = True
        for value in kwargs.values():
            bad = _not_utf8(value)
            if bad is not None:
                raise fail(
                    f"{bad}: the name is not valid UTF-8 (bytes of another encoding): rename it", 2
                )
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

    params = list(sig.parameters.values())
    if "debug" not in own:
        params.append(debug_param)
    wrapper.__signature__ = sig.replace(parameters=params)  # type: ignore[attr-defined]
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
    """Entry point of the ``sentencing`` console script (SIGTERM is handled like Ctrl-C).

    A finished command leaves through :func:`_exit_now`: the interpreter is not torn down.
    """
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        app(prog_name="sentencing")
    except SystemExit as exc:
        _exit_now(exc.code)
        raise


def _exit_now(code: object) -> None:
    """End the process with ``code`` (a ``SystemExit`` code) at once, when nothing is left to do.

    Once a command has returned, every output is written, closed and moved into place; what an
    ordinary exit would still do is tear down the interpreter: free every module's objects,
    numba's compiled code, Arrow's memory pools. That takes 0.2-0.3 s of CPU after a replay or a
    run (benchmarks/RESULTS.md) and changes nothing the user can see. So: run the ``atexit``
    handlers (multiprocessing's, which reap the figure workers; a coverage tool's), flush the
    standard streams, and ``os._exit``. Returns (and the ordinary exit follows) when another
    thread is still alive (it would be killed, not joined), when a stream cannot be flushed
    (Python reports that itself), or under ``SENTENCING_ORDINARY_EXIT=1``.
    """
    import os
    import threading

    if threading.active_count() > 1 or os.environ.get("SENTENCING_ORDINARY_EXIT") == "1":
        return
    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:  # sys.exit("message"): printed on standard error, status 1
        print(code, file=sys.stderr)
        status = 1
    import atexit

    atexit._run_exitfuncs()
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except (OSError, ValueError):
        return
    os._exit(status & 0xFF)


_register_commands()

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
