"""Progress display for long replays: a rich bar with cases/s and time left, on standard error.

:func:`progress` returns a context manager with one method, ``advance(n)``. The bar is shown only
when it is enabled (no ``--quiet``) *and* standard error is a terminal; otherwise (a pipe, a log
file, CI, a test) nothing is drawn and the command's own summary lines stay plain text.

>>> with progress(total=3, enabled=False) as bar:
...     bar.advance(3)
>>> bar.done
3
"""

from __future__ import annotations

from types import TracebackType

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

__all__ = ["CaseProgress", "progress"]


class _RateColumn(ProgressColumn):
    """Items per second, e.g. ``1.2M cases/s`` (``unit``: what is counted)."""

    def __init__(self, unit: str = "cases") -> None:
        super().__init__()
        self.unit = unit

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        unit = self.unit
        if speed is None:
            return Text(f"- {unit}/s", style="progress.data.speed")
        for scale, suffix in ((1e6, "M"), (1e3, "k")):
            if speed >= scale:
                return Text(f"{speed / scale:.1f}{suffix} {unit}/s", style="progress.data.speed")
        if speed < 10:
            return Text(f"{speed:.2f} {unit}/s", style="progress.data.speed")
        return Text(f"{speed:.0f} {unit}/s", style="progress.data.speed")


class CaseProgress:
    """Counts replayed cases; draws a bar when the console is a terminal and it is enabled."""

    def __init__(
        self,
        total: int | None,
        enabled: bool = True,
        description: str = "replaying",
        console: Console | None = None,
        unit: str = "cases",
    ) -> None:
        self.total = total
        self.done = 0
        console = console or Console(stderr=True)
        self._bar: Progress | None = None
        if enabled and console.is_terminal:
            self._bar = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                _RateColumn(unit),
                TimeElapsedColumn(),
                TextColumn("left"),
                TimeRemainingColumn(),
                console=console,
                transient=False,
            )
            self._task = self._bar.add_task(description, total=total)

    def __enter__(self) -> CaseProgress:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._bar is not None:
            self._bar.stop()

    def advance(self, n: int) -> None:
        """Record ``n`` more cases."""
        self.done += n
        if self._bar is not None:
            self._bar.update(self._task, advance=n)


def progress(
    total: int | None, enabled: bool = True, description: str = "replaying", unit: str = "cases"
) -> CaseProgress:
    """A :class:`CaseProgress` for ``total`` cases, or other ``unit`` (``None`` if unknown)."""
    return CaseProgress(total, enabled, description, unit=unit)
