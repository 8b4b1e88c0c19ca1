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
import html
import io
import math
import re
from collections.abc import Iterable, Sequence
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
from sentencing_cli.io.runfolder import BY_PREFIX, MANIFEST, PREDICTIONS, read_manifest, state_file
from sentencing_cli.report.metrics import (
    READ_BATCH,
    SPECIAL_TYPES,
    GroupSums,
    RunningCurve,
    cail_scores_masked,
    case_terms,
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
TABLES = ("overall", "by_year", "by_tier", "by_province", "coefficients")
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

    return out + league_outputs()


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


def compute(folder: str | Path) -> ReportData:
    """Read a replay folder and compute every metric, table and curve, batch by batch.

    One vectorised pass over ``predictions.parquet``: the text columns are read as Arrow
    dictionaries, so every grouping is an integer id per case, and each prediction column's
    per-case terms (:func:`~sentencing_cli.report.metrics.case_terms`) are computed once and
    summed per group with ``np.bincount``.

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
        pf = pq.ParquetFile(path, read_dictionary=text)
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
    curves = {s: RunningCurve(stride) for s in series}
    not_scored: dict[str, int] = {}
    n_cases = n_scored = n_learned = 0
    for rb in pf.iter_batches(batch_size=READ_BATCH):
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
        zeros = np.zeros(n, np.int64)
        for s in series:
            pred = (
                oracle
                if s == "oracle"
                else rb.column(f"pred_{s}").to_numpy(zero_copy_only=False).astype(np.float64)
            )
            assert pred is not None
            if s == "oracle":
                pred = np.where(np.isfinite(pred), pred, np.nan)
            else:
                _refuse_non_finite(path, rb, s, pred, n_cases - n)
            orc = oracle if s != "oracle" else None
            terms = case_terms(y, pred, cail_scores_masked(y, pred, special, exempt), orc)
            term_names = list(terms)
            stacked = np.stack([terms[k] for k in term_names])
            overall[s].add_stacked(zeros, 1, term_names, stacked)
            for g in groups:
                groups[g][s].add_stacked(ids[g], keys[g].n, term_names, stacked)
            curves[s].add(y, pred)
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


def _slug(name: str) -> str:
    """A file-name-safe form of a column name (``by_<slug>.csv``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "column"


def _by_keys(data: ReportData) -> list[str]:
    """A generic report's ``[report] by`` groupings (``by:<column>``), in spec order."""
    return [g for g in data.by if g.startswith(BY_PREFIX)]


def _tables(data: ReportData) -> dict[str, tuple[str, list[str], list[list[Any]]]]:
    if data.table is not None:  # generic: no tier table; by year when dated, by the columns
        out = {"overall": ("Overall", *_overall_rows(data))}
        if "year" in data.by:
            out["by_year"] = ("By year", *_group_rows(data, "year"))
        for g in _by_keys(data):
            col = g[len(BY_PREFIX) :]
            header, rows = _group_rows(data, g)
            out[f"by_{_slug(col)}"] = (f"By {col}", [col, *header[1:]], rows)
        out["coefficients"] = ("Final coefficients by feature", *_coef_rows(data))
        return out
    return {
        "overall": ("Overall", *_overall_rows(data)),
        "by_year": ("By year", *_group_rows(data, "year")),
        "by_tier": ("By tier (Article 234)", *_group_rows(data, "tier")),
        "by_province": ("By province", *_group_rows(data, "province")),
        "coefficients": ("Final coefficients by feature", *_coef_rows(data)),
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
                *(_fmt(v, k) for v, k in zip(row[1:], keys[1:], strict=True)),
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
def _figures(data: ReportData, folder: Path) -> dict[str, Path]:
    from sentencing_cli.report import figures  # matplotlib: only when drawing

    figdir = folder / "figures"
    made: dict[str, Path] = {}
    fig = figures.running_criterion_figure(data.curves)
    made["running_criterion"] = figures.save(fig, figdir, "running_criterion")[0]
    for grouping, label, stem in _bar_figures(data):
        keys = list(data.by[grouping])
        values = {s: [data.by[grouping][k][s]["criterion"] for k in keys] for s in data.series}
        name = grouping[len(BY_PREFIX) :] if grouping.startswith(BY_PREFIX) else grouping
        fig = figures.grouped_bar_figure(
            keys, values, xlabel=label, title=f"Prediction criterion by {name}"
        )
        made[stem] = figures.save(fig, figdir, stem)[0]
    fig = figures.coefficients_figure(data.coefficients)
    made["coefficients"] = figures.save(fig, figdir, "coefficients")[0]
    return made


def _bar_figures(data: ReportData) -> list[tuple[str, str, str]]:
    """``(grouping, axis label, file stem)`` of each bar chart of the criterion."""
    if data.table is None:
        return [
            ("year", "judgment year", "criterion_by_year"),
            ("tier", "tier (Article 234)", "criterion_by_tier"),
        ]
    out = [("year", "year", "criterion_by_year")] if "year" in data.by else []
    out += [
        (g, g[len(BY_PREFIX) :], f"criterion_by_{_slug(g[len(BY_PREFIX) :])}")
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
_CSS = (
    "body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;"
    "color:#222}table{border-collapse:collapse;margin:0.5rem 0 1.5rem}td,th{border:1px solid"
    " #ccc;padding:0.2rem 0.5rem}td.n{text-align:right;font-variant-numeric:tabular-nums}"
    "th{background:#f4f4f4}img{max-width:100%}code{background:#f4f4f4}"
)


def _markdown(
    data: ReportData,
    tables: dict[str, tuple[str, list[str], list[list[Any]]]],
    league: Any = None,
) -> str:
    out = ["# Sentencing prediction report", ""]
    out += [f"> **warning:** {md_escape(w)}\n" for w in _warning_lines(data)]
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
        "- The report shows aggregates, feature names and counts only.",
        "",
    ]
    return "\n".join(out)


def _html(
    data: ReportData,
    tables: dict[str, tuple[str, list[str], list[list[Any]]]],
    figs: dict[str, Path],
    league_parts: Sequence[str] = (),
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
        + "".join(f"<p><strong>warning:</strong> {esc(w)}</p>" for w in _warning_lines(data))
        + "<ul>",
    ]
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
    labels = _labels(data)
    for key, (title, header, rows) in tables.items():
        parts += [f"<h2>{esc(title)}</h2>", _html_table(header, rows, key == "overall", labels)]
    parts.append(
        "<p>Each prediction is made before its case is learned from. The report shows"
        " aggregates, feature names and counts only.</p></body></html>"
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
    from sentencing_cli.report.league import league_table

    out = Path(out_dir) if out_dir is not None else Path(replay_dir)
    data = compute(replay_dir)
    # the league table ranks the built-in profile's replays (a generic table's report, with its
    # own target and transforms, does not have one yet)
    league = None if "table" in data.manifest else league_table(replay_dir, data.manifest)
    if staged:
        with StagedDir(out, report_outputs(), force=force) as stage:
            return _render(data, stage.path, league)
    for rel in report_outputs():
        check_absent(out / rel, force)
    return _render(data, out, league)


def _league_group(data: ReportData) -> str | None:
    """What ``group_median`` grouped by: the tier, or a generic table's declared column."""
    if not data.table:
        return "tier"
    group = data.table.get("report_group")
    return f"`{group}`" if group else None


def _render(data: ReportData, folder: Path, league: Any = None) -> dict[str, Any]:
    from sentencing_cli.report.league import league_html, write_league

    metrics = data.metrics_dict()
    if league is not None:
        metrics["league"] = jsonable(league.to_dict(), digits=12)
    write_json(folder / METRICS, metrics, sort_keys=True)
    tables = _tables(data)
    (folder / "tables").mkdir(parents=True, exist_ok=True)
    for key, (_, header, rows) in tables.items():
        write_text(folder / "tables" / f"{key}.csv", _csv(header, rows), force=True)
    figs = _figures(data, folder)
    league_figs = write_league(league, folder) if league is not None else {}
    write_text(folder / "report.md", _markdown(data, tables, league), force=True)
    group = _league_group(data)
    parts = league_html(league, league_figs, data.unit, group) if league is not None else []
    write_text(folder / "report.html", _html(data, tables, figs, parts), force=True)
    return metrics
