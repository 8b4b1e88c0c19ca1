"""``sentencing init``: a commented starter spec (generic profile) for any table.

:func:`infer_columns` streams the table in batches (Arrow compute, no per-cell Python), each
column followed by statistics merged batch by batch (counts, min/max, whether every cell parses as
a number or an ISO date, distinct values as far as the spec needs them), never the whole table in
memory, and infers each column's type as the reader would read it: ``boolean`` (every value in
the schema's boolean vocabulary, 0/1 included), ``integer``, ``number``, ``date`` (any spelling
the reader takes) or ``string`` (integers past 2**53 too: no float64 holds them); or
``unusable`` (lists, structs, maps, bytes that are not text).
:func:`starter_spec` then guesses each column's role:

* the target: the column named by ``--target`` (it must be numeric);
* the id: the first string column whose values are all present and unique, else the first such
  integer column named like a case number (``case_no``, ``ref_id``);
* the date: the first date column (replay order ``date``; without one, ``row``);
* flags: boolean columns; numeric features: the other numeric columns;
* categorical: string columns with at most :data:`MAX_CATEGORIES` distinct values that are not
  near-unique; other string columns (free text, near-unique codes) are left out, with a comment
  saying why; so are empty, constant and unusable columns, and columns without a name.

The spec has a comment on every line, ``scale = "standardize"`` on, and bounds from the target's
observed range left commented out. It is parsed back before it is returned, so it always loads.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = (d / "t.csv").write_text(
...     "ref,held_days,priors,court,violent\\n"
...     "a1,10,1,North,yes\\na2,20,3,South,no\\na3,15,2.5,North,Y\\n"
... )
>>> text = starter_spec(d / "t.csv", "held_days")
>>> for line in text.splitlines():
...     if line.startswith(("id =", "order =", "target_unit", "numeric", "flags", "categorical")):
...         print(line)
id = "ref"  # unique strings in every row: the case id
order = "row"  # no dates: the cases are replayed in file order
target_unit = "days"  # guessed from the name 'held_days'
numeric = ["priors"]  # numeric features
flags = ["violent"]  # 0/1 features (booleans)
categorical = ["court"]  # one-hot, vocabulary grown online
"""

from __future__ import annotations

import codecs
import json
import shlex
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from sentencing_cli.data.coerce import (
    _MAX_EXACT_INT,  # the reader's limit: past it, an integer is not read as a number
    ISO_DATETIME,
    MISSING_MARKERS,
    bad_cell_hint,
    normalise_dates,
    number_cells,
    trimmed_strings,
)
from sentencing_cli.data.keys import hash_strings, repeated
from sentencing_cli.data.limits import DEFAULT_BATCH_SIZE
from sentencing_cli.data.problems import Problem, one_line
from sentencing_cli.data.readers import raw_batches, source_columns
from sentencing_cli.data.sniff import detect_format, scan_table
from sentencing_cli.data.spec import check_encoding, did_you_mean, parse_generic_spec
from sentencing_cli.errors import DataError

__all__ = ["FEW", "MAX_CATEGORIES", "ColumnProfile", "infer_columns", "starter_spec"]

#: A string column with more distinct values than this is not made categorical.
MAX_CATEGORIES = 200
#: Nor one whose distinct values exceed this share of its non-empty cells (near-unique).
NEAR_UNIQUE = 0.5
#: Distinct values counted of a numeric or date column: all the spec asks of one (one value:
#: constant; two: maybe 0/1).
FEW = 3
#: A text column's distinct values are kept as strings up to this many, or this many bytes;
#: past that they are counted by 64-bit hashes (see :class:`_Text`).
VOCAB_MAX = 1 << 16
VOCAB_BYTES = 1 << 24
#: A text column of at most this many distinct spellings, all of the boolean vocabulary, is
#: boolean (the vocabulary is never dropped below this many, nor :data:`FEW`).
_SPELLINGS = 12
_UNITS = (("day", "days"), ("week", "weeks"), ("month", "months"), ("year", "years"))


@dataclass(frozen=True)
class ColumnProfile:
    """What :func:`infer_columns` found in one column.

    Attributes:
        name: the header.
        type: ``boolean``, ``integer``, ``number``, ``date``, ``string``, ``empty``, or
            ``unusable`` (a column the reader cannot read as any of these: ``note`` says why).
        n: non-empty cells.
        distinct: distinct non-empty values; exact for a ``string``, ``boolean`` or ``empty``
            column, counted only up to :data:`FEW` for a numeric or ``date`` one.
        minimum, maximum: of a numeric column (None otherwise).
        unique: every cell present and distinct (looked for in ``string`` and ``integer``
            columns: the id candidates).
        note: why an ``unusable`` column cannot be used.
        missing: the missing-value markers read as empty cells in this column (those of
            :func:`infer_columns`' ``markers`` that some column is numeric, a date or boolean
            but for), each with its number of cells; they are not counted in ``n``.
        not_a_number: of a ``string`` column read as text, its first cell that is not a
            number (for a message; not compared).
    """

    name: str
    type: str
    n: int
    distinct: int
    minimum: float | None = None
    maximum: float | None = None
    unique: bool = False
    note: str = ""
    missing: tuple[tuple[str, int], ...] = ()
    not_a_number: str | None = field(default=None, compare=False)


def _bool_words() -> set[str]:
    from sentencing_cli.data.generic import _boolean_vocabulary

    t, f = _boolean_vocabulary()
    return set(t) | set(f)


