"""Filling the regressor matrix ``phi`` of a batch in one pass, row by row (compiled).

The featuriser computes each feature as a whole column (numpy/Arrow); :func:`fill_phi` then
writes them into one C-ordered ``(n, dim)`` buffer, the layout the replay kernel reads row by
row: the dense features from a ``(k, n)`` stack, then a 1 in the one-hot slot of each categorical
column, zeros elsewhere. Written with numba because a strided numpy copy into a C-ordered matrix
(one feature column at a time, or a transpose) costs several times the memory traffic.
Imported only when a batch is featurised, so that reading and validating a table never loads
numba.

>>> import numpy as np
>>> # one dense feature (1, 2), one categorical column at offset 1: slot 0, then empty
>>> fill_phi(None, np.array([[1.0, 2.0]]), np.array([[0, -1]]), np.array([1]), 3)
array([[1., 1., 0.],
       [2., 0., 0.]])
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

__all__ = ["dense_stack", "fill_phi", "fill_phi_columns"]


@numba.njit(cache=True, nogil=True)
def _fill(
    out: np.ndarray, dense: np.ndarray, slots: np.ndarray, offsets: np.ndarray
) -> None:  # pragma: no cover - compiled
    k, n = dense.shape
    m = slots.shape[0]
    d = out.shape[1]
    for i in range(n):
        for j in range(k):
            out[i, j] = dense[j, i]
        for j in range(k, d):
            out[i, j] = 0.0
        for c in range(m):
            s = slots[c, i]
            if s >= 0:
                out[i, offsets[c] + s] = 1.0


@numba.njit(cache=True, nogil=True)
def _fill_kept(
    out: np.ndarray, dense: np.ndarray, slots: np.ndarray, offsets: np.ndarray, keep: np.ndarray
) -> int:  # pragma: no cover - compiled
    # _fill's rows where keep is set, one after the other (the rows of the learned cases only)
    k, n = dense.shape
    m = slots.shape[0]
    d = out.shape[1]
    r = 0
    for i in range(n):
        if not keep[i]:
            continue
        for j in range(k):
            out[r, j] = dense[j, i]
        for j in range(k, d):
            out[r, j] = 0.0
        for c in range(m):
            s = slots[c, i]
            if s >= 0:
                out[r, offsets[c] + s] = 1.0
        r += 1
    return r


#: Padding (in float64 values) after each row of :func:`dense_stack` (one cache line).
DENSE_PAD = 8


def dense_stack(k: int, n: int, buffer: np.ndarray | None = None) -> np.ndarray:
    """A ``(k, n)`` float64 array for :func:`fill_phi`'s ``dense``, its rows ``n + DENSE_PAD``
    values apart; a view of ``buffer`` when that holds enough (reused from batch to batch: a
    fresh 19 MB array is mapped and paged in anew each time), else of a new array. The values
    are not set.

    >>> d = dense_stack(3, 5)
    >>> d.shape, d.strides
    ((3, 5), (104, 8))
    >>> dense_stack(2, 4, d.base).base is d.base  # (a smaller batch: the same buffer)
    True
    """
    width = n + DENSE_PAD
    if buffer is None or buffer.size < k * width:
        buffer = np.empty(max(k * width, 1), np.float64)
    return buffer[: k * width].reshape(k, width)[:, :n]


def fill_phi(
    out: np.ndarray | None,
    dense: np.ndarray,
    slots: np.ndarray,
    offsets: np.ndarray,
    dim: int,
) -> np.ndarray:
    """``phi`` of shape ``(n, dim)``, C-ordered: ``phi[i, :k] = dense[:, i]``, then for each
    categorical column ``c`` a 1 at ``offsets[c] + slots[c, i]`` (no 1 where the slot is -1).

    ``dense``: float64 ``(k, n)``; ``slots``: int64 ``(m, n)``; ``offsets``: int64 ``(m,)``.
    ``out``: a C-ordered float64 buffer of at least ``n`` rows to fill, or None for a new one.

    ``dense`` is best a view of rows of :func:`dense_stack` (its rows contiguous, the stride
    between them padded): it is read as it is. Each row of ``phi`` reads one value of every
    dense row; with rows ``n * 8`` bytes apart (a multiple of 4 KiB for a batch of 65,536) those
    ``k`` reads fall in one set of the L1 cache and evict each other: the padded stride made the
    fill 1.8 times as fast (8.0 -> 4.5 ms for 65,536 rows of 71).
    """
    n = dense.shape[1]
    if out is None or out.shape[0] < n or out.shape[1] != dim:
        out = np.empty((n, dim), dtype=np.float64)
    else:
        out = out[:n]
    rows_ok = dense.dtype == np.float64 and (dense.strides[1] == 8 or n <= 1)
    _fill(
        out,
        dense if rows_ok else np.ascontiguousarray(dense, dtype=np.float64),
        np.ascontiguousarray(slots, dtype=np.int64).reshape(len(offsets), n),
        np.ascontiguousarray(offsets, dtype=np.int64),
    )
    return out


# ------------------------------------------------------------------------------ from the columns
#: What a base value of :func:`fill_phi_columns` is computed from: a constant (``param``), the
#: tier (1 where ``tiers == param``), a column (its value, ``fill`` where empty), ``11 - value``
#: (0 where empty: ``disability_severity``), or whether the value (``fill`` where empty) is
#: ``< param`` or ``>= param`` (0/1: ``minor_offender``, ``elderly_offender``).
CONST, TIER, VALUE, ELEVEN_MINUS, LESS, AT_LEAST = range(6)
#: The column types a base value may read: int64 (the schema's integers), float64, boolean.
INT, FLOAT, BOOL = range(3)
#: Integers beyond this magnitude are not cast to float64 by Arrow (it raises: the value would
#: not be exact); :func:`fill_phi_columns` reports them instead of casting them.
EXACT_INT = 2**53


@numba.njit(cache=True, nogil=True, inline="always")
def _bit(bitmap: np.ndarray, at: int) -> int:  # pragma: no cover - compiled
    return (bitmap[at >> 3] >> (at & 7)) & 1


@numba.njit(cache=True, nogil=True)
def _unpack(bitmap: np.ndarray, o: int, n: int, out: np.ndarray) -> None:  # pragma: no cover
    """``out[i]`` = bit ``o + i`` of an Arrow bitmap (0 or 1), eight at a time from a byte."""
    start = 0
    if o & 7 == 0:
        first = o >> 3
        start = (n >> 3) << 3
        for j in range(n >> 3):
            byte = bitmap[first + j]
            for t in range(8):
                out[8 * j + t] = (byte >> t) & 1
    for i in range(start, n):
        out[i] = _bit(bitmap, o + i)


@numba.njit(cache=True, nogil=True)
def _base_values(
    stack: np.ndarray,
    n: int,
    ints: Any,
    floats: Any,
    bits: Any,
    bit_offsets: np.ndarray,
    tiers: np.ndarray,
    base: np.ndarray,
    params: np.ndarray,
) -> bool:  # pragma: no cover - compiled
    """Each base value into its row of ``stack``; False when an integer (in a valid cell) is
    not exact in float64."""
    mask = np.empty(n, np.uint8)  # the validity of the base value's column, unpacked
    for b in range(base.shape[0]):
        kind, stype, src, vsrc, dest = base[b, 0], base[b, 1], base[b, 2], base[b, 3], base[b, 4]
        fill, param = params[b, 0], params[b, 1]
        row = stack[dest]
        if kind == CONST:
            for i in range(n):
                row[i] = param
            continue
        if kind == TIER:
            for i in range(n):
                row[i] = 1.0 if tiers[i] == param else 0.0
            continue
        if vsrc >= 0:
            _unpack(bits[vsrc], bit_offsets[vsrc], n, mask)
        if stype == BOOL:  # (VALUE only; empty cells False)
            _unpack(bits[src], bit_offsets[src], n, row)
            if vsrc >= 0:
                for i in range(n):
                    row[i] = row[i] if mask[i] else 0.0
            continue
        if stype == INT:
            col = ints[src]
            wide = 0
            if vsrc >= 0:
                for i in range(n):
                    x = col[i]
                    wide |= ((x > EXACT_INT) | (x < -EXACT_INT)) & (mask[i] != 0)
                    row[i] = float(x)
            else:
                for i in range(n):
                    x = col[i]
                    wide |= (x > EXACT_INT) | (x < -EXACT_INT)
                    row[i] = float(x)
            if wide:
                return False
        else:
            fcol = floats[src]
            for i in range(n):
                row[i] = fcol[i]
        if vsrc < 0:
            if kind == ELEVEN_MINUS:
                for i in range(n):
                    row[i] = 11.0 - row[i]
            elif kind == LESS:
                for i in range(n):
                    row[i] = 1.0 if row[i] < param else 0.0
            elif kind == AT_LEAST:
                for i in range(n):
                    row[i] = 1.0 if row[i] >= param else 0.0
        elif kind == VALUE:
            for i in range(n):
                row[i] = row[i] if mask[i] else fill
        elif kind == ELEVEN_MINUS:
            for i in range(n):
                row[i] = 11.0 - row[i] if mask[i] else 0.0
        elif kind == LESS:
            for i in range(n):
                x = row[i] if mask[i] else fill
                row[i] = 1.0 if x < param else 0.0
        else:  # AT_LEAST
            for i in range(n):
                x = row[i] if mask[i] else fill
                row[i] = 1.0 if x >= param else 0.0
    return True


@numba.njit(cache=True, nogil=True)
def _fill_columns(
    out: np.ndarray,
    stack: np.ndarray,
    n: int,
    ints: Any,
    floats: Any,
    bits: Any,
    bit_offsets: np.ndarray,
    tiers: np.ndarray,
    base: np.ndarray,
    params: np.ndarray,
    products: np.ndarray,
    k: int,
    slots: np.ndarray,
    offsets: np.ndarray,
    keep: np.ndarray,
) -> bool:  # pragma: no cover - compiled
    if not _base_values(stack, n, ints, floats, bits, bit_offsets, tiers, base, params):
        return False
    for p in range(products.shape[0]):  # the interactions: a * b, as numpy multiplies
        dest, a, b = products[p, 0], products[p, 1], products[p, 2]
        ra, rb, rd = stack[a], stack[b], stack[dest]
        for i in range(n):
            rd[i] = ra[i] * rb[i]
    if keep.shape[0]:
        _fill_kept(out, stack[:k, :n], slots, offsets, keep)
    else:
        _fill(out, stack[:k, :n], slots, offsets)
    return True


def fill_phi_columns(
    out: np.ndarray | None,
    n: int,
    dim: int,
    k: int,
    sources: tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...], tuple[np.ndarray, ...]],
    bit_offsets: np.ndarray,
    tiers: np.ndarray,
    base: np.ndarray,
    params: np.ndarray,
    products: np.ndarray,
    slots: np.ndarray,
    offsets: np.ndarray,
    rows: int,
    buffer: np.ndarray | None = None,
    keep: np.ndarray | None = None,
) -> tuple[np.ndarray | None, np.ndarray]:
    """``phi`` of shape ``(n, dim)`` computed from a batch's column buffers in one compiled
    call: what :func:`fill_phi` writes from a dense stack the featuriser computed feature by
    feature with numpy and Arrow.

    ``sources``: arrays of the int64 and float64 source columns (their values, at least
    ``n``), and bitmaps (``uint8``, Arrow's layout: bit ``i % 8`` of byte ``i // 8``) of
    the boolean columns' values and of the columns' validity, the ``j``-th bitmap's first bit at
    ``bit_offsets[j]``. ``base``: int64 ``(B, 5)``, one row per base value: its kind
    (:data:`CONST` ...), source type (:data:`INT` ...), source index, validity bitmap (-1: no
    empty cell) and row of the stack; ``params``: float64 ``(B, 2)``, its fill and parameter.
    ``products``: int64 ``(P, 3)``, the stack row of each interaction and the two rows it is the
    product of (taken exactly as numpy takes ``a * b``). The first ``k`` rows of the stack (of
    ``rows``) are the dense features, filled into ``phi`` as :func:`fill_phi` does with
    ``slots`` and ``offsets``. ``buffer``: the stack's buffer to reuse (:func:`dense_stack`).
    ``keep``: only the rows where it is true, one after the other (``phi`` then has
    ``keep.sum()`` rows: the hindsight fit's, which sums the learned rows only).

    Every value is the float64 the featuriser's feature-by-feature path computes (an exact cast
    of each integer, 0/1, ``11 - g``, the comparisons, the products), so ``phi`` is the same bit
    for bit. Returns ``(phi, stack buffer)``, or ``(None, buffer)`` when an integer is too large
    to be exact in float64 (the other path raises Arrow's error for it).

    >>> col = np.frombuffer(np.array([3, 5], np.int64).tobytes(), np.int64)
    >>> flag = np.frombuffer(bytes([0b01]), np.uint8)  # [True, False]
    >>> base = np.array([[CONST, -1, -1, -1, 0], [VALUE, INT, 0, -1, 1], [VALUE, BOOL, 0, -1, 2]])
    >>> params = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    >>> products = np.array([[3, 1, 2]])  # row 3 = row 1 * row 2
    >>> phi, _ = fill_phi_columns(None, 2, 5, 4, ((col,), (), (flag,)), np.zeros(1, np.int64),
    ...     np.zeros(2, np.int8), base, params, products, np.zeros((0, 2), np.int64),
    ...     np.zeros(0, np.int64), 4)  # fmt: skip
    >>> phi
    array([[1., 3., 1., 3., 0.],
           [1., 5., 0., 0., 0.]])
    """
    size = n if keep is None else int(np.count_nonzero(keep))
    if out is None or out.shape[0] < size or out.shape[1] != dim:
        out = np.empty((size, dim), dtype=np.float64)
    else:
        out = out[:size]
    width = n + DENSE_PAD  # (padded rows, as dense_stack's: see fill_phi)
    if buffer is None or buffer.size < rows * width:
        buffer = np.empty(max(rows * width, 1), np.float64)
    stack = buffer[: rows * width].reshape(rows, width)
    # one array per type (a tuple of arrays would be compiled anew for each count of columns)
    ints, floats = _rows(sources[0], n, np.int64), _rows(sources[1], n, np.float64)
    bits, bit_offsets = _bitmap_rows(sources[2], bit_offsets, n)
    ok = _fill_columns(
        out, stack, n, ints, floats, bits, bit_offsets,
        np.ascontiguousarray(tiers, dtype=np.int8),
        np.ascontiguousarray(base, dtype=np.int64),
        np.ascontiguousarray(params, dtype=np.float64),
        np.ascontiguousarray(products, dtype=np.int64).reshape(-1, 3), k,
        np.ascontiguousarray(slots, dtype=np.int64).reshape(len(offsets), n),
        np.ascontiguousarray(offsets, dtype=np.int64),
        np.zeros(0, np.bool_) if keep is None else np.ascontiguousarray(keep, dtype=np.bool_),
    )  # fmt: skip
    return (out if ok else None), buffer


def _rows(columns: tuple[np.ndarray, ...], n: int, dtype: Any) -> np.ndarray:
    """The first ``n`` values of each column, as the rows of one array (at least one row)."""
    out = np.empty((max(len(columns), 1), n), dtype)
    for row, values in zip(out, columns, strict=False):
        row[:] = values[:n]
    return out


def _bitmap_rows(
    bitmaps: tuple[np.ndarray, ...], bit_offsets: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """The bytes of each bitmap that hold bits ``offset .. offset + n``, as the rows of one
    array, and each row's offset of its first bit (below 8)."""
    width = (n + 7) // 8 + 1
    out = np.zeros((max(len(bitmaps), 1), width), np.uint8)
    offsets = np.zeros(len(out), np.int64)
    for j, (bitmap, o) in enumerate(zip(bitmaps, bit_offsets, strict=True)):
        first = int(o) >> 3
        part = bitmap[first : first + width]
        out[j, : len(part)] = part
        offsets[j] = int(o) & 7
    return out, offsets
