"""Sniffing a case table: its format from the extension, checked against the content while the
file is hashed.

:func:`detect_format` maps the extension to ``csv``, ``parquet`` or ``jsonl``; :func:`scan_bytes`
reads the file once in 1 MB chunks, computing its SHA-256 (recorded in every replay manifest and
model file) and checking on the way that the content matches the extension (Parquet magic bytes,
no NUL bytes in a text file, UTF-8 that decodes). :func:`scan_table` does the same and, for a
CSV file, follows its quoted fields on the way (:class:`CsvQuotes`: a quote left open at the end
of the file, newlines inside quotes, empty lines); :func:`csv_quotes` follows them alone. Where a
quoted field holds a line break, or an empty line (which Arrow skips) comes before a record,
records and lines differ: :class:`CsvLines` then finds, by the same quote scan and only when a
problem's line is asked for, the line each record starts on.
"""

from __future__ import annotations

import bisect
import codecs
import contextlib
import hashlib
import os
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sentencing_cli.data.problems import AtLine, ProblemError, fatal
from sentencing_cli.io.background import Behind

__all__ = [
    "FORMATS",
    "CsvLines",
    "CsvQuotes",
    "byte_place",
    "csv_lines",
    "csv_quotes",
    "detect_format",
    "row_of_line",
    "scan_bytes",
    "scan_table",
]

FORMATS: dict[str, str] = {
    ".csv": "csv",
    ".parquet": "parquet",
    ".pq": "parquet",
    ".jsonl": "jsonl",
    ".ndjson": "jsonl",
}
_CHUNK = 1 << 20
#: Chunks the quote scan may lag behind the hash (:func:`scan_table`).
QUOTE_BEHIND = 4
_QUOTE, _COMMA, _LF, _CR = 0x22, 0x2C, 0x0A, 0x0D
#: Bytes after which a quote opens a quoted field (Arrow's and Python's CSV rule: only at the
#: start of a field; elsewhere it is an ordinary character).
_FIELD_START = (_COMMA, _LF, _CR)
#: By byte value: whether a quote after it may open a field under the parity rule (after a quote:
#: the second of a pair).
_OPENS_AFTER = np.zeros(256, dtype=bool)
_OPENS_AFTER[[*_FIELD_START, _QUOTE]] = True
_BOM = b"\xef\xbb\xbf"


def detect_format(path: str | Path) -> str:
    """``csv``, ``parquet`` or ``jsonl`` from the file extension.

    >>> detect_format("x/cases.CSV"), detect_format("a.parquet"), detect_format("b.jsonl")
    ('csv', 'parquet', 'jsonl')
    """
    p = Path(path)
    fmt = FORMATS.get(p.suffix.lower())
    if fmt is None:
        known = ", ".join(sorted(FORMATS))
        raise fatal(p, f"unknown file type {p.suffix or '(none)'!r}; expected one of {known}")
    return fmt


def row_of_line(fmt: str, line: int) -> int:
    """Data-row number of a 1-based physical line (CSV has a header line).

    >>> row_of_line("csv", 1), row_of_line("csv", 5), row_of_line("jsonl", 5)
    (0, 4, 5)
    """
    return max(line - 1, 0) if fmt == "csv" else line


def _guess(chunk: bytes) -> str:
    """A hint for bytes that are not UTF-8: GB18030 (a superset of GBK and GB2312, common in
    Chinese court exports) if they decode as that, else a general one."""
    try:
        chunk.decode("gb18030")
    except UnicodeDecodeError:
        return "pass --encoding with the file's encoding (for example gb18030, gbk or big5)"
    return (
        "they decode as GB18030: if that is the file's encoding (or GBK), pass --encoding gb18030"
    )