def _in_sorted(values: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Which of ``values`` are in the sorted array ``keys`` (a boolean mask).

    >>> _in_sorted(np.array([3, 1, 4]), np.array([1, 2, 3])).tolist()
    [True, True, False]
    """
    if keys.size == 0:
        return np.zeros(values.shape, dtype=bool)
    at = np.minimum(np.searchsorted(keys, values), keys.size - 1)
    return keys[at] == values


def _repeated(arrays: list[np.ndarray], parts: int = 16) -> np.ndarray:
    """:func:`~sentencing_cli.data.keys.repeated` of sorted arrays, a range of values at a time
    (split at quantiles of a sample), so that the copy it sorts is a ``1/parts`` share of them
    and not all of them at once.

    >>> a, b = np.arange(0, 100, 2), np.arange(0, 100, 3)
    >>> _repeated([a, b], parts=4).tolist() == sorted(set(a.tolist()) & set(b.tolist()))
    True
    """
    arrays = [a for a in arrays if a.size]
    if not arrays:
        return repeated([])
    sample = np.sort(np.concatenate([a[:: max(1, a.size // 64)] for a in arrays]))
    bounds = np.unique(sample[[sample.size * k // parts for k in range(1, parts)]])
    cuts = [np.searchsorted(a, bounds) for a in arrays]
    out = []
    for k in range(bounds.size + 1):
        pieces = []
        for a, c in zip(arrays, cuts, strict=True):
            lo = 0 if k == 0 else int(c[k - 1])
            hi = a.size if k == bounds.size else int(c[k])
            pieces.append(a[lo:hi])
        out.append(repeated(pieces))
    return np.concatenate(out)


class _Numbers:
    """What the profile of a numeric column needs, merged batch by batch.

    Of the finite values: the count, the minimum and maximum (a merged min or max is the whole
    column's), whether every value is whole, the distinct values up to :data:`FEW` (all the spec
    asks: one value is constant, two may be 0/1), whether a whole value reaches 2**53 in
    magnitude (``huge``: where float64 stops telling integers apart); and, with ``keys``,
    whether every value is distinct: each batch's sorted values are kept (8 bytes a cell) and
    compared at the end with :func:`~sentencing_cli.data.keys.repeated`, given up at the first
    empty, non-finite, fractional (only an integer column can be the id) or repeated cell of a
    batch.

    >>> a = _Numbers(keys=True)
    >>> a.add(np.array([3.0, 1.0]))
    >>> a.add(np.array([2.0, np.nan]))
    >>> a.n, a.lo, a.hi, a.whole, a.few.tolist(), a.keys, a.huge
    (3, 1.0, 3.0, True, [1.0, 2.0, 3.0], None, False)
    """

    def __init__(self, *, keys: bool = False) -> None:
        self.n = 0
        self.lo: float | None = None
        self.hi: float | None = None
        self.whole = True
        self.few = np.zeros(0, dtype=np.float64)
        self.keys: list[np.ndarray] | None = [] if keys else None

    def add(self, values: np.ndarray) -> None:
        """One batch's values (float64; NaN for an empty cell)."""
        v = values[np.isfinite(values)]
        if self.keys is not None and v.size < values.size:
            self.keys = None  # an empty or non-finite cell: not all present
        if v.size == 0:
            return
        self.n += int(v.size)
        lo, hi = float(v.min()), float(v.max())
        self.lo = lo if self.lo is None else min(self.lo, lo)
        self.hi = hi if self.hi is None else max(self.hi, hi)
        if self.whole:
            self.whole = bool(np.all(v == np.floor(v)))
            if not self.whole:
                self.keys = None
        u = None
        if self.keys is not None:
            u = np.unique(v)
            if u.size < v.size:
                self.keys = None
            else:
                self.keys.append(u)
        if self.few.size < FEW:
            u = np.unique(v) if u is None else u
            self.few = np.unique(np.concatenate([self.few, u]))[:FEW]

    @property
    def huge(self) -> bool:
        """Whole values only, one of them at least 2**53 in magnitude (``>=``: a float of 2**53
        may be a rounded 2**53 + 1 written in a text cell)."""
        if not self.whole or self.lo is None or self.hi is None:
            return False
        return max(-self.lo, self.hi) >= _MAX_EXACT_INT

    def profile(self, name: str, *, integer: bool | None, n_rows: int) -> ColumnProfile:
        """The profile of the values seen: ``boolean`` (only 0 and 1), ``integer`` (``integer``
        True, or None and every value whole), ``number``, or ``empty`` (no finite value)."""
        if self.n == 0 or self.lo is None or self.hi is None:
            return ColumnProfile(name, "empty", 0, 0)
        whole = self.whole if integer is None else integer
        distinct = int(self.few.size)
        if distinct <= 2 and set(self.few.tolist()) <= {0.0, 1.0}:
            kind = "boolean"
        else:
            kind = "integer" if whole else "number"
        unique = self.keys is not None and self.n == n_rows and _repeated(self.keys).size == 0
        return ColumnProfile(name, kind, self.n, distinct, self.lo, self.hi, unique=unique)


class _NativeNumbers:
    """A Parquet integer or floating column (:class:`_Numbers` of its values as float64).

    An integer column with a value past 2**53 in magnitude cannot be read as a number (the
    reader refuses what float64 would round), so it is profiled again as text (a
    :class:`_Text` given the whole column in a second pass, and any pass that one asks for):
    a string column, as the reader reads it, and the id if unique.

    >>> col = _NativeNumbers(integer=True)
    >>> col.add(pa.array([3, 1]))
    >>> col.add(pa.array([2]))
    >>> p = col.profile("case_no", n_rows=3)
    >>> p.type, p.minimum, p.maximum, p.unique
    ('integer', 1.0, 3.0, True)
    >>> col.add(pa.array([2**53 + 1]))
    >>> col.settle(), col.again(pa.array([3, 1, 2, 2**53 + 1])), col.settle()
    (True, None, False)
    >>> p = col.profile("case_no", n_rows=4)
    >>> p.type, p.distinct, p.unique
    ('string', 4, True)
    """

    def __init__(self, integer: bool) -> None:
        self.integer = integer
        self.numbers = _Numbers(keys=integer)  # (only an integer column can be the id)
        self.text: _Text | None = None  # past 2**53: the column profiled as text
        self._text_pass = ""  # the pass under way for ``text``: "first" or "later"

    def add(self, arr: pa.Array) -> None:
        if self.text is not None:
            return  # (profiled as text in the next pass)
        if self.integer:
            ends = pc.min_max(arr)
            lo, hi = ends["min"].as_py(), ends["max"].as_py()
            if hi is not None and max(-lo, hi) > _MAX_EXACT_INT:
                self.text = _Text()
                return
        self.numbers.add(pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False))

    def settle(self) -> bool:
        if self.text is None:
            return False
        if not self._text_pass:
            self._text_pass = "first"
            return True
        self._text_pass = "later"
        return self.text.settle()

    def again(self, arr: pa.Array) -> None:
        assert self.text is not None  # (settle() asks for no pass otherwise)
        if self._text_pass == "first":
            self.text.add(arr)
        else:
            self.text.again(arr)

    def profile(self, name: str, n_rows: int) -> ColumnProfile:
        if self.text is not None:
            return self.text.profile(name, n_rows)
        return self.numbers.profile(name, integer=self.integer, n_rows=n_rows)


