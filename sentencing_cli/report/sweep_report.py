"""The report of a sweep: ``report.md``, a self-contained ``report.html`` and heatmap figures.

Rendering only: everything shown comes from the sweep's ``summary.json`` dict
(:func:`sentencing_cli.pipeline.sweep.summarise`). The document is built once as a list of blocks
(headings, paragraphs, tables, figures) and written both as Markdown and as HTML, so the two never
disagree. Strings from the data (subset labels such as province names) are escaped in both.

>>> blocks = [("h1", "Sweep"), ("table", (["a", "b"], [["x|y", 0.5]]))]
>>> print(_markdown(blocks))
# Sweep
<BLANKLINE>
| a | b |
|---|---:|
| x\\|y | 0.5 |
<BLANKLINE>
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sentencing_cli.io.atomic import write_text
from sentencing_cli.io.plotstyle import BASE_RC
from sentencing_cli.report.render import md_escape

__all__ = ["heatmap_figure", "render_sweep", "sweep_outputs"]

Block = tuple[str, Any]

_CSS = (
    "body{font-family:system-ui,sans-serif;max-width:72rem;margin:2rem auto;padding:0 1rem;"
    "color:#222}table{border-collapse:collapse;margin:0.5rem 0 1.5rem}td,th{border:1px solid"
    " #ccc;padding:0.2rem 0.5rem}td.n{text-align:right;font-variant-numeric:tabular-nums}"
    "th{background:#f4f4f4}img{max-width:100%}.warn{background:#fff4e0;padding:0.5rem 1rem;"
    "border-left:4px solid #e69f00}"
)


def sweep_outputs(summary: dict[str, Any]) -> list[str]:
    """The files of a finished sweep folder, relative to it.

    >>> sweep_outputs({"subsets": {"all": {"heatmap": None}}})
    ['cells.parquet', 'summary.json', 'report.md', 'report.html']
    """
    out = ["cells.parquet", "summary.json", "report.md", "report.html"]
    for i, sub in enumerate(summary["subsets"].values(), start=1):
        if sub.get("heatmap"):
            out += [f"figures/heatmap_{i}.png", f"figures/heatmap_{i}.svg"]
    return out


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        if all(isinstance(x, str) for x in v):  # a set of algorithms
            return "+".join(v)
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _range(q: dict[str, Any]) -> str:
    if q["p5"] is None:
        return "-"
    return f"{q['p5']:.4g} - {q['p95']:.4g}"


def _params_text(params: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {_fmt(v)}" for k, v in params.items()) or "(defaults)"


# ---------------------------------------------------------------------------------------------
def heatmap_figure(hm: dict[str, Any], metric: str, title: str) -> Any:
    """One panel per algorithm: the median ``metric`` over the heatmap's two parameters."""
    from sentencing_cli.report.figures import plt  # (sets the Agg backend)

    algs = list(hm["median"])
    with plt.rc_context({**BASE_RC, "font.size": 9}):
        fig, axes = plt.subplots(
            1, len(algs), figsize=(4.2 * len(algs) + 0.6, 3.6), squeeze=False, layout="constrained"
        )
        finite = [v for a in algs for row in hm["median"][a] for v in row if v is not None]
        vmin, vmax = (min(finite), max(finite)) if finite else (0.0, 1.0)
        image = None
        for ax, a in zip(axes[0], algs, strict=True):
            data = np.array([[np.nan if v is None else v for v in row] for row in hm["median"][a]])
            image = ax.imshow(
                data, origin="lower", aspect="auto", cmap="viridis_r", vmin=vmin, vmax=vmax
            )
            ax.set_xticks(range(len(hm["x_values"])), [_fmt(v) for v in hm["x_values"]])
            ax.set_yticks(range(len(hm["y_values"])), [_fmt(v) for v in hm["y_values"]])
            ax.set_xlabel(hm["x"])
            ax.set_ylabel(hm["y"])
            ax.set_title(a)
            ax.grid(False)
            if data.size <= 144:
                for (r, c), v in np.ndenumerate(data):
                    label = "-" if not np.isfinite(v) else f"{v:.3g}"
                    ax.text(c, r, label, ha="center", va="center", fontsize=7, color="white")
        if image is not None:
            fig.colorbar(image, ax=axes[0].tolist(), label=f"median {metric}")
        fig.suptitle(title)
    return fig


