"""The duplicate check's candidate hashes (``KeyScan``): the batches' hashes, sorted per batch and
merged at the end, against ``np.unique`` with counts over all of them at once."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pyarrow as pa

from sentencing_cli.data.keys import KeyScan, hash_strings


def test_repeated_ids_within_and_across_batches_are_found() -> None:
    rng = np.random.default_rng(9)
    pool = [f"C{i:05d}" for i in range(300)] + ["x", "yy", "一二三"]
    batches = []
    for size in (0, 1, 57, 200, 3, 120):
        ids = [pool[int(i)] if rng.uniform() > 0.05 else None for i in rng.integers(0, 303, size)]
        batches.append(pa.array(ids, pa.string()))
    scan = KeyScan()
    rows = 0
    for ids in batches:
        dates = pa.array([dt.date(2020, 1, 1)] * len(ids), pa.date32())
        scan.add(ids, dates, np.arange(rows, rows + len(ids)))
        rows += len(ids)
    present = [v for b in batches for v in b.to_pylist() if v is not None]
    values, counts = np.unique(hash_strings(pa.array(present, pa.string())), return_counts=True)
    assert scan.duplicate_hashes().tolist() == values[counts > 1].tolist()
    # by hand: the ids seen more than once are exactly those whose hashes are returned
    repeated = sorted({v for v in present if present.count(v) > 1})
    assert len(scan.duplicate_hashes()) == len(repeated)
    assert scan.n_rows == rows


def test_no_repeated_id_no_candidate() -> None:
    scan = KeyScan()
    for start in (0, 40, 80):
        ids = pa.array([f"A{i}" for i in range(start, start + 40)])
        scan.add(ids, pa.array([dt.date(2021, 5, 1)] * 40, pa.date32()), np.arange(40))
    assert scan.duplicate_hashes().size == 0
    assert KeyScan().duplicate_hashes().size == 0