class _NativeValues:
    """A Parquet boolean, date or timestamp column: its filled cells, and its distinct values
    up to :data:`FEW`.

    >>> col = _NativeValues("boolean")
    >>> col.add(pa.array([True, None]))
    >>> col.add(pa.array([False, True]))
    >>> p = col.profile("b", n_rows=4)
    >>> p.type, p.n, p.distinct
    ('boolean', 3, 2)
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.n = 0
        self.few: pa.Array | None = None

    def add(self, arr: pa.Array) -> None:
        valid = pc.drop_null(arr)
        self.n += len(valid)
        if self.few is None:
            self.few = pc.unique(valid)[:FEW]
        elif len(self.few) < FEW:
            self.few = pc.unique(pa.concat_arrays([self.few, pc.unique(valid)]))[:FEW]

    def settle(self) -> bool:
        return False

    def again(self, arr: pa.Array) -> None:  # pragma: no cover - settle() asks for no pass
        raise AssertionError("no second pass")

    def profile(self, name: str, n_rows: int) -> ColumnProfile:
        return ColumnProfile(name, self.kind, self.n, 0 if self.few is None else len(self.few))


def _all_dates(s: pa.Array) -> bool:
    """Whether every cell of ``s`` (trimmed, none empty) is spelled as a date the reader takes
    (``data/coerce.py``): ISO ``YYYY-MM-DD``, an ISO date-time (its date as written), or another
    year-month-day spelling (``2021/3/5``, ``2021.03.05``, ``2021年3月5日``). A calendar-impossible
    date such as ``2021-02-30`` counts as one: the column is then declared a date, and the
    reader names that cell's row.

    >>> _all_dates(pa.array(["2021-03-05", "2021/3/5", "2021年3月5日", "2019-01-09T08:30+08:00"]))
    True
    >>> _all_dates(pa.array(["2021-02-30"])), _all_dates(pa.array(["05.03.2021"]))
    (True, False)
    """
    timed = pc.fill_null(pc.match_substring_regex(s, ISO_DATETIME), False)
    s = normalise_dates(pc.if_else(timed, pc.utf8_slice_codeunits(s, 0, 10), s))
    parsed = pc.strptime(s, format="%Y-%m-%d", unit="s", error_is_null=True)
    iso = pc.match_substring_regex(s, r"^\d{4}-\d{2}-\d{2}$")
    return parsed.null_count == 0 and bool(pc.all(iso).as_py())


class _Text:
    """A text column (CSV and JSON Lines cells, Parquet strings and other types read as text),
    trimmed, empty cells dropped, followed batch by batch as every type it could still be.

    * numeric while every cell parses as a number (:class:`_Numbers` of the values, with
      their keys: numbers can be the id), unless they are integers past 2**53 (the reader
      cannot read those as numbers: a case number of 18 digits is a string); a numeric column
      of only 0 and 1 is boolean only when spelled in the boolean vocabulary (``0.0`` and
      ``1.0``, as pandas writes a 0/1 column with an empty cell, are integers to the reader);
    * a date while every cell is a date the reader takes (:func:`_all_dates`);
    * boolean when at most 12 distinct spellings, all of the boolean vocabulary;
    * else a string, whose exact number of distinct values is printed in the spec;
    * ``unusable`` when the cells are not text at all (a Parquet binary column that is not
      UTF-8), which the reader could not read as any type.

    The distinct strings are kept as strings (``vocab``, exact) up to :data:`VOCAB_MAX` values
    or :data:`VOCAB_BYTES` bytes. Past that, a column that can only be a string goes on with the
    64-bit hash (:func:`~sentencing_cli.data.keys.hash_strings`) of each batch's distinct strings
    (8 bytes a distinct value of a batch); a column that may still be a number or a date drops
    them (``lost``: if it turns out a string after all, a second pass over that column counts
    again). A hash seen once stands for one string; the strings of the hashes seen more than
    once (:func:`~sentencing_cli.data.keys.repeated`: the same string in two batches, or a
    collision) are gathered and counted exactly in a second pass, so a collision never
    miscounts. :meth:`settle` says whether another pass is needed; :meth:`again` is given it.

    >>> col = _Text()
    >>> col.add(pa.array(["1", " 2 ", ""]))
    >>> col.kind(), col.n
    ('number', 2)
    >>> col.add(pa.array(["n/a", "1"]))
    >>> col.kind(), col.settle()
    ('string', False)
    >>> p = col.profile("x", n_rows=5)
    >>> p.type, p.n, p.distinct, p.unique
    ('string', 4, 3, False)

    With ``markers`` (spellings of a missing value, :data:`MISSING_MARKERS`), the cells that
    are one of them are counted apart and every type is followed without them: ``kind()`` is
    what the column is when they are read as missing, until :attr:`missing` (the markers read
    as missing in the whole table, set after the first pass) leaves some out, which are then
    values, and the column text:

    >>> col = _Text(("NA", "."))
    >>> col.add(pa.array(["4", "NA", "7", "NA"]))
    >>> col.kind(), col.n, col.seen
    ('number', 2, {'NA': 2})
    >>> col.missing = frozenset({"."})
    >>> col.kind(), col.settle(), col.profile("x", n_rows=4).distinct
    ('string', False, 3)
    """

    def __init__(self, markers: tuple[str, ...] = ()) -> None:
        self.markers = pa.array(markers, pa.string())
        self.seen: dict[str, int] = {}  # marker -> its cells
        self.missing = frozenset(markers)  # (the markers read as missing: see infer_columns)
        self.not_a_number: str | None = None  # the first cell seen that is not a number
        self.n = 0
        self.numbers: _Numbers | None = _Numbers(keys=True)
        self.unusable = ""  # why the cells cannot be read as text, once one batch could not
        self.dates = True
        self.vocab: pa.Array | None = None
        self.hashes: list[np.ndarray] | None = None
        self.lost = False
        self.distinct: int | None = None  # the exact count of a string column, once known
        self._mode = ""  # the pass under way: "recount" or "confirm"
        self._repeats = np.zeros(0, dtype=np.uint64)
        self._singles = 0
        self._found: list[pa.Array] = []
        self._found_n = 0

    def _cells(self, arr: pa.Array, count: bool = False) -> pa.Array:
        """The trimmed filled cells, without the markers (counted in :attr:`seen` when
        ``count``)."""
        s = pc.drop_null(trimmed_strings(arr))
        if not len(self.markers) or not len(s):
            return s
        hit = pc.is_in(s, value_set=self.markers)
        if not pc.any(hit).as_py():
            return s
        if count:
            for row in pc.value_counts(s.filter(hit)).to_pylist():
                self.seen[row["values"]] = self.seen.get(row["values"], 0) + row["counts"]
        return s.filter(pc.invert(hit))

    def _kept(self) -> list[str]:
        """The markers seen that are values (not read as missing): text, not a number."""
        return sorted(m for m in self.seen if m not in self.missing)

    def add(self, arr: pa.Array) -> None:
        """One batch of the first pass."""
        if self.unusable:
            return
        try:
            s = self._cells(arr, count=True)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
            # (the reader's string coercer casts the same way, and fails on every cell)
            self.unusable = f"{arr.type} cells that are not text ({one_line(exc)}): not usable"
            return
        if len(s) == 0:
            return
        self.n += len(s)
        if self.numbers is not None:
            v = number_cells(s)  # (the reader's rule of what a number is)
            bad = np.isnan(v)
            if bad.any():
                self.numbers = None
                self.not_a_number = s[int(np.argmax(bad))].as_py()
            else:
                self.numbers.add(v)
        if self.dates:
            self.dates = _all_dates(s)
        if self.lost:
            return
        u = pc.unique(s)
        if self.hashes is not None:
            self.hashes.append(np.sort(hash_strings(u)))
            return
        vocab = u if self.vocab is None else pc.unique(pa.concat_arrays([self.vocab, u]))
        if len(vocab) <= max(VOCAB_MAX, _SPELLINGS) and vocab.nbytes <= VOCAB_BYTES:
            self.vocab = vocab
            return
        self.vocab = None
        if self.numbers is not None or self.dates:
            self.lost = True  # its distinct strings may never be needed
        else:
            self.hashes = [np.sort(hash_strings(vocab))]

    def _spellings(self) -> set[str] | None:
        """The distinct spellings, lower-cased, when few enough to be booleans (else None)."""
        if self.vocab is None or len(self.vocab) > _SPELLINGS:
            return None
        return set(pc.utf8_lower(self.vocab).to_pylist())

    def _words(self) -> bool:
        """Boolean words (0 and 1 alone are left to the numbers, which also know the range)."""
        lowered = self._spellings()
        return lowered is not None and lowered <= _bool_words() and not lowered <= {"0", "1"}

    def kind(self) -> str:
        """The type decided, in the order of the whole-column rules (``number``: numeric)."""
        if self.unusable:
            return "unusable"
        if self._kept():
            return "string"
        if self.n == 0:
            return "empty"
        if self._words():
            return "boolean"
        if self.numbers is not None and not self.numbers.huge:
            return "number"
        return "date" if self.dates else "string"

    def settle(self) -> bool:
        """After a pass: whether this column needs another (the count of a string column)."""
        if self.distinct is not None or self.kind() != "string":
            return False
        if self.n == 0:  # markers only, and they are values
            self.distinct = 0
            return False
        if self.vocab is not None:
            self.distinct = len(self.vocab)
            return False
        if self.lost:  # looked numeric or a date past VOCAB_MAX values: count them again
            self.lost, self.hashes, self._mode = False, [], "recount"
            return True
        if self._mode == "confirm":
            self.distinct = self._singles + self._found_count()
            self._found = []
            return False
        assert self.hashes is not None
        self._repeats = _repeated(self.hashes)
        total = sum(h.size for h in self.hashes)
        self._singles = total - sum(int(_in_sorted(h, self._repeats).sum()) for h in self.hashes)
        self.hashes = None
        if self._repeats.size == 0:
            self.distinct = self._singles
            return False
        self._mode = "confirm"
        return True

    def again(self, arr: pa.Array) -> None:
        """One batch of a later pass: hashes counted again, or the strings of hashes seen more
        than once gathered."""
        s = self._cells(arr)
        if len(s) == 0:
            return
        u = pc.unique(s)
        h = hash_strings(u)
        if self._mode == "recount":
            assert self.hashes is not None
            self.hashes.append(np.sort(h))
            return
        hit = _in_sorted(h, self._repeats)
        if hit.any():
            self._found.append(u.filter(pa.array(hit)))
            self._found_n += int(hit.sum())
            if self._found_n > 2 * len(self._found[0]) + (1 << 16):
                self._found = [pc.unique(pa.concat_arrays(self._found))]
                self._found_n = len(self._found[0])

    def _found_count(self) -> int:
        if not self._found:
            return 0
        return len(pc.unique(pa.concat_arrays(self._found)))

    def profile(self, name: str, n_rows: int) -> ColumnProfile:
        """The column's :class:`ColumnProfile` (after the passes :meth:`settle` asked for)."""
        prof = self._profile(name, n_rows)
        gone = tuple((m, self.seen[m]) for m in sorted(self.seen) if m in self.missing)
        return replace(prof, missing=gone) if gone else prof

    def _profile(self, name: str, n_rows: int) -> ColumnProfile:
        kind = self.kind()
        if kind == "unusable":
            return ColumnProfile(name, "unusable", self.n, 0, note=self.unusable)
        if kind == "empty":
            return ColumnProfile(name, "empty", 0, 0)
        known = len(self.vocab) if self.vocab is not None else FEW  # (past VOCAB_MAX: >= FEW)
        if kind == "boolean":
            return ColumnProfile(name, "boolean", self.n, known)
        if kind == "number":
            assert self.numbers is not None
            prof = self.numbers.profile(name, integer=None, n_rows=n_rows)
            kind, spelled = prof.type, self._spellings()
            if kind == "boolean" and (spelled is None or not spelled <= _bool_words()):
                kind = "integer"  # 0/1 written otherwise (0.0, 01, -0): the reader wants a number
            return ColumnProfile(
                name, kind, self.n, prof.distinct, prof.minimum, prof.maximum, unique=prof.unique
            )
        if kind == "date":
            return ColumnProfile(name, "date", self.n, min(known, FEW))
        assert self.distinct is not None
        kept = self._kept()  # (markers that are values: each a distinct string)
        n = self.n + sum(self.seen[m] for m in kept)
        distinct = self.distinct + len(kept)
        unique = n == n_rows and distinct == n
        first = kept[0] if kept and self.not_a_number is None else self.not_a_number
        return ColumnProfile(name, "string", n, distinct, unique=unique, not_a_number=first)


