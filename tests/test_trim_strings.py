"""``trimmed_strings``' shortcut (no copy when no string has anything to trim) against Arrow's
trim itself.

The expected values are Arrow's ``utf8_trim_whitespace`` with empty strings made null, called
here directly: what ``trimmed_strings`` computed for every array before the shortcut existed.
"""

from __future__ import annotations

import pyarrow as pa
import pyarrow.compute as pc
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sentencing_cli.data.coerce import _nothing_to_trim, trimmed_strings

# every kind of first or last character: printable ASCII, spaces and controls, and non-ASCII
# characters that are (no-break, ideographic, line separator) and are not (CJK, accents) spaces
CHARS = st.sampled_from(
    ["a", "Z", "0", "~", "!", " ", "\t", "\n", "\x0b", "\x1f", "\x7f", "\u00a0", "\u3000",
     "\u2028", "\u5211", "é", "-"]
)  # fmt: skip
CELLS = st.one_of(st.none(), st.text(CHARS, max_size=5))


def arrow_trim(arr: pa.Array) -> list[str | None]:
    s = pc.utf8_trim_whitespace(arr)
    return [None if v == "" else v for v in s.to_pylist()]


@settings(max_examples=300, deadline=None)
@given(
    cells=st.lists(CELLS, max_size=12),
    start=st.integers(0, 3),
    large=st.booleans(),
)
def test_trimmed_strings_equal_arrows_trim(
    cells: list[str | None], start: int, large: bool
) -> None:
    arr = pa.array(["pad"] * 3 + cells, pa.large_string() if large else pa.string())
    arr = arr.slice(start)  # a slice: offsets that do not start at 0
    assert trimmed_strings(arr).to_pylist() == arrow_trim(arr)


@pytest.mark.parametrize(
    ("cells", "skip"),
    [
        (["a1", "b-2", None, "~!"], True),
        ([None, None], True),
        ([], True),
        (["a1", " b"], False),  # a leading space
        (["a1", "b\t"], False),  # a trailing tab
        (["a1", ""], False),  # an empty string becomes null
        (["a1", "\u3000b"], False),  # an ideographic space (its first byte is not ASCII)
        (["\u5211a"], False),  # not a space, but not ASCII either: left to Arrow
        (["a\x7f"], False),  # DEL is not printable
    ],
)
def test_the_shortcut_is_taken_only_when_nothing_can_change(
    cells: list[str | None], skip: bool
) -> None:
    arr = pa.array(cells, pa.string())
    assert _nothing_to_trim(arr) is skip
    if skip:  # the same array: no copy
        assert trimmed_strings(arr) is arr
