"""Report figures (matplotlib, Agg backend), each saved as PNG and SVG, byte-deterministic.

Each function takes already-computed numbers (rendering is kept apart from computing, see
:mod:`sentencing_cli.report.render`) and returns a matplotlib ``Figure``; :func:`save` writes it.

* :func:`running_criterion_figure`: ``(1/k) sum_{i<=k} |y_i - y_hat_i| / y_i`` against ``k``
  for each algorithm, like Figure 1 ("Comparison of prediction accuracy") of Liu, Zheng, Liu
  and Guo, Section 4.1;
* :func:`grouped_bar_figure`: the criterion by year or by tier;
* :func:`coefficients_figure`: the final coefficients by feature name;
* :func:`predicted_actual_figure`: predicted against actual, hexbin, for two series;
* :func:`error_distribution_figure`: the distribution of ``y_hat - y`` of each series.

Determinism: SVG ids come from a fixed hash salt, and neither file carries a date or the
software version, so the same numbers give the same bytes.

>>> import numpy as np
>>> fig = running_criterion_figure({"proposed": (np.array([1, 2]), np.array([0.5, 0.4]))})
>>> fig.axes[0].get_xlabel()
'k (cases scored, in replay order)'
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from sentencing_cli.io.plotstyle import BASE_RC, register_fonts
from sentencing_cli.io.plotstyle import colour as _colour

__all__ = [
    "coefficients_figure",
    "error_distribution_figure",
    "grouped_bar_figure",
    "predicted_actual_figure",
    "running_criterion_figure",
    "save",
    "without_glyph_warnings",
]

_STYLE = {
    **BASE_RC,
    "font.size": 10,
    "axes.spines.top": False,
    "axes.spines.right": False,
}
plt.rcParams["svg.hashsalt"] = BASE_RC["svg.hashsalt"]
register_fonts()


#: Legend labels with the step sizes as mathematics (matplotlib mathtext).
LABELS: dict[str, str] = {
    "proposed": r"proposed SG  $\mu\,/\,(r_k^{\beta_1}\log^{\beta_2} r_k + |\nabla f|^2)$",
    "classical": r"classical SG  $\mu\,/\,r_k$",
    "oracle": "oracle (ground-truth mean)",
}
#: The paper's criterion, as an axis label.
CRITERION_LABEL = r"criterion $\frac{1}{T}\sum_k |y_k - \hat y_k|\,/\,y_k$"
#: Features drawn in the coefficient chart; the rest are summarised in a note.
TOP_COEFFICIENTS = 25


def _label(name: str) -> str:
    return LABELS.get(name, name)


def running_criterion_figure(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str | None = None
) -> Figure:
    """The running criterion against ``k``, one line per algorithm (the paper's Figure 1).

    Args:
        curves: algorithm -> ``(k, value)`` arrays from
            :class:`~sentencing_cli.report.metrics.RunningCurve`.
    """
    many = len(curves) > 3  # the league's curves: the legend goes beside the axes, not on them
    with plt.rc_context(_STYLE):
        fig, ax = plt.subplots(figsize=(9.0, 4.2) if many else (7.0, 4.2), dpi=100)
        top = 0.0
        for i, (name, (k, v)) in enumerate(curves.items()):
            ax.plot(k, v, color=_colour(name, i), lw=1.6, label=_label(name))
            if len(v):
                # Scale to the settled part of the curves: the first cases, predicted from
                # theta_0 = 0, have errors near 100% and would flatten everything else.
                top = max(top, float(np.max(v[len(v) // 20 :])))
        if top > 0:
            ax.set_ylim(0, top * 1.15)
        if not any(len(v) for _, v in curves.values()):
            _no_data(ax)
        ax.set_xlabel("k (cases scored, in replay order)")
        ax.set_ylabel(r"$\frac{1}{k}\sum_{i \leq k} |y_i - \hat y_i|\,/\,y_i$")
        ax.set_title(title or "Running prediction criterion, case by case")
        if many:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
            fig.subplots_adjust(left=0.09, right=0.66, bottom=0.12, top=0.92)
        else:
            ax.legend(loc="lower right", frameon=False)
            fig.subplots_adjust(left=0.11, right=0.98, bottom=0.12, top=0.92)
    return fig


def _no_data(ax: Any, text: str = "no scored cases") -> None:
    """Say so on an empty plot, instead of leaving empty axes."""
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center")


def grouped_bar_figure(
    groups: Sequence[str],
    values: Mapping[str, Sequence[float | None]],
    *,
    xlabel: str,
    ylabel: str = CRITERION_LABEL,
    title: str,
) -> Figure:
    """Side-by-side bars: one group per x position, one bar per algorithm (None = no bar)."""
    with plt.rc_context(_STYLE):
        fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=100)
        x = np.arange(len(groups))
        width = 0.8 / max(1, len(values))
        for i, (name, vals) in enumerate(values.items()):
            heights = np.array([np.nan if v is None else v for v in vals], dtype=float)
            ax.bar(
                x + (i - (len(values) - 1) / 2) * width,
                heights,
                width,
                color=_colour(name, i),
                label=_label(name),
            )
        ax.set_xticks(x, [str(g) for g in groups])
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        # headroom above the tallest bar, so that the legend never covers a bar
        heights = np.array(
            [np.nan if v is None else v for vs in values.values() for v in vs], float
        )
        finite = heights[np.isfinite(heights)]
        if finite.size:
            ax.set_ylim(0.0, 1.3 * float(finite.max()))
        else:
            _no_data(ax)
        ax.legend(frameon=False, ncol=min(2, max(1, len(values))), loc="upper center", fontsize=8)
        fig.subplots_adjust(left=0.11, right=0.98, bottom=0.13, top=0.91)
    return fig


def chart_features(
    coefficients: Mapping[str, Mapping[str, float]],
    theta0: float = 0.0,
    top: int = TOP_COEFFICIENTS,
) -> tuple[list[str], int, list[str]]:
    """The features the coefficient chart draws: ``(drawn, n_rest, never)``.

    A feature whose coefficient is still ``theta0`` in every algorithm never occurred in a case
    learned from (its gradient was always 0): it is left out (``never``). The others are sorted by
    the largest absolute coefficient over the algorithms, largest first; the ``top`` largest are
    drawn and the ``n_rest`` others summarised.

    >>> coefs = {"proposed": {"a": 0.5, "b": -2.0, "c": 0.0, "d": 1.0}}
    >>> chart_features(coefs, 0.0, top=2)
    (['b', 'd'], 1, ['c'])
    """
    names = list(next(iter(coefficients.values()))) if coefficients else []
    never = [n for n in names if all(c[n] == theta0 for c in coefficients.values())]
    seen = [n for n in names if n not in never]
    size = {n: max(abs(c[n]) for c in coefficients.values()) for n in seen}
    ranked = sorted(seen, key=lambda n: (-size[n], seen.index(n)))
    return ranked[:top], max(0, len(ranked) - top), never


def coefficients_figure(
    coefficients: Mapping[str, Mapping[str, float]],
    theta0: float = 0.0,
    top: int = TOP_COEFFICIENTS,
) -> Figure:
    """Final coefficients by feature name, one bar per algorithm (horizontal bars): the ``top``
    largest in absolute value, largest on top, the rest summarised below the axis; features
    that never occurred (coefficient still ``theta0``) left out (:func:`chart_features`).

    Args:
        coefficients: algorithm -> {feature name: coefficient}; every algorithm has the same
            names in the same order.
        theta0: the initial value of every coefficient.
        top: how many features to draw.
    """
    names, n_rest, never = chart_features(coefficients, theta0, top)
    with plt.rc_context(_STYLE):
        height = max(3.0, 0.22 * len(names) * max(1, len(coefficients)) ** 0.5 + 1.2)
        fig, ax = plt.subplots(figsize=(7.0, height), dpi=100)
        y = np.arange(len(names))
        h = 0.8 / max(1, len(coefficients))
        for i, (alg, coefs) in enumerate(coefficients.items()):
            ax.barh(
                y + (i - (len(coefficients) - 1) / 2) * h,
                [coefs[n] for n in names],
                h,
                color=_colour(alg, i),
                label=_label(alg),
            )
        ax.set_yticks(y, names, fontsize=7)
        if names:
            ax.set_ylim(len(names) - 0.5, -0.5)  # first feature on top, no empty margins
        else:
            _no_data(ax, "no feature occurred in a case learned from")
        ax.axvline(0, color="0.3", lw=0.8)
        notes = []
        if n_rest:
            notes.append(f"{n_rest} smaller coefficient{'s' if n_rest != 1 else ''} not drawn")
        if never:
            notes.append(
                f"{len(never)} feature{'s' if len(never) != 1 else ''} never occurred (left out)"
            )
        note = ("\n" + "; ".join(notes)) if notes else ""
        ax.set_xlabel(f"coefficient (months per unit of the feature){note}", fontsize=8)
        ax.set_title(
            f"Final coefficients: the {len(names)} largest" if n_rest else "Final coefficients"
        )
        ax.legend(frameon=False, loc="lower right", fontsize=7)
        # fixed margins (tight_layout would draw the whole figure once more): room for the
        # longest feature name at 7 pt, about 4.2 pt per character
        left = min(0.6, (max((len(n) for n in names), default=4) * 4.2 + 12) / (72 * 7.0))
        fig.subplots_adjust(left=left, right=0.98, bottom=0.75 / height, top=1 - 0.4 / height)
    return fig


@contextlib.contextmanager
def without_glyph_warnings() -> Iterator[None]:
    """Silence Matplotlib's "Glyph N missing from font" warnings inside the block.

    A label in a script no bundled font has (Thai, say; Chinese has the CJK font) is drawn as
    boxes; the report's tables carry the names, so no Python warning reaches the terminal for
    it. Matplotlib warns wherever text is laid out, measuring included (a builder sizing its
    margins to its labels), not only when the file is written: wrap the whole of a figure's
    drawing, from its builder to :func:`save` (as :meth:`FigureJob.draw
    <sentencing_cli.report.figure_pool.FigureJob.draw>` does). Only warnings change, never a
    pixel.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Glyph \d+ .* missing from font")
        yield


def save(fig: Figure, folder: str | Path, stem: str) -> list[Path]:
    """Write ``<stem>.png`` and ``<stem>.svg`` into ``folder`` (without dates or versions) and
    close the figure; return the two paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    png, svg = folder / f"{stem}.png", folder / f"{stem}.svg"
    with plt.rc_context({"svg.hashsalt": "sentencing-cli"}), without_glyph_warnings():
        fig.savefig(png, format="png", metadata={"Software": None})
        fig.savefig(svg, format="svg", metadata={"Date": None, "Creator": None})
    plt.close(fig)
    return [png, svg]


def hexbin_centres(
    extent: tuple[float, float, float, float], gridsize: int
) -> tuple[np.ndarray, np.ndarray]:
    """The centres of ``Axes.hexbin``'s hexagons for ``extent`` and ``gridsize`` (linear axes), in
    its order: the first lattice ``(i sx, j sy)``, then the second, offset by half a hexagon (the
    offsets matplotlib computes)."""
    from sentencing_cli.report._sums import hexbin_grid

    xmin, ymin, sx, sy, nx1, ny1, nx2, ny2 = hexbin_grid(extent, gridsize)
    offsets = np.zeros((nx1 * ny1 + nx2 * ny2, 2), float)
    offsets[: nx1 * ny1, 0] = np.repeat(np.arange(nx1), ny1)
    offsets[: nx1 * ny1, 1] = np.tile(np.arange(ny1), nx1)
    offsets[nx1 * ny1 :, 0] = np.repeat(np.arange(nx2) + 0.5, ny2)
    offsets[nx1 * ny1 :, 1] = np.tile(np.arange(ny2), nx2) + 0.5
    offsets[:, 0] *= sx
    offsets[:, 1] *= sy
    offsets[:, 0] += xmin
    offsets[:, 1] += ymin
    return offsets[:, 0], offsets[:, 1]


def predicted_actual_figure(
    hexbins: Mapping[str, np.ndarray],
    extent: tuple[float, float],
    gridsize: int = 40,
    any_month: bool = True,
) -> Figure:
    """Predicted against actual months (hexbin, log counts), one panel per series.

    Args:
        hexbins: series -> the number of cases in each hexagon of the grid over ``extent``
            (:func:`sentencing_cli.report._sums.hexbin_counts`, actual on x, predicted on y).
        extent: ``(lo, hi)`` of both axes.
        gridsize: hexagons across.
        any_month: False: no case has a month term (the panels say so).

    Each panel is matplotlib's own ``hexbin`` of the counts, placed at the hexagons' centres
    (``C`` = the count, summed), so it draws what ``ax.hexbin`` of the cases would draw.

    >>> from sentencing_cli.report._sums import hexbin_counts, hexbin_grid
    >>> y, p = np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.5, 2.0])
    >>> fig = predicted_actual_figure(
    ...     {"a": hexbin_counts(y, p, hexbin_grid((0, 3, 0, 3), 40))}, (0.0, 3.0)
    ... )
    >>> fig.axes[0].get_xlabel(), fig.axes[0].collections[0].get_array().tolist()
    ('actual y (months)', [1.0, 1.0, 1.0])
    """
    lo, hi = extent
    cx, cy = hexbin_centres((lo, hi, lo, hi), gridsize)
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(1, max(1, len(hexbins)), figsize=(7.0, 3.6), dpi=100,
                                 squeeze=False)  # fmt: skip
        for ax, (name, counts) in zip(axes[0], hexbins.items(), strict=False):
            if any_month:
                at = np.flatnonzero(counts)
                ax.hexbin(cx[at], cy[at], C=counts[at].astype(float), reduce_C_function=np.sum,
                          gridsize=gridsize, extent=(lo, hi, lo, hi), bins="log", mincnt=1,
                          cmap="viridis")  # fmt: skip
            else:
                ax.text(0.5, 0.5, "no cases with a month term", ha="center", va="center",
                        transform=ax.transAxes)  # fmt: skip
            ax.plot([lo, hi], [lo, hi], color="0.3", lw=0.8)
            ax.set_xlim(lo, hi)
            ax.set_ylim(lo, hi)
            ax.set_title(name)
            ax.set_xlabel("actual y (months)")
        axes[0][0].set_ylabel("predicted y_hat (months)")
        fig.subplots_adjust(left=0.1, right=0.98, bottom=0.14, top=0.9, wspace=0.25)
    return fig


def error_distribution_figure(
    counts: Mapping[str, np.ndarray], edges: np.ndarray, any_month: bool = True
) -> Figure:
    """Step histograms of the signed error ``y_hat - y`` (months), one line per series, over
    the middle 98% of all errors.

    Args:
        counts: series -> cases in each bin (errors outside the bins clipped into the end bins;
            :func:`sentencing_cli.report._sums.histogram_counts`).
        edges: the bins' edges (``len(counts[s]) + 1`` values).
        any_month: False: no case has a month term (the axes say so).

    Each line is matplotlib's own ``hist`` of the bins' left edges weighted by the counts.

    >>> fig = error_distribution_figure({"a": np.array([1, 0, 1])}, np.array([0.0, 1.0, 2.0, 3.0]))
    >>> fig.axes[0].get_xlabel()
    'y_hat - y (months)'
    """
    with plt.rc_context(_STYLE):
        fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=100)
        for i, (name, c) in enumerate(counts.items()):
            ax.hist(edges[:-1], bins=edges, weights=c, histtype="step", lw=1.3,
                    color=_colour(name, i), label=name)  # fmt: skip
        if not any_month:
            ax.text(0.5, 0.5, "no cases with a month term", ha="center", va="center",
                    transform=ax.transAxes)  # fmt: skip
        ax.axvline(0, color="0.3", lw=0.8)
        ax.set_xlabel("y_hat - y (months)")
        ax.set_ylabel("cases")
        ax.set_title("Distribution of errors (clipped to the middle 98%)")
        ax.legend(frameon=False, fontsize=8, ncol=2)
        fig.subplots_adjust(left=0.11, right=0.98, bottom=0.13, top=0.91)
    return fig
