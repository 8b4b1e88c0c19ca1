"""One plot style for every figure of the tool: a colour and a label per algorithm, shared
Matplotlib settings.

Plain data (no Matplotlib import), so that any module can name a colour without loading
Matplotlib. The palette is Okabe and Ito's, safe for the common forms of colour blindness; an
algorithm keeps its colour in every figure, the sentencing report's and the simulations'.

>>> COLOURS["proposed"], colour("something new", 2)
('#0072B2', 'C2')
"""

from __future__ import annotations

__all__ = ["BASE_RC", "COLOURS", "SHORT_LABELS", "colour"]

#: One colour per series, stable across every figure (Okabe-Ito palette).
COLOURS: dict[str, str] = {
    "proposed": "#0072B2",
    "classical": "#D55E00",
    "oracle": "#009E73",
    "nlms": "#CC79A7",
    "adagrad": "#E69F00",
    "rls": "#56B4E9",
    "mean": "#999999",
    "median": "#000000",
    "group_median": "#8C564B",
    "hindsight_ols": "#F0E442",
}

#: Short legend labels of the paper's two rules.
SHORT_LABELS: dict[str, str] = {"proposed": "proposed SG", "classical": "classical SG"}

#: Matplotlib settings every figure starts from: SVG text stays text (smaller, searchable) and
#: the SVG ids are salted with a constant, so that the same figure gives the same bytes.
BASE_RC: dict[str, object] = {
    "svg.hashsalt": "sentencing-cli",
    "svg.fonttype": "none",
    "axes.grid": True,
    "grid.alpha": 0.3,
}


def colour(name: str, i: int) -> str:
    """The series' colour, or Matplotlib's ``C{i}`` cycle colour for a series without one."""
    return COLOURS.get(name, f"C{i}")