@dataclass(frozen=True)
class CsvQuotes:
    """What a byte scan of a CSV file found about its quoted fields.

    Attributes:
        open_quote: byte offset of a quote opened and never closed (the file ends inside the
            quoted field), or None.
        open_line: the physical line (1-based) of that quote; 0 when there is none.
        open_record: byte offset of the start of the record holding that quote.
        newlines: whether a quoted field holds a line break (``\\n`` or ``\\r``): Arrow must
            then find record boundaries quote by quote (``newlines_in_values``).
        blank_lines: whether the file has an empty line before a record (a line end right
            after a line end: ``\\n\\n``, ``\\r\\n\\r\\n``, ``\\r\\r``), which Arrow skips and
            numbers no row for; empty lines at the end of the file only are not counted
            (nothing after them is numbered). Found by the bytes alone: it may also be set by
            an empty line inside a quoted field (then ``newlines`` is set too).
        lines: where either is set (:attr:`differ`), the line each data row starts on
            (:class:`CsvLines`, which reads nothing until asked); None otherwise (data row
            ``r`` is line ``r + 1``). Not part of the value (equality, ``repr``).
    """

    open_quote: int | None = None
    open_line: int = 0
    open_record: int = 0
    newlines: bool = False
    blank_lines: bool = False
    lines: CsvLines | None = field(default=None, compare=False, repr=False)

    @property
    def differ(self) -> bool:
        """Whether the file's records and lines differ: data row ``r`` is not always line
        ``r + 1`` (a quoted line break, or an empty line Arrow skips)."""
        return self.newlines or self.blank_lines


