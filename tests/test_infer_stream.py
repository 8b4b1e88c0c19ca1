"""``sentencing init`` streams: the profile merged batch by batch equals the whole table's.

:func:`reference_profiles` is an independent whole-table reference: it reads the table in one
batch and profiles each whole column with Arrow and numpy (the rules of docs/tables.md and of
:class:`~sentencing_cli.data.infer.ColumnProfile`); the streaming :func:`infer_columns` is compared
with it on tables read in batches of a few rows, with the vocabulary limit made tiny (so that the
hash counting, the second pass that confirms repeated hashes and the recount of a column that
looked numeric are all exercised) and with a hash that collides on purpose. The spec lines of the
edge cases (a count of distinct values that only the whole table crosses, a duplicate id in the
last row, a column that turns out text in its last batch) are written out by hand.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from unittest import mock

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sentencing_cli.data import infer
from sentencing_cli.data.infer import FEW, ColumnProfile, infer_columns, starter_spec
from sentencing_cli.data.readers import raw_batches

BOOL_WORDS = infer._bool_words()


# ------------------------------------------------------------------------------ the reference
def _ref_numeric(
    name: str, v: np.ndarray, *, integer: bool | None, n_rows: int, keys: bool
) -> ColumnProfile:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return ColumnProfile(name, "empty", 0, 0)
    values = np.unique(v)
    all_whole = bool(np.all(v == np.floor(v)))
    whole = all_whole if integer is None else integer
    if values.size <= 2 and set(values.tolist()) <= {0.0, 1.0}:
        kind = "boolean"
    else:
        kind = "integer" if whole else "number"
    # (only whole numbers can be the id: the keys of fractional ones are not kept)
    unique = keys and all_whole and v.size == n_rows and values.size == v.size
    return ColumnProfile(
        name, kind, int(v.size), min(int(values.size), FEW), float(v.min()), float(v.max()), unique
    )


def _ref_profile(name: str, arr: pa.Array, n_rows: int) -> ColumnProfile:
    t = arr.type
    if pa.types.is_nested(t):
        return ColumnProfile(name, "unusable", 0, 0, note=f"nested column ({t}): not usable")
    if pa.types.is_boolean(t):
        valid = [x for x in arr.to_pylist() if x is not None]
        return ColumnProfile(name, "boolean", len(valid), len(set(valid)))
    if pa.types.is_date(t) or pa.types.is_timestamp(t):
        valid = pc.drop_null(arr)
        return ColumnProfile(name, "date", len(valid), min(len(pc.unique(valid)), FEW))
    past_2_53 = pa.types.is_integer(t) and any(
        abs(x) > 2**53 for x in pc.drop_null(arr).to_pylist()
    )
    if (pa.types.is_integer(t) or pa.types.is_floating(t)) and not past_2_53:
        v = pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False)
        integer = pa.types.is_integer(t)
        return _ref_numeric(name, v, integer=integer, n_rows=n_rows, keys=integer)
    # text, and integers past 2**53 (float64 would round them: the reader reads them as text)
    trimmed = pc.utf8_trim_whitespace(pc.cast(arr, pa.string()))
    cells = [c for c in trimmed.to_pylist() if c]  # (empty and blank cells dropped)
    n = len(cells)
    if n == 0:
        return ColumnProfile(name, "empty", 0, 0)
    values = set(cells)
    lowered = {c.lower() for c in values}
    if len(values) <= 12 and lowered <= BOOL_WORDS and not lowered <= {"0", "1"}:
        return ColumnProfile(name, "boolean", n, len(values))
    s = pa.array(cells, pa.string())
    try:
        f = pc.cast(s, pa.float64()).to_numpy(zero_copy_only=False)
    except pa.ArrowInvalid:
        f = None
    finite = np.zeros(0) if f is None else f[np.isfinite(f)]
    huge = finite.size > 0 and np.all(finite == np.floor(finite)) and np.abs(finite).max() >= 2**53
    if f is not None and not np.isnan(f).any() and not huge:
        p = _ref_numeric(name, f, integer=None, n_rows=n_rows, keys=True)
        kind = p.type
        if kind == "boolean" and not (len(values) <= 12 and lowered <= BOOL_WORDS):
            kind = "integer"  # 0/1 spelled 0.0, -0...: not in the reader's boolean vocabulary
        return ColumnProfile(name, kind, n, p.distinct, p.minimum, p.maximum, p.unique)
    # a date as the reader spells one: year-month-day with - / . or 年月日, one- or two-digit
    # month and day, rewritten as ISO; then Arrow's own parse of YYYY-MM-DD (which lets a
    # 2021-02-30 through, as the profile does: the reader names that cell's row)
    ymd = r"([0-9]{4})\s*[-/.年]\s*([0-9]{1,2})\s*[-/.月]\s*([0-9]{1,2})\s*日?"
    spelled = [re.fullmatch(ymd, c) for c in cells]
    iso_cells = [
        f"{m[1]}-{int(m[2]):02d}-{int(m[3]):02d}" if m else c
        for m, c in zip(spelled, cells, strict=True)
    ]
    parsed = pc.strptime(pa.array(iso_cells), format="%Y-%m-%d", unit="s", error_is_null=True)
    if parsed.null_count == 0 and all(spelled):
        return ColumnProfile(name, "date", n, min(len(values), FEW))
    unique = n == n_rows and len(values) == n
    return ColumnProfile(name, "string", n, len(values), unique=unique)


def reference_profiles(path: Path) -> tuple[list[ColumnProfile], int]:
    """Every column profiled whole (the table's batches concatenated, as before streaming)."""
    table = pa.concat_tables([t for t, _, _ in raw_batches(path, batch_size=1 << 40)])
    n = table.num_rows
    return [_ref_profile(h, table.column(h).combine_chunks(), n) for h in table.column_names], n


@contextmanager
def tiny_vocab(limit: int) -> Iterator[None]:
    """Text columns go over to hashes past ``limit`` distinct values (default: 65536)."""
    with mock.patch.object(infer, "VOCAB_MAX", limit):
        yield


def colliding_hash(arr: pa.Array) -> np.ndarray:
    """A hash that collides on purpose: every string of one length mod 3 hashes alike."""
    return (np.asarray(pc.utf8_length(arr).to_numpy(zero_copy_only=False)) % 3).astype(np.uint64)


def write_csv(path: Path, cols: dict[str, list[str]]) -> Path:
    keys = list(cols)
    n = len(cols[keys[0]])
    lines = [",".join(keys)] + [",".join(cols[k][i] for k in keys) for i in range(n)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# ------------------------------------------------------------------------------ the property
CELLS = {
    "ints": st.one_of(
        st.integers(-30, 30).map(str), st.sampled_from(["-0", "1e2", " 5 ", "+4", "007"])
    ),
    "floats": st.sampled_from(["0.5", "1.25", "-2.5", "3", "1e-3", "inf", "-inf", "9.75"]),
    "zero_one": st.sampled_from(["0", "1", "0.0", "1.0", "-0"]),
    "words": st.sampled_from(["yes", "no", "Y", "n", "是", "否", "TRUE", "false", "0", "1"]),
    "dates": st.sampled_from(
        ["2020-01-01", "2021-12-31", "2019-02-28", "2024-02-29", "2021/3/5", "2021年3月15日"]
    ),
    "bad_dates": st.sampled_from(["2021-02-30", "2021-1-5", "20210105", "2021-13-01"]),
    "text": st.text(alphabet="abcxyz ", min_size=1, max_size=3),
    "codes": st.integers(0, 40).map(lambda k: f"C{k}"),
    "huge": st.sampled_from(
        ["9007199254740993", "320102199001010000", "-9007199254740992", "1e20", "12"]
    ),
    "nan": st.sampled_from(["nan", "NaN"]),
    "blank": st.sampled_from(["", " ", "  "]),
}


@st.composite
def text_tables(draw: st.DrawFn) -> dict[str, list[str]]:
    n = draw(st.integers(1, 40))
    cols: dict[str, list[str]] = {}
    for j in range(draw(st.integers(1, 5))):
        kinds = draw(st.lists(st.sampled_from(sorted(CELLS)), min_size=1, max_size=3))
        if draw(st.booleans()):  # a column that changes kind late: the last cells differ
            late = draw(st.sampled_from(sorted(CELLS)))
            cut = draw(st.integers(0, n))
            cells = [draw(st.one_of(*(CELLS[k] for k in kinds))) for _ in range(cut)]
            cells += [draw(CELLS[late]) for _ in range(n - cut)]
        else:
            cells = [draw(st.one_of(*(CELLS[k] for k in kinds))) for _ in range(n)]
        cols[f"c{j}"] = cells
    return cols


@given(
    cols=text_tables(),
    batch=st.integers(1, 9),
    vocab=st.integers(1, 8),
    collide=st.booleans(),
    fmt=st.sampled_from(["csv", "jsonl", "parquet"]),
)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_streamed_profile_equals_the_whole_table_reference(
    tmp_path_factory: pytest.TempPathFactory,
    cols: dict[str, list[str]],
    batch: int,
    vocab: int,
    collide: bool,
    fmt: str,
) -> None:
    d = tmp_path_factory.mktemp("t")
    if fmt == "csv":
        path = write_csv(d / "t.csv", {k: [f'"{c}"' for c in v] for k, v in cols.items()})
    elif fmt == "jsonl":
        path = d / "t.jsonl"
        rows = [{k: v[i] for k, v in cols.items()} for i in range(len(next(iter(cols.values()))))]
        path.write_text("".join(json.dumps(r, ensure_ascii=False) + "\n" for r in rows), "utf-8")
    else:
        path = d / "t.parquet"
        pq.write_table(pa.table(cols), path, row_group_size=max(1, batch - 1))
    expect = reference_profiles(path)
    hashing = mock.patch.object(infer, "hash_strings", colliding_hash) if collide else None
    with tiny_vocab(vocab):
        if hashing is None:
            got = infer_columns(path, batch_size=batch)
        else:
            with hashing:
                got = infer_columns(path, batch_size=batch)
    assert got == expect


@given(
    n=st.integers(1, 30),
    batch=st.integers(1, 7),
    seed=st.integers(0, 2**16),
    nulls=st.floats(0, 1),
)
@settings(max_examples=150, deadline=None)
def test_streamed_native_parquet_profile_equals_the_whole_table_reference(
    tmp_path_factory: pytest.TempPathFactory, n: int, batch: int, seed: int, nulls: float
) -> None:
    rng = np.random.default_rng(seed)
    mask = rng.random(n) < nulls * 0.5
    ints = rng.permutation(n) if rng.random() < 0.5 else rng.integers(0, 4, n)
    floats = rng.choice([0.0, 1.0, 2.5, -0.0, np.nan, np.inf, 1e300], n)
    table = pa.table(
        {
            "case_no": pa.array(ints, mask=mask if rng.random() < 0.3 else None),
            "flag": pa.array(rng.random(n) < 0.5, mask=mask),
            "zo": pa.array(rng.integers(0, 2, n)),
            "x": pa.array(floats),
            "day": pa.array(rng.integers(0, 3, n).astype(np.int32), pa.date32(), mask=mask),
            "cat": pa.array(rng.choice(["a", "b", " c", ""], n), mask=mask).dictionary_encode(),
            "none": pa.nulls(n),
            # past 2**53 in some batches only (profiled again as text), or never
            "big": pa.array(ints + int(rng.choice([0, 2**53 - 2])), pa.int64(), mask=mask),
            "tags": pa.array([[str(k)] * int(k % 3) for k in ints], pa.list_(pa.string())),
        }
    )
    path = tmp_path_factory.mktemp("p") / "t.parquet"
    pq.write_table(table, path, row_group_size=max(1, batch + 1))
    assert infer_columns(path, batch_size=batch) == reference_profiles(path)


# ------------------------------------------------------------------------------ edge cases by hand
def spec_lines(path: Path, target: str, *, batch: int, vocab: int | None = None) -> list[str]:
    if vocab is None:
        return starter_spec(path, target, batch_size=batch).splitlines()
    with tiny_vocab(vocab):
        return starter_spec(path, target, batch_size=batch).splitlines()


@pytest.mark.parametrize("vocab", [None, 50, 1])
def test_a_count_of_distinct_values_only_the_whole_table_crosses(
    tmp_path: Path, vocab: int | None
) -> None:
    """402 rows in batches of 150 (at most 150 distinct values a batch): 201 values over the
    table is more than MAX_CATEGORIES = 200; 200 values in 402 cells is not near-unique
    (200 <= 0.5 * 402), so categorical with room min(200 + 100, 10000) = 300."""
    n = 402
    path = write_csv(
        tmp_path / "t.csv",
        {
            "days": [str(k % 7 + 1) for k in range(n)],
            "c201": [f"v{k % 201}" for k in range(n)],
            "c200": [f"w{k % 200}" for k in range(n)],
        },
    )
    lines = spec_lines(path, "days", batch=150, vocab=vocab)
    assert '# left out: "c201": 201 distinct values: free text or codes' in lines
    assert '"c200" = 300  # 200 levels seen, room for 100 more' in lines
    assert 'categorical = ["c200"]  # one-hot, vocabulary grown online' in lines


@pytest.mark.parametrize("vocab", [None, 3])
@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_a_string_id_with_one_duplicate_in_the_very_last_row(
    tmp_path: Path, vocab: int | None, fmt: str
) -> None:
    """12 ids in batches of 4, the last a copy of the first: 11 values in 12 cells (> 6),
    near-unique, and not the id; the other column of unique strings is."""
    ref = [f"r{k}" for k in range(12)]
    ref[-1] = "r0"
    cols = {"ref": ref, "uid": [f"u{k}" for k in range(12)], "y": [str(k) for k in range(12)]}
    if fmt == "csv":
        path = write_csv(tmp_path / "t.csv", cols)
    else:
        path = tmp_path / "t.parquet"
        pq.write_table(pa.table(cols), path, row_group_size=5)
    lines = spec_lines(path, "y", batch=4, vocab=vocab)
    assert 'id = "uid"  # unique strings in every row: the case id' in lines
    assert '# left out: "ref": near-unique (11 values in 12 cells)' in lines
    cols["uid"][-1] = "u0"  # no unique string column left: no id
    if fmt == "csv":
        write_csv(path, cols)
    else:
        pq.write_table(pa.table(cols), path, row_group_size=5)
    lines = spec_lines(path, "y", batch=4, vocab=vocab)
    assert "# id = ...  # no column of unique strings: the 1-based row number is the id" in lines


@pytest.mark.parametrize("vocab", [None, 5])
def test_a_column_that_looks_numeric_until_its_last_batch(
    tmp_path: Path, vocab: int | None
) -> None:
    """``amount``: the numbers 0..19 for 29 rows, then ``about 5``: a string column of 21 values in
    30 cells (> 15: near-unique). With a vocabulary of 5 its strings are dropped after batch
    one (it still looked numeric) and counted again in a second pass, then confirmed in a
    third (the values repeat across batches). ``late_flag``: 0/1 for 20 rows, then 2:
    an integer feature, not a flag; ``verdict``: yes/no, then maybe: categorical (3 levels)."""
    n = 30
    path = write_csv(
        tmp_path / "t.csv",
        {
            "y": [str(k % 9) for k in range(n)],
            "amount": [str(k % 20) for k in range(n - 1)] + ["about 5"],  # (n/a: missing)
            "late_flag": [str(k % 2) for k in range(20)] + ["2"] * 10,
            "verdict": ["yes" if k % 2 else "no" for k in range(25)] + ["maybe"] * 5,
        },
    )
    lines = spec_lines(path, "y", batch=10, vocab=vocab)
    assert '# left out: "amount": near-unique (21 values in 30 cells)' in lines
    assert 'numeric = ["late_flag"]  # numeric features' in lines
    assert "flags = []  # 0/1 features (booleans)" in lines
    assert '"verdict" = 5  # 3 levels seen, room for 2 more' in lines


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_dates_with_one_bad_cell_in_the_last_batch_are_text(tmp_path: Path, fmt: str) -> None:
    """``decided`` (six dates, twice) has a month 13 in its last row: a string of 7 values in
    12 cells (> 6: near-unique, left out); ``lodged`` (complete) is the replay order; ``heard``
    has an empty cell: a date but not a replay order."""
    dates = [f"2021-01-{k + 1:02d}" for k in range(12)]
    cols = {
        "y": [str(k) for k in range(12)],
        "decided": [*dates[:6], *dates[:5], "2021-13-01"],
        "lodged": dates,
        "heard": [*dates[:5], "", *dates[6:]],
    }
    if fmt == "csv":
        path = write_csv(tmp_path / "t.csv", cols)
    else:
        path = tmp_path / "t.jsonl"
        rows = [{k: v[i] for k, v in cols.items()} for i in range(12)]
        path.write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8")
    lines = spec_lines(path, "y", batch=5)
    assert 'date = "lodged"  # dates in every row: the replay order' in lines
    assert '# left out: "decided": near-unique (7 values in 12 cells)' in lines
    assert '# left out: "heard": a second date column (could be table.predict_at)' in lines


def test_booleans_empty_and_constant_columns_across_batches(tmp_path: Path) -> None:
    """是/否 and 0/1 are flags; every cell blank, whitespace only, or one value in another
    spelling of the same number are left out with the reason."""
    n = 20
    path = write_csv(
        tmp_path / "t.csv",
        {
            "y": [str(k * 1.5) for k in range(n)],
            "是否累犯": ["是" if k % 3 else "否" for k in range(n)],
            "zo": [str(k % 2) for k in range(n)],
            "blank": [""] * n,
            "spaces": ["  "] * n,
            "same": ["1", "1.0", " 01 ", "1e0"] * 5,
            "infs": ["inf", "-inf"] * 10,
        },
    )
    lines = spec_lines(path, "y", batch=3, vocab=2)
    assert 'flags = ["是否累犯", "zo"]  # 0/1 features (booleans)' in lines
    assert '# left out: "blank": every cell is empty' in lines
    assert '# left out: "spaces": every cell is empty' in lines
    assert '# left out: "same": constant: the same value in every filled cell' in lines
    assert '# left out: "infs": every cell is empty' in lines
    assert "# lower = 0  # the smallest target seen" in lines
    assert "# upper = 28.5  # the largest seen (a legal cap, if any?)" in lines


def test_parquet_integer_ids_unique_over_the_whole_table(tmp_path: Path) -> None:
    """``ticket_id`` repeats its first value in the last row (batches of 4): not unique, so the
    id is ``case_no``, the unique integers named like a case number."""
    ticket = np.arange(10, 22)
    ticket[-1] = 10
    path = tmp_path / "t.parquet"
    pq.write_table(
        pa.table(
            {
                "ticket_id": ticket,
                "case_no": np.arange(12),
                "fine": np.linspace(-2.5, 3.0, 12),
            }
        ),
        path,
        row_group_size=5,
    )
    lines = spec_lines(path, "fine", batch=4)
    assert 'id = "case_no"  # unique strings in every row: the case id' in lines
    assert "# lower = -2.5  # the smallest target seen" in lines
    assert "# upper = 3  # the largest seen (a legal cap, if any?)" in lines
    assert 'numeric = ["ticket_id"]  # numeric features' in lines


def test_the_target_is_never_also_guessed_as_the_id(tmp_path: Path) -> None:
    """Unique integers named like a case number were guessed as the id even when they are the
    target, and the spec failed to load ("both the target and the id column")."""
    path = tmp_path / "t.parquet"
    pq.write_table(pa.table({"case_no": np.arange(1, 13), "court": ["A", "B"] * 6}), path)
    lines = starter_spec(path, "case_no").splitlines()
    assert 'target = "case_no"  # the column predicted (integer)' in lines
    assert any(line.startswith("# id = ...  # no column of unique") for line in lines)


def test_hash_collisions_never_miscount(tmp_path: Path) -> None:
    """With a hash that puts every string of a length (mod 3) together, the counts are still
    exact: the repeated hashes are confirmed on the strings. 30 ids (more than the 12 strings
    always kept, so they are hashed): ``a`` unique, the id; ``b`` repeats its first id in the
    last row: 29 values in 30 cells, near-unique."""
    ids = [f"id{k}" for k in range(30)]
    path = write_csv(
        tmp_path / "t.csv",
        {"y": [str(k) for k in range(30)], "a": ids, "b": [*ids[:-1], "id0"]},
    )
    with mock.patch.object(infer, "hash_strings", colliding_hash):
        lines = spec_lines(path, "y", batch=7, vocab=1)
    assert 'id = "a"  # unique strings in every row: the case id' in lines
    assert '# left out: "b": near-unique (29 values in 30 cells)' in lines


def test_the_spec_does_not_depend_on_the_batch_size(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    n = 300
    path = write_csv(
        tmp_path / "t.csv",
        {
            "case": [f"K{k}" for k in rng.permutation(n)],
            "when": [
                str(np.datetime64("2020-01-01") + int(d)) for d in np.sort(rng.integers(0, 90, n))
            ],
            "months": [f"{v:.2f}" for v in rng.gamma(2, 10, n)],
            "court": [f"ct{k}" for k in rng.integers(0, 9, n)],
            "note": [f"n{k}" for k in rng.integers(0, 250, n)],
            "violent": rng.choice(["Y", "N", "是"], n).tolist(),
        },
    )
    whole = starter_spec(path, "months", batch_size=10_000)
    for batch in (1, 7, 64, 299):
        for vocab in (None, 1, 20):
            assert "\n".join(spec_lines(path, "months", batch=batch, vocab=vocab)) + "\n" == whole


# ------------------------------------------------------------ dates as the reader spells them
DATE_SPELLINGS = st.sampled_from(
    [
        "2021-03-05",
        "2021/3/5",
        "2021.03.05",
        "2021年3月5日",
        "2021-3-5",
        "2019-01-09T08:30:00+08:00",
        "2019-01-09 23:59Z",
        "2021-02-30",  # impossible: declared a date, and the reader names the row
        "2021-13-01",  # month 13: text (the reader would call it impossible too)
        "05.03.2021",  # day first: ambiguous, refused by the reader
        "March 5, 2021",
        "20210305",
    ]
)


@settings(max_examples=200, deadline=None)
@given(st.lists(DATE_SPELLINGS, min_size=1, max_size=8))
def test_init_calls_a_column_dates_as_the_reader_reads_them(cells: list[str]) -> None:
    """The reference is the reader's own parser (``coerce._date_cells``), a separate code path:
    every cell it reads as a date makes a date column; a cell it cannot parse at all makes text;
    cells it calls impossible may go either way (see ``_all_dates``)."""
    from sentencing_cli.data.coerce import _date_cells

    _, errors = _date_cells(pa.array(cells))
    guessed = infer._all_dates(pa.array(cells))
    if not errors:
        assert guessed
    if any("unparseable" in message for _, message in errors):
        assert not guessed


def test_a_table_dated_with_slashes_is_replayed_by_date(tmp_path: Path) -> None:
    """Its only date column is spelled 2021/3/5 (and one date-time): the starter spec orders by
    it, the replay accepts the spec, and the cases go in date order, not file order."""
    from typer.testing import CliRunner

    from sentencing_cli.cli import app

    days = [5, 3, 9, 1, 7, 2, 8, 4, 6, 10] * 3
    cols = {
        "case": [f"c{k}" for k in range(30)],
        "filed": [f"2021/3/{d}" for d in days[:-1]] + ["2021-03-10T09:00+08:00"],
        "y": [str(10 + k % 7) for k in range(30)],
        "x": [str(k % 3) for k in range(30)],
    }
    path = write_csv(tmp_path / "t.csv", cols)
    lines = spec_lines(path, "y", batch=7)
    assert 'date = "filed"  # dates in every row: the replay order' in lines
    (tmp_path / "spec.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")
    done = CliRunner().invoke(
        app, ["replay", str(path), "--features", str(tmp_path / "spec.toml"), "--out",
              str(tmp_path / "r"), "--quiet"],
    )  # fmt: skip
    assert done.exit_code == 0, done.output
    got = pq.read_table(tmp_path / "r" / "predictions.parquet").column("case_id").to_pylist()
    expected = [c for _, c in sorted(zip(days, cols["case"], strict=True))]
    assert got == expected
