"""Bias by circumstance and by group, learning per group, and the circumstances of the worst
predictions: the report's "who is predicted too high or too low" sections.

:func:`circumstances` reads a replay folder once more (only the columns it needs, batch by batch,
vectorised) after :func:`~sentencing_cli.report.render.compute` and the league:

* **bias by circumstance**: for each 0/1 flag carried in ``predictions.parquet`` (``flag:<name>``,
  see :class:`~sentencing_cli.pipeline.replay.PredictionWriter`), the mean signed error
  ``mean(y_hat - y)`` (the target's unit) of the cases with the flag set and of those without it,
  over the cases with a target value (a month term), per series, with case counts and the
  standard error ``s / sqrt(n)``;
* **bias by group**: the same by tier and province (built-in profile) or by a generic table's
  ``[report] by`` and ``group`` columns;
* **learning per group**: the criterion ``|y - y_hat| / y`` of each group's last ``W`` scored
  cases (a rolling window, see :data:`WINDOW_MAX`) against ``k``, for the proposed rule and the
  best online reference of the league;
* **the worst predictions' circumstances**: the flags set on each of the report's worst cases.

Every sum is a matrix product or an ``np.bincount`` over a whole batch; the rolling windows keep
only the cumulative sums at the points drawn, so memory does not grow with the table.

>>> s = _Sums(1, 1)
>>> s.add(np.array([[1.0], [0.0], [1.0]]), np.array([[2.0], [4.0], [-1.0]]))
>>> with_flag = s.mean(s.s1_with, s.n_with)[0, 0]  # (2 - 1) / 2
>>> without = s.mean(s.s1_all - s.s1_with, s.n_all - s.n_with)[0, 0]
>>> float(with_flag), float(without)
(0.5, 4.0)
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sentencing_cli.errors import DataError
from sentencing_cli.io.runfolder import BY_PREFIX, FLAG_PREFIX, PREDICTIONS, REFERENCES

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = ["Circumstances", "circumstances", "flag_words"]

# (pyarrow is imported where the rows are read: the figure workers import this module for its
# constants, and a process that has started Arrow's threads is not forked)

#: Largest rolling window of the learning-per-group figure (scored cases of one group).
WINDOW_MAX = 500
#: A group's window is its number of scored cases over this (at most :data:`WINDOW_MAX`), so
#: that every panel shows at least this many independent windows.
WINDOW_SHARE = 5
#: Fewest scored cases of a group for a learning panel (fewer: the panel says so).
MIN_LEARNING_CASES = 20
#: Normal quantile of a two-sided 95% interval (the report's intervals: mean +- Z95 standard
#: errors, in the bias tables and the error bars of the bias figures).
Z95 = 1.959963984540054
#: Points drawn per learning curve.
LEARNING_POINTS = 400
#: Panels of the learning figure (the largest groups).
LEARNING_PANELS = 6
#: Rows read at a time.
BATCH = 65_536
NONE_KEY = "(none)"
OTHER_KEY = "<other>"


def flag_words(flags: Iterable[str], generic: bool) -> dict[str, str]:
    """Each flag in words: the built-in schema's description (``surrender (自首)``), the derived
    flags' rule (``minor offender (defendant_age < 18)``); a generic table's column name as is.

    >>> flag_words(["surrender", "minor_offender"], generic=False)
    {'surrender': 'surrender (自首)', 'minor_offender': 'minor offender (defendant_age < 18)'}
    >>> flag_words(["drug_offence"], generic=True)
    {'drug_offence': 'drug_offence'}
    """
    flags = list(flags)
    if generic:
        return {f: f for f in flags}
    from sentencing_cli.data.features import DERIVED_FLAGS
    from sentencing_cli.data.schema import load_schema

    described = {f.name: f.description for f in load_schema().fields}
    out = {}
    for f in flags:
        text = described.get(f, "")
        if text.startswith("Circumstance: "):
            out[f] = text[len("Circumstance: ") :].rstrip(".")
        elif f in DERIVED_FLAGS:
            out[f] = f"{f.replace('_', ' ')} ({DERIVED_FLAGS[f]})"
        else:
            out[f] = f.replace("_", " ")
    return out


@dataclass
class Circumstances:
    """What the report's bias and learning sections show (see the module docstring).

    ``by_flag``: flag -> series -> ``n_with, bias_with, se_with, n_without, bias_without,
    se_without``; ``by_group``: grouping -> key -> series -> ``n, bias, se``; ``learning``: key ->
    series -> ``(k, criterion of the last window)``; ``windows``: key -> ``W``; ``worst``: source
    row -> the flags set (in words); ``notes``: sections left out, and why.
    """

    series: list[str]
    flags: list[str]
    words: dict[str, str]
    by_flag: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    groupings: list[tuple[str, str]] = field(default_factory=list)
    by_group: dict[str, dict[str, dict[str, dict[str, Any]]]] = field(default_factory=dict)
    learning_group: str | None = None
    learning_label: str = ""
    learning_series: list[str] = field(default_factory=list)
    learning: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)
    windows: dict[str, int] = field(default_factory=dict)
    group_sizes: dict[str, int] = field(default_factory=dict)
    worst: dict[int, list[str]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (for ``metrics.json``): the biases, the windows, the series."""
        return {
            "series": self.series,
            "by_circumstance": self.by_flag,
            "by_group": {_plain(g): v for g, v in self.by_group.items()},
            "learning": {
                "group": self.learning_label or None,
                "series": self.learning_series,
                "window": self.windows,
            },
        }


