"""Figures of the simulations: rendering only, the numbers come from :mod:`~.simulate`.

Each function takes per-algorithm curves, shape ``(seeds, n)``, and returns a matplotlib figure;
:func:`render` turns a figure into deterministic PNG and SVG bytes (Agg backend, fixed SVG hash
salt, no date or software stamp), so the same run gives byte-identical files. With more than one
seed a curve is drawn as its mean with a shaded 5-95 % band. Long curves are thinned to at most
:data:`MAX_POINTS` points per line for drawing only.

>>> import numpy as np
>>> curves = {"proposed": np.ones((1, 10)), "classical": np.full((1, 10), 2.0)}
>>> files = render(regret_figure(curves))
>>> sorted(files), files["png"][:4]
(['png', 'svg'], b'\\x89PNG')
"""

from __future__ import annotations

import io
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import ticker
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from sentencing_cli.io.plotstyle import BASE_RC, COLOURS, SHORT_LABELS, register_fonts
from sentencing_cli.simulate.diagnostics import band

__all__ = [
    "MAX_POINTS",
    "panel_figure",
    "regret_figure",
    "render",
    "series_figure",
    "tracking_figure",
]

MAX_POINTS = 4000
# no mathtext tick labels (slow to lay out)
_RC = {**BASE_RC, "font.size": 9, "axes.formatter.use_mathtext": False}
register_fonts()

Curves = dict[str, np.ndarray]


def _thin(n: int) -> np.ndarray:
    step = max(1, -(-n // MAX_POINTS))
    idx = np.arange(0, n, step)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def _draw(ax: Axes, x: np.ndarray, curves: Curves) -> None:
    for alg, values in curves.items():
        values = np.atleast_2d(values)
        idx = _thin(values.shape[1])
        color = COLOURS.get(alg)
        if values.shape[0] == 1:
            ax.plot(x[idx], values[0, idx], color=color, lw=1.2, label=SHORT_LABELS.get(alg, alg))
            continue
        b = band(values[:, idx])
        ax.plot(
            x[idx], b["mean"], color=color, lw=1.2, label=f"{SHORT_LABELS.get(alg, alg)} (mean)"
        )
        ax.fill_between(x[idx], b["q05"], b["q95"], color=color, alpha=0.2, lw=0)


def _figure(size: tuple[float, float] = (5.0, 3.4)) -> tuple[Figure, Axes]:
    with plt.rc_context(_RC):
        # constrained layout: axis labels, tick labels and titles are never cut at the edges
        fig = Figure(figsize=size, layout="constrained")
        ax = fig.add_subplot()
    return fig, ax


def _seed_note(curves: Curves) -> str:
    """A second title line for Monte Carlo runs (a long one-line title would be cut)."""
    seeds = max(np.atleast_2d(v).shape[0] for v in curves.values())
    return "" if seeds == 1 else f"\n{seeds} seeds: mean and 5-95 % band"


def regret_figure(curves: Curves, title: str = "Average regret") -> Figure:
    """The paper's Figure 2: ``(1/k) sum_{i<=k} (f(phi_i, theta*) - f(phi_i, theta_i))^2``."""
    return series_figure(curves, title=title, ylabel="average regret", logy=False)


def tracking_figure(curves: Curves, target: float) -> Figure:
    """The paper's Figure 3: ``y_{k+1}`` against the target ``y*``, both algorithms."""
    fig, ax = _figure()
    n = np.atleast_2d(next(iter(curves.values()))).shape[1]
    x = np.arange(1, n + 1)
    with plt.rc_context(_RC):
        _draw(ax, x, curves)
        ax.axhline(target, color="black", ls="--", lw=1.0, label=f"target y* = {target:g}")
        ax.set_xlabel("k")
        ax.set_ylabel("$y_{k}$")
        ax.set_title("Control performance" + _seed_note(curves))
        ax.legend(loc="best", fontsize=8)
    return fig


def series_figure(
    curves: Curves, *, title: str, ylabel: str, logy: bool = False, logx: bool = False
) -> Figure:
    """One quantity against ``k`` (or ``n``), both algorithms on one axis."""
    fig, ax = _figure()
    n = np.atleast_2d(next(iter(curves.values()))).shape[1]
    x = np.arange(1, n + 1)
    with plt.rc_context(_RC):
        _draw(ax, x, curves)
        _axes(ax, ylabel, logx, logy)
        ax.set_title(title + _seed_note(curves))
        ax.legend(loc="best", fontsize=8)
    return fig


def _log_minor_labels(axis: Any) -> ticker.Formatter:
    """Minor-tick labels of a log axis: ``2`` and ``5`` times a power of ten, but only while the
    axis spans less than two decades (otherwise the decades alone are labelled), so that an axis
    over 0.1-0.8 does not carry a single label."""

    def label(value: float, _: int) -> str:
        lo, hi = sorted(axis.get_view_interval())
        if value <= 0 or lo <= 0 or hi / lo >= 100:
            return ""
        mantissa = value / 10 ** np.floor(np.log10(value) + 1e-9)
        return f"{value:g}" if round(mantissa) in (2, 5) else ""

    return ticker.FuncFormatter(label)


def _axes(ax: Axes, ylabel: str, logx: bool, logy: bool) -> None:
    ax.set_xlabel("k")
    ax.set_ylabel(ylabel)
    plain = ticker.FuncFormatter(lambda v, _: f"{v:g}")  # 0.001, 10, 1000: no 10^x notation
    for on, axis, setter in ((logx, ax.xaxis, ax.set_xscale), (logy, ax.yaxis, ax.set_yscale)):
        if on:
            setter("log")
            axis.set_major_formatter(plain)
            axis.set_minor_formatter(_log_minor_labels(axis))


def panel_figure(
    panels: dict[str, tuple[np.ndarray, Curves]],
    *,
    title: str,
    ylabel: str,
    logy: bool = False,
    logx: bool = False,
) -> Figure:
    """One panel per example: ``{panel title: (x, curves)}`` in a grid of three columns."""
    count = len(panels)
    cols = min(3, count)
    rows = -(-count // cols)
    with plt.rc_context(_RC):
        fig = Figure(figsize=(4.0 * cols, 3.0 * rows), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False)
        for ax, (name, (x, curves)) in zip(axes.flat, panels.items(), strict=False):
            _draw(ax, np.asarray(x), curves)
            _axes(ax, ylabel, logx, logy)
            ax.set_title(name, fontsize=9)
        for ax in list(axes.flat)[count:]:
            ax.set_axis_off()
        first = next(iter(panels.values()))[1]
        axes.flat[0].legend(loc="best", fontsize=7)
        fig.suptitle(title + _seed_note(first).replace("\n", ", "))
    return fig


def render(fig: Figure) -> dict[str, bytes]:
    """``{"png": bytes, "svg": bytes}``, deterministic: no dates, no software stamp."""
    out: dict[str, bytes] = {}
    with plt.rc_context(_RC):
        for fmt, meta in (("png", {"Software": None}), ("svg", {"Date": None, "Creator": None})):
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=120, metadata=meta)
            out[fmt] = buf.getvalue()
    return out