class _QuoteScan:
    """Follows, chunk by chunk, whether each byte of a CSV file is inside a quoted field.

    A quote opens a quoted field only at the start of a field; inside, a quote closes it (two in
    a row stand for one quote, which reads as a close and a reopen); anywhere else it is an
    ordinary character (Arrow's rule, and Python's). A quoted field is usually RFC 4180's: every
    quote outside one opens one, so the state after a quote is the parity of the quotes so far,
    computed on the whole chunk at once. A chunk where that does not hold (a stray quote in an
    unquoted field, ``12" pipe``) is followed quote by quote, still never byte by byte.

    On the way it looks for an empty line (:attr:`CsvQuotes.blank_lines`), until it finds one:
    a few vectorised comparisons a chunk (:meth:`_blank`), on this thread, not the hash's.
    """

    #: Whether :meth:`feed` looks for empty lines (not for the record scan of :class:`CsvLines`,
    #: which counts them itself).
    finds_blanks = True

    def __init__(self) -> None:
        self.offset = 0  # of the next chunk
        self.lines = 0  # newlines before the next chunk
        self.inside = False  # whether the next chunk starts inside a quoted field
        self.prev = _LF  # the byte before the next chunk (the file start reads as a field start)
        self.last_close = -2  # offset of the last quote that closed a field
        self.record = 0  # offset of the start of the record the next chunk starts in
        self.open_quote = 0  # offset of the last quote that opened a field, and its line
        self.open_line = 0
        self.open_record = 0  # offset of the start of its record
        self.newlines = False
        self.blank = False  # an empty line found, with a record after it
        self.blank_tail = False  # an empty line found in the line ends the chunks so far end in
        self._masks: np.ndarray | None = None  # (the comparisons of _blank)

    def feed(self, chunk: bytes, lines: int | None = None) -> None:
        """Follow the next ``chunk`` of the file (``lines``: its count of ``\\n`` if known)."""
        if not chunk:
            return
        if lines is None:
            lines = chunk.count(b"\n")
        if self.offset == 0 and chunk.startswith(_BOM):  # the byte after it starts a field
            self.offset = len(_BOM)
            chunk = chunk[len(_BOM) :]
            if not chunk:
                return
        lf: np.ndarray | None = None
        if self.inside or b'"' in chunk:
            lf = self._quoted(chunk)
        else:  # no quote, nothing inside one: every line break ends a record
            last = chunk.rfind(b"\n")
            if last >= 0:
                self.record = self.offset + last + 1
        if self.finds_blanks and not self.blank:
            self._blank(chunk, lf)
        self.lines += lines
        self.offset += len(chunk)
        self.prev = chunk[-1]

    def _blank(self, chunk: bytes, lf: np.ndarray | None) -> None:
        """Look for an empty line in ``chunk`` and at its start (after the chunk before): a line
        end (``\\n``, ``\\r\\n`` or a lone ``\\r``) right after one, which shows as ``\\n\\n``,
        ``\\n\\r`` or ``\\r\\r`` (``\\r\\n`` is one line end). ``lf``: the chunk's ``\\n``
        offsets, if known. Only where one is found is it placed: with a byte that is no line end
        after it (in this chunk or a later one), it is before a record.

        The comparisons write into masks kept from chunk to chunk: a new megabyte array each
        time would cost more in page faults than the comparisons themselves."""
        arr = np.frombuffer(chunk, dtype=np.uint8)
        ends = (_LF, _CR)
        if self.blank_tail:  # (the chunks so far end in line ends holding an empty line)
            self.blank = bool(chunk.strip(b"\r\n"))
            return
        at_start = self.prev in ends and arr[0] in ends and not (self.prev == _CR and arr[0] == _LF)
        found = at_start
        n = arr.size
        if not found and n > 1:
            if self._masks is None or self._masks.shape[1] < n:
                self._masks = np.empty((3, max(n, _CHUNK)), dtype=bool)
            is_lf, is_cr, pair = self._masks[0, :n], self._masks[1, :n], self._masks[2, : n - 1]
            if lf is None:
                np.equal(arr, _LF, out=is_lf)
                found = bool(np.logical_and(is_lf[:-1], is_lf[1:], out=pair).any())
            else:  # (a few thousand offsets)
                found = bool((np.diff(lf) == 1).any())
            if not found and b"\r" in chunk:
                np.equal(arr, _CR, out=is_cr)
                found = bool(np.logical_and(is_cr[:-1], is_cr[1:], out=pair).any())
                if not found and lf is None:
                    found = bool(np.logical_and(is_lf[:-1], is_cr[1:], out=pair).any())
                elif not found:
                    inner = lf[:-1] if lf.size and lf[-1] == n - 1 else lf
                    found = bool(is_cr[inner + 1].any())
        if not found:
            return
        # where: the first (a later one is no earlier than it), then whether a record follows
        first = 0
        if not at_start:
            first = min(i for p in (b"\n\n", b"\n\r", b"\r\r") if (i := chunk.find(p)) >= 0)
        if len(chunk.rstrip(b"\r\n")) > first:
            self.blank = True
        else:
            self.blank_tail = True

    def _quoted(self, chunk: bytes) -> np.ndarray:
        """Follow a chunk holding a quote (or starting inside a quoted field); its ``\\n``
        offsets."""
        arr = np.frombuffer(chunk, dtype=np.uint8)
        toggles = self._toggles(arr, np.flatnonzero(arr == _QUOTE))
        lf = np.flatnonzero(arr == _LF)
        # a line break is inside a quoted field when an odd number of toggles precede it
        lf_in = (np.searchsorted(toggles, lf) + self.inside) % 2 == 1
        lf_out = lf[~lf_in]
        record = self.record  # (the record the chunk starts in)
        if lf_out.size:
            self.record = self.offset + int(lf_out[-1]) + 1
        if not self.newlines:
            self.newlines = bool(lf_in.any())
            if not self.newlines and b"\r" in chunk:
                cr = np.flatnonzero(arr == _CR)
                self.newlines = bool(((np.searchsorted(toggles, cr) + self.inside) % 2).any())
        if not toggles.size:
            return lf
        inside = (toggles.size + self.inside) % 2 == 1
        if inside or toggles[-1] == arr.size - 1:  # (a quote there may be the first of a pair)
            self._opened(toggles, lf, lf_out, record)
        closes = toggles[int(not self.inside) :: 2]  # toggles alternate: (close,) open, close...
        if closes.size:
            self.last_close = self.offset + int(closes[-1])
        self.inside = inside
        return lf

    def _opened(self, toggles: np.ndarray, lf: np.ndarray, lf_out: np.ndarray, record: int) -> None:
        """Note the last quote of the chunk that opened a field: the last open that is not the
        second quote of a pair (an open right after a close). None: the one noted before."""
        first = int(self.inside)
        opens = toggles[first::2]
        for i in range(opens.size - 1, -1, -1):
            k = first + 2 * i - 1  # the toggle before
            before = int(toggles[k]) if k >= 0 else self.last_close - self.offset
            opened = int(opens[i])
            if opened - 1 != before:
                self.open_quote = self.offset + opened
                self.open_line = self.lines + int(np.searchsorted(lf, opened)) + 1
                j = int(np.searchsorted(lf_out, opened))
                self.open_record = self.offset + int(lf_out[j - 1]) + 1 if j else record
                return

    def _toggles(self, arr: np.ndarray, quotes: np.ndarray) -> np.ndarray:
        """The quotes of a chunk that open or close a quoted field, in order."""
        opens = quotes[int(self.inside) :: 2]  # under the parity rule
        if not opens.size:
            return quotes
        if opens[0] == 0:  # the byte before is the previous chunk's last
            ok = bool(_OPENS_AFTER[self._prev_byte()]) and _OPENS_AFTER[arr[opens[1:] - 1]].all()
        else:
            ok = _OPENS_AFTER[arr[opens - 1]].all()
        if ok:
            return quotes
        before = arr[np.maximum(quotes - 1, 0)]  # (a copy)
        if quotes[0] == 0:
            before[0] = self._prev_byte()
        return self._toggles_one_by_one(quotes, before)

    def _prev_byte(self) -> int:
        """The byte before the chunk; a quote only if it closed a field (else an ordinary one)."""
        closed = self.last_close == self.offset - 1
        return self.prev if self.prev != _QUOTE or closed else 0

    def _toggles_one_by_one(self, quotes: np.ndarray, before: np.ndarray) -> np.ndarray:
        inside, last_close, out = self.inside, self.last_close - self.offset, []
        field_start = set(_FIELD_START)
        for q, b in zip(quotes.tolist(), before.tolist(), strict=True):
            if inside:
                inside, last_close = False, q
                out.append(q)
            elif b in field_start or q - 1 == last_close:
                inside = True
                out.append(q)
        return np.asarray(out, dtype=np.int64)

    def result(self) -> CsvQuotes:
        """What the scan found, once the whole file has been fed."""
        blank = self.blank
        if not self.inside:
            return CsvQuotes(newlines=self.newlines, blank_lines=blank)
        return CsvQuotes(self.open_quote, self.open_line, self.open_record, self.newlines, blank)


