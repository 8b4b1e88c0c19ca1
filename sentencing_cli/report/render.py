"""The report of a replay: metrics, tables, figures, ``report.md`` and ``report.html``.

:func:`compute` reads a replay folder (``predictions.parquet``, ``manifest.json``,
``state_<algorithm>.json``) batch by batch and returns a :class:`ReportData`; :func:`write_report`
renders it into a folder:

* ``metrics.json``: per algorithm the paper's criterion ``(1/T) sum |y - y_hat| / y`` over the
  cases with ``y > 0``, MAE and RMSE in months, the CAIL2018 term score, the share within
  10/20/30%, the average regret against the oracle where the input carries one; the case counts
  and the exclusions; the same by year, by tier and by province; the final coefficients by name.
  Sorted keys and floats rounded to 12 significant digits, so it is byte-identical for the same
  input and configuration;
* ``figures/``: the running criterion against ``k`` (the paper's Figure 1), the criterion by
  year and by tier, the final coefficients (PNG and SVG);
* ``tables/``: the same tables as CSV, guarded against formula injection;
* ``report.md`` and a self-contained ``report.html`` (figures embedded as base64 PNG, every string
  that comes from the data HTML-escaped, a Content-Security-Policy that forbids scripts).

Only aggregates, feature names and case counts appear in a report; no free-text column of the
input is ever shown.
"""

from __future__ import annotations

import base64
import csv
import hashlib
import html
import io
import math
import re
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from sentencing_cli.data.schema import NO_TERM_TYPES
from sentencing_cli.engine.state import EngineState
from sentencing_cli.errors import DataError
from sentencing_cli.io.atomic import StagedDir, check_absent, write_text
from sentencing_cli.io.jsonio import clean_float, jsonable, write_json
from sentencing_cli.io.progress import phase
from sentencing_cli.io.runfolder import BY_PREFIX, MANIFEST, PREDICTIONS, read_manifest, state_file
from sentencing_cli.report.metrics import (
    CAIL_THRESHOLDS,
    READ_BATCH,
    SPECIAL_TYPES,
    SUMS,
    WITHIN,
    GroupSums,
    RunningCurve,
    metrics_of_sums,
)

__all__ = [
    "METRICS",
    "ReportData",
    "compute",
    "csv_cell",
    "md_escape",
    "report_outputs",
    "write_report",
]

METRICS = "metrics.json"
METRICS_FORMAT = "sentencing-cli/metrics"
METRICS_VERSION = 1
FIGURES = ("running_criterion", "criterion_by_year", "criterion_by_tier", "coefficients")
TABLES = ("overall", "by_year", "by_tier", "by_province", "coefficients", "worst_predictions")
#: Rows of the table of the worst mispredictions (largest |y - y_hat| of the first algorithm).
WORST = 20
#: Below this many scored cases a report warns that the criterion mostly reflects the start-up.
SMALL_TABLE = 1000
#: Above this share of cases not scored a report warns.
MANY_EXCLUDED = 0.10
#: Above this share of the features never occurring a report warns that the profile may not fit.
UNFIT_PROFILE = 0.25
TIER_ORDER = ("minor", "serious", "grave")
NONE_KEY = "(none)"
#: Breakdown key of the levels the model folds together (the featuriser's ``<other>`` column).
OTHER_KEY = "<other>"
#: Points of the running-criterion curve kept (evenly spaced in k).
CURVE_POINTS = 2000
#: Text columns of ``predictions.parquet`` read as dictionaries (few distinct values).
_TEXT_COLUMNS = ("sentence_type", "tier", "province")
#: Metrics shown in the overall table, with their labels.
_LABELS: dict[str, str] = {
    "criterion": "criterion (1/T) sum |y - y_hat| / y",
    "mae_months": "MAE (months)",
    "rmse_months": "RMSE (months)",
    "cail_term_score": "CAIL2018 term score",
    "within_10pct": "share within 10%",
    "within_20pct": "share within 20%",
    "within_30pct": "share within 30%",
    "average_regret": "average regret vs oracle (months^2)",
    "criterion_minus_oracle": "criterion minus oracle's",
    "n_scored": "cases scored (y > 0)",
    "n_month_term": "cases with a month term",
    "n_cail": "cases in the CAIL2018 score",
}


def report_outputs() -> list[str]:
    """The files :func:`write_report` writes, relative to its folder (built-in profile; a
    generic table's report writes its own set of tables and figures, see :func:`_tables`)."""
    out = [METRICS, "report.md", "report.html"]
    out += [f"figures/{f}.{ext}" for f in FIGURES for ext in ("png", "svg")]
    out += [f"tables/{t}.csv" for t in TABLES]
    from sentencing_cli.report.league import league_outputs

    return out + league_outputs() + _bias_outputs()


@dataclass
class ReportData:
    """Everything a report shows, computed from a replay folder."""

    manifest: dict[str, Any]
    algorithms: list[str]
    series: list[str]  # algorithms, plus "oracle" when present
    overall: dict[str, dict[str, Any]]
    by: dict[str, dict[str, dict[str, dict[str, Any]]]]  # grouping -> key -> series -> metrics
    curves: dict[str, tuple[np.ndarray, np.ndarray]]
    coefficients: dict[str, dict[str, float]]
    counts: dict[str, Any] = field(default_factory=dict)
    worst: list[dict[str, Any]] = field(default_factory=list)
    #: The bias and learning sections (report/circumstances.py), set by :func:`write_report`.
    circumstances: Any = None
    #: Each algorithm's metrics over its whole column, the terms summed case after case from
    #: the first (not batch by batch, as ``overall``), and the oracle's where it has no infinite
    #: prediction: the league's numbers, which it takes from here instead of a pass of its own
    #: (:func:`~sentencing_cli.report.league.league_parts`).
    columns: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def table(self) -> dict[str, Any] | None:
        """The manifest's ``table`` record of a generic table (None for the built-in profile)."""
        return self.manifest.get("table")

    @property
    def unit(self) -> str:
        """The target's unit (``months`` for the built-in profile)."""
        return str(self.table["target_unit"]) if self.table else "months"

    def metrics_dict(self) -> dict[str, Any]:
        """The content of ``metrics.json`` (floats rounded, NaN as null)."""
        if self.table is not None:  # generic profile: by year when dated, by the report columns
            out: dict[str, Any] = {
                "format": METRICS_FORMAT,
                "version": METRICS_VERSION,
                "input_sha256": self.manifest.get("input", {}).get("sha256"),
                "config": self.manifest.get("config", {}).get("engine", {}),
                "table": self.table,
                "counts": self.counts,
                "algorithms": {s: self.overall[s] for s in self.series},
                "by": {g[len(BY_PREFIX) :]: v for g, v in self.by.items() if g != "year"},
                "coefficients": self.coefficients,
            }
            if "year" in self.by:
                out["by_year"] = self.by["year"]
            return jsonable(out)
        return jsonable(
            {
                "format": METRICS_FORMAT,
                "version": METRICS_VERSION,
                "input_sha256": self.manifest.get("input", {}).get("sha256"),
                "config": self.manifest.get("config", {}).get("engine", {}),
                "counts": self.counts,
                "algorithms": {s: self.overall[s] for s in self.series},
                "by_year": self.by["year"],
                "by_tier": self.by["tier"],
                "by_province": self.by["province"],
                "coefficients": self.coefficients,
            },
            digits=12,
        )


def _order(grouping: str, keys: Iterable[Any], sizes: dict[Any, int]) -> list[Any]:
    keys = list(keys)
    if grouping == "year":
        return sorted(keys)
    if grouping == "tier":
        rank = {t: i for i, t in enumerate(TIER_ORDER)}
        return sorted(keys, key=lambda t: (rank.get(t, len(rank)), str(t)))
    return sorted(keys, key=lambda k: (-sizes.get(k, 0), str(k)))


class _Keys:
    """Global integer ids of the keys of one grouping, in order of first appearance."""

    def __init__(self) -> None:
        self.index: dict[Any, int] = {}
        self.sizes = np.zeros(0, dtype=np.int64)

    def ids(self, local_keys: list[Any], local_ids: np.ndarray) -> np.ndarray:
        """Global ids of a batch whose cases carry ``local_ids`` into ``local_keys``."""
        used = np.bincount(local_ids, minlength=len(local_keys)) > 0
        lookup = np.zeros(len(local_keys), dtype=np.int64)
        for i, key in enumerate(local_keys):
            if not used[i]:  # a key of the batch's dictionary that no case carries
                continue
            j = self.index.get(key)
            if j is None:
                j = self.index[key] = len(self.index)
            lookup[i] = j
        ids = lookup[local_ids]
        counts = np.bincount(ids, minlength=len(self.index))
        self.sizes = np.concatenate([self.sizes, np.zeros(len(self.index) - self.sizes.size, int)])
        self.sizes += counts
        return ids

    @property
    def n(self) -> int:
        return len(self.index)


def _dictionary(rb: Any, name: str) -> tuple[list[Any], np.ndarray]:
    """A string column of a record batch as (distinct values, index of each case); a null is
    the last index, with value None."""
    col = rb.column(name)
    if not pa.types.is_dictionary(col.type):
        col = col.dictionary_encode()
    values = col.dictionary.to_pylist()
    idx = pc.fill_null(col.indices, len(values)).to_numpy(zero_copy_only=False).astype(np.int64)
    return [*values, None], idx


