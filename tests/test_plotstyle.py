"""The plot style: Chinese labels render with the bundled font, with no glyph warning."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from sentencing_cli.io.plotstyle import BASE_RC, CJK_FAMILY, register_fonts


def test_chinese_labels_render_without_glyph_warnings(tmp_path: Path) -> None:
    """Without the CJK fallback Matplotlib warns 'Glyph ... missing from font(s) DejaVu Sans'
    for every Chinese character it draws (and draws an empty box)."""
    import matplotlib.pyplot as plt

    from sentencing_cli.report.figures import save  # registers the font

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with plt.rc_context(BASE_RC):
            fig, ax = plt.subplots()
            ax.bar(["广东", "河南", "黑龙江"], [1, 2, 3])
            ax.set_title("各省 criterion 判决日期")
        save(fig, tmp_path, "zh")
    assert (tmp_path / "zh.png").stat().st_size > 0


def test_the_cjk_face_is_registered_and_covers_simplified_chinese() -> None:
    from matplotlib import font_manager
    from matplotlib.ft2font import FT2Font

    register_fonts()
    entry = next(f for f in font_manager.fontManager.ttflist if f.name == CJK_FAMILY)
    font = FT2Font(entry.fname, face_index=getattr(entry.fname, "face_index", 2))
    assert font.family_name == CJK_FAMILY
    assert all(font.get_char_index(ord(c)) > 0 for c in "广东黑龙江内蒙古判决日期刑期")


def test_without_the_fallback_matplotlib_would_warn(tmp_path: Path) -> None:
    """The control: the same title with DejaVu Sans alone does warn (so the test above can fail)."""
    import matplotlib.pyplot as plt

    with plt.rc_context({**BASE_RC, "font.family": ["DejaVu Sans"]}):
        fig, ax = plt.subplots()
        ax.set_title("广东")
        with pytest.warns(UserWarning, match="missing from font"):
            fig.savefig(tmp_path / "x.png")
    plt.close(fig)
