"""One problem in a case table, and the exception that stops reading a file at one.

Every reader, coercer and check of :mod:`sentencing_cli.data` reports what is wrong with a table as
a :class:`Problem`, printed ``file:row:column: message``. Row numbers: row 1 is the first data
record (the line after the header in a CSV file; the first line of a JSON Lines file, which has no
header); row 0 means the header or the file as a whole.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sentencing_cli.errors import DataError

__all__ = ["Problem", "ProblemError", "fatal", "one_line"]


@dataclass(frozen=True)
class Problem:
    """One problem in a case table, printed as ``file:row:column: message``.

    ``row`` 0 stands for the header or the whole file (printed ``header``), ``column`` None for
    no particular column (printed ``-``).

    >>> str(Problem("cases.csv", 17, "judgment_date", "impossible date '2023-02-30'"))
    "cases.csv:17:judgment_date: impossible date '2023-02-30'"
    >>> str(Problem("c.csv", 3, "sentence_months", "above the bound", "warning"))
    'c.csv:3:sentence_months: warning: above the bound'
    """

    file: str
    row: int
    column: str | None
    message: str
    severity: str = "error"

    def __str__(self) -> str:
        row = "header" if self.row == 0 else str(self.row)
        tag = "warning: " if self.severity == "warning" else ""
        return f"{self.file}:{row}:{self.column or '-'}: {tag}{self.message}"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``row`` 0 for header or file)."""
        return {
            "row": self.row,
            "column": self.column,
            "severity": self.severity,
            "message": self.message,
        }


class ProblemError(DataError):
    """A :class:`DataError` that stops reading a file, carrying its :class:`Problem`."""

    def __init__(self, problem: Problem) -> None:
        super().__init__(str(problem))
        self.problem = problem


def fatal(path: Path, message: str, row: int = 0, column: str | None = None) -> ProblemError:
    """The :class:`ProblemError` for ``path`` (by its file name), to be raised by the caller.

    >>> str(fatal(Path("x/c.csv"), "no such file"))
    'c.csv:header:-: no such file'
    """
    return ProblemError(Problem(path.name, row, column, message))


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (Arrow's messages span several).

    >>> one_line(ValueError("a\\n  b"))
    'a b'
    """
    return " ".join(str(exc).split())
