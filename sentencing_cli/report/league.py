"""The league table: every algorithm and reference on the same cases, ranked by the criterion,
with a paired test of each against the proposed rule.

Rows are the algorithms of the replay, the references replayed beside them (``mean``,
``median``, ``group_median``, ``hindsight_ols``; see :mod:`sentencing_cli.engine.references`) and,
on a synthetic table, the oracle. Columns: the paper's criterion ``(1/T) sum |y - y_hat| / y``,
MAE and RMSE in months, the symmetric log-ratio error ``mean |log((y_hat + 1) / (y + 1))|``
(predictions below 0 count as 0 months), the bias ``mean (y_hat - y)`` in months (negative:
under-prediction, which the criterion rewards: predicting 0 scores exactly 1), the CAIL2018
score, the shares within 10/20/30%, and the average regret against the oracle where there is one.

Each row other than ``proposed`` is compared with ``proposed`` on the per-case errors of the
criterion (:func:`sentencing_cli.report.significance.paired_comparison`).

>>> y = np.array([10.0, 20.0, 30.0, 40.0])
>>> log_ratio_error(y, np.array([10.0, 20.0, 30.0, 40.0])), bias(y, y - 1.0)
(0.0, -1.0)
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from sentencing_cli.engine.algorithms import ALGORITHMS, NOT_ONLINE
from sentencing_cli.errors import DataError
from sentencing_cli.report.metrics import CAIL_THRESHOLDS, SPECIAL_TYPES, SUMS, WITHIN, GroupSums
from sentencing_cli.report.significance import paired_comparisons

__all__ = ["League", "bias", "league_markdown", "league_table", "log_ratio_error"]

#: What the league's table says about rows that are not online predictors.
NOTES = {
    "hindsight_ols": "not online: fitted on the whole table",
    "oracle": "not online: knows the ground truth",
}


def log_ratio_error(y: np.ndarray, pred: np.ndarray) -> float:
    """``mean |log((y_hat + 1) / (y + 1))|`` over finite ``y`` (predictions below 0 as 0)."""
    m = np.isfinite(y)
    if not m.any():
        return math.nan
    return float(np.mean(np.abs(np.log1p(np.maximum(pred[m], 0.0)) - np.log1p(y[m]))))


def bias(y: np.ndarray, pred: np.ndarray) -> float:
    """The mean signed error ``mean (y_hat - y)`` in months over finite ``y``."""
    m = np.isfinite(y)
    return float(np.mean(pred[m] - y[m])) if m.any() else math.nan


class League:
    """The league of one replay folder: ``rows`` ranked by the criterion and ``comparisons``."""

    def __init__(self, rows: list[dict[str, Any]], comparisons: dict[str, dict[str, Any]],
                 errors: Mapping[str, np.ndarray], y: np.ndarray,
                 preds: dict[str, np.ndarray]) -> None:  # fmt: skip
        self.rows = rows
        self.comparisons = comparisons
        self.errors = errors
        self.y = y
        self.preds = preds

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"rows": [...], "against_proposed": {name: comparison}}``."""
        return {"rows": self.rows, "against_proposed": self.comparisons}

    def best(self, k: int = 2, online_only: bool = True) -> list[str]:
        """The ``k`` best rows by the criterion (online predictors only, by default)."""
        names = [r["name"] for r in self.rows if not (online_only and not r["online"])]
        return names[:k]


