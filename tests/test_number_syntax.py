"""What a number is: one rule for the reader and ``sentencing init`` (Arrow's cast).

The reader used to fall back to Python's ``float`` cell by cell when Arrow refused a batch, and
Python's ``float`` takes what Arrow does not: ``1_000`` (read silently as 1000), fullwidth
``１２``, Arabic-Indic ``١٢`` and the digits of every other script, while ``init`` (Arrow's cast)
called such a column text. Now a cell is a number when Arrow's cast to float64 accepts its
trimmed text and it is not NaN (:func:`~sentencing_cli.data.coerce.number_cells`), for both.

The findings below were made by experiment (pyarrow 26, Python 3.11) and are checked again
against both parsers, so that a new pyarrow or Python that changes them is noticed.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from unittest import mock

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data import coerce
from sentencing_cli.data.coerce import coerce_column, number_cells, trimmed_strings
from sentencing_cli.data.schema import Field

runner = CliRunner()


def arrow_number(cell: str) -> float | None:
    """Arrow's cast of one cell to float64 (None: refused)."""
    try:
        return pc.cast(pa.array([cell]), pa.float64())[0].as_py()
    except pa.ArrowInvalid:
        return None


def python_number(cell: str) -> float | None:
    try:
        return float(cell)
    except ValueError:
        return None


# ------------------------------------------------------------------------ the findings, by hand
#: (cell, what Python's float reads, what Arrow's cast reads); None: refused.
PYTHON_ONLY = [
    ("1_000", 1000.0),  # digit grouping with underscores (PEP 515)
    ("-1_0.5_0", -10.5),
    ("1e1_0", 1e10),  # in the exponent too
    ("１２", 12.0),  # fullwidth (CJK input methods)
    ("١٢", 12.0),  # Arabic-Indic
    ("۱۲", 12.0),  # Extended Arabic-Indic (Persian, Urdu)
    ("१२", 12.0),  # Devanagari
    ("๑๒", 12.0),  # Thai
    ("𝟏𝟐", 12.0),  # mathematical bold
    ("١.٥", 1.5),  # other digits with an ASCII point
    ("1٢", 12.0),  # scripts mixed
    ("1e١", 10.0),
]
ARROW_ONLY = [
    ("nan(123)", "nan"),  # C's NaN with a payload (a NaN: not a number to the reader either)
    ("-nan(q)", "nan"),
    ("nan()", "nan"),
]
BOTH_REFUSE = ["1,000", "1 000", "1.2.3", "--1", "+-1", "1e", "e5", ".e5", "0x10", "1d5", "1f"]
BOTH_REFUSE += ["", ".", "-", "+", "¹²", "½", "Ⅻ", "١٬٠٠٠", "٫5", "nan(a b)", "infinit", "NA"]
BOTH_ACCEPT = [
    ("+1", 1.0),
    (".5", 0.5),
    ("5.", 5.0),
    ("-.5", -0.5),
    ("1.e5", 1e5),
    ("1E+05", 1e5),
    ("007", 7.0),
    ("-0", -0.0),
    ("1e400", math.inf),  # overflow: infinite in both (the reader then says not finite)
    ("1e-400", 0.0),
    ("iNfInItY", math.inf),
    ("-inf", -math.inf),
    ("NaN", "nan"),  # a NaN in both: the reader and init refuse it
    ("1" + "0" * 400, math.inf),
    ("12345678901234567890123", 1.2345678901234568e22),
]


def _same(got: float | None, want: float | str | None) -> bool:
    if want == "nan":
        return got is not None and math.isnan(got)
    return got == want and (want is None or math.copysign(1, got) == math.copysign(1, want))


@pytest.mark.parametrize(("cell", "value"), PYTHON_ONLY)
def test_python_float_takes_what_arrow_refuses(cell: str, value: float) -> None:
    assert python_number(cell) == value
    assert arrow_number(cell) is None
    assert np.isnan(number_cells(pa.array([cell]))).all()  # the rule is Arrow's


@pytest.mark.parametrize(("cell", "value"), ARROW_ONLY)
def test_arrow_takes_c_nan_payloads_that_python_refuses(cell: str, value: str) -> None:
    assert python_number(cell) is None
    assert _same(arrow_number(cell), value)
    assert np.isnan(number_cells(pa.array([cell]))).all()  # NaN: never a number


@pytest.mark.parametrize("cell", BOTH_REFUSE)
def test_both_refuse(cell: str) -> None:
    assert python_number(cell) is None
    assert arrow_number(cell) is None


@pytest.mark.parametrize(("cell", "value"), BOTH_ACCEPT)
def test_both_accept(cell: str, value: float | str) -> None:
    assert _same(python_number(cell), value)
    assert _same(arrow_number(cell), value)