def _plain(grouping: str) -> str:
    """A grouping's column name without the ``by:`` prefix."""
    return grouping[len(BY_PREFIX) :] if grouping.startswith(BY_PREFIX) else grouping


class _Sums:
    """Sums of the signed errors (and their squares) of ``nf`` flags x ``ns`` series."""

    def __init__(self, nf: int, ns: int) -> None:
        self.n_with = np.zeros((nf, 1))
        self.s1_with = np.zeros((nf, ns))
        self.s2_with = np.zeros((nf, ns))
        self.n_all = np.zeros((1, 1))
        self.s1_all = np.zeros((1, ns))
        self.s2_all = np.zeros((1, ns))

    def add(self, flags: np.ndarray, err: np.ndarray) -> None:
        """``flags``: (n, nf) 0/1 of the cases with a target; ``err``: (n, ns) signed errors."""
        sq = err * err
        self.n_with += flags.sum(axis=0)[:, None]
        self.s1_with += flags.T @ err
        self.s2_with += flags.T @ sq
        self.n_all += err.shape[0]
        self.s1_all += err.sum(axis=0)
        self.s2_all += sq.sum(axis=0)

    @staticmethod
    def mean(s1: np.ndarray, n: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, s1 / np.where(n > 0, n, 1), np.nan)

    @staticmethod
    def se(s1: np.ndarray, s2: np.ndarray, n: np.ndarray) -> np.ndarray:
        """``s / sqrt(n)``, ``s`` the sample standard deviation (NaN below two cases)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            nn = np.where(n > 1, n, 2)
            var = np.maximum(s2 - s1 * s1 / nn, 0.0) / (nn - 1)
            return np.where(n > 1, np.sqrt(var / nn), np.nan)


def _stat(n: Any, s1: Any, s2: Any) -> dict[str, Any]:
    n_ = np.asarray(n, float)
    mean = _Sums.mean(np.asarray(s1, float), n_)
    se = _Sums.se(np.asarray(s1, float), np.asarray(s2, float), n_)
    return {"n": int(n_), "bias": float(mean), "se": float(se)}


class _Rolling:
    """The mean of the last ``window`` values of one group's stream, at ``points`` positions, kept
    as cumulative sums recorded only where needed (``C[end] - C[end - window]``)."""

    def __init__(self, n: int, window: int, ns: int) -> None:
        self.window = window
        ends = np.unique(np.linspace(window, n, min(LEARNING_POINTS, n - window + 1)).round())
        self.ends = ends.astype(np.int64)
        need = np.unique(np.concatenate([self.ends, self.ends - window]))
        self.need = need[need > 0]
        self.at = np.zeros((self.need.size, ns))  # C at each needed position
        self.k = np.zeros(self.need.size, np.int64)  # the replay index of that case
        self.seen = 0
        self.carry = np.zeros(ns)

    def add(self, values: np.ndarray, k: np.ndarray) -> None:
        """``values``: (m, ns) of the group's next ``m`` cases; ``k``: their replay indices."""
        m = values.shape[0]
        if not m:
            return
        csum = np.cumsum(values, axis=0) + self.carry
        lo, hi = np.searchsorted(self.need, [self.seen + 1, self.seen + m + 1])
        pos = self.need[lo:hi] - self.seen - 1
        self.at[lo:hi] = csum[pos]
        self.k[lo:hi] = k[pos]
        self.carry = csum[-1]
        self.seen += m

    def curve(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        c = dict(zip(self.need.tolist(), self.at[:, j].tolist(), strict=True))
        kk = dict(zip(self.need.tolist(), self.k.tolist(), strict=True))
        c[0] = 0.0
        vals = np.array([(c[e] - c[e - self.window]) / self.window for e in self.ends.tolist()])
        return np.array([kk[e] for e in self.ends.tolist()], np.int64), vals


def _rechunk(batches: Iterable[pa.RecordBatch], size: int) -> Iterator[pa.Table]:
    """The rows of ``batches`` in tables of exactly ``size`` rows (the last one shorter), so that
    two files with different row groups can be read side by side."""
    import pyarrow as pa

    pending: list[pa.RecordBatch] = []
    n = 0
    for rb in batches:
        pending.append(rb)
        n += rb.num_rows
        while n >= size:
            t = pa.Table.from_batches(pending).combine_chunks()
            yield t.slice(0, size)
            rest = t.slice(size)
            pending, n = rest.to_batches(), rest.num_rows
    if n:
        yield pa.Table.from_batches(pending).combine_chunks()


def _floats(t: pa.Table, name: str) -> np.ndarray:
    return t.column(name).to_numpy(zero_copy_only=False).astype(np.float64)


def _bools(t: pa.Table, name: str) -> np.ndarray:
    import pyarrow.compute as pc

    return pc.fill_null(t.column(name), False).to_numpy(zero_copy_only=False)


def _texts(t: pa.Table, name: str) -> tuple[list[Any], np.ndarray]:
    import pyarrow as pa
    import pyarrow.compute as pc

    col = t.column(name).combine_chunks()
    if not pa.types.is_dictionary(col.type):
        col = col.dictionary_encode()
    values = col.dictionary.to_pylist()
    idx = pc.fill_null(col.indices, len(values)).to_numpy(zero_copy_only=False).astype(np.int64)
    return [*values, None], idx


def _choose(algorithms: list[str], league: Any) -> tuple[list[str], list[str]]:
    """The series shown (the replayed algorithms, then the league's two best online predictors)
    and the two of the learning figure (the proposed rule, or the first algorithm, and the best
    online reference)."""
    series = list(algorithms)
    learn = ["proposed" if "proposed" in algorithms else algorithms[0]]
    if league is not None:
        for name in league.best(2):
            if name not in series:
                series.append(name)
        refs = [r["name"] for r in league.rows if r.get("kind") == "reference" and r["online"]]
        if refs:
            learn.append(refs[0])
            if refs[0] not in series:
                series.append(refs[0])
    if len(learn) == 1 and len(algorithms) > 1:
        learn.append(next(a for a in algorithms if a != learn[0]))
    return series, learn


def circumstances(
    folder: str | Path, data: Any, league: Any = None, batch_size: int = BATCH
) -> Circumstances:
    """Compute the bias and learning sections of a replay folder's report.

    ``data``: the folder's :class:`~sentencing_cli.report.render.ReportData` (its algorithms,
    groupings and worst cases); ``league``: its league table (for the series), or None.

    Raises:
        DataError: a file of the folder is unreadable or its rows do not match.
    """
    import pyarrow.parquet as pq

    folder = Path(folder)
    manifest = data.manifest
    table = manifest.get("table")
    generic = table is not None
    path = folder / PREDICTIONS
    try:
        names = pq.read_schema(path).names
        # the text columns as Arrow dictionaries (each group key decoded once per row group,
        # not once per case); without pre-buffering, which would keep each row group's pages
        text = [c for c in names if c in ("tier", "province") or c.startswith(BY_PREFIX)]
        pf = pq.ParquetFile(path, read_dictionary=text, pre_buffer=False)
    except Exception as exc:  # pyarrow raises ArrowInvalid and friends
        raise DataError(f"{path}: not a readable Parquet file ({exc})") from None
    series, learn_series = _choose(list(data.algorithms), league)
    references = list(manifest.get("config", {}).get("references", []))
    in_refs = [s for s in series if f"pred_{s}" not in names and s in references]
    series = [s for s in series if f"pred_{s}" in names or s in in_refs]
    learn_series = [s for s in learn_series if s in series]
    flags = [c[len(FLAG_PREFIX) :] for c in names if c.startswith(FLAG_PREFIX)]
    out = Circumstances(series=series, flags=flags, words=flag_words(flags, generic))
    if not flags:
        out.notes.append(
            "Bias by circumstance: this table's spec declares no `[features] flags`."
            if generic
            else "Bias by circumstance: this run folder's predictions.parquet does not carry the"
            " circumstance flags (written by an older sentencing-cli); replay the table again"
            " to see it."
        )
    if generic:
        cols = list(dict.fromkeys([*table.get("report_by", []), *([table["report_group"]]
                    if table.get("report_group") else [])]))  # fmt: skip
        out.groupings = [(BY_PREFIX + c, c) for c in cols if BY_PREFIX + c in names]
        group = table.get("report_group") or (cols[0] if cols else None)
        if group is not None and BY_PREFIX + group in names:
            out.learning_group, out.learning_label = BY_PREFIX + group, group
        else:
            out.notes.append(
                "Bias by group and learning per group: the spec declares no `[report] group`"
                " or `by` column."
            )
    else:
        out.groupings = [(g, g) for g in ("tier", "province") if g in names]
        if "tier" in names:
            out.learning_group, out.learning_label = "tier", "tier"

    def batches(columns: list[str]) -> Iterator[pa.Table]:
        main = _rechunk(pf.iter_batches(batch_size=batch_size, columns=columns), batch_size)
        if not in_refs:
            yield from main
            return
        rpath = folder / REFERENCES
        try:
            rf = pq.ParquetFile(rpath)
            ref = _rechunk(
                rf.iter_batches(batch_size=batch_size, columns=[f"pred_{s}" for s in in_refs]),
                batch_size,
            )
        except Exception as exc:
            raise DataError(f"{rpath}: not readable ({exc})") from None
        for t in main:
            r = next(ref, None)
            if r is None or r.num_rows != t.num_rows:
                raise DataError(f"{rpath}: not the rows of {PREDICTIONS}")
            yield _side_by_side(t, r)

    # the learning windows need each group's count of scored cases first: a pass over two columns
    lg = out.learning_group
    sizes: dict[Any, int] = {}
    if lg is not None and not generic and lg in data.by:
        # the report's own breakdown counted them (the tier is not folded): no pass needed
        sizes = _scored_sizes(data.by[lg])
    elif lg is not None:
        for t in _rechunk(pf.iter_batches(batch_size=batch_size, columns=["y", lg]), batch_size):
            y = _floats(t, "y")
            values, idx = _texts(t, lg)
            cnt = np.bincount(idx[y > 0], minlength=len(values))
            for v, c in zip(values, cnt.tolist(), strict=True):
                if c:
                    key = NONE_KEY if v is None else str(v)
                    sizes[key] = sizes.get(key, 0) + c
    shown = _learning_keys(sizes, data, lg)
    rolling = {}
    for key in shown:
        n = sizes[key]
        if n >= MIN_LEARNING_CASES:
            w = min(WINDOW_MAX, max(1, n // WINDOW_SHARE))
            rolling[key] = _Rolling(n, w, len(learn_series))
            out.windows[key] = w
    out.group_sizes = {k: sizes[k] for k in shown}

    ns = len(series)
    sums = _Sums(len(flags), ns)
    gsum: dict[str, dict[str, np.ndarray]] = {}
    gkeys: dict[str, dict[Any, int]] = {g: {} for g, _ in out.groupings}
    allowed = {g: set(data.by[g]) if g in data.by else None for g, _ in out.groupings}
    worst_rows = np.array(sorted({int(r["row"]) for r in data.worst if r.get("row") is not None}))
    columns = ["y", "row", *(FLAG_PREFIX + f for f in flags), *(g for g, _ in out.groupings)]
    if lg is not None and lg not in columns:
        columns.append(lg)
    columns += [f"pred_{s}" for s in series if s not in in_refs]
    start = 0
    for t in batches(columns):
        n = t.num_rows
        y = _floats(t, "y")
        month = np.isfinite(y)
        with np.errstate(invalid="ignore"):
            err = np.stack([_floats(t, f"pred_{s}") - y for s in series], axis=1)
        err_m = err[month]
        fl = (
            np.stack([_bools(t, FLAG_PREFIX + f) for f in flags], axis=1)
            if flags
            else np.zeros((n, 0), bool)
        )
        sums.add(fl[month].astype(np.float64), err_m)
        wanted = [*(g for g, _ in out.groupings), *([lg] if rolling else [])]
        texts = {g: _texts(t, g) for g in dict.fromkeys(wanted)}  # (each column decoded once)
        for g, _ in out.groupings:
            values, idx = texts[g]
            used = np.bincount(idx, minlength=len(values)) > 0  # (a dictionary may hold more)
            keys = [NONE_KEY if v is None else str(v) for v in values]
            if allowed[g] is not None:  # the levels of the report's own breakdown
                keys = [k if k in allowed[g] else OTHER_KEY for k in keys]
            lookup = np.array([gkeys[g].setdefault(k, len(gkeys[g])) if u else 0
                               for k, u in zip(keys, used, strict=True)], np.int64)  # fmt: skip
            gid = lookup[idx][month]
            m = len(gkeys[g])
            acc = gsum.setdefault(g, {"n": np.zeros(0), "s1": np.zeros((0, ns)),
                                      "s2": np.zeros((0, ns))})  # fmt: skip
            for name, width in (("n", None), ("s1", ns), ("s2", ns)):
                grow = m - acc[name].shape[0]
                if grow > 0:
                    pad = np.zeros(grow) if width is None else np.zeros((grow, width))
                    acc[name] = np.concatenate([acc[name], pad])
            # per group: the count, and each series' sum of err and err ** 2, each added in case
            # order from 0.0 (np.bincount's additions), in one compiled pass
            cnt, s1, s2 = _error_sums(gid, err_m, m)
            acc["n"] += cnt
            acc["s1"] += s1
            acc["s2"] += s2
        if rolling:
            values, idx = texts[lg]
            panels = {key: r for r, key in enumerate(rolling)}
            # each dictionary code's panel (-1: a group not drawn)
            which = np.array(
                [panels.get(NONE_KEY if v is None else str(v), -1) for v in values], np.int64
            )
            scored = y > 0
            kidx = np.arange(start + 1, start + n + 1)
            with np.errstate(invalid="ignore", divide="ignore"):
                rel = np.abs(err[:, [series.index(s) for s in learn_series]]) / y[:, None]
            panel = which[idx]
            for r, roll in enumerate(rolling.values()):
                sel = scored & (panel == r)
                roll.add(rel[sel], kidx[sel])
        if worst_rows.size and flags:
            rows = t.column("row").to_numpy(zero_copy_only=False)
            hit = np.flatnonzero(np.isin(rows, worst_rows))
            for i in hit.tolist():
                out.worst[int(rows[i])] = [
                    out.words[f] for f, v in zip(flags, fl[i], strict=True) if v
                ]
        start += n
    if start != pf.metadata.num_rows:  # pragma: no cover - (a file changed while read)
        raise DataError(f"{path}: changed while the report read it; run it again")

    for fi, f in enumerate(flags):
        out.by_flag[f] = {}
        for j, s in enumerate(series):
            w = _stat(sums.n_with[fi, 0], sums.s1_with[fi, j], sums.s2_with[fi, j])
            wo = _stat(
                sums.n_all[0, 0] - sums.n_with[fi, 0],
                sums.s1_all[0, j] - sums.s1_with[fi, j],
                sums.s2_all[0, j] - sums.s2_with[fi, j],
            )
            out.by_flag[f][s] = {
                "n_with": w["n"], "bias_with": w["bias"], "se_with": w["se"],
                "n_without": wo["n"], "bias_without": wo["bias"], "se_without": wo["se"],
            }  # fmt: skip
    for g, _ in out.groupings:
        acc = gsum.get(g)
        if acc is None:
            continue
        index = gkeys[g]
        by_size = sorted(index, key=lambda k: (-acc["n"][index[k]], str(k)))
        order = list(data.by[g]) if g in data.by else by_size
        order = [k for k in order if k in index] + [k for k in index if k not in order]
        out.by_group[g] = {
            k: {s: _stat(acc["n"][index[k]], acc["s1"][index[k], j], acc["s2"][index[k], j])
                for j, s in enumerate(series)}
            for k in order
            if acc["n"][index[k]] > 0 or k in (data.by.get(g) or {})
        }  # fmt: skip
    for key, roll in rolling.items():
        out.learning[key] = {s: roll.curve(j) for j, s in enumerate(learn_series)}
    out.learning_series = learn_series
    if lg is not None and len(sizes) > len(shown):
        out.notes.append(
            f"Learning per {out.learning_label}: the {len(shown)} largest of {len(sizes)} groups"
            " are drawn."
        )
    return out


def _scored_sizes(by_key: dict[str, dict[str, dict[str, Any]]]) -> dict[str, int]:
    """The scored cases of each group with any, from the report's breakdown (``ReportData.by``
    of the grouping: key -> series -> metrics, ``n_scored`` the same for every series).

    >>> _scored_sizes({"a": {"p": {"n_scored": 3}}, "b": {"p": {"n_scored": 0}}})
    {'a': 3}
    """
    out = {}
    for key, per_series in by_key.items():
        n = int(next(iter(per_series.values()))["n_scored"]) if per_series else 0
        if n:
            out[str(key)] = n
    return out


def _error_sums(gid: np.ndarray, err: np.ndarray, m: int) -> tuple[np.ndarray, ...]:
    """``(np.bincount(gid, minlength=m), [np.bincount(gid, weights=err[:, j], minlength=m)],
    [... weights=err[:, j] ** 2 ...])`` for every column ``j`` of ``err`` (``(m,)``, ``(m, ns)``,
    ``(m, ns)``): the same additions in the same order, in one compiled pass
    (:func:`sentencing_cli.report._sums.group_error_sums`)."""
    from sentencing_cli.report._sums import group_error_sums  # numba, loaded on first use

    return group_error_sums(gid, err, m)


def _side_by_side(t: pa.Table, r: pa.Table) -> pa.Table:
    for name in r.column_names:
        t = t.append_column(name, r.column(name))
    return t


def _learning_keys(sizes: dict[Any, int], data: Any, group: str | None) -> list[str]:
    """The groups drawn: in the report's order (tiers by severity), the largest
    :data:`LEARNING_PANELS` by scored cases."""
    if group is None or not sizes:
        return []
    top = sorted(sizes, key=lambda k: (-sizes[k], str(k)))[:LEARNING_PANELS]
    order = list(data.by.get(group, {})) if group in data.by else []
    return [k for k in order if k in top] + [k for k in top if k not in order]
