"""Sizes of the data layer, as plain constants (importable without pyarrow, e.g. by the CLI).

>>> DEFAULT_BATCH_SIZE
65536
"""

from __future__ import annotations

#: Cases per record batch read, featurised and replayed at a time (memory against overhead).
DEFAULT_BATCH_SIZE = 65_536