class _Unusable:
    """A Parquet column of lists, structs or maps: nothing is followed, the reader reads no type
    from it (each cell is a whole list or record), so the spec leaves it out.

    >>> _Unusable(pa.list_(pa.string())).profile("tags", n_rows=3).note
    'nested column (list<item: string>): not usable'
    """

    def __init__(self, t: pa.DataType) -> None:
        self.note = f"nested column ({t}): not usable"

    def add(self, arr: pa.Array) -> None:
        pass

    def settle(self) -> bool:
        return False

    def again(self, arr: pa.Array) -> None:  # pragma: no cover - settle() asks for no pass
        raise AssertionError("no second pass")

    def profile(self, name: str, n_rows: int) -> ColumnProfile:
        return ColumnProfile(name, "unusable", 0, 0, note=self.note)


_Profiler = _NativeNumbers | _NativeValues | _Text | _Unusable


def _profiler(t: pa.DataType, markers: tuple[str, ...] = ()) -> _Profiler:
    """The statistics followed for a column of Arrow type ``t`` (``markers``: of a text column,
    see :class:`_Text`).

    >>> kinds = (pa.int32(), pa.date32(), pa.string(), pa.binary(), pa.struct([("a", pa.int8())]))
    >>> [type(_profiler(t)).__name__ for t in kinds]
    ['_NativeNumbers', '_NativeValues', '_Text', '_Text', '_Unusable']
    """
    value = t.value_type if pa.types.is_dictionary(t) else t
    if pa.types.is_nested(value):
        return _Unusable(t)
    if pa.types.is_boolean(t):
        return _NativeValues("boolean")
    if pa.types.is_date(t) or pa.types.is_timestamp(t):
        return _NativeValues("date")
    if pa.types.is_integer(t) or pa.types.is_floating(t):
        return _NativeNumbers(integer=pa.types.is_integer(t))
    return _Text(markers)