def test_spaces_python_strips_are_the_spaces_the_reader_trims() -> None:
    """Python's float strips every character ``str.isspace`` calls a space, Arrow's cast none;
    the reader trims with Arrow's ``utf8_trim_whitespace`` first, which trims the very same
    set (all of Unicode checked), so spaces around a number never make the two differ."""
    import sys

    spaces = [chr(c) for c in range(sys.maxunicode + 1) if chr(c).isspace()]
    assert len(spaces) == 29
    cells = pa.array([f"{w}12{w}" for w in spaces])
    assert arrow_number(" 12") is None
    assert python_number("\u3000 12\u00a0") == 12.0
    assert pc.utf8_trim_whitespace(cells).to_pylist() == ["12"] * len(spaces)
    assert number_cells(trimmed_strings(cells)).tolist() == [12.0] * len(spaces)
    inner = pa.array(["1\u30002", "1\u00a0000"])  # a space inside stays: not a number
    assert np.isnan(number_cells(trimmed_strings(inner))).all()


# ---------------------------------------------------------------------- the rule, cell by cell
ALPHABET = "0123456789.eE+-_ nNaAiIfFtTyY(),x١１"
cells = st.text(alphabet=ALPHABET, min_size=0, max_size=8) | st.sampled_from(
    [c for c, _ in PYTHON_ONLY + BOTH_ACCEPT] + [c for c, _ in ARROW_ONLY] + BOTH_REFUSE
)


@given(st.lists(cells | st.none(), min_size=1, max_size=40))
@settings(max_examples=400, deadline=None)
def test_number_cells_is_arrow_cell_by_cell(batch: list[str | None]) -> None:
    """Whatever else the batch holds, each cell is what Arrow's cast makes of it alone: a
    number, or (refused, NaN, empty) NaN. So the shape test that picks the cells given to
    Arrow again is a superset of what Arrow accepts."""
    s = trimmed_strings(pa.array(batch, pa.string()))
    want = []
    for cell in s.to_pylist():
        v = None if cell is None else arrow_number(cell)
        want.append(math.nan if v is None else v)
    np.testing.assert_array_equal(number_cells(s), np.array(want, dtype=np.float64))