def csv_quotes(path: str | Path, encoding: str = "utf-8") -> CsvQuotes:
    """The quoted fields of a CSV file (:class:`CsvQuotes`), from a scan of its bytes alone
    (``encoding``: the file's, for :attr:`CsvQuotes.lines`).

    >>> from sentencing_cli.data.paths import sample_dir
    >>> csv_quotes(sample_dir() / "cases.csv")
    CsvQuotes(open_quote=None, open_line=0, open_record=0, newlines=False, blank_lines=False)
    """
    scan = _QuoteScan()
    with Path(path).open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            scan.feed(chunk)
    return _with_lines(scan.result(), Path(path), encoding)


def _with_lines(quotes: CsvQuotes, path: Path, encoding: str) -> CsvQuotes:
    """``quotes`` with the file's :class:`CsvLines` where its records and lines differ (a
    quoted line break, an empty line: :attr:`CsvQuotes.differ`)."""
    return replace(quotes, lines=CsvLines(path, encoding)) if quotes.differ else quotes


class _RecordScan(_QuoteScan):
    """A :class:`_QuoteScan` that also notes the line each data record starts on.

    A line ends at ``\\n``, ``\\r\\n`` or a lone ``\\r`` (as editors, Python's csv module and
    Arrow count them), a record at a line end outside quotes. The first record is the header; an
    empty one (a blank line) is no record: Arrow skips it, and numbers the rows without it. A chunk
    fed may end with ``\\r`` only at the end of the file (whether that ends a line of its own
    depends on the byte after it); :meth:`finish` counts a last record without a line end.
    """

    finds_blanks = False  # (it counts them itself)

    def __init__(self) -> None:
        super().__init__()
        self.breaks = 0  # line ends before the next chunk
        self.last_end = -1  # offset of the last byte of the last record's line end
        self.start_line = 1  # the line the record after it starts on
        self.header = True  # whether the next record is the header
        self.starts: list[np.ndarray] = []  # the lines the data records found start on
        self.n = 0  # data records found
        self._chunk_toggles: np.ndarray | None = None

    def _toggles(self, arr: np.ndarray, quotes: np.ndarray) -> np.ndarray:
        self._chunk_toggles = super()._toggles(arr, quotes)
        return self._chunk_toggles

    def feed(self, chunk: bytes, lines: int | None = None) -> None:
        body, offset, inside = chunk, self.offset, self.inside
        if offset == 0 and chunk.startswith(_BOM):  # (as the quote scan: before the first field)
            body, offset = chunk[len(_BOM) :], len(_BOM)
            self.last_end = offset - 1
        self._chunk_toggles = None
        super().feed(chunk, lines)
        if body:
            toggles = self._chunk_toggles
            self._records(np.frombuffer(body, dtype=np.uint8), offset, inside, toggles)

    def _records(
        self, arr: np.ndarray, offset: int, inside: bool, toggles: np.ndarray | None
    ) -> None:
        ends = np.flatnonzero(arr == _LF)
        cr = np.flatnonzero(arr == _CR)
        if cr.size:  # a lone \r ends a line; one before \n is part of that line end
            ends = np.union1d(ends, cr[arr[np.minimum(cr + 1, arr.size - 1)] != _LF])
        if not ends.size:
            return
        if toggles is None or not toggles.size:
            out = np.full(ends.size, not inside)
        else:  # outside quotes: an even number of toggles before (as the quote scan's)
            out = (np.searchsorted(toggles, ends) + inside) % 2 == 0
        line = self.breaks + np.flatnonzero(out) + 1  # the line each record's line end ends
        self.breaks += int(ends.size)
        ends = ends[out]
        if not ends.size:
            return
        crlf = (arr[ends] == _LF) & (arr[np.maximum(ends - 1, 0)] == _CR) & (ends > 0)
        first = offset + ends - crlf  # each line end's first byte
        before = np.concatenate(([self.last_end], offset + ends[:-1]))  # the line end before
        starts = np.concatenate(([self.start_line], line[:-1] + 1))
        record = first > before + 1  # at least one byte (else a blank line)
        if self.header:
            record[0] = False
            self.header = False
        if record.any():
            self.starts.append(starts[record])
            self.n += int(np.count_nonzero(record))
        self.last_end = offset + int(ends[-1])
        self.start_line = int(line[-1]) + 1

    def finish(self) -> None:
        """At the end of the file: the last record, when no line end follows it."""
        if self.offset > self.last_end + 1:
            if self.header:
                self.header = False
            else:
                self.starts.append(np.array([self.start_line], dtype=np.int64))
                self.n += 1
        self.last_end = self.offset - 1


