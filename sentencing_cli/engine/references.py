"""The references a learner is judged by: running mean, exact running median, group median and
the hindsight least-squares fit.

They predict each case *before* its target is used, like the learners, from the targets of the
past cases learned from (``learn``); a case not learned from is predicted but not added. With no
past target the prediction is 0 (as the learners' first prediction from ``theta_0 = 0``).

``mean``
    ``(1/m) sum y_i`` over the ``m`` past targets, with a compensated (Neumaier) sum, so that it
    is exact to rounding whatever the order of magnitude of the targets.
``median``
    the exact median of the past targets (the mean of the two middle ones for an even count), from
    a Fenwick tree of counts over the distinct target values: ``O(log U)`` per case for ``U``
    distinct values (months are few distinct values, so the tree is small and its state is a list
    of ``(value, count)`` pairs).
``group_median``
    the same, over the past cases of the case's group; a group's first case gets ``median``.
``hindsight_ols``
    ``o_k + phi_k' theta_hat`` with ``theta_hat`` the least-squares fit of ``y - o`` on ``phi``
    over *every* learned case of the table, the minimum-norm solution when ``phi'phi`` is
    singular (:class:`NormalEquations`). It sees the future: not an online predictor, the ceiling
    a linear model could reach.

>>> y = np.array([4.0, 1.0, 3.0, 2.0])
>>> learn = np.ones(4, dtype=bool)
>>> running_median(y, learn, MedianState())[0].tolist()
[0.0, 4.0, 2.5, 3.0]
>>> running_mean(y, learn, 0.0, 0.0, 0)[0].tolist()
[0.0, 4.0, 2.5, 2.6666666666666665]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from sentencing_cli.engine.losses import loss_value

__all__ = [
    "GroupCodes",
    "MedianState",
    "NormalEquations",
    "group_median",
    "reference_losses",
    "running_mean",
    "running_median",
]


# ------------------------------------------------------------------------------------- mean
@numba.njit(cache=True, nogil=True)
def _mean_loop(
    y: np.ndarray, learn: np.ndarray, s: float, c: float, m: int, out: np.ndarray
) -> tuple[float, float, int]:
    for i in range(y.shape[0]):
        # mean of the past targets: (s + c) / m, s + c the Neumaier-compensated sum
        out[i] = (s + c) / m if m > 0 else 0.0
        if learn[i]:
            v = y[i]
            t = s + v
            if abs(s) >= abs(v):
                c += (s - t) + v
            else:
                c += (v - t) + s
            s = t
            m += 1
    return s, c, m


def running_mean(
    y: np.ndarray, learn: np.ndarray, total: float, compensation: float, count: int
) -> tuple[np.ndarray, float, float, int]:
    """Predictions (the mean of the past learned targets) and the new ``(sum, compensation,
    count)``."""
    out = np.empty(len(y))
    s, c, m = _mean_loop(np.asarray(y, np.float64), np.asarray(learn, np.bool_), total,
                         compensation, count, out)  # fmt: skip
    return out, s, c, m


# ----------------------------------------------------------------------------------- median
@dataclass
class MedianState:
    """A multiset of past targets: sorted distinct ``values`` and their ``counts``."""

    values: np.ndarray = field(default_factory=lambda: np.empty(0))
    counts: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"values": [...], "counts": [...]}``."""
        return {"values": [float(v) for v in self.values], "counts": [int(c) for c in self.counts]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MedianState:
        """Inverse of :meth:`to_dict`; ``ValueError`` if malformed."""
        values = np.asarray(data["values"], np.float64).reshape(-1)
        counts = np.asarray(data["counts"], np.int64).reshape(-1)
        if values.shape != counts.shape or (counts < 1).any() or not np.isfinite(values).all():
            raise ValueError("median values and counts must be finite, positive and of one length")
        if (np.diff(values) <= 0).any():
            raise ValueError("median values must be sorted and distinct")
        return cls(values, counts)

    @property
    def size(self) -> int:
        """How many targets the multiset holds."""
        return int(self.counts.sum())


@numba.njit(cache=True, nogil=True)
def _median_loop(
    tree: np.ndarray,
    values: np.ndarray,
    total: int,
    rank: np.ndarray,
    learn: np.ndarray,
    out: np.ndarray,
) -> int:
    # tree: a Fenwick (binary indexed) tree of counts over the ranks 1..U of the distinct values
    top = _top(values.shape[0])
    for i in range(rank.shape[0]):
        if total == 0:
            out[i] = math.nan  # no past target: the caller decides
        else:
            out[i] = _tree_median(tree, values, total, top)
        if learn[i]:
            _tree_add(tree, rank[i])
            total += 1
    return total


@numba.njit(cache=True, nogil=True, inline="always")
def _top(u: int) -> int:
    # the largest power of two not above u (at least 1): where a Fenwick descent starts
    top = 1
    while top * 2 <= u:
        top *= 2
    return top


@numba.njit(cache=True, nogil=True, inline="always")
def _tree_median(tree: np.ndarray, values: np.ndarray, total: int, top: int) -> float:
    # the median of a Fenwick tree of counts (total > 0): the mean of the order statistics
    # (total - 1) // 2 and total // 2 (0-based), each the smallest rank whose prefix count
    # exceeds it (Fenwick descent)
    u = values.shape[0]
    med = 0.0
    for q in ((total - 1) // 2, total // 2):
        pos = 0
        rem = q
        step = top
        while step > 0:
            nxt = pos + step
            if nxt <= u and tree[nxt] <= rem:
                pos = nxt
                rem -= tree[nxt]
            step //= 2
        med += values[pos]
    return 0.5 * med


@numba.njit(cache=True, nogil=True, inline="always")
def _tree_add(tree: np.ndarray, rank: int) -> None:
    u = tree.shape[0] - 1
    j = rank + 1
    while j <= u:
        tree[j] += 1
        j += j & -j


@numba.njit(cache=True, nogil=True)
def _group_loop(
    trees: np.ndarray,
    totals: np.ndarray,
    tree: np.ndarray,
    total: int,
    values: np.ndarray,
    group: np.ndarray,
    rank: np.ndarray,
    learn: np.ndarray,
    out: np.ndarray,
) -> int:
    # trees[g]: the Fenwick tree of group g; tree: of every case (the fallback)
    top = _top(values.shape[0])
    for i in range(rank.shape[0]):
        g = group[i]
        if totals[g] > 0:
            out[i] = _tree_median(trees[g], values, totals[g], top)
        elif total > 0:
            out[i] = _tree_median(tree, values, total, top)  # a group's first case: the median
        else:
            out[i] = 0.0
        if learn[i]:
            _tree_add(trees[g], rank[i])
            totals[g] += 1
            _tree_add(tree, rank[i])
            total += 1
    return total


@numba.njit(cache=True, nogil=True)
def _build_tree(counts: np.ndarray) -> np.ndarray:
    u = counts.shape[0]
    tree = np.zeros(u + 1, np.int64)
    for i in range(1, u + 1):
        tree[i] += counts[i - 1]
        j = i + (i & -i)
        if j <= u:
            tree[j] += tree[i]
    return tree


@numba.njit(cache=True, nogil=True)
def _tree_counts(tree: np.ndarray) -> np.ndarray:
    # counts from prefix sums: count_i = prefix(i) - prefix(i - 1)
    u = tree.shape[0] - 1
    out = np.empty(u, np.int64)
    prev = 0
    for i in range(1, u + 1):
        s = 0
        j = i
        while j > 0:
            s += tree[j]
            j -= j & -j
        out[i - 1] = s - prev
        prev = s
    return out


def _ranks(known: np.ndarray, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sorted distinct values of ``known`` (sorted, distinct) and ``new``, and the index of
    each of ``new`` among them.

    Hash-based (pandas' ``factorize``, ``O(n)``), then a search among the few distinct values:
    sorting or binary-searching every target cost more than the median's own loop.

    >>> v, r = _ranks(np.array([2.0, 5.0]), np.array([5.0, 1.0, 5.0, 3.0]))
    >>> v.tolist(), r.tolist()
    ([1.0, 2.0, 3.0, 5.0], [3, 0, 3, 2])
    """
    import pandas as pd

    codes, uniques = pd.factorize(new)
    values = np.union1d(known, uniques)
    return values, np.searchsorted(values, uniques)[codes]


def running_median(
    y: np.ndarray, learn: np.ndarray, state: MedianState, *, empty: float = 0.0
) -> tuple[np.ndarray, MedianState]:
    """Predictions (the exact median of the past learned targets; ``empty`` before any) and the
    new state. ``y`` need only be finite where ``learn`` is true."""
    y = np.asarray(y, np.float64)
    learn = np.asarray(learn, np.bool_)
    new = y[learn]
    rank = np.zeros(y.shape[0], np.int64)
    if new.size:
        values, rank[learn] = _ranks(state.values, new)
    else:
        values = state.values
    counts = np.zeros(values.shape[0], np.int64)
    counts[np.searchsorted(values, state.values)] = state.counts
    tree = _build_tree(counts)
    out = np.empty(y.shape[0])
    _median_loop(tree, values, state.size, rank, learn, out)
    counts = _tree_counts(tree)
    if not state.size and not new.size:
        out[:] = empty
    else:
        np.copyto(out, empty, where=np.isnan(out))
    return out, MedianState(values, counts)


@dataclass(frozen=True)
class GroupCodes:
    """Group labels given as codes: case ``i`` is in group ``labels[codes[i]]`` (a label may be
    None, the empty group, as in a labels array; labels no case has are allowed).

    What a dictionary-encoded column already holds: :func:`group_median` then needs no hashing
    of the labels case by case. Sliced as an array (``codes[key]``, the same labels).

    >>> g = GroupCodes(np.array([1, 0, 1]), ("a", "b"))
    >>> len(g), g[1:].codes.tolist(), g[1:].labels
    (3, [0, 1], ('a', 'b'))
    """

    codes: np.ndarray
    labels: tuple[str | None, ...]

    def __len__(self) -> int:
        return int(self.codes.shape[0])

    def __getitem__(self, key: Any) -> GroupCodes:
        return GroupCodes(self.codes[key], self.labels)


def group_median(
    y: np.ndarray,
    learn: np.ndarray,
    groups: np.ndarray | GroupCodes,
    states: dict[str, MedianState],
    overall: MedianState,
) -> tuple[np.ndarray, dict[str, MedianState], MedianState]:
    """Predictions (the median of the past learned targets of the case's group, or the overall
    median for a group's first case) and the new group and overall states.

    ``groups``: a label per case (None and NaN are the empty label ``""``), or
    :class:`GroupCodes` (the same groups, the same results).

    >>> y = np.array([10.0, 2.0, 20.0, 4.0])
    >>> g = np.array(["a", "b", "a", "b"], dtype=object)
    >>> pred, states, _ = group_median(y, np.ones(4, bool), g, {}, MedianState())
    >>> pred.tolist()  # b's first case: the median of {10}; a's second: 10; b's second: 2
    [0.0, 10.0, 10.0, 2.0]
    """
    y = np.asarray(y, np.float64)
    learn = np.asarray(learn, np.bool_)
    if isinstance(groups, GroupCodes):
        codes, uniques = np.asarray(groups.codes, np.int64), list(groups.labels)
    else:
        import pandas as pd  # its hash-based factorize: sorting strings would cost more

        codes, uniques = pd.factorize(np.asarray(groups, dtype=object), use_na_sentinel=False)
        uniques = uniques.tolist()
    labels = ["" if g is None or g != g else str(g) for g in uniques]  # None, NaN -> ""
    names = sorted(set(states) | set(labels))
    index = {k: i for i, k in enumerate(names)}
    group = np.array([index[k] for k in labels], np.int64)[codes]
    new = y[learn]
    known = np.unique(np.concatenate([overall.values, *(st.values for st in states.values())]))
    rank = np.zeros(y.shape[0], np.int64)
    if new.size:
        values, rank[learn] = _ranks(known, new)
    else:
        values = known

    def counts_of(st: MedianState) -> np.ndarray:
        c = np.zeros(values.shape[0], np.int64)
        c[np.searchsorted(values, st.values)] = st.counts
        return c

    empty = MedianState()
    trees = np.stack([_build_tree(counts_of(states.get(k, empty))) for k in names])
    # (one tree per group: G x (U + 1) counts for G groups and U distinct targets)
    totals = np.array([states.get(k, empty).size for k in names], np.int64)
    tree = _build_tree(counts_of(overall))
    out = np.empty(y.shape[0])
    _group_loop(trees, totals, tree, overall.size, values, group, rank, learn, out)

    def state_of(t: np.ndarray) -> MedianState:
        c = _tree_counts(t)
        keep = c > 0
        return MedianState(values[keep], c[keep])

    new_states = {k: state_of(trees[i]) for i, k in enumerate(names)}
    new_states = {k: v for k, v in new_states.items() if v.size or k in states}
    return out, new_states, state_of(tree)


# ------------------------------------------------------------------------------ hindsight OLS
#: Largest ``|phi|`` entry the exact Gram path takes (:func:`_exact_gram`): products stay below
#: ``2**32``, a chunk's sums below ``2**45``, far inside ``int64``.
EXACT_ENTRY = 2.0**16
#: The exact path holds while every column's running sum of squares stays below this: then every
#: partial sum of ``phi'phi`` in any order is an integer below ``2**53`` (see ``NormalEquations``).
EXACT_TOTAL = 2**53


@numba.njit(cache=True, nogil=True)
def _gather_rows(x: np.ndarray, learn: np.ndarray, out: np.ndarray) -> int:
    # the rows of x where learn is true, in order, into out (a row copy each: np.compress
    # along axis 0 took 3 to 4 times as long for the same bytes)
    m = 0
    d = x.shape[1]
    for i in range(x.shape[0]):
        if learn[i]:
            for j in range(d):
                out[m, j] = x[i, j]
            m += 1
    return m


@numba.njit(cache=True, nogil=True)
def _exact_gram(
    x: np.ndarray, gram: np.ndarray, squares: np.ndarray, limit: float, total: int
) -> bool:
    # If every entry of x is an integer of magnitude <= limit and every column's running sum of
    # squares (squares + this chunk's) stays below total: add x'x to gram (upper triangle, in
    # int64, from the nonzero entries of each row) and this chunk's squares to squares; return
    # True. Otherwise change nothing and return False.
    n, d = x.shape
    if n > 2**20:  # (a chunk's sums must stay far inside int64: 2**20 rows of products <= 2**32)
        return False
    local = np.zeros((d, d), np.int64)
    idx = np.empty(d, np.int64)
    val = np.empty(d, np.int64)
    for i in range(n):
        nnz = 0
        for j in range(d):
            v = x[i, j]
            if v != 0.0:
                if not (abs(v) <= limit) or v != math.floor(v):  # (NaN fails the first test)
                    return False
                idx[nnz] = j
                val[nnz] = np.int64(v)
                nnz += 1
        for a in range(nnz):
            ia = idx[a]
            va = val[a]
            for b in range(a, nnz):
                local[ia, idx[b]] += va * val[b]
    for j in range(d):
        if squares[j] + local[j, j] >= total:
            return False
    for j in range(d):
        squares[j] += local[j, j]
        for k in range(j, d):
            gram[j, k] += local[j, k]
    return True


_BLAS_CONTROLLER: Any = None


def _one_blas_thread() -> Any:
    """A context in which BLAS runs one thread (threadpoolctl).

    The controller is made once per process: ``threadpool_limits`` looks the loaded libraries up
    again on every call (``dl_iterate_phdr`` over numba's, LLVM's and Arrow's: about a
    millisecond each time, once per batch of the fit), where a controller keeps what it found.
    BLAS is loaded with numpy, before the first fit, so nothing loaded later is missed.
    """
    global _BLAS_CONTROLLER
    if _BLAS_CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _BLAS_CONTROLLER = ThreadpoolController()
    return _BLAS_CONTROLLER.limit(limits=1, user_api="blas")


class NormalEquations:
    """Accumulates ``phi'phi`` and ``phi'(y - o)`` over learned cases, batch by batch.

    ``phi'(y - o)`` is summed by BLAS over chunks of :attr:`CHUNK` learned rows, always in the same
    order. ``phi'phi`` too, unless the rows are exact small integers (every feature of the bundled
    spec is: counts, 0/1 flags, their products, one-hot slots), when it is summed exactly in
    ``int64`` from the nonzero entries of each row (:func:`_exact_gram`, a few times cheaper than
    a dense ``syrk`` of rows with 7 nonzeros in 71). The bits are the same:

    *Proof.* Let every entry of the rows summed so far be an integer with ``|x| <= 2**16`` and
    every column's sum of squares ``S_j`` be below ``2**53``. Each product ``x_i x_j`` is an
    integer, exact in float64 (``<= 2**32``). Any partial sum BLAS forms, within a chunk or when
    a chunk is added to the running ``phi'phi`` (starting from ``+0.0``), is a sum of a subset of
    these products, an integer of magnitude at most ``sum |x_i x_j| <= sqrt(S_i S_j) < 2**53``
    (Cauchy-Schwarz): representable, so every rounding (FMA or not) is exact and the float64
    result is the exact integer sum, in whatever order it was added; ``int64`` gives the same
    integer, and its conversion to float64 is exact. A zero entry is ``+0.0`` in both (a negative
    zero added to ``+0.0`` is ``+0.0``). The first chunk that breaks a condition (a fraction, a
    large or non-finite entry, a sum of squares reaching ``2**53``) and every chunk after it are
    summed by BLAS, onto the exact sums of the chunks before it: what the BLAS path would hold
    then, bit for bit. ``phi'(y - o)`` is not exact in general (fractional targets): its order is
    kept.

    >>> ne = NormalEquations(2)
    >>> phi = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]])
    >>> ne.add(phi, np.array([1.0, 3.0, 5.0]), np.ones(3, bool), 0.0)
    >>> ne.solve().round(12).tolist()  # y = 1 + 2 x exactly
    [1.0, 2.0]
    >>> ne.exact, ne.xtx.tolist()
    (True, [[3.0, 3.0], [3.0, 5.0]])
    """

    #: Learned rows are summed in chunks of this many, counted from the first learned case, so
    #: that the fit does not depend on how the table was cut into batches (bit for bit).
    CHUNK = 8192

    def __init__(self, dim: int) -> None:
        self._xtx = np.zeros((dim, dim))
        self.xty = np.zeros(dim)
        self.n = 0
        #: Whether ``phi'phi`` is still summed exactly (in :attr:`_gram`, upper triangle).
        self.exact = True
        self._gram = np.zeros((dim, dim), np.int64)
        self._squares = np.zeros(dim, np.int64)
        self._rows: list[np.ndarray] = []
        self._targets: list[np.ndarray] = []
        self._pending = 0
        self._scratch: np.ndarray | None = None

    @property
    def xtx(self) -> np.ndarray:
        """``phi'phi`` of the chunks summed so far (float64)."""
        if self.exact:
            upper = np.triu(self._gram)
            return (upper + np.triu(upper, 1).T).astype(np.float64)
        return self._xtx

    def _sum(self, final: bool) -> None:
        # Chunk by chunk: a chunk inside one pending batch is a view of it (no copy); only a
        # chunk that straddles two batches is assembled. By BLAS (numpy calls syrk for
        # x.T @ x), one chunk at a time, in the same order whatever the batches were.
        if self._pending < self.CHUNK and not (final and self._pending):
            return
        # One BLAS thread: a chunk's syrk is ~0.1 s at d = 200, too short for threads to pay
        # on a busy machine (measured: two OpenBLAS threads ran it 4 to 20 times slower than
        # one, in CPU and in wall time, at a load average of 4 to 8 on 2 cores;
        # benchmarks/RESULTS.md, "Algorithms"). The sums are the same bits either way.
        with _one_blas_thread():
            self._sum_chunks(final)

    def _add_gram(self, xc: np.ndarray) -> None:
        """Add one chunk's ``x'x``: exactly while the rows allow it (see the class), else BLAS."""
        if self.exact:
            if _exact_gram(xc, self._gram, self._squares, EXACT_ENTRY, EXACT_TOTAL):
                return
            self._xtx = self.xtx  # the exact sums so far, as BLAS would hold them
            self.exact = False
        self._xtx += xc.T @ xc

    def _sum_chunks(self, final: bool) -> None:
        rows, targets = self._rows, self._targets
        while self._pending >= self.CHUNK or (final and self._pending):
            size = min(self.CHUNK, self._pending)
            if rows[0].shape[0] >= size:
                xc, tc = rows[0][:size], targets[0][:size]
                rows[0], targets[0] = rows[0][size:], targets[0][size:]
            else:
                xs, ts, need = [], [], size
                while need:
                    take = min(need, rows[0].shape[0])
                    xs.append(rows[0][:take])
                    ts.append(targets[0][:take])
                    rows[0], targets[0] = rows[0][take:], targets[0][take:]
                    need -= take
                    if not rows[0].shape[0]:
                        del rows[0], targets[0]
                xc, tc = np.concatenate(xs), np.concatenate(ts)
            if rows and not rows[0].shape[0]:
                del rows[0], targets[0]
            self._add_gram(xc)
            self.xty += xc.T @ tc
            self._pending -= size

    def add(
        self, phi: np.ndarray, y: np.ndarray, learn: np.ndarray, offset: np.ndarray | float
    ) -> None:
        """Add the learned cases of one batch (``phi`` is not held after the call: the caller
        may refill it)."""
        learn = np.asarray(learn, np.bool_)
        x = src = np.asarray(phi, np.float64)
        off = np.broadcast_to(np.asarray(offset, np.float64), learn.shape)
        t = np.asarray(y, np.float64) - off
        if not learn.all():  # the learned rows, gathered into a buffer kept from batch to batch
            m = int(learn.sum())
            if self._scratch is None or self._scratch.shape[0] < m:
                self._scratch = np.empty((max(m, x.shape[0]), x.shape[1]))
            x = self._scratch[:m]
            _gather_rows(np.ascontiguousarray(src), learn, x)
            t = t[learn]
        self._rows.append(np.ascontiguousarray(x))
        self._targets.append(np.ascontiguousarray(t))
        self._pending += x.shape[0]
        self.n += x.shape[0]
        if self._pending >= self.CHUNK:
            self._sum(final=False)
        # the rows left for the next chunk (fewer than CHUNK) are copied: neither the caller's
        # phi nor the buffer is held after this call, so both may be refilled
        self._rows = [
            r.copy() if np.may_share_memory(r, x) or np.may_share_memory(r, src) else r
            for r in self._rows
        ]

    def solve(self) -> np.ndarray:
        """``theta_hat``: the minimum-norm least-squares solution (0 with no case)."""
        self._sum(final=True)
        if self.n == 0:
            return np.zeros_like(self.xty)
        # the normal equations may be singular (collinear one-hot columns): minimum-norm solution
        # of phi'phi theta = phi'y, which is the minimum-norm least-squares fit
        return np.linalg.lstsq(self.xtx, self.xty, rcond=None)[0]


@numba.njit(cache=True, nogil=True)
def _losses(loss: int, y: np.ndarray, pred: np.ndarray, learn: np.ndarray, param: float,
            out: np.ndarray) -> None:  # fmt: skip
    for i in range(y.shape[0]):
        out[i] = loss_value(loss, y[i], pred[i], pred[i], param) if learn[i] else math.nan


def reference_losses(
    loss: int, y: np.ndarray, pred: np.ndarray, learn: np.ndarray, param: float
) -> np.ndarray:
    """``L(y, pred)`` per case under a loss code (NaN where not learned from)."""
    out = np.empty(y.shape[0])
    _losses(loss, y, pred, learn, param, out)
    return out
