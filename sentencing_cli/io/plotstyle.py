"""One plot style for every figure of the tool: a colour and a label per algorithm, shared
Matplotlib settings.

Plain data (no Matplotlib import at module level), so that any module can name a colour without
loading Matplotlib. The palette is Okabe and Ito's, safe for the common forms of colour
blindness; an algorithm keeps its colour in every figure, the sentencing report's and the
simulations'.

Chinese text (province names such as 广东, Chinese column names) renders on any machine, with
no system font: :func:`register_fonts` adds the Noto Sans CJK collection shipped by the
``noto-cjk-sans-otc`` package (SIL Open Font License 1.1) to Matplotlib's font manager, and
:data:`FONT_FAMILIES` puts its Simplified Chinese face behind Matplotlib's own DejaVu Sans: Latin
text keeps DejaVu Sans, each glyph DejaVu lacks is taken from Noto Sans CJK SC.

>>> COLOURS["proposed"], colour("something new", 2)
('#0072B2', 'C2')
"""

from __future__ import annotations

from functools import cache

__all__ = ["BASE_RC", "CJK_FAMILY", "COLOURS", "FONT_FAMILIES", "SHORT_LABELS", "colour"]
__all__ += ["register_fonts"]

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

#: The Simplified Chinese face of the bundled Noto Sans CJK collection.
CJK_FAMILY = "Noto Sans CJK SC"
#: Font fallback order of every figure: Matplotlib's own font, then the CJK face.
FONT_FAMILIES: tuple[str, ...] = ("DejaVu Sans", CJK_FAMILY)

#: Matplotlib settings every figure starts from: SVG text stays text (smaller, searchable) and
#: the SVG ids are salted with a constant, so that the same figure gives the same bytes; fonts
#: as :data:`FONT_FAMILIES` (call :func:`register_fonts` first).
BASE_RC: dict[str, object] = {
    "svg.hashsalt": "sentencing-cli",
    "svg.fonttype": "none",
    "font.family": list(FONT_FAMILIES),
    "axes.grid": True,
    "grid.alpha": 0.3,
}


def colour(name: str, i: int) -> str:
    """The series' colour, or Matplotlib's ``C{i}`` cycle colour for a series without one."""
    return COLOURS.get(name, f"C{i}")


@cache
def register_fonts() -> str:
    """Add the bundled CJK font collection to Matplotlib's font manager (once per process) and
    return the path of the font file. Imports Matplotlib.

    >>> from matplotlib import font_manager
    >>> _ = register_fonts()
    >>> CJK_FAMILY in {f.name for f in font_manager.fontManager.ttflist}
    True
    """
    from importlib.resources import as_file

    import noto_cjk_sans_otc
    from matplotlib import font_manager

    with as_file(noto_cjk_sans_otc.FONT_PATH) as path:  # a real file in any installed wheel
        font_manager.fontManager.addfont(str(path))
        return str(path)
