"""Progress display for long commands: one rich display on standard error for the whole command,
with a row per phase (checking the table, replaying with cases/s and time left, writing the
report), so that nothing sits silent.

:func:`command_progress` opens the display for a command; inside it, :func:`progress` (a count
of cases) and :func:`phase` (a step of known or unknown length) add rows to it. Library code calls
:func:`progress` and :func:`phase` freely: without an open display (a library call, ``--quiet``,
``--json``) they draw nothing. The display is drawn only when standard error is a terminal;
otherwise (a pipe, a log file, CI, a test) the command's own summary lines stay plain text.

>>> with progress(total=3, enabled=False) as bar:
...     bar.advance(3)
>>> bar.done
3
>>> with phase("writing the report", total=2) as step:
...     step.advance()
>>> step.done
1
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from types import TracebackType

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    SpinnerColumn,
    Task,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

__all__ = ["CaseProgress", "command_progress", "phase", "progress"]

#: The display of the running command, if one is open (and drawn).
_DISPLAY: ContextVar[Progress | None] = ContextVar("sentencing_progress", default=None)


class _RateColumn(ProgressColumn):
    """Items per second, e.g. ``1.2M cases/s`` (the task's ``unit``: what is counted); nothing
    for a phase that is not a count of items."""

    def render(self, task: Task) -> Text:
        if not task.fields.get("cases", False):
            return Text("")
        unit = task.fields.get("unit", "cases")
        speed = task.finished_speed or task.speed
        if speed is None:
            return Text("" if task.finished else f"- {unit}/s", style="progress.data.speed")
        for scale, suffix in ((1e6, "M"), (1e3, "k")):
            if speed >= scale:
                return Text(f"{speed / scale:.1f}{suffix} {unit}/s", style="progress.data.speed")
        return Text(f"{speed:.0f} {unit}/s", style="progress.data.speed")


class _CountColumn(MofNCompleteColumn):
    """``done/total``, or nothing for a step of unknown length (a spinner)."""

    def render(self, task: Task) -> Text:
        if not task.fields.get("counted", True):
            return Text("")
        return super().render(task)


#: Room the columns beside the description take on a terminal ("done", the bar, ``done/total``
#: of ten million cases, the rate, the times), so that a long path in a description cannot
#: squeeze them out (rich would cut the counts to "30…" first).
_OTHER_COLUMNS = 88


def _fit(description: str, width: int) -> str:
    """``description`` cut in the middle to at most ``width`` characters (at least 24), so that
    both the step and the end of a path (the file's name) stay visible.

    >>> _fit("checking /data/exports/2024/cases.csv", 24)
    'checking /d…24/cases.csv'
    >>> _fit("replaying", 24)
    'replaying'
    """
    width = max(width, 24)
    if len(description) <= width:
        return description
    head = (width - 1) // 2
    tail = width - 1 - head
    return f"{description[:head]}…{description[-tail:]}"


def _new_display(console: Console) -> Progress:
    return Progress(
        SpinnerColumn(finished_text="[green]done"),
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        _CountColumn(),
        _RateColumn(),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )


@contextmanager
def command_progress(enabled: bool = True, console: Console | None = None) -> Iterator[None]:
    """Open the display of a whole command (when ``enabled`` and standard error, or
    ``console``, is a terminal); :func:`progress` and :func:`phase` draw into it."""
    console = console or Console(stderr=True)
    if not enabled or not console.is_terminal or _DISPLAY.get() is not None:
        yield
        return
    display = _new_display(console)
    token = _DISPLAY.set(display)
    display.start()
    try:
        yield
    finally:
        display.stop()
        _DISPLAY.reset(token)


class CaseProgress:
    """Counts done units (cases, steps) and draws them as one row of the display, if any.

    Used as a context manager: on a clean exit the row is shown complete.
    """

    def __init__(
        self,
        total: int | None,
        enabled: bool = True,
        description: str = "replaying",
        console: Console | None = None,
        cases: bool = True,
        unit: str = "cases",
    ) -> None:
        self.total = total
        self.done = 0
        self._own: Progress | None = None
        self._bar = _DISPLAY.get() if enabled else None
        if enabled and self._bar is None:
            console = console or Console(stderr=True)
            if console.is_terminal:  # a display of its own (a library call outside a command)
                self._own = self._bar = _new_display(console)
        self._task: TaskID | None = None
        if self._bar is not None:
            self._task = self._bar.add_task(
                _fit(description, self._bar.console.width - _OTHER_COLUMNS),
                total=total,
                cases=cases,
                counted=total is not None,
                unit=unit,
            )

    def __enter__(self) -> CaseProgress:
        if self._own is not None:
            self._own.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._bar is not None and self._task is not None and exc_type is None:
            end = max(self.total or 0, self.done, 1)
            self._bar.update(self._task, total=end, completed=end)
        if self._own is not None:
            self._own.stop()

    def advance(self, n: int = 1) -> None:
        """Record ``n`` more units."""
        self.done += n
        if self._bar is not None and self._task is not None:
            self._bar.update(self._task, advance=n)


def progress(
    total: int | None, enabled: bool = True, description: str = "replaying", unit: str = "cases"
) -> CaseProgress:
    """A :class:`CaseProgress` for ``total`` cases, or other ``unit`` (``None`` if unknown)."""
    return CaseProgress(total, enabled, description, unit=unit)


def phase(description: str, total: int | None = None) -> CaseProgress:
    """One step of a command (``total`` units, or a spinner when None), drawn only inside an
    open :func:`command_progress`."""
    return CaseProgress(total, _DISPLAY.get() is not None, description, cases=False)
