"""Shared fixtures, helpers and hypothesis settings for the test suite."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Deterministic, bounded property tests: CI machines are shared and noisy.
settings.register_profile(
    "ci",
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", max_examples=200, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

HEADER = "case_id,judgment_date,sentence_months,victims_minor,victims_serious,province,surrender"


def write_csv(path: Path, rows: list[str], header: str = HEADER, bom: bool = False) -> Path:
    """Write a small CSV file (rows are already comma-joined)."""
    text = "\n".join([header, *rows]) + "\n"
    path.write_bytes(("\ufeff" if bom else "").encode() + text.encode("utf-8"))
    return path


def write_lines(path: Path, lines: list[str], newline: str = "\n", encoding: str = "utf-8") -> Path:
    """A text file of ``lines`` (physical lines, as an editor numbers them) joined by
    ``newline``, also inside quoted cells, with one after the last."""
    path.write_bytes((newline.join(lines) + newline).encode(encoding))
    return path


@pytest.fixture
def good_rows() -> list[str]:
    return [
        "A1,2020-01-02,12,1,0,Henan,true",
        "A2,2020-01-01,40,0,1,Hebei,false",
        "A3,2020-01-02,,1,0,,0",
    ]