class CsvLines:
    """The line an editor shows for each data row of a CSV file whose quoted fields hold line
    breaks, or with empty lines (a :class:`~sentencing_cli.data.problems.LineMap`): the line its
    record starts on.

    Nothing is read until a line is asked for (:meth:`line`; reading a table counts nothing):
    then the file is scanned from where the last question left it, up to that row only, by the
    quote scan (:class:`_QuoteScan`) of its text as UTF-8 (another ``encoding`` is transcoded on
    the way, as Arrow reads it), keeping 8 bytes a row scanned. ``newlines``: whether the file
    has such line breaks or empty lines (:attr:`CsvQuotes.differ`); None for a caller that does
    not know (looked up at the first question: without them, data row ``r`` is line ``r + 1``).
    A file that can no longer be read gives
    ``r + 1``: a problem is still printed.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     f = Path(d) / "c.csv"
    ...     _ = f.write_bytes(b'id,"note\\non two lines"\\r\\na,"x\\ny\\nz"\\r\\n\\r\\nb,w\\r\\n')
    ...     [CsvLines(f).line(r) for r in (1, 2)]
    [3, 7]
    """

    def __init__(
        self, path: str | Path, encoding: str = "utf-8", newlines: bool | None = True
    ) -> None:
        self.path = Path(path)
        self.encoding = encoding
        self._newlines = newlines
        self._lock = threading.Lock()
        self._scan: _RecordScan | None = None
        self._decoder: codecs.IncrementalDecoder | None = None
        self._read = 0  # bytes of the file scanned
        self._done = False
        self._broken = False
        self._parts: list[np.ndarray] = []  # the start lines of the data rows, in parts
        self._counts: list[int] = []  # the rows up to the end of each part

    def line(self, row: int) -> int:
        """The line data row ``row`` (1-based) starts on; ``row`` itself for the header (0)."""
        if row <= 0:
            return row
        with self._lock:
            if not self._broken:
                try:
                    if self._newlines is None:
                        self._newlines = csv_quotes(self.path).differ
                    if self._newlines:
                        self._scan_to(row)
                except (OSError, ValueError):  # (moved, removed, or not what it was)
                    self._broken = True
            if self._newlines and not self._broken and self._counts and row <= self._counts[-1]:
                k = bisect.bisect_left(self._counts, row)
                return int(self._parts[k][row - 1 - (self._counts[k - 1] if k else 0)])
        return row + 1

    def _scan_to(self, row: int) -> None:
        scan = self._scan
        if scan is None:
            scan = self._scan = _RecordScan()
            if codecs.lookup(self.encoding).name != "utf-8":
                self._decoder = codecs.getincrementaldecoder(self.encoding)(errors="replace")
        if self._done or scan.n >= row:
            return
        with self.path.open("rb") as fh:
            fh.seek(self._read)
            while scan.n < row:
                raw = fh.read(_CHUNK)
                data = self._utf8(raw, final=not raw)
                while data.endswith(b"\r") and raw:  # a line end of its own? the next byte says
                    more = fh.read(1)
                    raw += more
                    data += self._utf8(more, final=not more)
                    if not more:
                        break
                self._read += len(raw)
                scan.feed(data)
                if not raw:
                    scan.finish()
                    self._done = True
                if scan.starts:
                    for part in scan.starts:
                        self._parts.append(part)
                        self._counts.append((self._counts[-1] if self._counts else 0) + part.size)
                    scan.starts = []
                if self._done:
                    return

    def _utf8(self, raw: bytes, final: bool) -> bytes:
        """``raw`` as UTF-8 (a UTF-8 file as it is)."""
        if self._decoder is None:
            return raw
        return self._decoder.decode(raw, final).encode("utf-8", errors="replace")