# ---------------------------------------------------------------------------------------------
def _blocks(summary: dict[str, Any], figures: dict[str, str]) -> list[Block]:
    study = summary["study"]
    metric, second = study["metrics"]["primary"], study["metrics"]["secondary"]
    rep = summary["replicate"]
    b: list[Block] = [("h1", "Sweep report")]
    items = []
    if study["kind"] == "cases":
        inp = study["input"]
        items.append(
            f"Cases: {md_escape(inp['path'])} ({inp['n_cases']:,} cases, SHA-256"
            f" {inp['sha256'][:12]}...), feature spec {md_escape(study['feature_spec']['path'])}."
        )
        table = study.get("table")
        if table is not None:  # a generic table: its target, unit and scale
            scale = (
                f", learned on the {table['target_transform']} scale and back-transformed"
                if table["target_transform"] != "none"
                else ""
            )
            items.append(
                f"Generic table: target {md_escape(table['target'])} in"
                f" {md_escape(table['target_unit'])}{scale}; every metric on the target's own"
                f" scale (MAE and RMSE in {md_escape(table['target_unit'])})."
            )
        o = study["orders"]
        dated = table is None or table.get("date") is not None
        items.append(
            f"Orders: the table's own replay order ({md_escape(o['replay_order'])}) and"
            f" {o['n_random']} random orders (scheme {o['scheme']}: "
            + (
                "the cases of each date shuffled among themselves, dates kept in order"
                if o["scheme"] == "within-date"
                else "every case shuffled, dates ignored"
                if dated
                else "every case shuffled; the table has no dates"
            )
            + f"; seed {o['seed']})."
        )
    else:
        items.append(
            f"Simulation: {study['kind']}; seeds {study['seeds'][0]} to {study['seeds'][-1]}"
            " (both algorithms see the same disturbance or stream for a seed)."
        )
    grid = "; ".join(f"{k} = {', '.join(_fmt(v) for v in vs)}" for k, vs in study["grid"].items())
    items.append(f"Grid: {grid or 'nothing swept'}; fixed: {_params_text(study['fixed'])}.")
    sub = study["subsets"]
    if sub["column"]:
        items.append(
            f"Subsets: one sweep per value of {md_escape(sub['column'])} ({len(sub['values'])})."
        )
    items.append(
        f"{summary['n_cells']:,} configurations, {summary['n_rows']:,} rows in cells.parquet"
        f" (configuration x {rep} x subset)."
    )
    t1 = summary["theorem1"]
    if t1["cells_outside"]:
        items.append(
            f"Theorem 1: {t1['cells_outside']} configurations lie outside its conditions (run,"
            f" and flagged): {md_escape('; '.join(t1['messages']))}."
        )
    items.append(
        f"Figures are the median and the 5-95% range over the {rep}s; the win share is the"
        f" share of {rep}s in which an algorithm has the lowest {metric} (or {second}) of its"
        " configuration, ties shared."
    )
    b.append(("list", items))
    b.append(("warn", summary["warning"]))
    unit = "cases" if study["kind"] == "cases" else "seeds"
    for i, (label, s) in enumerate(summary["subsets"].items(), start=1):
        if len(summary["subsets"]) > 1 or sub["column"]:
            b.append(
                (
                    "h2",
                    f"Subset {md_escape(label)} ({s['size']:,} {unit})",
                )
            )
        b.append(("h3", "Best configuration per algorithm"))
        rows = []
        for a, best in s["best"].items():
            if best is None:
                rows.append([a, "diverged everywhere", None, "-", None, "-"])
                continue
            rows.append(
                [
                    a,
                    _params_text(best["params"]),
                    best[metric]["median"],
                    _range(best[metric]),
                    best[second]["median"],
                    _range(best[second]),
                ]
            )
        b.append(
            (
                "table",
                (
                    [
                        "algorithm",
                        "configuration",
                        f"median {metric}",
                        "5-95%",
                        f"median {second}",
                        "5-95%",
                    ],
                    rows,
                ),
            )
        )
        b.append(
            ("p", "Chosen on the same data it is scored on: optimistic (see the warning above).")
        )
        b.append(("h3", "Every configuration"))
        names = list(study["grid"])
        header = [
            "cell",
            *names,
            "algorithm",
            f"{metric} median",
            "5-95%",
            f"{second} median",
            "5-95%",
            f"wins ({metric})",
            f"wins ({second})",
            "diverged",
            "Theorem 1",
        ]
        rows = []
        for c in s["configurations"]:
            for a, m in c["algorithms"].items():
                ws = m["win_share"] or {}
                rows.append(
                    [
                        c["cell"],
                        *(c["params"][n] for n in names),
                        a,
                        m[metric]["median"],
                        _range(m[metric]),
                        m[second]["median"],
                        _range(m[second]),
                        ws.get(metric),
                        ws.get(second),
                        m["diverged"],
                        "inside" if m["theorem1_ok"] else "outside",
                    ]
                )
        b.append(("table", (header, rows)))
        hm = s["heatmap"]
        if hm:
            b.append(("h3", f"Heatmap: median {metric} over {hm['x']} and {hm['y']}"))
            b.append(("p", f"Each square: {summary['heatmap_note']}."))
            if f"heatmap_{i}" in figures:
                b.append(("figure", (figures[f"heatmap_{i}"], f"median {metric}, {label}")))
            for a, grid_vals in hm["median"].items():
                head = [f"{a}: {hm['y']} \\ {hm['x']}", *(_fmt(x) for x in hm["x_values"])]
                body = [[_fmt(yv), *row] for yv, row in zip(hm["y_values"], grid_vals, strict=True)]
                b.append(("table", (head, body)))
        elif i == 1:
            b.append(("p", "No heatmap: it needs two swept parameters with two values or more."))
    return b