def infer_columns(
    path: str | Path,
    *,
    batch_size: int = DEFAULT_BATCH_SIZE,
    encoding: str = "utf-8",
    markers: tuple[str, ...] = (),
) -> tuple[list[ColumnProfile], int]:
    """Every column's :class:`ColumnProfile` and the number of rows.

    ``markers``: spellings of a missing value to look for (``starter_spec`` gives
    :data:`~sentencing_cli.data.coerce.MISSING_MARKERS`). Those that a text column is a number,
    a date or boolean but for are read as missing in every column, as the reader reads them
    under ``[source] missing`` (each profile's ``missing`` says which it had); any other is a
    value, and its column text.

    Streams: one pass over the table in batches of ``batch_size`` rows, each column followed by
    mergeable statistics (memory: a batch, plus at most 8 bytes a cell of a text column of more
    than :data:`VOCAB_MAX` distinct values, and of an integer column while it may be unique); a
    second pass (rarely a third), reading only those columns, for the string columns whose exact
    count of distinct values needs one (see :class:`_Text`).

    Raises :class:`DataError` for a CSV file whose header is one column that looks like a
    semicolon- or tab-separated header, and for rows with the wrong number of fields (the reader
    skips them, and a profile without them would be a guess; the count and the first are named).

    >>> from sentencing_cli.data.paths import sample_dir
    >>> cols, n = infer_columns(sample_dir() / "cases.csv", batch_size=1000)
    >>> n, cols[0].name, cols[0].type, cols[0].unique
    (5000, 'case_id', 'string', True)
    """
    p = Path(path)
    _sha, quotes = scan_table(p, encoding)  # the file is what its extension says, decodable
    headers = source_columns(p, encoding)
    if detect_format(p) == "csv":
        _one_column_header(p, headers)
    dup = sorted({h for h in headers if headers.count(h) > 1})
    if dup[:1] == [""]:  # (sorted: the empty name first) a clearer word than duplicate ''
        at = ", ".join(str(i + 1) for i, h in enumerate(headers) if not h)
        raise DataError(f"{p}:header:-: columns {at} have no name in the header: name them")
    if dup:
        raise DataError(f"{p}:header:{dup[0]}: duplicate column {dup[0]!r} in the header")
    cols: dict[str, _Profiler] = {}
    n = 0
    first_skipped: Problem | None = None  # of the records the reader skips (wrong field count)
    n_skipped = 0
    for raw, _, problems in raw_batches(p, batch_size, encoding=encoding, quotes=quotes):
        if problems and first_skipped is None:
            first_skipped = problems[0]
        n_skipped += len(problems)
        n += raw.num_rows
        for h in headers:
            arr = raw.column(h).combine_chunks()
            col = cols.get(h)
            if col is None:
                col = cols[h] = _profiler(arr.type, markers)
            col.add(arr)
    if first_skipped is not None:
        why = first_skipped.message.removesuffix("; row skipped")
        why += (
            " (1 row in all has the wrong number of fields: fix it first)"
            if n_skipped == 1
            else f" ({n_skipped} rows in all have the wrong number of fields: fix them first)"
        )
        at = Problem(str(p), first_skipped.row, None, why, lines=first_skipped.lines)
        raise DataError(str(at))
    if n == 0:
        raise DataError(f"{p}: the table has no data rows")
    if markers:
        missing = _missing_markers([c for c in cols.values() if isinstance(c, _Text)])
        for col in cols.values():
            if isinstance(col, _Text):
                col.missing = missing
    pending = [h for h in headers if cols[h].settle()]
    while pending:
        for raw, _, _ in raw_batches(p, batch_size, pending, encoding=encoding, quotes=quotes):
            for h in pending:
                cols[h].again(raw.column(h).combine_chunks())
        pending = [h for h in pending if cols[h].settle()]
    return [cols[h].profile(h, n) for h in headers], n