def byte_place(path: str | Path, offset: int, encoding: str = "utf-8") -> tuple[int, int]:
    """The data row (1-based; 0 in the header) of the CSV record holding the byte at ``offset``
    of the file, numbered as Arrow numbers its records (an empty line is none), and the line of
    that byte (1-based, as an editor counts them: after ``\\n``, ``\\r\\n`` or a lone ``\\r``).

    For a problem found in the bytes of the file, before any record is read (undecodable
    bytes, a NUL byte, a quote never closed): the record scan of :class:`CsvLines` over the
    bytes before ``offset`` (another ``encoding`` transcoded as there), only then.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     f = Path(d) / "c.csv"
    ...     _ = f.write_bytes(b'id,note\\r\\na,"x\\ny"\\r\\n\\r\\nb,\\x00\\r\\n')
    ...     byte_place(f, 22), byte_place(f, 3)
    ((2, 5), (0, 1))
    """
    scan = _RecordScan()
    decoder = None
    if codecs.lookup(encoding).name != "utf-8":
        decoder = codecs.getincrementaldecoder(encoding)(errors="replace")

    def utf8(raw: bytes, final: bool) -> bytes:
        if decoder is None:
            return raw
        return decoder.decode(raw, final).encode("utf-8", errors="replace")

    with Path(path).open("rb") as fh:
        left = offset
        while left > 0:
            raw = fh.read(min(_CHUNK, left))
            if not raw:
                break
            left -= len(raw)
            data = utf8(raw, left <= 0)
            while data.endswith(b"\r") and left > 0:  # (a \r\n is fed in one chunk)
                more = fh.read(1)
                if not more:
                    break
                left -= 1
                data += utf8(more, left <= 0)
            scan.feed(data)
            scan.starts.clear()  # (the lines the records start on: not needed here)
    return (0 if scan.header else scan.n + 1), scan.breaks + 1