def test_a_large_batch_of_bad_cells_costs_a_few_casts() -> None:
    """The error path of a 65,536-row batch (a text column declared a number, some cells
    numbers): one cast of the batch, one of the cells shaped like a number, and halves only
    around the cells Arrow still refuses (here 16, shaped like a number: none in practice)."""
    n = 1 << 16
    cells = np.array([f"{i}" if i % 3 else f"x{i}" for i in range(n)], dtype=object)
    calls: list[int] = []
    real = pc.cast

    def counted(arr: object, *a: object, **k: object) -> object:
        calls.append(len(arr))  # type: ignore[arg-type]
        return real(arr, *a, **k)

    with mock.patch.object(coerce.pc, "cast", counted):
        v = number_cells(pa.array(cells.tolist()))
    assert len(calls) == 2
    assert np.isnan(v[::3]).all()
    assert not np.isnan(v[1::3]).any()
    assert v[1] == 1.0
    assert v[n - 2] == float(n - 2)

    shaped_but_refused = ["1"] * n
    at = list(range(0, n, n // 16))
    with (
        mock.patch.object(coerce.pc, "cast", counted),
        mock.patch.object(coerce, "_NUMBER_SHAPE", r"^[0-9x]+$"),  # a looser shape, as a test
    ):
        for i in at:
            shaped_but_refused[i] = "1x"
        calls.clear()
        v = number_cells(pa.array(shaped_but_refused))
    assert np.flatnonzero(np.isnan(v)).tolist() == at
    assert len(calls) < 2 + 2 * 16 * 13  # (about 2 * bad * log2(n / bad)), not n


# ----------------------------------------------------------------- the reader's messages
@pytest.mark.parametrize(
    ("cell", "kind", "message"),
    [
        ("1_000", "number", "expected a number, got '1_000'"),
        ("1,000", "integer", "expected an integer, got '1,000'"),
        (
            "١٢",
            "integer",
            "expected an integer, got '١٢' (digits other than 0-9: convert them first;"
            " in 0-9 it reads '12')",
        ),
        (
            "１２.５",
            "number",
            "expected a number, got '１２.５' (digits other than 0-9: convert them first;"
            " in 0-9 it reads '12.5')",
        ),
        (
            "٢٠٢١-٠٣-٠٥",
            "date",
            "unparseable date '٢٠٢١-٠٣-٠٥'; expected year-month-day: 2021-03-05, 2021/03/05,"
            " 2021.03.05 or 2021年3月5日 (digits other than 0-9: convert them first; in 0-9"
            " it reads '2021-03-05')",
        ),
        (
            "١",
            "boolean",
            "expected a boolean (true|false/1|0/yes|no), got '١' (digits other than 0-9:"
            " convert them first; in 0-9 it reads '1')",
        ),
        ("inf", "number", "expected a finite number, got inf"),
    ],
)
def test_the_reader_names_each_cell_arrow_refuses(cell: str, kind: str, message: str) -> None:
    good = {"number": "2.5", "integer": "7", "date": "2021-03-05", "boolean": "yes"}[kind]
    f = Field("x", kind, true_values=("true", "1", "yes"), false_values=("false", "0", "no"))
    out, errs = coerce_column(pa.array([good, f" {cell} ", None, good]), f)
    assert errs == [(1, message)]
    assert out.null_count == 2


# ------------------------------------------------------------------- end to end: init and read
#: A labour court's wage claims, typed by hand in a Gulf registry: the amounts owed partly in
#: Arabic-Indic digits, one fine written with a digit separator.
CLAIMS = """claim_ref,filed,award_days,amount_owed,fine
LC-7/301,2022-05-02,30,1200,50
LC-7/302,2022-05-02,45,٣٤٠٠,0
LC-7/303,2022-05-09,15,800,1_000
LC-7/304,2022-05-16,60,٢٢٥٠,75
LC-7/305,2022-05-23,30,990,20
LC-7/306,2022-06-06,90,4100,0
"""


def test_init_and_validate_agree_on_a_table_with_other_digits(tmp_path: Path) -> None:
    table = tmp_path / "claims.csv"
    table.write_text(CLAIMS, encoding="utf-8")
    spec = tmp_path / "claims.toml"
    res = runner.invoke(
        app, ["init", str(table), "--target", "award_days", "--out", str(spec), "-q"]
    )
    assert res.exit_code == 0, res.output
    raw = tomllib.loads(spec.read_text(encoding="utf-8"))
    # text to init, as to the reader: neither column is a number
    assert raw["columns"]["amount_owed"]["type"] == "string"
    assert raw["columns"]["fine"]["type"] == "string"
    assert raw["features"]["numeric"] == []
    assert "source" not in raw  # (no missing-value marker either)
    check = runner.invoke(app, ["validate", str(table), "--features", str(spec)])
    assert check.exit_code == 0, check.output

    # declared numbers: each bad cell named by row, none read silently (1_000 was read as 1000)
    spec.write_text(
        'spec_version = 2\nprofile = "generic"\n[table]\nid = "claim_ref"\ndate = "filed"\n'
        'target = "award_days"\n[features]\nnumeric = ["amount_owed", "fine"]\n',
        encoding="utf-8",
    )
    res = runner.invoke(app, ["validate", str(table), "--features", str(spec)])
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith(f"{table}:")][:-1]  # (summary)
    assert lines == [
        f"{table}:3:amount_owed: expected a number, got '٣٤٠٠' (digits other than 0-9:"
        " convert them first; in 0-9 it reads '3400')",
        f"{table}:4:fine: expected a number, got '1_000'",
        f"{table}:5:amount_owed: expected a number, got '٢٢٥٠' (digits other than 0-9:"
        " convert them first; in 0-9 it reads '2250')",
    ]


@given(st.lists(cells, min_size=1, max_size=12))
@settings(max_examples=150, deadline=None)
def test_init_calls_a_column_numeric_exactly_when_the_reader_reads_its_numbers(
    column: list[str],
) -> None:
    """init's type and the reader's coercion of the same column never disagree: numeric to
    init exactly when the reader reads every filled cell as a number, refusing at most the
    infinite ones (``inf``, ``1e400``: init leaves them out of the range, the reader names
    their rows)."""
    import csv
    import io
    import tempfile

    from sentencing_cli.data.infer import infer_columns

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["x"])
    w.writerows([c] for c in column)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "t.csv"
        path.write_text(buf.getvalue(), encoding="utf-8")
        (prof,), _ = infer_columns(path)
    numeric = prof.type in ("integer", "number") or (
        prof.type == "boolean" and prof.minimum is not None
    )
    _, errs = coerce_column(pa.array(column, pa.string()), Field("x", "number"))
    only_infinite = all("finite" in msg for _, msg in errs)
    if prof.type == "empty":  # (no cell, or only infinite ones: no range to profile)
        assert only_infinite, errs
    else:
        assert numeric == only_infinite, (prof, errs)


def test_a_target_in_other_digits_is_refused_with_the_hint(tmp_path: Path) -> None:
    table = tmp_path / "t.csv"
    table.write_text("ref,days\nr1,30\nr2,٤٥\nr3,15\n", encoding="utf-8")
    res = runner.invoke(app, ["init", str(table), "--target", "days"])
    assert res.exit_code == 1
    assert res.output.strip() == (
        f"error: {table}: the target 'days' must be numeric; its values look like string; '٤٥' is"
        " not a number (digits other than 0-9: convert them first; in 0-9 it reads '45')"
    )