def _md_cell(v: Any) -> str:
    return md_escape(v) if isinstance(v, str) else _fmt(v)


def _markdown(blocks: Sequence[Block]) -> str:
    out: list[str] = []
    for kind, value in blocks:
        if kind in ("h1", "h2", "h3"):
            out += ["#" * int(kind[1]) + " " + value, ""]
        elif kind == "list":
            out += [f"- {item}" for item in value] + [""]
        elif kind == "p":
            out += [value, ""]
        elif kind == "warn":
            out += [f"> **Warning.** {value}", ""]
        elif kind == "table":
            header, rows = value
            out.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
            out.append("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|")
            out += ["| " + " | ".join(_md_cell(v) for v in row) + " |" for row in rows]
            out.append("")
        elif kind == "figure":
            path, alt = value
            out += [f"![{md_escape(alt)}]({path})", ""]
    return "\n".join(out)


def _text(md: str) -> str:
    """A Markdown-escaped string as HTML text (it is already HTML-escaped by ``md_escape``)."""
    for ch in "\\|`*_[]":
        md = md.replace("\\" + ch, ch)
    return md


def _html(blocks: Sequence[Block], folder: Path) -> str:
    def cell(v: Any) -> str:
        return _text(md_escape(v)) if isinstance(v, str) else html.escape(_fmt(v))

    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\';'
        " img-src data:; style-src 'unsafe-inline'\">",
        "<title>Sweep report</title>",
        f"<style>{_CSS}</style></head><body>",
    ]
    for kind, value in blocks:
        if kind in ("h1", "h2", "h3"):
            parts.append(f"<{kind}>{_text(value)}</{kind}>")
        elif kind == "list":
            parts.append("<ul>" + "".join(f"<li>{_text(i)}</li>" for i in value) + "</ul>")
        elif kind == "p":
            parts.append(f"<p>{_text(value)}</p>")
        elif kind == "warn":
            parts.append(f'<p class="warn"><strong>Warning.</strong> {html.escape(value)}</p>')
        elif kind == "table":
            header, rows = value
            parts.append("<table><thead><tr>" + "".join(f"<th>{cell(h)}</th>" for h in header))
            parts.append("</tr></thead><tbody>")
            for row in rows:
                tds = "".join(
                    f"<td>{cell(v)}</td>" if isinstance(v, str) else f"<td class=n>{cell(v)}</td>"
                    for v in row
                )
                parts.append(f"<tr>{tds}</tr>")
            parts.append("</tbody></table>")
        elif kind == "figure":
            path, alt = value
            b64 = base64.b64encode((folder / path).read_bytes()).decode("ascii")
            parts.append(
                f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}">'
                f"<figcaption>{html.escape(alt)}</figcaption></figure>"
            )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def render_sweep(summary: dict[str, Any], folder: str | Path) -> list[Path]:
    """Write the heatmaps, ``report.md`` and ``report.html`` of a sweep summary into ``folder``."""
    from sentencing_cli.report.figures import save, without_glyph_warnings

    folder = Path(folder)
    metric = summary["study"]["metrics"]["primary"]
    figures: dict[str, str] = {}
    written: list[Path] = []
    for i, (label, s) in enumerate(summary["subsets"].items(), start=1):
        if s["heatmap"]:
            with without_glyph_warnings():  # (a subset's label in any script)
                fig = heatmap_figure(s["heatmap"], metric, str(label))
                written += save(fig, folder / "figures", f"heatmap_{i}")
            figures[f"heatmap_{i}"] = f"figures/heatmap_{i}.png"
    blocks = _blocks(summary, figures)
    write_text(folder / "report.md", _markdown(blocks), force=True)
    write_text(folder / "report.html", _html(blocks, folder), force=True)
    return [*written, folder / "report.md", folder / "report.html"]