def csv_lines(path: str | Path, encoding: str = "utf-8") -> CsvLines | None:
    """For a caller that has not scanned the file: its :class:`CsvLines` if it is a CSV file
    (which looks, at its first question, whether its quoted fields hold line breaks or it has
    empty lines), else None."""
    p = Path(path)
    return CsvLines(p, encoding, newlines=None) if FORMATS.get(p.suffix.lower()) == "csv" else None


def scan_bytes(path: str | Path, encoding: str = "utf-8") -> str:
    """SHA-256 of the file, checking on the way that its content matches its extension
    (:func:`scan_table`).

    >>> from sentencing_cli.data.paths import sample_dir
    >>> len(scan_bytes(sample_dir() / "cases.csv"))
    64
    """
    return scan_table(path, encoding)[0]


def scan_table(path: str | Path, encoding: str = "utf-8") -> tuple[str, CsvQuotes | None]:
    """SHA-256 of the file, checking on the way that its content matches its extension, and
    the quoted fields of a CSV file (:class:`CsvQuotes`; None for another format).

    Raises :class:`~sentencing_cli.errors.DataError` for a missing file, a ``.parquet`` without
    the ``PAR1`` magic bytes, a text file holding binary data (NUL bytes, or a Parquet file) or
    bytes that do not decode in ``encoding`` (UTF-8 unless told; the message suggests
    ``--encoding``).

    >>> from sentencing_cli.data.paths import sample_dir
    >>> scan_table(sample_dir() / "cases.csv")[1].newlines
    False
    """
    p = Path(path)
    fmt = detect_format(p)
    quotes = _QuoteScan() if fmt == "csv" else None
    if not p.is_file():
        raise fatal(p, "no such file")
    digest = hashlib.sha256()
    decoder = codecs.getincrementaldecoder(encoding)()
    name = "UTF-8" if codecs.lookup(encoding).name == "utf-8" else encoding
    lines = 0
    offset = 0
    # The quote scan follows the chunks in a thread of its own, at most QUOTE_BEHIND chunks
    # behind the hash and the decoding check (both cost about as much; numpy and hashlib
    # release the GIL): at 10 M cases of a CSV with quoted text, 3.3 s alone, 5.4 s with the
    # scan in this thread.
    follow: Any = contextlib.nullcontext()
    if quotes is not None:
        follow = Behind(lambda item: quotes.feed(*item), QUOTE_BEHIND, "sentencing-quotes")
    with p.open("rb") as fh, follow:
        head = fh.read(4)
        fh.seek(0)
        if fmt == "parquet":
            size = p.stat().st_size
            fh.seek(max(size - 4, 0))
            tail = fh.read(4)
            fh.seek(0)
            if head != b"PAR1" or tail != b"PAR1" or size < 12:
                raise fatal(p, "not a Parquet file (the PAR1 magic bytes are missing)")
        elif head == b"PAR1":
            raise fatal(p, f"this is a Parquet file, not {fmt.upper()}; rename it to .parquet")
        while chunk := fh.read(_CHUNK):
            digest.update(chunk)
            if fmt == "parquet":
                continue
            nul = chunk.find(b"\0")
            if nul >= 0:
                msg = f"binary data (NUL byte at offset {offset + nul}), not {fmt}"
                before = lines + chunk.count(b"\n", 0, nul)
                raise _at_byte(p, fmt, msg, offset + nul, before, encoding)
            try:
                decoder.decode(chunk)
            except UnicodeDecodeError as exc:
                where = f"undecodable bytes: not {name} at byte offset {offset + exc.start}"
                hint = f"; {_guess(chunk)}" if name == "UTF-8" else ""
                before = lines + chunk.count(b"\n", 0, exc.start)
                raise _at_byte(p, fmt, where + hint, offset + exc.start, before, encoding) from None
            n_lf = chunk.count(b"\n")
            if quotes is not None:
                follow.put((chunk, n_lf))
            lines += n_lf
            offset += len(chunk)
        if fmt != "parquet":
            try:
                decoder.decode(b"", final=True)
            except UnicodeDecodeError:
                raise fatal(
                    p, f"undecodable bytes: truncated {name} at the end of the file"
                ) from None
    if quotes is None:
        return digest.hexdigest(), None
    return digest.hexdigest(), _with_lines(quotes.result(), p, encoding)


