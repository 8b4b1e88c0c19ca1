"""Figures of the report's bias and learning sections (see
:mod:`sentencing_cli.report.circumstances`), in the style of :mod:`sentencing_cli.report.figures`:
one colour per series (:mod:`sentencing_cli.io.plotstyle`), Chinese labels in the bundled CJK
font, PNG and SVG written by :func:`~sentencing_cli.report.figures.save`.

* :func:`bias_by_circumstance_figure`: per flag, the mean signed error of the cases with it
  (filled) and without it (open), with 95% intervals, per series;
* :func:`bias_by_group_figure`: the mean signed error per group, one panel per grouping;
* :func:`learning_by_group_figure`: the criterion of each group's last ``W`` scored cases against
  ``k``, one panel per group.

>>> fig = bias_by_group_figure(
...     {"tier": {"minor": {"a": {"n": 3, "bias": 0.5, "se": 0.1}}}},
...     ["a"],
...     [("tier", "tier")],
...     "months",
... )
>>> fig.axes[0].get_xlabel()
'mean signed error y_hat - y (months)'
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from sentencing_cli.report.circumstances import MIN_LEARNING_CASES, Z95
from sentencing_cli.report.figures import _STYLE, LABELS, plt
from sentencing_cli.report.figures import _colour as colour

__all__ = ["bias_by_circumstance_figure", "bias_by_group_figure", "learning_by_group_figure"]

#: Groups drawn per panel of the bias-by-group figure (the largest; the table has them all).
GROUPS_DRAWN = 15


def _label(name: str) -> str:
    return LABELS.get(name, _plain(name))


def _plain(text: object) -> str:
    """A data-derived string drawn as it is: a ``$`` would start Matplotlib's mathtext.

    >>> print(_plain("cost $5$"))
    cost \\$5\\$
    """
    return str(text).replace("$", r"\$")


def _fit_left(fig: Figure, axes: Sequence[Any], right: float) -> None:
    """Set the left margin to the widest y tick label, measured with the figure's renderer (so
    that long circumstance names and Chinese labels are never clipped)."""
    renderer = fig.canvas.get_renderer()
    width = max(
        (t.get_window_extent(renderer).width for ax in axes for t in ax.get_yticklabels()),
        default=0.0,
    )
    fig_w = fig.get_figwidth() * fig.dpi
    fig.subplots_adjust(left=min(0.6, (width + 14.0) / fig_w), right=right)


def _bar(v: dict[str, Any], mean: str, se: str) -> tuple[float, float]:
    m, s = v.get(mean), v.get(se)
    m = m if isinstance(m, float) and math.isfinite(m) else math.nan
    s = Z95 * s if isinstance(s, float) and math.isfinite(s) else 0.0
    return m, s


def bias_by_circumstance_figure(
    by_flag: Mapping[str, Mapping[str, dict[str, Any]]],
    words: Mapping[str, str],
    series: Sequence[str],
    unit: str,
) -> Figure:
    """One row per flag: for each series the mean ``y_hat - y`` of the cases with the flag
    (filled marker) and without it (open marker), each with a 95% interval.

    >>> fig = bias_by_circumstance_figure(
    ...     {
    ...         "f": {
    ...             "a": {
    ...                 "n_with": 2,
    ...                 "bias_with": 1.0,
    ...                 "se_with": 0.5,
    ...                 "n_without": 3,
    ...                 "bias_without": -1.0,
    ...                 "se_without": 0.2,
    ...             }
    ...         }
    ...     },
    ...     {"f": "f"},
    ...     ["a"],
    ...     "days",
    ... )
    >>> fig.axes[0].get_yticklabels()[0].get_text()
    'f (2 / 3)'
    """
    flags = list(by_flag)
    rows = max(1, len(flags))
    height = 1.9 + 0.42 * rows
    with plt.rc_context(_STYLE):
        fig, ax = plt.subplots(figsize=(9.0, height), dpi=100)
        y = np.arange(len(flags))[::-1].astype(float)
        step = 0.7 / max(1, len(series))
        for i, s in enumerate(series):
            off = (i - (len(series) - 1) / 2) * step
            c = colour(s, i)
            for j, f in enumerate(flags):
                v = by_flag[f].get(s, {})
                for key, filled in (("with", True), ("without", False)):
                    m, e = _bar(v, f"bias_{key}", f"se_{key}")
                    ax.errorbar(
                        m, y[j] + off + (0.06 if filled else -0.06), xerr=e, fmt="o",
                        ms=5, color=c, mfc=c if filled else "white", mec=c, lw=1.0, capsize=2,
                        label=(_label(s) if filled else None) if j == 0 else None,
                    )  # fmt: skip
        first = by_flag[flags[0]] if flags else {}
        ticks = []
        for f in flags:
            v = next(iter(by_flag[f].values()), {}) if by_flag[f] else {}
            ticks.append(
                f"{_plain(words.get(f, f))} ({v.get('n_with', 0):,} / {v.get('n_without', 0):,})"
            )
        ax.set_yticks(y, ticks)
        ax.axvline(0.0, color="0.3", lw=0.8)
        ax.set_xlabel(f"mean signed error y_hat - y ({unit})")
        ax.set_title(
            "Bias by circumstance: filled = cases with it, open = without (95% intervals)",
            fontsize=10,
        )
        ax.set_ylabel("circumstance (cases with / without it)")
        if first:
            fig.legend(loc="lower center", ncol=min(3, len(series)), frameon=False, fontsize=8)
        else:
            ax.text(0.5, 0.5, "no flags", transform=ax.transAxes, ha="center", va="center")
        fig.subplots_adjust(bottom=1.2 / height, top=1 - 0.45 / height)
        _fit_left(fig, [ax], right=0.97)
    return fig


def bias_by_group_figure(
    by_group: Mapping[str, Mapping[str, Mapping[str, dict[str, Any]]]],
    series: Sequence[str],
    groupings: Sequence[tuple[str, str]],
    unit: str,
) -> Figure:
    """One panel per grouping (tier, province, a generic table's columns): the mean
    ``y_hat - y`` of each group (its :data:`GROUPS_DRAWN` largest) per series, 95% intervals."""
    panels = [(g, label) for g, label in groupings if by_group.get(g)]
    if not panels:
        panels = [("", "group")]
    keys_of = {}
    for g, _ in panels:
        keys = list(by_group.get(g, {}))
        if len(keys) > GROUPS_DRAWN:  # the largest, in the report's order
            size = {k: next(iter(by_group[g][k].values()), {}).get("n", 0) for k in keys}
            top = set(sorted(keys, key=lambda k: (-size[k], str(k)))[:GROUPS_DRAWN])
            keys = [k for k in keys if k in top]
        keys_of[g] = keys
    rows = sum(max(1, len(k)) for k in keys_of.values())
    height = 1.6 + 0.32 * rows + 0.6 * len(panels)
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(
            len(panels), 1, figsize=(9.0, height), dpi=100, squeeze=False,
            gridspec_kw={"height_ratios": [max(1, len(keys_of[g])) for g, _ in panels]},
        )  # fmt: skip
        for ax, (g, label) in zip(axes[:, 0], panels, strict=True):
            keys = keys_of[g]
            y = np.arange(len(keys))[::-1].astype(float)
            step = 0.7 / max(1, len(series))
            for i, s in enumerate(series):
                off = (i - (len(series) - 1) / 2) * step
                c = colour(s, i)
                for j, k in enumerate(keys):
                    m, e = _bar(by_group[g][k].get(s, {}), "bias", "se")
                    ax.errorbar(m, y[j] + off, xerr=e, fmt="o", ms=4, color=c, lw=1.0,
                                capsize=2, label=_label(s) if j == 0 else None)  # fmt: skip
            counts = [next(iter(by_group[g][k].values()), {}).get("n", 0) for k in keys]
            ticks = [f"{_plain(k)} ({c:,})" for k, c in zip(keys, counts, strict=True)]
            ax.set_yticks(y, ticks)
            ax.axvline(0.0, color="0.3", lw=0.8)
            more = len(by_group.get(g, {})) - len(keys)
            ax.set_title(
                f"by {_plain(label)}" + (f" (the {len(keys)} largest; {more} more in the table)"
                                 if more > 0 else ""), fontsize=10, loc="left",
            )  # fmt: skip
            if not keys:
                ax.text(0.5, 0.5, "no groups", transform=ax.transAxes, ha="center")
        axes[-1, 0].set_xlabel(f"mean signed error y_hat - y ({unit})")
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="lower center",
                   ncol=min(3, len(series)), frameon=False, fontsize=8)  # fmt: skip
        fig.suptitle("Bias by group (cases with a target value; 95% intervals)", fontsize=10)
        bottom, top = 1.25 / height, 1 - 0.6 / height
        gap = 0.75  # inches between panels (a title and tick labels)
        axes_h = (height * (top - bottom) - gap * (len(panels) - 1)) / len(panels)
        fig.subplots_adjust(bottom=bottom, top=top, hspace=gap / max(axes_h, 0.3))
        _fit_left(fig, list(axes[:, 0]), right=0.97)
    return fig


def learning_by_group_figure(
    learning: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]],
    windows: Mapping[str, int],
    sizes: Mapping[str, int],
    series: Sequence[str],
    label: str,
) -> Figure:
    """One panel per group: the criterion of the group's last ``W`` scored cases
    (``(1/W) sum |y - y_hat| / y``) against ``k``, one line per series; ``W`` in the title.

    >>> fig = learning_by_group_figure(
    ...     {"g": {"a": (np.array([3, 4]), np.array([0.5, 0.4]))}},
    ...     {"g": 2},
    ...     {"g": 4},
    ...     ["a"],
    ...     "tier",
    ... )
    >>> fig.axes[0].get_title()
    'g: 4 scored cases, window W = 2'
    """
    keys = list(sizes)
    n = max(1, len(keys))
    cols = n if n <= 3 else 2 if n == 4 else 3
    nrows = math.ceil(n / cols)
    xmax = max((float(c[0].max()) for per in learning.values() for c in per.values()
                if c[0].size), default=1.0)  # fmt: skip
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(nrows, cols, figsize=(3.4 * cols + 1.4, 2.6 * nrows + 1.1),
                                 dpi=100, squeeze=False)  # fmt: skip
        handles: dict[str, Any] = {}
        for idx, ax in enumerate(axes.flat):
            if idx >= len(keys):
                ax.set_visible(False)
                continue
            key = keys[idx]
            curves = learning.get(key)
            if not curves:
                text = f"fewer than {MIN_LEARNING_CASES} scored cases"
                ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center")
                ax.set_title(f"{_plain(key)}: {sizes[key]:,} scored cases", fontsize=9)
                continue
            top = 0.0
            for i, s in enumerate(series):
                k, v = curves[s]
                (line,) = ax.plot(k, v, color=colour(s, i), lw=1.3, label=_label(s))
                handles.setdefault(s, line)
                if v.size:
                    top = max(top, float(np.nanmax(v)))
            if top > 0:
                ax.set_ylim(0.0, top * 1.1)
            ax.set_xlim(0.0, xmax * 1.02)
            ax.set_xlabel("k (case, in replay order)", fontsize=9)
            ax.set_title(f"{_plain(key)}: {sizes[key]:,} scored cases, window W = {windows[key]:,}",
                         fontsize=9)  # fmt: skip
        for ax in axes[:, 0]:
            ax.set_ylabel(r"$\frac{1}{W}\sum |y - \hat y|\,/\,y$")
        fig.legend(list(handles.values()), [_label(s) for s in handles], loc="lower center",
                   ncol=max(1, len(handles)), frameon=False, fontsize=8)  # fmt: skip
        title = f"Learning per {_plain(label)}: the criterion of each group's last W scored cases"
        fig.suptitle(title, fontsize=10)
        h = 2.6 * nrows + 1.1
        w = 3.4 * cols + 1.4
        fig.subplots_adjust(left=0.9 / w, right=1 - 0.2 / w, bottom=1.0 / h,
                            top=1 - 0.55 / h, hspace=0.6, wspace=0.3)  # fmt: skip
    return fig
