"""Shared helpers of the data tests."""

from __future__ import annotations

from pathlib import Path

import pytest

HEADER = "case_id,judgment_date,sentence_months,victims_minor,victims_serious,province,surrender"


def write_csv(path: Path, rows: list[str], header: str = HEADER, bom: bool = False) -> Path:
    """Write a small CSV file (rows are already comma-joined)."""
    text = "\n".join([header, *rows]) + "\n"
    path.write_bytes(("\ufeff" if bom else "").encode() + text.encode("utf-8"))
    return path


@pytest.fixture
def good_rows() -> list[str]:
    return [
        "A1,2020-01-02,12,1,0,Henan,true",
        "A2,2020-01-01,40,0,1,Hebei,false",
        "A3,2020-01-02,,1,0,,0",
    ]
