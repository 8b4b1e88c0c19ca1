"""Sniffing a case table: its format from the extension, checked against the content while the
file is hashed.

:func:`detect_format` maps the extension to ``csv``, ``parquet`` or ``jsonl``; :func:`scan_bytes`
reads the file once in 1 MB chunks, computing its SHA-256 (recorded in every replay manifest and
model file) and checking on the way that the content matches the extension (Parquet magic bytes,
no NUL bytes in a text file, UTF-8 that decodes).
"""

from __future__ import annotations

import codecs
import hashlib
from pathlib import Path

from sentencing_cli.data.problems import fatal

__all__ = ["FORMATS", "detect_format", "row_of_line", "scan_bytes"]

FORMATS: dict[str, str] = {
    ".csv": "csv",
    ".parquet": "parquet",
    ".pq": "parquet",
    ".jsonl": "jsonl",
    ".ndjson": "jsonl",
}
_CHUNK = 1 << 20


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


def scan_bytes(path: str | Path, encoding: str = "utf-8") -> str:
    """SHA-256 of the file, checking on the way that its content matches its extension.

    Raises :class:`~sentencing_cli.errors.DataError` for a missing file, a ``.parquet`` without
    the ``PAR1`` magic bytes, a text file holding binary data (NUL bytes, or a Parquet file) or
    bytes that do not decode in ``encoding`` (UTF-8 unless told; the message suggests
    ``--encoding``).

    >>> from sentencing_cli.data.paths import sample_dir
    >>> len(scan_bytes(sample_dir() / "cases.csv"))
    64
    """
    p = Path(path)
    fmt = detect_format(p)
    if not p.is_file():
        raise fatal(p, "no such file")
    digest = hashlib.sha256()
    decoder = codecs.getincrementaldecoder(encoding)()
    name = "UTF-8" if codecs.lookup(encoding).name == "utf-8" else encoding
    lines = 0
    offset = 0
    with p.open("rb") as fh:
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
                row = row_of_line(fmt, lines + chunk.count(b"\n", 0, nul) + 1)
                raise fatal(p, f"binary data (NUL byte at offset {offset + nul}), not {fmt}", row)
            try:
                decoder.decode(chunk)
            except UnicodeDecodeError as exc:
                row = row_of_line(fmt, lines + chunk.count(b"\n", 0, exc.start) + 1)
                where = f"undecodable bytes: not {name} at byte offset {offset + exc.start}"
                hint = f"; {_guess(chunk)}" if name == "UTF-8" else ""
                raise fatal(p, where + hint, row) from None
            lines += chunk.count(b"\n")
            offset += len(chunk)
        if fmt != "parquet":
            try:
                decoder.decode(b"", final=True)
            except UnicodeDecodeError:
                raise fatal(
                    p, f"undecodable bytes: truncated {name} at the end of the file"
                ) from None
    return digest.hexdigest()