def _missing_markers(texts: list[_Text]) -> frozenset[str]:
    """The markers read as missing: those seen in a text column that is, without them, a
    number, a date or boolean (a column of text keeps its markers as they are unless another
    column needs them read as missing)."""
    out: set[str] = set()
    for col in texts:
        if col.seen and col.kind() in ("number", "date", "boolean"):
            out |= set(col.seen)
    return frozenset(out)


def _one_column_header(p: Path, headers: list[str]) -> None:
    """Refuse a CSV header that is one column holding semicolons or tabs: another separator
    (Excel's in many locales), which would otherwise be one column, or no rows at all (every
    row with a decimal comma has two fields, and is skipped).

    >>> _one_column_header(Path("t.csv"), ["id;when;months"])
    Traceback (most recent call last):
    ...
    sentencing_cli.errors.DataError: t.csv:header:-: looks like a semicolon-separated file; ...
    """
    from sentencing_cli.data.columns import separator_problem  # (validate says the same)

    problem = separator_problem(str(p), headers)
    if problem is not None:
        raise DataError(str(problem))


def _q(text: str) -> str:
    r"""A TOML basic string: JSON's escapes are valid TOML, and TOML also forbids a raw DEL.

    >>> print(_q('say "hi" \x7f'))
    "say \"hi\" \u007f"
    """
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _comment(text: str) -> str:
    r"""``text`` safe in a TOML comment, on one line: its characters that are not printable
    (control characters such as a newline in a file name, which TOML forbids in a comment, and
    a file name's bytes that are not UTF-8) escaped as Python's ``repr`` does.

    >>> print(_comment("a\nb\x7f\u2028c.csv"))
    a\nb\x7f\u2028c.csv
    """
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)