def _check_columns(
    path: Path, schema: pa.Schema, algorithms: list[str], groups: list[str], typed: bool
) -> None:
    """The columns the report reads, with types it can read (a damaged or foreign file):
    ``groups`` are the breakdown columns, ``typed`` says whether ``sentence_type`` is read."""
    number = (pa.types.is_floating, pa.types.is_integer)
    text = (pa.types.is_string, pa.types.is_large_string, pa.types.is_dictionary, pa.types.is_null)
    wanted: dict[str, tuple[Any, ...]] = {
        "y": number,
        "learned": (pa.types.is_boolean,),
        **{g: (pa.types.is_integer,) if g == "year" else text for g in groups},
        **({"sentence_type": text} if typed else {}),
        **{f"pred_{a}": number for a in algorithms},
    }
    if "pred_oracle" in schema.names:
        wanted["pred_oracle"] = number
    for name, kinds in wanted.items():
        if name not in schema.names:
            raise DataError(f"{path}: missing column {name}")
        kind = schema.field(name).type
        if not any(k(kind) for k in kinds):
            raise DataError(f"{path}: column {name} has type {kind}, which the report cannot read")


def _refuse_non_finite(path: Path, rb: Any, series: str, pred: np.ndarray, start: int) -> None:
    """A NaN or infinite prediction cannot be scored: refuse the file, naming the first one."""
    bad = ~np.isfinite(pred)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        src = rb.column("row")[i].as_py() if "row" in rb.schema.names else None
        where = f" (input row {src})" if src else ""
        raise DataError(
            f"{path}:{start + i + 1}:pred_{series}: prediction {float(pred[i])} is not finite"
            f"{where}; a replay never writes one, so the file was damaged or changed"
        )


class _LevelFold:
    """Caps a breakdown (the province; a generic table's ``[report] by`` columns) at the model's
    levels plus ``<other>``.

    The levels are the featuriser vocabulary saved in the first algorithm's state (at most the
    spec's ``max_levels``); without one, the first ``DEFAULT_MAX_LEVELS`` levels met (the
    featuriser's own rule). Every other level is counted under ``<other>``; ``folded`` holds the
    distinct levels folded.
    """

    def __init__(self, folder: Path, algorithms: list[str], column: str = "province") -> None:
        from sentencing_cli.data.features import DEFAULT_MAX_LEVELS

        self.levels: set[str] = set()
        self.fixed = False
        self.cap = DEFAULT_MAX_LEVELS
        self.folded: set[str] = set()
        try:
            meta = EngineState.load(folder / state_file(algorithms[0])).meta
            vocab = meta["featuriser"]["vocabulary"][column]
            self.levels, self.fixed = {str(v) for v in vocab}, True
        except (KeyError, TypeError, DataError):
            pass  # (an unreadable state is reported when the coefficients are read)

    def __call__(self, keys: list[Any]) -> list[Any]:
        """The keys of one batch's dictionary, with the levels outside the model folded."""
        out = []
        for k in keys:
            if k == NONE_KEY or k in self.levels:
                out.append(k)
            elif not self.fixed and len(self.levels) < self.cap:
                self.levels.add(k)
                out.append(k)
            else:
                self.folded.add(str(k))
                out.append(OTHER_KEY)
        return out


def _counted(batches: Iterable[Any], step: Any) -> Iterable[Any]:
    """The batches, counting their rows on a progress row (shown complete at the end)."""
    with step:
        for rb in batches:
            yield rb
            step.advance(rb.num_rows)


_WORST_COLUMNS = ["case_id", "row", "judgment_date", "tier", "province", "sentence_type", "y"]


class _Worst:
    """The :data:`WORST` cases with the largest ``|y - y_hat|`` of the first algorithm (cases
    with a month term), kept batch by batch; ties by source row."""

    def __init__(self, algorithms: list[str], with_oracle: bool) -> None:
        self.key = f"pred_{algorithms[0]}"
        self.preds = [f"pred_{a}" for a in algorithms] + (["pred_oracle"] if with_oracle else [])
        #: the columns a kept case carries
        self.columns = [*_WORST_COLUMNS, *self.preds]
        self.kept: list[dict[str, Any]] = []

    def add(self, rb: Any, y: np.ndarray) -> None:
        pred = rb.column(self.key).to_numpy(zero_copy_only=False).astype(np.float64)
        err = np.abs(y - pred)
        err[~np.isfinite(err)] = -1.0
        n = min(WORST, len(err))
        if n == 0:
            return
        idx = np.argpartition(-err, n - 1)[:n]
        idx = idx[err[idx] >= 0]
        if not idx.size:
            return
        take = pa.array(idx)
        names = set(rb.schema.names)  # a generic table has no tier, province or sentence type
        got = {
            c: rb.column(c).take(take).to_pylist() if c in names else [None] * idx.size
            for c in self.columns
        }
        for j in range(idx.size):
            rec = {c: got[c][j] for c in got}
            rec["error"] = float(err[idx[j]])
            self.kept.append(rec)
        self.kept.sort(key=lambda r: (-r["error"], r["row"]))
        del self.kept[WORST:]

    def rows(self) -> list[dict[str, Any]]:
        return list(self.kept)


def _case_sums(*args: Any) -> None:
    """:func:`sentencing_cli.report._sums.case_sums` (numba: loaded on first use)."""
    from sentencing_cli.report._sums import case_sums as compiled

    compiled(*args)


class _Curve(RunningCurve):
    """:class:`~sentencing_cli.report.metrics.RunningCurve` with each batch added by a compiled
    pass (:func:`sentencing_cli.report._sums.running_batch`: the same operations in the same
    order, without its arrays of errors, sums and indices; 0.15 CPU s per series at ten million
    cases instead of about 0.4)."""

    def add(self, y: np.ndarray, pred: np.ndarray) -> None:
        from sentencing_cli.report._sums import running_batch  # numba, loaded on first use

        k, v, self._n, self._sum = running_batch(y, pred, self.stride, self._n, self._sum)
        self._k.extend(k)
        self._v.extend(v)


def _target_logs(y: np.ndarray, exempt: np.ndarray | None) -> np.ndarray:
    """:func:`sentencing_cli.report._sums.target_logs` (numba: loaded on first use)."""
    from sentencing_cli.report._sums import target_logs

    return target_logs(y, exempt)


