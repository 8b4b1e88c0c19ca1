"""The statutory tiers of intentional injury (Criminal Law, Article 234) and their month bounds.

Source: ``docs/domain.md`` section 1. Article 234 has three tiers by consequence:

* ``minor``: minor injuries (轻伤) only: up to 3 years, detention (1-6 months) or surveillance;
  month bounds ``[1, 36]``;
* ``serious``: a serious injury (重伤): 3 to 10 years, bounds ``[36, 120]``;
* ``grave``: a death, or a serious injury by especially cruel means causing severe disability
  (grades 1-6): 10 years or more, life or death; fixed-term imprisonment tops out at 15 years
  (Article 45), bounds ``[120, 180]``.

These bounds are the saturation limits ``L_k, U_k`` of Example 2 of the paper when the case table
gives none. A case with no recorded injury at all is put in the minor tier.

>>> tier_of([1, 0, 0], [0, 1, 1], [0, 0, 0], [None, 8, 5], [False, False, True]).tolist()
['minor', 'serious', 'grave']
>>> tier_bounds(["minor", "grave"])
(array([  1., 120.]), array([ 36., 180.]))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

TIERS: tuple[str, ...] = ("minor", "serious", "grave")
# Article 234 with Article 45 (15-year ceiling of fixed-term imprisonment); docs/domain.md, D1.
TIER_BOUNDS: dict[str, tuple[float, float]] = {
    "minor": (1.0, 36.0),
    "serious": (36.0, 120.0),
    "grave": (120.0, 180.0),
}
#: Tier names indexed by tier code (:func:`tier_codes`).
TIER_NAMES = np.array(TIERS, dtype=object)
_LOWER = np.array([TIER_BOUNDS[t][0] for t in TIERS])
_UPPER = np.array([TIER_BOUNDS[t][1] for t in TIERS])
# Disability grades 1 (most severe) to 6 count as severe disability (严重残疾).
SEVERE_DISABILITY_GRADE = 6


def tier_codes(
    victims_minor: Sequence[Any] | np.ndarray,
    victims_serious: Sequence[Any] | np.ndarray,
    victims_dead: Sequence[Any] | np.ndarray,
    disability_grade: Sequence[Any] | np.ndarray | None = None,
    cruel_means: Sequence[Any] | np.ndarray | None = None,
) -> np.ndarray:
    """The Article 234 tier of each case as an int8 code: the index into :data:`TIERS`
    (0 minor, 1 serious, 2 grave).

    Grave: any death, or a serious injury by cruel means with disability grade 1-6. Serious: any
    other serious injury. Minor: everything else (``victims_minor`` is accepted for symmetry).
    Missing disability grades (None/NaN) count as no disability.
    """
    del victims_minor  # the minor tier is the default; the count does not change the tier
    serious = np.asarray(victims_serious, dtype=float) > 0
    dead = np.asarray(victims_dead, dtype=float) > 0
    n = serious.shape[0]
    grade = np.full(n, np.nan) if disability_grade is None else _as_float(disability_grade)
    cruel = (
        np.zeros(n, dtype=bool)
        if cruel_means is None
        else np.nan_to_num(_as_float(cruel_means), nan=0.0) > 0
    )
    severe = np.nan_to_num(grade, nan=99.0) <= SEVERE_DISABILITY_GRADE
    codes = serious.astype(np.int8)  # 0 minor, 1 serious
    codes[dead | (serious & cruel & severe)] = 2  # grave
    return codes


def tier_of(
    victims_minor: Sequence[Any] | np.ndarray,
    victims_serious: Sequence[Any] | np.ndarray,
    victims_dead: Sequence[Any] | np.ndarray,
    disability_grade: Sequence[Any] | np.ndarray | None = None,
    cruel_means: Sequence[Any] | np.ndarray | None = None,
) -> np.ndarray:
    """The tier name of each case (object array of ``minor``, ``serious``, ``grave``)."""
    codes = tier_codes(victims_minor, victims_serious, victims_dead, disability_grade, cruel_means)
    return TIER_NAMES[codes]


def _as_float(values: Sequence[Any] | np.ndarray) -> np.ndarray:
    """Float array with None as NaN (numpy arrays of numbers pass through without a loop)."""
    if isinstance(values, np.ndarray) and values.dtype != object:
        return values.astype(np.float64)
    return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)


def tier_bounds(tiers: Sequence[str] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper month bounds ``(L, U)`` of each tier (names, or codes from
    :func:`tier_codes`), as float64 arrays."""
    if isinstance(tiers, np.ndarray) and tiers.dtype.kind in "iu":
        return _LOWER[tiers], _UPPER[tiers]
    t = np.asarray(tiers, dtype=object)
    lo = np.zeros(t.shape[0], dtype=np.float64)
    hi = np.zeros(t.shape[0], dtype=np.float64)
    for name, (a, b) in TIER_BOUNDS.items():
        hit = t == name
        lo[hit] = a
        hi[hit] = b
    return lo, hi