def _shell_word(text: str) -> str:
    r"""``text`` as one shell word to paste: ``shlex.quote``, or bash's ``$'...'`` with escapes
    when it holds characters that are not printable (one line, which ``shlex.quote`` is not).

    >>> print(_shell_word("it's.csv"), _shell_word("a\nb's.csv"), _shell_word("\udcff.csv"))
    'it'"'"'s.csv' $'a\x0ab\'s.csv' $'\xff.csv'
    """
    if text.isprintable():
        return shlex.quote(text)
    out = []
    for c in text:
        o = ord(c)
        if c in "\\'":
            out.append("\\" + c)
        elif c.isprintable():
            out.append(c)
        elif 0xDC80 <= o <= 0xDCFF:  # a byte of a file name that is not UTF-8 (surrogateescape)
            out.append(f"\\x{o - 0xDC00:02x}")
        elif o < 0x80:
            out.append(f"\\x{o:02x}")
        elif o < 0x10000:
            out.append(f"\\u{o:04x}")
        else:
            out.append(f"\\U{o:08x}")
    return "$'" + "".join(out) + "'"


def _list(names: list[str]) -> str:
    return "[" + ", ".join(_q(n) for n in names) + "]"


def _unit(target: str) -> tuple[str, str]:
    low = target.lower()
    for word, unit in _UNITS:
        if word in low:
            return unit, f"guessed from the name {target!r}"
    return "months", "a guess: say what the target counts"


def _id_like(name: str) -> bool:
    """Whether a column name reads like a case number.

    >>> _id_like("case_no"), _id_like("BookingID"), _id_like("age")
    (True, True, False)
    """
    low = name.lower()
    words = set(low.replace("-", "_").replace(" ", "_").split("_"))
    return bool(words & {"id", "no", "nr", "num", "number", "ref"}) or low.endswith("id")


def _gone(c: ColumnProfile) -> str:
    """`` (2 "NA" read as empty)``: the markers of a column read as missing, for its comment."""
    if not c.missing:
        return ""
    return " (" + ", ".join(f"{k} {_q(m)}" for m, k in c.missing) + " read as empty)"


#: Columns named in the comment of each marker of ``[source] missing``, at most.
_MARKER_COLUMNS = 8