def _at_byte(
    path: Path, fmt: str, message: str, offset: int, lines: int, encoding: str
) -> ProblemError:
    """The error for a problem at byte ``offset`` of a text file, after ``lines`` ``\\n``: in a
    CSV file, in the data row of the record holding it, on the line of that byte
    (:func:`byte_place`); in a JSON Lines file, on line (and row) ``lines + 1``."""
    if fmt != "csv":
        return fatal(path, message, row_of_line(fmt, lines + 1))
    try:
        row, line = byte_place(path, offset, encoding)
    except OSError:  # (moved, removed): the line counted, its row as if one line a record
        row, line = row_of_line(fmt, lines + 1), lines + 1
    return fatal(path, message, row, lines=AtLine(line))


@dataclass(frozen=True)
class FileStamp:
    """What the file system says of a file: which file it is, its size and its last change.

    A command hashes a table (:func:`scan_bytes`) before it reads it, and may read it more than
    once (the key scan, the check, the replay): a file still being written, or replaced, would
    be replayed other than what the manifest's hash says. The stamp is taken before the hash
    and compared after the last read (:meth:`check`).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     f = Path(d) / "cases.csv"
    ...     _ = f.write_text("a\\n1\\n")
    ...     stamp = FileStamp.of(f)
    ...     stamp.check(f)  # unchanged: nothing happens
    ...     _ = f.open("a").write("2\\n")
    ...     stamp.check(f)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    sentencing_cli.data.problems.ProblemError: .../cases.csv:header:-: changed while it was read ...
    """

    device: int
    inode: int
    size: int
    mtime_ns: int

    @classmethod
    def of(cls, path: str | Path) -> FileStamp:
        """The stamp of ``path`` now (a missing file: the one-line error :func:`scan_bytes`
        gives)."""
        try:
            st = os.stat(path)
        except FileNotFoundError:
            raise fatal(Path(path), "no such file") from None
        return cls(st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)

    def check(self, path: str | Path) -> None:
        """Raise a one-line error if ``path`` is no longer the file this stamp was taken of."""
        try:
            now: FileStamp | None = FileStamp.of(path)
        except (OSError, ProblemError):
            now = None
        if now != self:
            raise fatal(
                Path(path),
                "changed while it was read (its size, time of last change or identity moved):"
                " run the command again once the file is complete",
            )
