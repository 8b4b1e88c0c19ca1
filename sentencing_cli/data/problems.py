"""One problem in a case table, and the exception that stops reading a file at one.

Every reader, coercer and check of :mod:`sentencing_cli.data` reports what is wrong with a table as
a :class:`Problem`, printed ``file:line:column: message`` with the file named as the user gave it
and the line an editor shows: in a CSV file the header is line 1, so data row ``r`` is line
``r + 1``; in a JSON Lines file (no header) row and line are the same; a Parquet file has no lines
and its rows are counted from 1. Row 0 means the header or the file as a whole (printed
``header``).

A CSV file whose quoted fields hold line breaks (a multi-line text cell, a header name on two
lines), or with empty lines before a record (which Arrow skips: they are no rows), has more lines
than records: there a problem carries the file's :class:`LineMap`
(:class:`~sentencing_cli.data.sniff.CsvLines`, which the quote scan of the file attaches to its
:class:`~sentencing_cli.data.sniff.CsvQuotes`) and names the line its record starts on, which a
second scan of the file finds when the problem is first printed: nothing is counted while a table
is read (:func:`located`, :func:`line_of`).

In JSON (:meth:`Problem.to_dict`) ``row`` is always the data row (1 = the first record, as the
``row`` column of the predictions counts them; 0 the header or the file) and ``line`` the line
printed. A problem found in the bytes of the file before its records are read (undecodable bytes,
a NUL byte, a quote never closed) has the same ``row``, that of the record holding the byte, and
as ``line`` the line of that byte itself (:class:`AtLine`), which in a record spanning several
lines may come after the line the record starts on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from sentencing_cli.errors import DataError

__all__ = [
    "AtLine",
    "LineMap",
    "Problem",
    "ProblemError",
    "fatal",
    "line_of",
    "located",
    "one_line",
    "printable",
    "where_in",
]


class LineMap(Protocol):
    """The line an editor shows for each data row of one file, where that is not ``r + 1``."""

    def line(self, row: int) -> int:
        """The physical line (1-based) data row ``row`` (1-based) starts on."""
        ...  # pragma: no cover


@dataclass(frozen=True)
class AtLine:
    """The :class:`LineMap` of one problem found at a byte of the file (undecodable bytes, a NUL
    byte, a quote never closed) rather than in a record read: the line of that byte, whatever
    the row (in a record spanning several lines, it may come after the line the record starts
    on).

    >>> str(Problem("c.csv", 2, None, "NUL byte", lines=AtLine(7)))
    'c.csv:7:-: NUL byte'
    """

    at: int

    def line(self, row: int) -> int:
        """The line of the byte (``row``: the data row holding it)."""
        return self.at


def line_of(file: str, row: int, lines: LineMap | None = None) -> int:
    """The line an editor shows for data row ``row`` of ``file`` (CSV: after the header line);
    ``lines``: the file's :class:`LineMap` when its records and lines differ.

    >>> (
    ...     line_of("data/c.csv", 1),
    ...     line_of("c.jsonl", 1),
    ...     line_of("c.parquet", 1),
    ...     line_of("c.CSV", 0),
    ... )
    (2, 1, 1, 0)
    """
    if row > 0 and lines is not None:
        return lines.line(row)
    return row + 1 if row > 0 and file.lower().endswith(".csv") else row


def where_in(file: str, row: int, lines: LineMap | None = None) -> str:
    """``line N`` (CSV, JSON Lines) or ``row N`` (Parquet) for data row ``row`` of ``file``
    (``lines`` as for :func:`line_of`).

    >>> where_in("c.csv", 3), where_in("c.parquet", 3)
    ('line 4', 'row 3')
    """
    kind = "row" if file.lower().endswith(".parquet") else "line"
    return f"{kind} {line_of(file, row, lines)}"


@dataclass(frozen=True)
class Problem:
    """One problem in a case table, printed as ``file:line:column: message``.

    ``row`` is the data row (1 = the first record); it is printed as the line an editor shows
    (:attr:`line`). ``row`` 0 stands for the header or the whole file (printed ``header``),
    ``column`` None for no particular column (printed ``-``). ``lines``: the file's
    :class:`LineMap` when its records and lines differ (see the module's docstring); it is not
    part of the problem's value (equality, ``repr``).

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
    lines: LineMap | None = field(default=None, compare=False, repr=False)

    @property
    def line(self) -> int:
        """The line an editor shows for the problem's row (0: the header or the file)."""
        return line_of(self.file, self.row, self.lines)

    def __str__(self) -> str:
        row = "header" if self.row == 0 else str(self.line)
        tag = "warning: " if self.severity == "warning" else ""
        text = f"{self.file}:{row}:{self.column or '-'}: {tag}{self.message}"
        return text if text.isprintable() else printable(text)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``row`` 0 for header or file; ``line`` as an editor shows it)."""
        return {
            "row": self.row,
            "line": self.line,
            "column": self.column,
            "severity": self.severity,
            "message": self.message,
        }


def located(problems: list[Problem], lines: LineMap | None) -> list[Problem]:
    """``problems`` naming their lines by ``lines`` (their file's :class:`LineMap`; nothing is
    read here, only when a line is asked for): copies; the same list when ``lines`` is None. A
    problem that has a map of its own (:class:`AtLine`) keeps it.

    >>> class Twice:
    ...     def line(self, row: int) -> int:
    ...         return 2 * row
    >>> found = [Problem("c.csv", 3, "x", "bad"), Problem("c.csv", 0, None, "in the header")]
    >>> [str(p) for p in located(found, Twice())]
    ['c.csv:6:x: bad', 'c.csv:header:-: in the header']
    """
    if lines is None:
        return problems
    return [
        p
        if p.row <= 0 or p.lines is not None
        else Problem(p.file, p.row, p.column, p.message, p.severity, lines)
        for p in problems
    ]


class ProblemError(DataError):
    """A :class:`DataError` that stops reading a file, carrying its :class:`Problem`."""

    def __init__(self, problem: Problem) -> None:
        super().__init__(str(problem))
        self.problem = problem


def fatal(
    path: Path,
    message: str,
    row: int = 0,
    column: str | None = None,
    lines: LineMap | None = None,
) -> ProblemError:
    """The :class:`ProblemError` for ``path`` (named as given), to be raised by the caller;
    ``lines``: the file's :class:`LineMap` when its records and lines differ.

    >>> str(fatal(Path("x/c.csv"), "no such file"))
    'x/c.csv:header:-: no such file'
    """
    return ProblemError(Problem(str(path), row, column, message, lines=lines))


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (Arrow's messages span several).

    >>> one_line(ValueError("a\\n  b"))
    'a b'
    """
    return " ".join(str(exc).split())


def printable(text: str) -> str:
    """``text`` on one line: control characters (a newline in a column name...) escaped.

    >>> printable("a\\nb\\tc")
    'a\\\\nb\\\\tc'
    """
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)