def compute(folder: str | Path) -> ReportData:
    """Read a replay folder and compute every metric, table and curve, batch by batch.

    One vectorised pass over ``predictions.parquet``: the text columns are read as Arrow
    dictionaries, so every grouping is an integer id per case, and each prediction column's
    per-case terms (:func:`~sentencing_cli.report.metrics.case_terms`) are added to the sums of
    every grouping in one compiled pass per batch (``report/_sums.py``, the same additions in
    the same order as ``np.bincount`` of the terms).

    Raises:
        DataError: the folder is not a replay folder, or a file in it is unreadable.
    """
    folder = Path(folder)
    manifest = read_manifest(folder)
    algorithms = list(manifest["config"]["algorithms"])
    path = folder / PREDICTIONS
    try:
        present = pq.read_schema(path).names  # a generic table has its own text columns
        text = [c for c in present if c in _TEXT_COLUMNS or c.startswith(BY_PREFIX)]
        # (without pre-buffering: it would keep each row group's compressed pages as well)
        pf = pq.ParquetFile(path, read_dictionary=text, pre_buffer=False)
    except FileNotFoundError:
        raise DataError(f"{path}: missing; run `sentencing replay` first") from None
    except Exception as exc:  # pyarrow raises ArrowInvalid and friends
        raise DataError(f"{path}: not a readable Parquet file ({exc})") from None
    names = pf.schema_arrow.names
    missing = [f"pred_{a}" for a in algorithms if f"pred_{a}" not in names]
    if missing:
        raise DataError(f"{path}: missing column {missing[0]}")
    with_oracle = "pred_oracle" in names
    table_info = manifest.get("table")
    if table_info is not None:  # generic profile: by year when dated, by the [report] columns
        group_names = ["year"] if table_info.get("date") else []
        group_names += [BY_PREFIX + c for c in table_info.get("report_by", [])]
        typed = "sentence_type" in names
    else:
        group_names = ["year", "tier", "province"]
        typed = True
    _check_columns(path, pf.schema_arrow, algorithms, group_names, typed)
    series = [*algorithms, "oracle"] if with_oracle else list(algorithms)
    n_rows = pf.metadata.num_rows
    expected = manifest.get("rows", {}).get("read")
    if isinstance(expected, int) and not isinstance(expected, bool) and expected != n_rows:
        raise DataError(
            f"{path}: {n_rows:,} rows, but {MANIFEST} says {expected:,} cases were replayed;"
            " the folder mixes files of two runs"
        )
    stride = max(1, n_rows // CURVE_POINTS)
    fold = _LevelFold(folder, algorithms)
    folds = {  # a generic report column: its feature's vocabulary, or the first 32 levels met
        g: _LevelFold(folder, algorithms, g[len(BY_PREFIX) :])
        for g in group_names
        if g.startswith(BY_PREFIX)
    }

    overall = {s: GroupSums() for s in series}
    groups = {g: {s: GroupSums() for s in series} for g in group_names}
    keys = {g: _Keys() for g in groups}
    curves = {s: _Curve(stride) for s in series}
    # each algorithm's sums over its whole column, in case order (the league's, see `columns`),
    # and the oracle's while it has no infinite prediction (which its own series reads as NaN)
    whole = {a: np.zeros(len(SUMS if with_oracle else SUMS[:-2])) for a in algorithms}
    if with_oracle:
        whole["oracle"] = np.zeros(len(SUMS[:-2]))
    not_scored: dict[str, int] = {}
    n_cases = n_scored = n_learned = 0
    worst = _Worst(algorithms, with_oracle)
    reading = phase("reading the predictions", total=n_rows)
    # only the columns read below (not the circumstance flags, which the bias pass reads)
    wanted = {"y", "learned", "row", *group_names, *worst.columns, *(f"pred_{s}" for s in series)}
    if typed:
        wanted.add("sentence_type")
    columns = [c for c in names if c in wanted]
    batches = pf.iter_batches(batch_size=READ_BATCH, columns=columns)
    for rb in _counted(batches, reading):
        y = rb.column("y").to_numpy(zero_copy_only=False).astype(np.float64)  # null -> NaN
        n = rb.num_rows
        if typed:
            types, type_idx = _dictionary(rb, "sentence_type")
        else:  # a generic table: every case is a plain numeric target
            types, type_idx = [None], np.zeros(n, np.int64)
        special = np.array([t in SPECIAL_TYPES for t in types])[type_idx]
        exempt = np.array([t == "exempt" for t in types])[type_idx]
        ids = {}
        for g in group_names:
            if g == "year":
                years = rb.column("year").to_numpy(zero_copy_only=False).astype(np.int64)
                year_keys, year_idx = np.unique(years, return_inverse=True)
                ids[g] = keys[g].ids(year_keys.tolist(), year_idx.reshape(-1))
                continue
            values, idx = _dictionary(rb, g)
            local = [NONE_KEY if v is None else v for v in values]
            if g == "province" or g in folds:
                used = np.bincount(idx, minlength=len(local)) > 0
                local = [k if u else NONE_KEY for k, u in zip(local, used, strict=True)]
                local = fold(local) if g == "province" else folds[g](local)
            ids[g] = keys[g].ids(local, idx)
        oracle = (
            rb.column("pred_oracle").to_numpy(zero_copy_only=False).astype(np.float64)
            if with_oracle
            else None
        )
        n_cases += n
        scored = y > 0
        n_scored += int(scored.sum())
        n_learned += int(rb.column("learned").to_numpy(zero_copy_only=False).sum())
        if not typed:  # generic: an empty target, or one the criterion cannot divide by
            for reason, cnt in (
                ("empty_target", int(np.isnan(y).sum())),
                ("not_positive", int((y <= 0).sum())),
            ):
                if cnt:
                    not_scored[reason] = not_scored.get(reason, 0) + cnt
        elif not scored.all():
            reasons = [t if t in NO_TERM_TYPES else None for t in types]
            out = ~scored
            codes = type_idx[out]
            named = np.array([r is not None for r in reasons])[codes]
            for code, cnt in enumerate(np.bincount(codes[named], minlength=len(types)).tolist()):
                if cnt:
                    reason = reasons[code]
                    not_scored[reason] = not_scored.get(reason, 0) + cnt
            zero = int(np.count_nonzero(y[out][~named] == 0))
            other = int(np.count_nonzero(~named)) - zero
            for reason, cnt in (("zero_months", zero), ("no_month_term", other)):
                if cnt:
                    not_scored[reason] = not_scored.get(reason, 0) + cnt
        # every grouping's ids in one array (row 0: the overall figures, one group), so that
        # one compiled pass per series adds each case's terms to all of its sums
        all_ids = np.stack([np.zeros(n, np.int64), *(ids[g] for g in groups)])
        width = max([1, *(keys[g].n for g in groups)])
        log_y = _target_logs(y, exempt)  # (once for every series)
        for s in series:
            pred = (
                oracle
                if s == "oracle"
                else rb.column(f"pred_{s}").to_numpy(zero_copy_only=False).astype(np.float64)
            )
            assert pred is not None
            if s == "oracle":
                if "oracle" in whole and np.isinf(pred).any():
                    del whole["oracle"]  # (the league sums the column as it is)
                pred = np.where(np.isfinite(pred), pred, np.nan)
            else:
                _refuse_non_finite(path, rb, s, pred, n_cases - n)
            orc = oracle if s != "oracle" else None
            # the sums of metrics.case_terms, per group, in one pass (report/_sums.py)
            term_names = list(SUMS if orc is not None else SUMS[:-2])
            batch = np.zeros((all_ids.shape[0], len(term_names), width))
            _case_sums(y, pred, special, exempt, orc, all_ids, batch, WITHIN, CAIL_THRESHOLDS,
                       log_y, whole.get(s))  # fmt: skip
            overall[s].add_sums(term_names, batch[0, :, :1])
            for gi, g in enumerate(groups, 1):
                groups[g][s].add_sums(term_names, batch[gi, :, : keys[g].n])
            curves[s].add(y, pred)
        worst.add(rb, y)
    if n_cases == 0:
        raise DataError(f"{path}: no predictions")

    overall_m = {s: overall[s].result(0) for s in series}
    if with_oracle:
        base = overall_m["oracle"]["criterion"]
        for a in algorithms:
            overall_m[a]["criterion_minus_oracle"] = overall_m[a]["criterion"] - base
    by: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    for g, accs in groups.items():
        index = keys[g].index
        sizes = {key: int(keys[g].sizes[j]) for key, j in index.items()}
        by[g] = {
            str(key): {s: accs[s].result(index[key]) for s in series}
            for key in _order(g, sizes, sizes)
        }
    coefficients = {}
    for a in algorithms:
        st_path = folder / state_file(a)
        state = EngineState.load(st_path)
        coefficients[a] = {
            name: value for name, value in state.coefficients().items() if "=<slot " not in name
        }
    counts = {
        "n_cases": n_cases,
        "n_scored": n_scored,
        "n_learned_from": n_learned,
        "not_scored": dict(sorted(not_scored.items())),
    }
    if fold.folded:
        counts["levels_folded_into_other"] = {"province": len(fold.folded)}
    folded = {g[len(BY_PREFIX) :]: len(f.folded) for g, f in folds.items() if f.folded}
    if folded:
        counts["levels_folded_into_other"] = folded
    if read_manifest(folder) != manifest:  # (it carries the replay's start and end times)
        raise DataError(
            f"{folder}: rewritten by another command while the report read it; run it again"
        )
    return ReportData(
        manifest=manifest,
        algorithms=algorithms,
        series=series,
        overall=overall_m,
        by=by,
        curves={s: c.points() for s, c in curves.items()},
        coefficients=coefficients,
        counts=counts,
        worst=worst.rows(),
        columns={a: metrics_of_sums(SUMS[: t.size], t) for a, t in whole.items()},
    )


# ------------------------------------------------------------------------------ escaping
def md_escape(text: Any) -> str:
    """Escape a data-derived string for a Markdown table cell (no HTML, no table breaks).

    >>> md_escape("<script>alert(1)</script> | x")
    '&lt;script&gt;alert(1)&lt;/script&gt; \\\\| x'
    """
    s = html.escape(str(text), quote=False)
    for ch in "\\|`*_[]":
        s = s.replace(ch, "\\" + ch)
    return s.replace("\n", " ").replace("\r", " ")


def csv_cell(value: Any) -> Any:
    """A CSV cell guarded against formula injection: text starting with ``= + - @`` (or a tab
    or carriage return) gets a leading ``'``; numbers are left as they are.

    >>> csv_cell("=HYPERLINK(1)"), csv_cell(-1.5), csv_cell("Henan")
    ("'=HYPERLINK(1)", -1.5, 'Henan')
    """
    if isinstance(value, str) and value[:1] in ("=", "+", "-", "@", "\t", "\r"):
        return "'" + value
    return value


def _fmt(value: Any, key: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, str):  # (escaped by the caller: Markdown or HTML)
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return f"{int(value):,}"
    if key.startswith(("criterion", "within", "cail")):
        return f"{value:.4f}"
    return f"{value:.3f}"


# ------------------------------------------------------------------------------ tables
def _labels(data: ReportData) -> dict[str, str]:
    """The metric labels, in the target's unit."""
    if data.table is None:
        return _LABELS
    unit = data.unit
    out = {k: v.replace("months", unit) for k, v in _LABELS.items()}
    out["n_month_term"] = "cases with a target value"
    return out


def _overall_rows(data: ReportData) -> tuple[list[str], list[list[Any]]]:
    header = ["metric", *data.series]
    labels = _labels(data)
    keys = [k for k in labels if any(k in data.overall[s] for s in data.series)]
    return header, [[labels[k], *(data.overall[s].get(k) for s in data.series)] for k in keys]


def _group_rows(data: ReportData, grouping: str) -> tuple[list[str], list[list[Any]]]:
    header = [grouping, "cases", "scored"]
    header += [f"criterion {s}" for s in data.series]
    header += [f"MAE {s}" for s in data.algorithms]
    rows = []
    for key, per in data.by[grouping].items():
        first = per[data.series[0]]
        folded = data.counts.get("levels_folded_into_other", {}).get(grouping)
        label = f"{key} ({folded:,} levels)" if key == OTHER_KEY and folded else key
        row: list[Any] = [label, first["n_cases"], first["n_scored"]]
        row += [per[s]["criterion"] for s in data.series]
        row += [per[s]["mae_months"] for s in data.algorithms]
        rows.append(row)
    return header, rows


def _coef_rows(data: ReportData) -> tuple[list[str], list[list[Any]]]:
    header = ["feature", *data.algorithms]
    names = list(next(iter(data.coefficients.values()))) if data.coefficients else []
    return header, [[n, *(data.coefficients[a][n] for a in data.algorithms)] for n in names]


def _worst_rows(data: ReportData) -> tuple[list[str], list[list[Any]]]:
    preds = [a for a in data.algorithms] + (["oracle"] if "oracle" in data.series else [])
    sentencing = data.table is None  # a generic table has no tier, province or sentence type
    unit = "months" if sentencing else "target"
    header = ["case_id", "row", "judgment date"]
    header += ["tier", "province", "sentence"] if sentencing else []
    header += [f"y ({unit})", *(f"prediction {a}" for a in preds), f"error ({unit})"]
    circ = data.circumstances
    with_flags = circ is not None and bool(circ.flags)
    header += ["circumstances (flags set)"] if with_flags else []
    rows = []
    for r in data.worst:
        date = r["judgment_date"]
        row = [
            r["case_id"],
            str(r["row"]),  # a source row number, not a quantity: no thousands separator
            date.isoformat() if hasattr(date, "isoformat") else date,
        ]
        row += [r["tier"], r["province"], r["sentence_type"]] if sentencing else []
        row += [r["y"], *(r[f"pred_{a}"] for a in preds), r["error"]]
        if with_flags:
            row.append("; ".join(circ.worst.get(r["row"], [])) or "none")
        rows.append(row)
    return header, rows


#: Most UTF-8 bytes of a slug: a file name holds 255 bytes, and a slug's goes into
#: ``criterion_by_<slug>_<n>.png`` and its temporary ``.<name>.<random>.tmp`` (34 bytes more).
SLUG_BYTES = 80
#: Hex digits of the hash that ends a shortened slug (two long names alike at first differ).
SLUG_HASH = 8


def _slug(name: str) -> str:
    """A file-name-safe form of a column name (``by_<slug>.csv``): letters of any script kept;
    one longer than :data:`SLUG_BYTES` is cut, and ended by a short hash of the whole name.

    >>> _slug("法院 名称"), _slug("court/level"), _slug("..")
    ('法院_名称', 'court_level', 'column')
    >>> _slug("c" * 300) == "c" * 71 + "_b9defaed"  # (71 + 1 + 8 = SLUG_BYTES)
    True
    """
    slug = re.sub(r"[^\w.-]+", "_", name).strip("._") or "column"
    if len(slug.encode("utf-8")) <= SLUG_BYTES:
        return slug
    room = SLUG_BYTES - SLUG_HASH - 1
    head = slug.encode("utf-8")[:room].decode("utf-8", errors="ignore").rstrip("._")
    digest = hashlib.sha256(name.encode("utf-8", errors="surrogatepass")).hexdigest()
    return f"{head}_{digest[:SLUG_HASH]}"


def _slugs(names: list[str], taken: set[str] | None = None) -> dict[str, str]:
    """One distinct slug per name, in order: a clash gets ``_2``, ``_3``... (never overwritten).

    ``taken`` holds slugs already used by the caller's other files.

    >>> _slugs(["a b", "a/b", "?"], taken={"year"})
    {'a b': 'a_b', 'a/b': 'a_b_2', '?': 'column'}
    """
    used = set(taken or ())
    out: dict[str, str] = {}
    for name in names:
        base = _slug(name)
        slug, k = base, 1
        while slug in used:
            k += 1
            slug = f"{base}_{k}"
        used.add(slug)
        out[name] = slug
    return out


def _by_slugs(data: ReportData) -> dict[str, str]:
    """The file slug of each ``[report] by`` column (``year`` reserved when the table is dated)."""
    cols = [g[len(BY_PREFIX) :] for g in _by_keys(data)]
    return _slugs(cols, taken={"year"} if "year" in data.by else set())


def _by_keys(data: ReportData) -> list[str]:
    """A generic report's ``[report] by`` groupings (``by:<column>``), in spec order."""
    return [g for g in data.by if g.startswith(BY_PREFIX)]


def _tables(data: ReportData) -> dict[str, tuple[str, list[str], list[list[Any]]]]:
    if data.table is not None:  # generic: no tier table; by year when dated, by the columns
        out = {"overall": ("Overall", *_overall_rows(data))}
        if "year" in data.by:
            out["by_year"] = ("By year", *_group_rows(data, "year"))
        slugs = _by_slugs(data)
        for g in _by_keys(data):
            col = g[len(BY_PREFIX) :]
            header, rows = _group_rows(data, g)
            out[f"by_{slugs[col]}"] = (f"By {col}", [col, *header[1:]], rows)
        out["coefficients"] = ("Final coefficients by feature", *_coef_rows(data))
        out["worst_predictions"] = (
            f"The {WORST} worst predictions ({data.algorithms[0]}: the largest errors in"
            f" {data.unit})",
            *_worst_rows(data),
        )
        return out
    return {
        "overall": ("Overall", *_overall_rows(data)),
        "by_year": ("By year", *_group_rows(data, "year")),
        "by_tier": ("By tier (Article 234)", *_group_rows(data, "tier")),
        "by_province": ("By province", *_group_rows(data, "province")),
        "coefficients": ("Final coefficients by feature", *_coef_rows(data)),
        "worst_predictions": (
            f"The {WORST} worst predictions ({data.algorithms[0]}: the largest errors in months)",
            *_worst_rows(data),
        ),
    }


def _csv(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([csv_cell(h) for h in header])
    for row in rows:
        w.writerow(
            [
                "" if v is None else (repr(clean_float(v)) if isinstance(v, float) else csv_cell(v))
                for v in row
            ]
        )
    return buf.getvalue()


def _row_keys(header: Sequence[str]) -> list[str]:
    return [("criterion" if h.startswith("criterion") else h) for h in header]


def _md_table(
    header: Sequence[str],
    rows: Sequence[Sequence[Any]],
    label_keys: bool,
    labels: dict[str, str] = _LABELS,
) -> str:
    lines = ["| " + " | ".join(md_escape(h) for h in header) + " |"]
    lines.append("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|")
    keys = _row_keys(header)
    for row in rows:
        if label_keys:  # overall table: the metric name decides the format
            key = next((k for k, v in labels.items() if v == row[0]), "")
            cells = [md_escape(row[0]), *(_fmt(v, key) for v in row[1:])]
        else:
            cells = [
                md_escape(row[0]),
                *(
                    md_escape(v) if isinstance(v, str) else _fmt(v, k)
                    for v, k in zip(row[1:], keys[1:], strict=True)
                ),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _html_table(
    header: Sequence[str],
    rows: Sequence[Sequence[Any]],
    label_keys: bool,
    labels: dict[str, str] = _LABELS,
) -> str:
    esc = html.escape
    out = ["<table>", "<thead><tr>" + "".join(f"<th>{esc(str(h))}</th>" for h in header)]
    out.append("</tr></thead><tbody>")
    keys = _row_keys(header)
    for row in rows:
        if label_keys:
            key = next((k for k, v in labels.items() if v == row[0]), "")
            vals = [_fmt(v, key) for v in row[1:]]
        else:
            vals = [_fmt(v, k) for v, k in zip(row[1:], keys[1:], strict=True)]
        cells = f"<td>{esc(str(row[0]))}</td>" + "".join(f"<td class=n>{esc(v)}</td>" for v in vals)
        out.append(f"<tr>{cells}</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


# ------------------------------------------------------------------------------ rendering
def _figures(data: ReportData, folder: Path, step: Any = None) -> dict[str, Path]:
    """Draw the running criterion, the bars by year and tier and the coefficients (in the
    workers of the active :func:`~sentencing_cli.report.figure_pool.figure_pool`, if any: the
    files are written when the enclosing ``figure_batch`` ends)."""
    from sentencing_cli.report.figure_pool import FigureJob, draw

    figdir = folder / "figures"
    made: dict[str, Path] = {}
    tick = step.advance if step is not None else None
    job = FigureJob("figures.running_criterion_figure", "running_criterion", (data.curves,))
    made["running_criterion"] = draw(job, figdir, tick)[0]
    for grouping, label, stem in _bar_figures(data):
        keys = list(data.by[grouping])
        values = {s: [data.by[grouping][k][s]["criterion"] for k in keys] for s in data.series}
        name = grouping[len(BY_PREFIX) :] if grouping.startswith(BY_PREFIX) else grouping
        kwargs = {"xlabel": label, "title": f"Prediction criterion by {name}"}
        job = FigureJob("figures.grouped_bar_figure", stem, (keys, values), kwargs)
        made[stem] = draw(job, figdir, tick)[0]
    job = FigureJob("figures.coefficients_figure", "coefficients",
                    (data.coefficients, _theta0(data)))  # fmt: skip
    made["coefficients"] = draw(job, figdir, tick)[0]
    return made


def _bar_figures(data: ReportData) -> list[tuple[str, str, str]]:
    """``(grouping, axis label, file stem)`` of each bar chart of the criterion."""
    if data.table is None:
        return [
            ("year", "judgment year", "criterion_by_year"),
            ("tier", "tier (Article 234)", "criterion_by_tier"),
        ]
    out = [("year", "year", "criterion_by_year")] if "year" in data.by else []
    slugs = _by_slugs(data)
    out += [
        (g, g[len(BY_PREFIX) :], f"criterion_by_{slugs[g[len(BY_PREFIX) :]]}")
        for g in _by_keys(data)
    ]
    return out


def _fig_titles(data: ReportData) -> dict[str, str]:
    if data.table is None:
        return _FIG_TITLES
    out = {"running_criterion": "Running criterion against k (the paper's Figure 1)"}
    for _, label, stem in _bar_figures(data):
        out[stem] = f"Criterion by {label}"
    out["coefficients"] = "Final coefficients by feature"
    return out


def _warning_lines(data: ReportData) -> list[str]:
    """The "no silent defaults" warnings recorded in the manifest (shown at the top)."""
    return [str(w) for w in data.manifest.get("warnings", [])]


def _table_lines(data: ReportData) -> list[str]:
    """A generic table's summary: the target, its scale, the replay order and the labels."""
    t = data.table
    assert t is not None
    rows = data.manifest.get("rows", {})
    lines = [
        f"Input: `{md_escape(Path(str(data.manifest['input']['path'])).name)}`"
        f" (SHA-256 `{md_escape(data.manifest['input']['sha256'])}`), generic profile.",
        f"Target: `{md_escape(t['target'])}` in {md_escape(t['target_unit'])}.",
    ]
    if t["target_transform"] != "none":
        lines.append(
            f"Learned on the {md_escape(t['target_transform'])} scale (bounds transformed alike);"
            " predictions and metrics are on the original scale. A back-transformed prediction"
            " is a median of the target, not a mean."
        )
    lines.append(f"Replay order: {md_escape(t['order'])}.")
    if rows.get("first_judgment_date"):
        lines.append(
            f"Dates (`{md_escape(t['date'])}`): {md_escape(rows['first_judgment_date'])} to"
            f" {md_escape(rows['last_judgment_date'])}."
        )
    if t.get("predict_at"):
        lines.append(
            f"Delayed labels: each case predicted at `{md_escape(t['predict_at'])}` with what was"
            " learned from cases dated strictly earlier; learned from at its date."
        )
    lines.append(
        f"Cases replayed: {data.counts['n_cases']:,};"
        f" learned from: {data.counts['n_learned_from']:,};"
        f" scored by the criterion (y > 0): {data.counts['n_scored']:,}."
    )
    ns = data.counts["not_scored"]
    if ns:
        parts = ", ".join(f"{md_escape(k)} {v:,}" for k, v in ns.items())
        lines.append(f"Not scored (kept, predicted, counted): {parts}.")
    crit = ", ".join(f"{s} {_fmt(data.overall[s]['criterion'], 'criterion')}" for s in data.series)
    lines.append(f"Criterion (1/T) sum |y - y_hat| / y: {crit}.")
    return lines


def _summary_lines(data: ReportData) -> list[str]:
    if data.table is not None:
        return _table_lines(data)
    m = data.manifest
    rows = m.get("rows", {})
    lines = [
        f"Input: `{md_escape(Path(str(m['input']['path'])).name)}`"
        f" (SHA-256 `{md_escape(m['input']['sha256'])}`).",
        f"Cases replayed: {data.counts['n_cases']:,};"
        f" learned from: {data.counts['n_learned_from']:,};"
        f" scored by the criterion (y > 0): {data.counts['n_scored']:,}.",
    ]
    ns = data.counts["not_scored"]
    if ns:
        parts = ", ".join(f"{md_escape(k)} {v:,}" for k, v in ns.items())
        lines.append(f"Not scored (kept, predicted, counted): {parts}.")
    if rows.get("first_judgment_date"):
        lines.append(
            f"Judgment dates: {md_escape(rows['first_judgment_date'])} to"
            f" {md_escape(rows['last_judgment_date'])}, replayed in date order."
        )
    crit = ", ".join(f"{s} {_fmt(data.overall[s]['criterion'], 'criterion')}" for s in data.series)
    lines.append(f"Criterion (1/T) sum |y - y_hat| / y: {crit}.")
    return lines


def _config_line(data: ReportData) -> str:
    engine = data.manifest.get("config", {}).get("engine", {})
    if not engine:
        return ""
    order = data.manifest.get("config", {}).get("algorithms") or list(engine)
    c = engine[order[0]]
    return (
        f"Model `{md_escape(c['model'])}`, loss `{md_escape(c['loss'])}`, mu = {c['mu']:g},"
        f" beta1 = {c['beta1']:g}, beta2 = {c['beta2']:g}, beta3 = {c['beta3']:g},"
        f" r0 (classical) = {c['r0']:g}, noise sd = {c['noise_sd']:g}, theta0 = {c['theta0']:g};"
        f" algorithms: {', '.join(md_escape(a) for a in order)}.{_offset_note(data)}"
    )


def _offset_note(data: ReportData) -> str:
    offset = data.manifest.get("config", {}).get("offset")
    if not offset:
        return " No offset: the index is phi' theta."
    if offset == "lower" and data.table is not None:
        return (
            " Offset `lower`: each case's index starts at its lower bound L_k,"
            f" so the coefficients are {md_escape(data.unit)} above it (on the model's scale)."
        )
    if offset == "lower":
        return (
            " Offset `lower`: each case's index starts at its tier's floor L_k,"
            " so the coefficients are months above the floor."
        )
    return f" Offset column `{md_escape(str(offset))}` (coefficient fixed at 1)."


_FIG_TITLES = {
    "running_criterion": "Running criterion against k (the paper's Figure 1)",
    "criterion_by_year": "Criterion by judgment year",
    "criterion_by_tier": "Criterion by tier",
    "coefficients": "Final coefficients by feature",
}


def _md_inline(text: str) -> str:
    """A generated Markdown sentence as HTML: ``**bold**`` and ``code`` marks, Markdown escapes
    dropped (every data string in it was HTML-escaped by :func:`md_escape` already)."""
    import re

    text = text.replace("\\", "")
    text = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", text)


_CSS = (
    "body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;"
    "color:#222}table{border-collapse:collapse;margin:0.5rem 0 1.5rem}td,th{border:1px solid"
    " #ccc;padding:0.2rem 0.5rem}td.n{text-align:right;font-variant-numeric:tabular-nums}"
    "th{background:#f4f4f4}img{max-width:100%}code{background:#f4f4f4}"
    ".warn{background:#fff4e5;border-left:4px solid #d55e00;padding:0.5rem 0.8rem}"
    # a long column name (a court's export may have 120-character names) breaks where it must,
    # in a heading, a paragraph or a table's first column (the names), instead of pushing the
    # numbers beside it out of the page; the other columns' words and numbers never break
    "h1,h2,h3,p,li,td:first-child,th:first-child{overflow-wrap:anywhere}"
)


def _theta0(data: ReportData) -> float:
    """The initial coefficient value of the first algorithm (0 when the manifest says none)."""
    engine = data.manifest.get("config", {}).get("engine", {})
    first = engine.get(data.algorithms[0], {}) if data.algorithms else {}
    value = first.get("theta0", 0.0)
    return float(value) if isinstance(value, (int, float)) else 0.0


def _never_occurring(data: ReportData) -> tuple[list[str], int]:
    """Features whose coefficient never moved from ``theta_0`` (never in a learned case), and the
    number of features (intercept and unfilled categorical slots not counted)."""
    names = [n for n in (next(iter(data.coefficients.values()), {}) or {}) if n != "intercept"]
    theta0 = _theta0(data)
    never = [n for n in names if all(c[n] == theta0 for c in data.coefficients.values())]
    return never, len(names)


def _warnings(data: ReportData) -> list[str]:
    """Warnings a reader should see first (each a Markdown sentence), when they apply."""
    out: list[str] = []
    c = data.counts
    if c["n_scored"] < SMALL_TABLE:
        out.append(
            f"**Small table.** Only {c['n_scored']:,} cases were scored. Below"
            f" {SMALL_TABLE:,} the numbers mostly reflect the start: every algorithm begins from"
            " coefficients of 0 and its first few hundred predictions come from a model that"
            " has seen few cases (see the running criterion), so the differences between"
            " algorithms are not reliable."
        )
    left_out = c["n_cases"] - c["n_scored"]
    if c["n_cases"] and left_out / c["n_cases"] > MANY_EXCLUDED:
        reasons = ", ".join(f"{md_escape(k)} {v:,}" for k, v in c["not_scored"].items())
        out.append(
            f"**Many cases not scored.** {left_out:,} of {c['n_cases']:,} cases"
            f" ({left_out / c['n_cases']:.0%}) have no month term and are not in the criterion"
            f" ({reasons}); the numbers describe the others only."
        )
    never, total = _never_occurring(data)
    if total and len(never) / total > UNFIT_PROFILE:
        shown = ", ".join("`" + html.escape(n).replace("`", "'") + "`" for n in never[:6])
        more = f" and {len(never) - 6} more" if len(never) > 6 else ""
        out.append(
            f"**The feature profile may not fit this table.** {len(never)} of its {total}"
            f" features never occur in a case learned from ({shown}{more}): their columns are"
            " missing or always 0. Map your columns in a feature spec (`--features`)."
        )
    return out


def _pct(a: float, b: float) -> str:
    return f"{abs(a - b) / b:.0%}" if b else "-"


def _league_says(league: Any) -> list[str]:
    """The league table's part of 'What this report says': the paired tests against the
    proposed rule, and the simplest reference (the running mean of the terms seen so far)."""
    lg = league.to_dict() if league is not None else {}
    tests = lg.get("against_proposed", {}) or {}
    rows = {r.get("name"): r for r in lg.get("rows", []) or []}
    out: list[str] = []
    t = tests.get("classical")
    if isinstance(t, dict) and t.get("p_value") is not None:
        worse = t["mean_difference"] > 0
        verdict = (
            f"a significant difference (paired Diebold-Mariano test, p = {t['p_value']:.2g})"
            if t.get("significant")
            else f"not a significant difference (p = {t['p_value']:.2g})"
        )
        out.append(
            f"Case by case, the classical rule's relative error is"
            f" {abs(t['mean_difference']):.3f} {'higher' if worse else 'lower'} than the proposed"
            f" rule's on average ({t.get('level', 0.95):.0%} interval {t['ci_low']:.3f} to"
            f" {t['ci_high']:.3f}): {verdict}."
        )
    simplest = rows.get("mean")
    if isinstance(simplest, dict) and simplest.get("criterion") is not None:
        out.append(
            f"The simplest reference, the running mean of the terms seen so far, is off by"
            f" {simplest['criterion']:.1%}."
        )
    online = [r for r in rows.values() if r.get("online") and r.get("criterion") is not None]
    if online:
        top = min(online, key=lambda r: r["criterion"])
        out.append(
            f"Of every online predictor in the league table, `{md_escape(top['name'])}` is"
            f" first (criterion {top['criterion']:.4f})."
        )
    return out


def _says(data: ReportData, league: Any = None) -> list[str]:
    """'What this report says': plain sentences generated from the numbers (and the league
    table's paired tests, when there is one)."""
    c = data.counts
    rows = data.manifest.get("rows", {})
    crit = {s: data.overall[s].get("criterion") for s in data.series}
    algs = [a for a in data.algorithms if crit.get(a) is not None]
    out: list[str] = []
    span = ""
    if rows.get("first_judgment_date"):
        span = (
            f", judged between {md_escape(rows['first_judgment_date'])} and"
            f" {md_escape(rows['last_judgment_date'])}"
        )
    out.append(
        f"The table has {c['n_cases']:,} cases{span}. Each was predicted before the algorithms"
        f" learned from it; {c['n_scored']:,} have a prison term in months and are scored."
    )
    if algs:
        best = min(algs, key=lambda a: crit[a])
        mae = data.overall[best].get("mae_months")
        line = (
            f"Of the algorithms replayed, the {md_escape(_NAMES.get(best, best))} predicted best:"
            " on average its prediction"
            f" was off by {crit[best]:.1%} of the actual term (criterion {crit[best]:.4f})"
        )
        if isinstance(mae, float):
            line += f", or {mae:.2f} months"
        out.append(line + ".")
        for other in algs:
            if other != best:
                out.append(
                    f"The {md_escape(_NAMES.get(other, other))} was off by {crit[other]:.1%}"
                    f" (criterion {crit[other]:.4f}): its relative error is"
                    f" {_pct(crit[other], crit[best])} larger."
                )
        if crit.get("oracle") is not None:
            out.append(
                f"The true mean of each case, known here because the table is synthetic, would"
                f" be off by {crit['oracle']:.1%} (criterion {crit['oracle']:.4f}): no"
                f" predictor can do much better, and the best algorithm is"
                f" {crit[best] - crit['oracle']:.4f} above it."
            )
    out += _league_says(league)
    ns = c["not_scored"]
    if ns:
        parts = ", ".join(f"{md_escape(k)} {v:,}" for k, v in ns.items())
        out.append(
            f"Not scored ({c['n_cases'] - c['n_scored']:,} cases, kept and predicted): {parts};"
            " life and death sentences and exemptions have no term in months."
        )
    return out


_NAMES = {
    "proposed": "proposed step size (the paper's adaptive SG)",
    "classical": "classical step size (mu / r_k)",
}

#: The glossary: term, explanation in plain words, formula (LaTeX for Markdown, MathML for HTML).
_GLOSSARY: list[tuple[str, str, str, str]] = [
    (
        "criterion",
        "The paper's measure: the average relative error of the predicted term, over the T"
        " cases with a term y > 0. 0.30 means off by 30% of the actual term on average.",
        r"\frac{1}{T}\sum_{k=1}^{T} \frac{|y_k - \hat y_k|}{y_k}",
        "<mfrac><mn>1</mn><mi>T</mi></mfrac><munderover><mo>&#x2211;</mo><mrow><mi>k</mi>"
        "<mo>=</mo><mn>1</mn></mrow><mi>T</mi></munderover><mfrac><mrow><mo>|</mo>"
        "<msub><mi>y</mi><mi>k</mi></msub><mo>&#x2212;</mo><msub><mover><mi>y</mi><mo>^</mo>"
        "</mover><mi>k</mi></msub><mo>|</mo></mrow><msub><mi>y</mi><mi>k</mi></msub></mfrac>",
    ),
    (
        "MAE",
        "Mean absolute error: how many months a prediction is off, on average, over the cases"
        " with a term.",
        r"\frac{1}{T}\sum_{k} |y_k - \hat y_k|",
        "<mfrac><mn>1</mn><mi>T</mi></mfrac><munder><mo>&#x2211;</mo><mi>k</mi></munder>"
        "<mo>|</mo><msub><mi>y</mi><mi>k</mi></msub><mo>&#x2212;</mo><msub><mover><mi>y</mi>"
        "<mo>^</mo></mover><mi>k</mi></msub><mo>|</mo>",
    ),
    (
        "RMSE",
        "Root mean squared error, in months: like the MAE, but large errors count more.",
        r"\sqrt{\frac{1}{T}\sum_{k} (y_k - \hat y_k)^2}",
        "<msqrt><mfrac><mn>1</mn><mi>T</mi></mfrac><munder><mo>&#x2211;</mo><mi>k</mi>"
        "</munder><msup><mrow><mo>(</mo><msub><mi>y</mi><mi>k</mi></msub><mo>&#x2212;</mo>"
        "<msub><mover><mi>y</mi><mo>^</mo></mover><mi>k</mi></msub><mo>)</mo></mrow><mn>2</mn>"
        "</msup></msqrt>",
    ),
    (
        "CAIL2018 score",
        "The score of the Chinese legal AI challenge of 2018: 1 for a prediction within about"
        " 20% of the term on a log scale, then 0.8, 0.6, 0.4, 0.2 and 0 as the log distance v"
        " passes 0.2, 0.4, 0.6, 0.8 and 1; life and death count only when predicted exactly.",
        r"v = |\log(y+1) - \log(\hat y+1)|",
        "<mi>v</mi><mo>=</mo><mo>|</mo><mi>log</mi><mo>(</mo><mi>y</mi><mo>+</mo><mn>1</mn>"
        "<mo>)</mo><mo>&#x2212;</mo><mi>log</mi><mo>(</mo><mover><mi>y</mi><mo>^</mo></mover>"
        "<mo>+</mo><mn>1</mn><mo>)</mo><mo>|</mo>",
    ),
    (
        "oracle",
        "The true average sentence of each case (the generator's noise-free mean), known only"
        " for synthetic tables: the best any predictor can do, since the rest is the judges'"
        " discretion.",
        r"f^*_k = E[\,y_k \mid \text{case } k\,]",
        "<msubsup><mi>f</mi><mi>k</mi><mo>*</mo></msubsup><mo>=</mo><mi>E</mi><mo>[</mo>"
        "<msub><mi>y</mi><mi>k</mi></msub><mo>|</mo><mtext>case&#xA0;</mtext><mi>k</mi>"
        "<mo>]</mo>",
    ),
    (
        "regret",
        "How far the predictions are from the oracle's, in squared months, on average: 0 would"
        " mean predicting as well as knowing the true average of every case.",
        r"\frac{1}{T}\sum_{k} (f^*_k - \hat y_k)^2",
        "<mfrac><mn>1</mn><mi>T</mi></mfrac><munder><mo>&#x2211;</mo><mi>k</mi></munder>"
        "<msup><mrow><mo>(</mo><msubsup><mi>f</mi><mi>k</mi><mo>*</mo></msubsup>"
        "<mo>&#x2212;</mo><msub><mover><mi>y</mi><mo>^</mo></mover><mi>k</mi></msub><mo>)"
        "</mo></mrow><mn>2</mn></msup>",
    ),
    (
        "offset",
        "A known starting point of each prediction: with the offset L_k, every case starts at"
        " its lower bound (for a sentence, the lowest term the law allows for the case) and the"
        " coefficients add to it.",
        r"\hat y_k = G(L_k + \phi_k^\top \theta_k)",
        "<msub><mover><mi>y</mi><mo>^</mo></mover><mi>k</mi></msub><mo>=</mo><mi>G</mi>"
        "<mo>(</mo><msub><mi>L</mi><mi>k</mi></msub><mo>+</mo><msubsup><mi>&#x3C6;</mi>"
        "<mi>k</mi><mo>&#x22A4;</mo></msubsup><msub><mi>&#x3B8;</mi><mi>k</mi></msub><mo>)</mo>",
    ),
    (
        "step size",
        "How far each case moves the coefficients. The paper's proposed rule divides by the"
        " accumulated gradients r_k and the current one, so it adapts; the classical rule is"
        " mu / r_k.",
        r"\mu_k = \frac{\mu}{r_k^{\beta_1}\log^{\beta_2} r_k + |\nabla f|^2}",
        "<msub><mi>&#x3BC;</mi><mi>k</mi></msub><mo>=</mo><mfrac><mi>&#x3BC;</mi><mrow>"
        "<msubsup><mi>r</mi><mi>k</mi><msub><mi>&#x3B2;</mi><mn>1</mn></msub></msubsup>"
        "<msup><mi>log</mi><msub><mi>&#x3B2;</mi><mn>2</mn></msub></msup><msub><mi>r</mi>"
        "<mi>k</mi></msub><mo>+</mo><mo>|</mo><mo>&#x2207;</mo><mi>f</mi><msup><mo>|</mo>"
        "<mn>2</mn></msup></mrow></mfrac>",
    ),
]


def _markdown(
    data: ReportData,
    tables: dict[str, tuple[str, list[str], list[list[Any]]]],
    league: Any = None,
) -> str:
    out = ["# Sentencing prediction report", ""]
    out += [f"> **warning:** {md_escape(w)}\n" for w in _warning_lines(data)]
    for warning in _warnings(data):
        out += [f"> {warning}", ""]
    if data.table is None:  # a sentencing table: the plain-language summary
        out += ["## What this report says", "", " ".join(_says(data, league)), ""]
    out += ["## The run", ""]
    out += [f"- {line}" for line in _summary_lines(data)]
    out += [f"- {_config_line(data)}", ""]
    if league is not None:  # the league table (report/league.py) comes first
        from sentencing_cli.report.league import league_markdown

        out += league_markdown(league, data.unit, _league_group(data))
    out += ["## Figures", ""]
    for stem, title in _fig_titles(data).items():
        out += [f"![{md_escape(title)}](figures/{stem}.png)", ""]
    if league is not None:
        from sentencing_cli.report.league import league_figures_markdown

        out += league_figures_markdown()
    out += _bias_markdown(data)
    labels = _labels(data)
    for key, (title, header, rows) in tables.items():
        out += [f"## {md_escape(title)}", "", _md_table(header, rows, key == "overall", labels), ""]
    out += [
        "## Notes",
        "",
        "- Each prediction is made *before* its case is learned from (predict, then update).",
        (
            "- The criterion is the paper's (1/T) sum |y - y_hat| / y over cases with y > 0;"
            " MAE and RMSE are over every case with a target value; the CAIL2018 score is"
            " computed on the target as if it were a term of months."
            if data.table is not None
            else "- The criterion is the paper's (1/T) sum |y - y_hat| / y over cases with a month"
            " term y > 0; MAE and RMSE are over every case with a month term; the CAIL2018 score"
            " counts life and death sentences (exact match only) and exemptions (0 months) too."
        ),
        "- The report shows aggregates, feature names and counts, and the case ids of the"
        f" {WORST} worst predictions; no free text of the table.",
        "",
        "## Glossary",
        "",
    ]
    out += [f"- **{term}**: {text} ${tex}$" for term, text, tex, _ in _GLOSSARY]
    out += [""]
    return "\n".join(out)


def _html(
    data: ReportData,
    tables: dict[str, tuple[str, list[str], list[list[Any]]]],
    figs: dict[str, Path],
    league_parts: Sequence[str] = (),
    league: Any = None,
) -> str:
    esc = html.escape

    def md_to_text(line: str) -> str:  # the summary lines, without Markdown escapes
        return line.replace("`", "").replace("\\", "")

    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\';'
        " img-src data:; style-src 'unsafe-inline'\">",
        "<title>Sentencing prediction report</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>Sentencing prediction report</h1>"
        + "".join(f"<p><strong>warning:</strong> {esc(w)}</p>" for w in _warning_lines(data)),
    ]
    for warning in _warnings(data):
        parts.append(f'<p class="warn">{_md_inline(warning)}</p>')
    if data.table is None:  # a sentencing table: the plain-language summary
        parts += [
            "<h2>What this report says</h2>",
            f"<p>{_md_inline(' '.join(_says(data, league)))}</p>",
        ]
    parts.append("<h2>The run</h2><ul>")
    for line in [*_summary_lines(data), _config_line(data)]:
        # md_escape already HTML-escaped every data string; undo nothing, drop Markdown marks.
        parts.append(f"<li>{md_to_text(line)}</li>")
    parts.append("</ul>")
    parts += league_parts
    parts.append("<h2>Figures</h2>")
    for stem, title in _fig_titles(data).items():
        b64 = base64.b64encode(figs[stem].read_bytes()).decode("ascii")
        parts.append(
            f'<figure><img alt="{esc(title)}" src="data:image/png;base64,{b64}">'
            f"<figcaption>{esc(title)}</figcaption></figure>"
        )
    parts += _bias_html(data, figs)
    labels = _labels(data)
    for key, (title, header, rows) in tables.items():
        parts += [f"<h2>{esc(title)}</h2>", _html_table(header, rows, key == "overall", labels)]
    parts.append("<h2>Glossary</h2><dl>")
    for term, text, _tex, mathml in _GLOSSARY:
        parts.append(
            f'<dt>{esc(term)}</dt><dd>{esc(text)} <math display="block">{mathml}</math></dd>'
        )
    parts.append("</dl>")
    parts.append(
        "<p>Each prediction is made before its case is learned from. The report shows"
        f" aggregates, feature names and counts, and the case ids of the {WORST} worst"
        " predictions; no free text of the table.</p></body></html>"
    )
    return "\n".join(parts) + "\n"


def write_report(
    replay_dir: str | Path,
    out_dir: str | Path | None = None,
    *,
    force: bool = False,
    staged: bool = True,
) -> dict[str, Any]:
    """Compute the report of a replay folder and write it into ``out_dir`` (default: the same
    folder). Returns the content of ``metrics.json``.

    With ``staged`` (default) the files are written into a staging folder and moved into place
    at the end; existing outputs are refused unless ``force``.
    """
    from sentencing_cli.report.figure_pool import figure_pool

    out = Path(out_dir) if out_dir is not None else Path(replay_dir)
    # the figure workers import Matplotlib while the numbers are computed (an enclosing pool,
    # as `run`'s, started before its replay, is reused)
    with figure_pool():
        data, league, league_figures = _numbers(replay_dir)
        if staged:
            with StagedDir(out, report_outputs(), force=force) as stage:
                return _finish(replay_dir, stage.path, data, league, league_figures)
        for rel in report_outputs():
            check_absent(out / rel, force)
        return _finish(replay_dir, out, data, league, league_figures)


def _numbers(replay_dir: str | Path) -> tuple[ReportData, Any, Callable[[], None]]:
    """:func:`compute` and the league's first read (``league_parts``), side by side."""
    from sentencing_cli.report.league import league_parts

    manifest = read_manifest(replay_dir)  # (compute's first check, before any thread)
    made: Future[ReportData] = Future()

    def numbers() -> None:
        try:
            made.set_result(compute(replay_dir))
        except BaseException as exc:  # (the league, waiting for its columns, fails too)
            made.set_exception(exc)
            raise

    # the league ranks every algorithm and reference on the table's own scale (a generic
    # table's predictions and references are written back from its target transform); its
    # first read needs only the manifest, so it runs in a second thread beside compute's pass
    # (an error of compute's is the one reported, as when compute ran first), which sums the
    # algorithms' whole columns, and the oracle's, for it
    given = {
        a: (lambda a=a: made.result().columns.get(a))
        for a in [*manifest.get("config", {}).get("algorithms", []), "oracle"]
    }
    league, league_figures = _beside(lambda: league_parts(replay_dir, manifest, given), numbers)
    return made.result(), league, league_figures


def _finish(
    replay_dir: str | Path,
    folder: Path,
    data: ReportData,
    league: Any,
    league_figures: Callable[[], None],
) -> dict[str, Any]:
    """The bias pass, the league's second read and the report's files, into ``folder``."""
    from sentencing_cli.report.circumstances import circumstances
    from sentencing_cli.report.figure_pool import figure_batch
    from sentencing_cli.report.league import write_league

    early: dict[str, dict[str, Path]] = {}

    def here() -> None:
        league_figures()
        # the report's and the league's figures need nothing of the bias pass: handed to the
        # figure workers now, they are drawn while it still runs
        early["figures"] = _figures(data, folder)
        early["league"] = write_league(league, folder)

    with figure_batch():
        # the bias pass needs only the ranking: it reads in a second thread while this one
        # takes the league's second read (its figures' counts); an error of the league's is
        # the one reported, as when the two ran one after the other
        data.circumstances = _beside(lambda: circumstances(replay_dir, data, league), here)
        return _render(data, folder, league, early)


def _beside(task: Callable[[], Any], here: Callable[[], None]) -> Any:
    """Run ``task`` in a second thread while ``here`` runs in this one; return ``task``'s result.
    An exception of ``here`` wins (``task`` is waited for, its outcome dropped); then one of
    ``task``'s is raised. The work of both is compiled or Arrow code that releases the GIL."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        fut = pool.submit(task)
        try:
            here()
        except BaseException:
            fut.exception()  # (waited for: no thread outlives the report)
            raise
        return fut.result()


def _league_group(data: ReportData) -> str | None:
    """What ``group_median`` grouped by: the tier, or a generic table's declared column."""
    if not data.table:
        return "tier"
    group = data.table.get("report_group")
    return f"`{group}`" if group else None


def _render(
    data: ReportData,
    folder: Path,
    league: Any = None,
    early: dict[str, dict[str, Path]] | None = None,
) -> dict[str, Any]:
    """Write the report's files into ``folder``; ``early``: the paths of the report's
    (``"figures"``) and the league's (``"league"``) figures, when they are drawn already (or
    being drawn, in the figure workers of an enclosing :func:`figure_batch`)."""
    from sentencing_cli.report.figure_pool import figure_batch
    from sentencing_cli.report.league import league_html, write_league

    early = early or {}

    with phase("writing the report", total=len(FIGURES) + 2) as step:
        metrics = data.metrics_dict()
        if league is not None:
            metrics["league"] = jsonable(league.to_dict(), digits=12)
        if data.circumstances is not None:
            metrics["bias"] = jsonable(data.circumstances.to_dict(), digits=12)
        write_json(folder / METRICS, metrics, sort_keys=True)
        tables = _tables(data)
        (folder / "tables").mkdir(parents=True, exist_ok=True)
        bias_tables = _bias_tables(data)
        for key, (_, header, rows) in {**tables, **bias_tables}.items():
            write_text(folder / "tables" / f"{key}.csv", _csv(header, rows), force=True)
        step.advance()
        # the figures are drawn in the pool's workers, if any, while report.md is written here;
        # the largest (the bias figures) are handed out first, so that no worker ends long
        # after the others. report.html embeds the PNG files: it waits for them.
        with figure_batch():
            figs = _bias_figures(data, folder)
            figs = {**(early.get("figures") or _figures(data, folder, step)), **figs}
            league_figs = early.get("league") or (
                write_league(league, folder) if league is not None else {}
            )
            write_text(folder / "report.md", _markdown(data, tables, league), force=True)
        group = _league_group(data)
        parts = league_html(league, league_figs, data.unit, group) if league is not None else []
        write_text(folder / "report.html", _html(data, tables, figs, parts, league), force=True)
        step.advance()
    return metrics


# ------------------------------------------------------------------------------ bias sections
#: Figures of the bias and learning sections (report/circumstances.py), with their titles.
_BIAS_FIGURES = {
    "bias_by_circumstance": "Bias by circumstance: mean y_hat - y with and without each flag",
    "bias_by_group": "Bias by group: mean y_hat - y per group",
    "learning_by_group": "Learning over time per group: the criterion of each group's last W cases",
}


def _bias_outputs() -> list[str]:
    """The files of the bias sections in a built-in report."""
    out = [f"figures/{f}.{ext}" for f in _BIAS_FIGURES for ext in ("png", "svg")]
    return out + [f"tables/{t}.csv" for t in ("bias_by_circumstance", "bias_by_tier",
                                              "bias_by_province")]  # fmt: skip


def _half95(*ses: Any) -> float:
    """Half the width of a 95% interval from standard errors (of a difference: in quadrature)."""
    from sentencing_cli.report.circumstances import Z95

    vals = [s for s in ses if isinstance(s, float)]
    if len(vals) != len(ses) or not all(math.isfinite(v) for v in vals):
        return math.nan
    return Z95 * math.sqrt(sum(v * v for v in vals))


def _bias_tables(data: ReportData) -> dict[str, tuple[str, list[str], list[list[Any]]]]:
    """``tables/bias_by_*.csv``: by circumstance (with, without, the difference and its 95%
    half-width, per series) and by each grouping (mean and 95% half-width per series)."""
    circ = data.circumstances
    if circ is None:
        return {}
    unit = data.unit
    out: dict[str, tuple[str, list[str], list[list[Any]]]] = {}
    if circ.by_flag:
        header = ["circumstance", "flag", "series", "cases with", "cases without", "bias with"]
        header += ["bias without", "difference", "± 95% (difference)"]
        rows = []
        for f, per in circ.by_flag.items():
            for s in circ.series:
                v = per[s]
                rows.append(
                    [circ.words[f], f, s, v["n_with"], v["n_without"], v["bias_with"],
                     v["bias_without"], v["bias_with"] - v["bias_without"],
                     _half95(v["se_with"], v["se_without"])]
                )  # fmt: skip
        out["bias_by_circumstance"] = (
            f"Bias by circumstance (mean y_hat - y, {unit})",
            header,
            rows,
        )
    bias_slugs = _slugs([label for _, label in circ.groupings], taken={"circumstance"})
    for g, label in circ.groupings:
        per_key = circ.by_group.get(g)
        if not per_key:
            continue
        header = [label, "cases", *(f"bias {s}" for s in circ.series)]
        header += [f"± 95% {s}" for s in circ.series]
        rows = []
        for key, per in per_key.items():
            row = [key, per[circ.series[0]]["n"], *(per[s]["bias"] for s in circ.series)]
            rows.append(row + [_half95(per[s]["se"]) for s in circ.series])
        title = f"Bias by {label} (mean y_hat - y, {unit})"
        out[f"bias_by_{bias_slugs[label]}"] = (title, header, rows)
    return out


def _bias_figures(data: ReportData, folder: Path) -> dict[str, Path]:
    """Draw the bias and learning figures that have data (a section without is left out); in
    the active figure pool's workers, as :func:`_figures`."""
    circ = data.circumstances
    if circ is None:
        return {}
    from sentencing_cli.report.figure_pool import FigureJob, draw

    figdir = folder / "figures"
    made: dict[str, Path] = {}
    if circ.by_flag:
        args = (circ.by_flag, circ.words, circ.series, data.unit)
        job = FigureJob("bias_figures.bias_by_circumstance_figure", "bias_by_circumstance", args)
        made["bias_by_circumstance"] = draw(job, figdir)[0]
    if circ.by_group:
        args = (circ.by_group, circ.series, circ.groupings, data.unit)
        job = FigureJob("bias_figures.bias_by_group_figure", "bias_by_group", args)
        made["bias_by_group"] = draw(job, figdir)[0]
    if circ.group_sizes:
        args = (circ.learning, circ.windows, circ.group_sizes, circ.learning_series,
                circ.learning_label)  # fmt: skip
        job = FigureJob("bias_figures.learning_by_group_figure", "learning_by_group", args)
        made["learning_by_group"] = draw(job, figdir)[0]
    return made


def _bias_text(data: ReportData) -> tuple[list[str], list[str]]:
    """The plain-language paragraphs of the bias section and of the learning section."""
    circ = data.circumstances
    unit = data.unit
    names = ", ".join(f"`{md_escape(s)}`" for s in circ.series)
    bias = [
        f"The mean signed error y_hat - y in {md_escape(unit)} of the cases with a target value:"
        " above 0 the cases are predicted too high on average, below 0 too low. ± is half the"
        " width of a 95% interval (1.96 standard errors, the cases taken as independent). Series:"
        f" {names} (the replayed algorithms, then the league's best online predictors and its"
        " best online reference). Every prediction was made before its case was learned from,"
        " so an online rule's bias includes its start-up, when it predicts from theta_0.",
    ]
    if circ.by_flag:
        gaps = []
        s0 = circ.series[0]
        for f, per in circ.by_flag.items():
            v = per[s0]
            gap = v["bias_with"] - v["bias_without"]
            half = _half95(v["se_with"], v["se_without"])
            if math.isfinite(gap) and math.isfinite(half) and abs(gap) > half:
                gaps.append((abs(gap), f, gap, half))
        if gaps:
            _, f, gap, half = max(gaps)
            bias.append(
                f"For `{md_escape(s0)}`, of the gaps whose 95% interval excludes 0 (one of"
                f" {len(circ.by_flag)} flags tested, so read it as a lead, not a finding), the"
                f" largest is for {md_escape(circ.words[f])}: cases with it are predicted"
                f" {gap:+.2f} {md_escape(unit)} (± {half:.2f}) against cases without it."
            )
    from sentencing_cli.report.circumstances import WINDOW_MAX, WINDOW_SHARE

    learn = []
    if circ.group_sizes:
        pair = " and ".join(f"`{md_escape(s)}`" for s in circ.learning_series)
        learn.append(
            f"For {pair}, per {md_escape(circ.learning_label)}: the criterion"
            " (1/W) sum |y - y_hat| / y of the group's last W scored cases, drawn at the case k"
            " (in replay order) that ends the window. A rolling window, not the running"
            " criterion of the paper's Figure 1: the running criterion at k averages every error"
            " since the first case, so late in a long table it mostly shows the start-up, and a"
            " group that stopped improving looks like one that still improves. W is the group's"
            f" scored cases / {WINDOW_SHARE}, at most {WINDOW_MAX}, so each panel holds"
            " at least five independent windows; its noise is about that of a criterion over W"
            " cases."
        )
    return bias, learn


def _bias_sections(data: ReportData) -> list[tuple[str, list[str], list[str], list[str]]]:
    """``(title, paragraphs, figure stems, table keys)`` of the bias and learning sections."""
    circ = data.circumstances
    if circ is None:
        return []
    bias, learn = _bias_text(data)
    tables = list(_bias_tables(data))
    figs = [f for f in ("bias_by_circumstance", "bias_by_group") if _has_bias_fig(circ, f)]
    out = []
    if figs or tables:
        out.append(("Bias by circumstance and by group", bias, figs, tables))
    if circ.group_sizes:
        out.append((f"Learning over time per {circ.learning_label}", learn,
                    ["learning_by_group"], []))  # fmt: skip
    if circ.notes:
        if out:
            out[-1][1].extend(circ.notes)
        else:
            out.append(("Bias by circumstance and by group", list(circ.notes), [], []))
    return out


def _has_bias_fig(circ: Any, stem: str) -> bool:
    return bool(circ.by_flag) if stem == "bias_by_circumstance" else bool(circ.by_group)


def _bias_markdown(data: ReportData) -> list[str]:
    out: list[str] = []
    tables = _bias_tables(data)
    for title, paragraphs, figs, keys in _bias_sections(data):
        out += [f"## {md_escape(title)}", ""]
        out += [" ".join(paragraphs[:2]) if len(paragraphs) > 1 else paragraphs[0], ""]
        out += [f"{p}\n" for p in paragraphs[2:]]
        for stem in figs:
            out += [f"![{md_escape(_BIAS_FIGURES[stem])}](figures/{stem}.png)", ""]
        for key in keys:
            t_title, header, rows = tables[key]
            out += [f"### {md_escape(t_title)}", "", _md_table(header, rows, False), ""]
    return out


def _bias_html(data: ReportData, figs: dict[str, Path]) -> list[str]:
    esc = html.escape
    parts: list[str] = []
    tables = _bias_tables(data)
    for title, paragraphs, stems, keys in _bias_sections(data):
        parts.append(f"<h2>{esc(title)}</h2>")
        parts += [f"<p>{_md_inline(p)}</p>" for p in paragraphs]
        for stem in stems:
            if stem not in figs:
                continue
            b64 = base64.b64encode(figs[stem].read_bytes()).decode("ascii")
            cap = esc(_BIAS_FIGURES[stem])
            parts.append(
                f'<figure><img alt="{cap}" src="data:image/png;base64,{b64}">'
                f"<figcaption>{cap}</figcaption></figure>"
            )
        for key in keys:
            t_title, header, rows = tables[key]
            parts += [f"<h3>{esc(t_title)}</h3>", _html_table(header, rows, False)]
    return parts
