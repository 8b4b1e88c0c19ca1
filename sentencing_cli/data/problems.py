"""One problem in a case table, and the exception that stops reading a file at one.

Every reader, coercer and check of :mod:`sentencing_cli.data` reports what is wrong with a table as
a :class:`Problem`, printed ``file:line:column: message`` with the file named as the user gave it
and the line an editor shows: in a CSV file the header is line 1, so data row ``r`` is line
``r + 1`` (a record with a quoted field spanning several lines counts as one); in a JSON Lines
file (no header) row and line are the same; a Parquet file has no lines and its rows are counted
from 1. Row 0 means the header or the file as a whole (printed ``header``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sentencing_cli.errors import DataError

__all__ = ["Problem", "ProblemError", "fatal", "line_of", "one_line", "where_in"]


def line_of(file: str, row: int) -> int:
    """The line an editor shows for data row ``row`` of ``file`` (CSV: after the header line).

    >>> (
    ...     line_of("data/c.csv", 1),
    ...     line_of("c.jsonl", 1),
    ...     line_of("c.parquet", 1),
    ...     line_of("c.CSV", 0),
    ... )
    (2, 1, 1, 0)
    """
    return row + 1 if row > 0 and file.lower().endswith(".csv") else row


def where_in(file: str, row: int) -> str:
    """``line N`` (CSV, JSON Lines) or ``row N`` (Parquet) for data row ``row`` of ``file``.

    >>> where_in("c.csv", 3), where_in("c.parquet", 3)
    ('line 4', 'row 3')
    """
    kind = "row" if file.lower().endswith(".parquet") else "line"
    return f"{kind} {line_of(file, row)}"


@dataclass(frozen=True)
class Problem:
    """One problem in a case table, printed as ``file:line:column: message``.

    ``row`` is the data row (1 = the first record); it is printed as the line an editor shows
    (:func:`line_of`). ``row`` 0 stands for the header or the whole file (printed ``header``),
    ``column`` None for no particular column (printed ``-``).

    >>> str(Problem("data/cases.csv", 17, "judgment_date", "impossible date '2023-02-30'"))
    "data/cases.csv:18:judgment_date: impossible date '2023-02-30'"
    >>> str(Problem("c.jsonl", 3, "sentence_months", "above the bound", "warning"))
    'c.jsonl:3:sentence_months: warning: above the bound'
    """

    file: str
    row: int
    column: str | None
    message: str
    severity: str = "error"

    def __str__(self) -> str:
        row = "header" if self.row == 0 else str(line_of(self.file, self.row))
        tag = "warning: " if self.severity == "warning" else ""
        text = f"{self.file}:{row}:{self.column or '-'}: {tag}{self.message}"
        return text if text.isprintable() else _printable(text)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``row`` 0 for header or file; ``line`` as an editor shows it)."""
        return {
            "row": self.row,
            "line": line_of(self.file, self.row),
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
    """The :class:`ProblemError` for ``path`` (named as given), to be raised by the caller.

    >>> str(fatal(Path("x/c.csv"), "no such file"))
    'x/c.csv:header:-: no such file'
    """
    return ProblemError(Problem(str(path), row, column, message))


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (Arrow's messages span several).

    >>> one_line(ValueError("a\\n  b"))
    'a b'
    """
    return " ".join(str(exc).split())


def _printable(text: str) -> str:
    """``text`` on one line: control characters (a newline in a column name...) escaped.

    >>> _printable("a\\nb\\tc")
    'a\\\\nb\\\\tc'
    """
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)