def league_table(folder: str | Path, manifest: dict[str, Any]) -> League:
    """Read ``predictions.parquet`` of a replay folder and build its league."""
    from sentencing_cli.io.runfolder import PREDICTIONS, REFERENCES

    path = Path(folder) / PREDICTIONS
    config = manifest.get("config", {})
    algorithms = list(config.get("algorithms", []))
    references = list(config.get("references", []))
    unreadable = f"{path.parent}: predictions not readable for the league"
    try:
        pf = pq.ParquetFile(path)  # (pq.read_table would import pyarrow.dataset, and pandas)
        rf = pq.ParquetFile(Path(folder) / REFERENCES) if references else None
    except Exception as exc:  # pyarrow raises ArrowInvalid, FileNotFoundError and friends
        raise DataError(f"{unreadable} ({exc})") from None
    schema = pf.schema_arrow
    typed = "sentence_type" in schema.names  # a generic table has none
    if rf is not None and rf.metadata.num_rows != pf.metadata.num_rows:
        raise DataError(f"{path.parent / REFERENCES}: not the rows of {PREDICTIONS}")
    names = [*algorithms, *references, *(["oracle"] if "pred_oracle" in schema.names else [])]
    try:  # one column at a time: only its numpy copy is kept
        y = _floats(pf.read(columns=["y"]).column(0))
        special, exempt = _type_masks(pf.read(columns=["sentence_type"])) if typed else (None, None)
        preds = {}
        for n in names:
            src = rf if rf is not None and n in references else pf
            preds[n] = _floats(src.read(columns=[f"pred_{n}"]).column(0))
    except Exception as exc:
        raise DataError(f"{unreadable} ({exc})") from None
    oracle = preds.get("oracle")
    has_oracle = oracle is not None and bool(np.isfinite(oracle).any())
    rows = []
    for n in names:
        p = preds[n]
        m = _metrics(y, p, special, exempt, oracle if has_oracle and n != "oracle" else None)
        row = {
            "name": n,
            "online": n not in NOT_ONLINE and n != "oracle",
            "kind": "learner"
            if n in config.get("algorithms", []) and n in _LEARNERS
            else ("oracle" if n == "oracle" else "reference"),
            "criterion": m["criterion"],
            "mae_months": m["mae_months"],
            "rmse_months": m["rmse_months"],
            "log_ratio_error": log_ratio_error(y, p),
            "bias_months": bias(y, p),
            "cail_term_score": m["cail_term_score"],
            "within_10pct": m["within_10pct"],
            "within_20pct": m["within_20pct"],
            "within_30pct": m["within_30pct"],
        }
        if "average_regret" in m:
            row["average_regret"] = m["average_regret"]
        rows.append(row)
    rows.sort(key=lambda r: (_key(r["criterion"]), names.index(r["name"])))
    for rank, r in enumerate(rows, 1):
        r["rank"] = rank
    errors = _Errors(y, preds)
    comparisons = {}
    if "proposed" in preds:
        others = _Errors(y, {n: preds[n] for n in names if n != "proposed"})
        comparisons = paired_comparisons(errors["proposed"], others)
    return League(rows, comparisons, errors, y, preds)


def _floats(col: Any) -> np.ndarray:
    """An Arrow column as float64 (null as NaN), copied once."""
    a = col.to_numpy(zero_copy_only=False)
    return a if a.dtype == np.float64 else a.astype(np.float64)


def _metrics(
    y: np.ndarray,
    p: np.ndarray,
    special: np.ndarray | None,
    exempt: np.ndarray | None,
    oracle: np.ndarray | None,
) -> dict[str, Any]:
    """Every metric of one prediction column: the sums of the per-case terms of
    :func:`~sentencing_cli.report.metrics.case_terms` over the whole column, in one compiled
    pass without per-term arrays (the bits of ``np.bincount`` of the terms)."""
    from sentencing_cli.report._sums import case_sums  # numba, loaded on first use

    names = list(SUMS if oracle is not None else SUMS[:-2])
    out = np.zeros((1, len(names), 1))
    case_sums(y, p, special, exempt, oracle, None, out, WITHIN, CAIL_THRESHOLDS)
    sums = GroupSums()
    sums.add_sums(names, out[0])
    return sums.result(0)


class _Errors(Mapping[str, np.ndarray]):
    """The criterion's per-case errors ``|y - y_hat| / y`` of each row (NaN where not scored),
    computed when asked for rather than held (ten million cases: 80 MB a row)."""

    def __init__(self, y: np.ndarray, preds: dict[str, np.ndarray]) -> None:
        self._y = y
        self._preds = preds

    def __getitem__(self, name: str) -> np.ndarray:
        y, p = self._y, self._preds[name]
        scored = y > 0
        return np.where(scored, np.abs(y - p) / np.where(scored, y, 1.0), np.nan)

    def __iter__(self) -> Iterator[str]:
        return iter(self._preds)

    def __len__(self) -> int:
        return len(self._preds)