def _missing_lines(profiles: list[ColumnProfile]) -> list[str]:
    """``[source] missing`` with the markers found (:func:`infer_columns`), and a comment line
    for each naming the columns it was found in and its cells there; none without markers."""
    where: dict[str, list[str]] = {}
    for c in profiles:
        for m, k in c.missing:
            where.setdefault(m, []).append(f"{_q(c.name)} ({k} cell{'s' if k > 1 else ''})")
    if not where:
        return []
    found = [m for m in MISSING_MARKERS if m in where] + sorted(set(where) - set(MISSING_MARKERS))
    lines = [f"missing = {_list(found)}  # cells read as empty, in every column (docs/tables.md)"]
    for m in found:
        cols = where[m]
        more = f" and {len(cols) - _MARKER_COLUMNS} more" if len(cols) > _MARKER_COLUMNS else ""
        lines.append(f"# {_q(m)} found in {', '.join(cols[:_MARKER_COLUMNS])}{more}")
    return lines


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def starter_spec(
    path: str | Path,
    target: str,
    *,
    batch_size: int = DEFAULT_BATCH_SIZE,
    encoding: str | None = None,
) -> str:
    """The text of a starter generic spec for the table, with a comment on every line (the same
    for any ``batch_size`` the table is read in). ``encoding``: a CSV or JSON Lines table's text
    encoding (UTF-8 when None), written into the spec's ``[source]`` unless UTF-8.

    Raises :class:`DataError` when the target is missing or not numeric.
    """
    p = Path(path)
    if encoding is not None:
        check_encoding(encoding)
    profiles, n_rows = infer_columns(
        p, batch_size=batch_size, encoding=encoding or "utf-8", markers=MISSING_MARKERS
    )
    # a column without a name (an empty header cell) cannot be named in a spec: left out
    unnamed = [i + 1 for i, c in enumerate(profiles) if not c.name]
    profiles = [c for c in profiles if c.name]
    by_name = {c.name: c for c in profiles}
    if target not in by_name:
        hint = did_you_mean(target, list(by_name))
        raise DataError(f"{p}: no column {target!r} for --target{hint}")
    tgt = by_name[target]
    numeric_01 = tgt.type == "boolean" and tgt.minimum is not None  # a 0/1 numeric column
    if tgt.type not in ("integer", "number") and not numeric_01:
        looks = tgt.note if tgt.type == "unusable" else f"its values look like {tgt.type}"
        if tgt.not_a_number is not None:
            looks += f"; {tgt.not_a_number!r} is not a number{bad_cell_hint(tgt.not_a_number)}"
        raise DataError(f"{p}: the target {target!r} must be numeric; {looks}")
    if numeric_01:
        tgt = ColumnProfile(tgt.name, "integer", tgt.n, tgt.distinct, tgt.minimum, tgt.maximum)
        by_name[target] = tgt
        profiles = [tgt if c.name == target else c for c in profiles]
    ids = [c for c in profiles if c.name != target and c.unique]  # (never the target itself)
    id_col = next((c.name for c in ids if c.type == "string"), None)
    if id_col is None:  # unique integers named like a case number (``case_no``, ``ref_id``)
        id_col = next(
            (c.name for c in ids if c.type == "integer" and _id_like(c.name)),
            None,
        )
    date_col = next((c.name for c in profiles if c.type == "date" and c.n == n_rows), None)
    numeric: list[str] = []
    flags: list[str] = []
    categorical: list[tuple[str, int]] = []
    left_out: list[tuple[str, str]] = []
    for c in profiles:
        if c.name in (target, id_col, date_col):
            continue
        if c.type == "unusable":
            left_out.append((c.name, c.note))
        elif c.type == "empty":
            left_out.append((c.name, "every cell is empty"))
        elif c.distinct <= 1:
            left_out.append((c.name, "constant: the same value in every filled cell"))
        elif c.type == "date" and date_col is None:
            left_out.append((c.name, "a date column with empty cells: not a replay order"))
        elif c.type == "date":
            left_out.append((c.name, "a second date column (could be table.predict_at)"))
        elif c.type == "boolean":
            flags.append(c.name)
        elif c.type in ("integer", "number"):
            numeric.append(c.name)
        elif c.distinct > MAX_CATEGORIES:
            left_out.append((c.name, f"{c.distinct} distinct values: free text or codes"))
        elif c.n >= 10 and c.distinct > NEAR_UNIQUE * c.n:
            left_out.append((c.name, f"near-unique ({c.distinct} values in {c.n} cells)"))
        else:
            categorical.append((c.name, c.distinct))
    unit, why_unit = _unit(target)
    rows = f"{n_rows} row{'s' if n_rows != 1 else ''}"
    lines = [
        f"# Starter feature spec for {_comment(p.name)} ({rows}), written by `sentencing init`.",
        "# Every setting is a guess from the data: read each line, then run",
        f"#   sentencing run {_shell_word(p.name)} --features <this file>",
        "# Reference: docs/tables.md.",
        "spec_version = 2  # the spec format with profiles",
        'profile = "generic"  # any table (not the built-in Article 234 schema)',
        "",
        "[table]  # which column is what",
    ]
    if id_col:
        lines.append(f"id = {_q(id_col)}  # unique strings in every row: the case id")
    else:
        lines.append("# id = ...  # no column of unique strings: the 1-based row number is the id")
    if date_col:
        lines.append(f"date = {_q(date_col)}  # dates in every row: the replay order")
        lines.append('order = "date"  # date ascending, ties by id')
    else:
        lines.append("# date = ...  # no complete date column found")
        lines.append('order = "row"  # no dates: the cases are replayed in file order')
    lines.append(f"target = {_q(target)}  # the column predicted ({tgt.type})")
    lines.append(f"target_unit = {_q(unit)}  # {_comment(why_unit)}")
    hint = ""
    if tgt.minimum is not None and tgt.minimum >= 0:
        hint = '; "log1p" suits right-skewed durations (see docs/tables.md)'
    lines.append(f'target_transform = "none"  # or "log", "log1p"{hint}')
    for c in profiles:
        if c.name in (*numeric, *flags, *(n for n, _ in categorical), id_col, date_col, target):
            kind = "string" if c.name == id_col else c.type
            lines.append("")
            lines.append(f"[columns.{_q(c.name)}]  # declared so that a bad cell is an error")
            cells = f"{c.n} filled cell{'s' if c.n != 1 else ''}"
            lines.append(f"type = {_q(kind)}  # inferred from {cells}{_gone(c)}")
            if kind in ("integer", "number") and c.minimum is not None and c.minimum >= 0:
                lines.append("minimum = 0  # every value seen is >= 0")
    lines += [
        "",
        "[features]  # what becomes phi_k",
        "intercept = true  # a constant-1 feature",
        f"numeric = {_list(numeric)}  # numeric features",
        f"flags = {_list(flags)}  # 0/1 features (booleans)",
        f"categorical = {_list([n for n, _ in categorical])}  # one-hot, vocabulary grown online",
        'scale = "standardize"  # running mean and sd of cases 1..k (causal)',
    ]
    if categorical:
        lines.append("")
        lines.append("[features.max_levels]  # one-hot slots; later new levels share <other>")
        for name, k in categorical:
            room = min(k + max(2, k // 2), 10_000)  # headroom for levels not seen yet
            lines.append(f"{_q(name)} = {room}  # {k} levels seen, room for {room - k} more")
    for name, why in left_out:
        lines.append(f"# left out: {_q(name)}: {_comment(why)}")
    for at in unnamed:
        lines.append(f"# left out: column {at}: no name in the header (a spec names its columns)")
    lines += ["", "[bounds]  # saturation bounds of the saturated model; absent = unbounded"]
    if tgt.minimum is not None and tgt.maximum is not None:
        lines.append(f"# lower = {_fmt(tgt.minimum)}  # the smallest target seen")
        lines.append(f"# upper = {_fmt(tgt.maximum)}  # the largest seen (a legal cap, if any?)")
    lines.append('offset = "none"  # or "lower" (start every case at its lower bound)')
    by = [n for n, k in categorical if k <= 12][:2]
    lines += [
        "",
        "[report]  # breakdowns of the report (by year comes with a date)",
        f"by = {_list(by)}  # categorical columns with few levels",
    ]
    source: list[str] = []
    if encoding is not None and codecs.lookup(encoding).name != "utf-8":
        source.append(f"encoding = {_q(encoding)}  # its text")
    source += _missing_lines(profiles)
    if source:
        lines += ["", "[source]  # how the file is read", *source]
    text = "\n".join(lines) + "\n"
    parse_generic_spec(tomllib.loads(text))  # the starter spec must load as written
    return text