def _type_masks(table: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(special, exempt)`` per case from the ``sentence_type`` column, through its Arrow
    dictionary (one comparison per distinct type, not per case): life or death, and exemption."""
    import pyarrow as pa
    import pyarrow.compute as pc

    col = table.column("sentence_type").combine_chunks()
    if not pa.types.is_dictionary(col.type):
        col = col.dictionary_encode()
    values = col.dictionary.to_pylist()
    idx = pc.fill_null(col.indices, len(values)).to_numpy(zero_copy_only=False)
    values.append(None)  # a missing type: neither
    special = np.array([v in SPECIAL_TYPES for v in values])[idx]
    exempt = np.array([v == "exempt" for v in values])[idx]
    return special, exempt


_LEARNERS = {n for n in ALGORITHMS if n not in ("mean", "median", "group_median", *NOT_ONLINE)}


def _key(value: float) -> float:
    return value if value is not None and math.isfinite(value) else math.inf


def _f(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def league_markdown(league: League, unit: str = "months", group: str | None = "tier") -> list[str]:
    """The league's Markdown section (the report's first table), as lines; ``unit`` is the
    target's unit and ``group`` what ``group_median`` groups by (a generic table's declared
    column; None: no group_median)."""
    has_regret = any("average_regret" in r for r in league.rows)
    grouped = f" group_median (past cases of the same {group})," if group else ""
    header = ["rank", "algorithm", "criterion", "MAE", "RMSE", "log-ratio", f"bias ({unit})",
              "CAIL2018", "within 10%", "within 20%", "within 30%"]  # fmt: skip
    if has_regret:
        header.append("regret vs oracle")
    out = [
        "## League table",
        "",
        "Every algorithm and reference on the same cases, ranked by the paper's criterion"
        " (1/T) sum |y - y_hat| / y (lower is better). The criterion rewards under-prediction"
        " (predicting 0 scores exactly 1), so read it with the bias and the log-ratio error"
        " mean |log((y_hat + 1) / (y + 1))|. References: mean and median of the past targets,"
        f"{grouped} hindsight_ols (one least-squares fit on"
        " the whole table: not an online predictor, the ceiling a linear model could reach).",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---:", "---", *["---:"] * (len(header) - 2)]) + "|",
    ]
    for r in league.rows:
        name = r["name"] + (f" ({NOTES[r['name']]})" if r["name"] in NOTES else "")
        cells = [str(r["rank"]), name, _f(r["criterion"]), _f(r["mae_months"], 3),
                 _f(r["rmse_months"], 3), _f(r["log_ratio_error"]), _f(r["bias_months"], 3),
                 _f(r["cail_term_score"]), _f(r["within_10pct"]), _f(r["within_20pct"]),
                 _f(r["within_30pct"])]  # fmt: skip
        if has_regret:
            cells.append(_f(r.get("average_regret"), 3))
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    if league.comparisons:
        any_c = next(iter(league.comparisons.values()))
        out += [
            "### Paired comparison with the proposed rule",
            "",
            "Difference in the criterion, other minus proposed (negative: the other is better),"
            " on the per-case errors |y - y_hat| / y of the same cases: Diebold-Mariano statistic"
            f" with a Newey-West (HAC) variance ({any_c['hac_lags']} lags), two-sided p-value, and"
            f" a moving-block bootstrap {round(100 * any_c['level'])}% interval"
            f" (blocks of {any_c['block_length']} consecutive cases, {any_c['reps']} resamples).",
            "",
            "| algorithm | difference | 95% interval | DM | p-value | verdict |",
            "|---|---:|---:|---:|---:|---|",
        ]
        for r in league.rows:
            c = league.comparisons.get(r["name"])
            if c is None:
                continue
            if not c["significant"]:
                verdict = "not significant at 5%"
            else:
                verdict = (
                    "better than proposed" if c["mean_difference"] < 0 else "worse than proposed"
                )
            out.append(
                f"| {r['name']} | {_f(c['mean_difference'])} |"
                f" [{_f(c['ci_low'])}, {_f(c['ci_high'])}] | {_f(c['dm_statistic'], 2)} |"
                f" {_pval(c['p_value'])} | {verdict} |"
            )
        out.append("")
    return out


def _pval(p: float) -> str:
    if p is None or not math.isfinite(p):
        return "-"
    return "< 0.0001" if p < 1e-4 else f"{p:.4f}"


# ------------------------------------------------------------------------------ files
#: The league's figures (PNG and SVG each) and table, relative to the report folder.
FIGURES = {
    "league_running_criterion": "Running criterion of every algorithm and reference",
    "predicted_vs_actual": "Predicted against actual, the two best online predictors",
    "error_distribution": "Distribution of errors",
}
TABLE = "tables/league.csv"


def league_outputs() -> list[str]:
    """The files :func:`write_league` writes."""
    return [*(f"figures/{f}.{ext}" for f in FIGURES for ext in ("png", "svg")), TABLE]


def running_curves(league: League, points: int = 2000) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The running criterion of every row, sampled at about ``points`` values of ``k``."""
    from sentencing_cli.report.metrics import RunningCurve

    stride = max(1, league.y.size // points)
    out = {}
    for r in league.rows:
        c = RunningCurve(stride)
        c.add(league.y, league.preds[r["name"]])
        out[r["name"]] = c.points()
    return out


def write_league(league: League, folder: Path) -> dict[str, Path]:
    """Write the league's figures and CSV table into ``folder``; return the PNG paths."""
    import csv
    import io

    from sentencing_cli.io.atomic import write_text
    from sentencing_cli.report.figure_pool import FigureJob, draw  # (drawn in its workers)

    figdir = folder / "figures"
    made: dict[str, Path] = {}
    fig = FigureJob("figures.running_criterion_figure", "league_running_criterion",
        (running_curves(league),), {"title": "Running criterion: every algorithm and reference"}
    )  # fmt: skip
    made["league_running_criterion"] = draw(fig, figdir)[0]
    best = league.best(2)
    fig = FigureJob("figures.predicted_actual_figure", "predicted_vs_actual",
        (league.y, {n: league.preds[n] for n in best})
    )  # fmt: skip
    made["predicted_vs_actual"] = draw(fig, figdir)[0]
    fig = FigureJob("figures.error_distribution_figure", "error_distribution",
        (league.y, {r["name"]: league.preds[r["name"]] for r in league.rows})
    )  # fmt: skip
    made["error_distribution"] = draw(fig, figdir)[0]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    keys = [k for k in league.rows[0] if k not in ("name", "rank")] if league.rows else []
    cmp_keys = ["mean_difference", "ci_low", "ci_high", "dm_statistic", "p_value"]
    w.writerow(["rank", "name", *keys, *(f"vs_proposed_{k}" for k in cmp_keys)])
    for r in league.rows:
        c = league.comparisons.get(r["name"], {})
        w.writerow([r["rank"], r["name"], *(_cell(r.get(k)) for k in keys),
                    *(_cell(c.get(k)) for k in cmp_keys)])  # fmt: skip
    (folder / "tables").mkdir(parents=True, exist_ok=True)
    write_text(folder / TABLE, buf.getvalue(), force=True)
    return made


def _cell(v: Any) -> Any:
    from sentencing_cli.io.jsonio import clean_float

    if v is None:
        return ""
    if isinstance(v, bool):
        return v
    if isinstance(v, float):
        c = clean_float(v)
        return "" if c is None else repr(c)
    return v


def league_figures_markdown() -> list[str]:
    """Markdown image lines of the league's figures."""
    out = []
    for stem, title in FIGURES.items():
        out += [f"![{title}](figures/{stem}.png)", ""]
    return out


def league_html(
    league: League, figs: dict[str, Path], unit: str = "months", group: str | None = "tier"
) -> list[str]:
    """The league's section of ``report.html``: its tables (from the Markdown) and figures."""
    import base64
    import html

    parts = []
    for line in league_markdown(league, unit, group):
        if line.startswith("## "):
            parts.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("### "):
            parts.append(f"<h3>{html.escape(line[4:])}</h3>")
        elif line.startswith("|---") or line.startswith("|:"):
            continue
        elif line.startswith("| "):
            cells = [c.strip() for c in line.strip("|").split("|")]
            tag = "td"
            if not (parts and parts[-1].startswith("<tr")):
                parts.append("<table>")
                tag = "th"
            parts.append(
                "<tr>" + "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in cells) + "</tr>"
            )
        else:
            if parts and parts[-1].startswith("<tr"):
                parts.append("</table>")
            if line:
                parts.append(f"<p>{html.escape(line)}</p>")
    if parts and parts[-1].startswith("<tr"):
        parts.append("</table>")
    for stem, title in FIGURES.items():
        b64 = base64.b64encode(figs[stem].read_bytes()).decode("ascii")
        parts.append(
            f'<figure><img alt="{html.escape(title)}" src="data:image/png;base64,{b64}">'
            f"<figcaption>{html.escape(title)}</figcaption></figure>"
        )
    return parts
