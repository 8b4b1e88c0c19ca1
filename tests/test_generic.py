"""Generic tables (issue #8): any table in, spec v2, standardisation, log targets, delayed labels.

Every table here is made by the test and shares no column name with the built-in schema.
Expected values come from hand computation or from an independent reference (numpy's mean and
standard deviation, a quadrature of the saturated link), never from the code under test.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import shlex
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from sentencing_cli.cli import app
from sentencing_cli.data.features import load_feature_spec
from sentencing_cli.data.generic import GenericFeaturiser, read_generic, validate_generic
from sentencing_cli.data.scaling import RunningStandardiser, StatisticsOverflowError
from sentencing_cli.data.schema import load_schema
from sentencing_cli.data.spec import parse_generic_spec
from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.models import saturated_link
from sentencing_cli.errors import DataError
from sentencing_cli.pipeline.fit import fit
from sentencing_cli.pipeline.replay import replay_to_dir
from sentencing_cli.pipeline.tables import event_order

runner = CliRunner()


def cli(*args: object) -> object:
    return runner.invoke(app, [str(a) for a in args])


def base(**table: object) -> dict[str, object]:
    return {"spec_version": 2, "profile": "generic", "table": dict(table)}


def write_spec(path: Path, text: str) -> Path:
    path.write_text('spec_version = 2\nprofile = "generic"\n' + text, encoding="utf-8")
    return path


def custody_table(n: int, seed: int = 0) -> dict[str, list[object]]:
    """Custody days with priors, age, charge and a felony flag in mixed spellings; capped at 365."""
    rng = np.random.default_rng(seed)
    days = np.datetime64("2018-01-01") + rng.integers(0, 2000, n)
    priors = rng.poisson(2.0, n)
    age = np.round(rng.uniform(18, 70, n), 1)
    felony = rng.random(n) < 0.4
    spell_t = np.array(["yes", "Y", "true", "1", "是"])
    spell_f = np.array(["no", "N", "false", "0", "否"])
    pick = rng.integers(0, 5, n)
    charge = rng.choice(["theft", "assault", "drugs", "fraud"], n)
    held = np.exp(1.0 + 0.3 * priors + 0.8 * felony + rng.normal(0, 0.3, n))
    held = np.minimum(np.round(held, 1), 365.0)
    return {
        "booking": [f"B{i:05d}" for i in range(n)],
        "jail_in": [str(d) for d in days],
        "days_held": held.tolist(),
        "priors_count": priors.tolist(),
        "age_at_booking": age.tolist(),
        "felony": np.where(felony, spell_t[pick], spell_f[pick]).tolist(),
        "charge": charge.tolist(),
    }


def write_table(cols: dict[str, list[object]], path: Path) -> Path:
    if path.suffix == ".parquet":
        pq.write_table(pa.table(cols), path)
    elif path.suffix == ".jsonl":
        keys = list(cols)
        with path.open("w", encoding="utf-8") as fh:
            for i in range(len(cols[keys[0]])):
                fh.write(json.dumps({k: cols[k][i] for k in keys}, ensure_ascii=False) + "\n")
    else:
        keys = list(cols)
        lines = [",".join(keys)]
        lines += [",".join(str(cols[k][i]) for k in keys) for i in range(len(cols[keys[0]]))]
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


CUSTODY_SPEC = """
[table]
id = "booking"
date = "jail_in"
target = "days_held"
target_unit = "days"
target_transform = "log1p"

[columns.priors_count]
type = "integer"
minimum = 0

[features]
numeric = ["priors_count", "age_at_booking"]
flags = ["felony"]
categorical = ["charge"]
interactions = [["felony", "priors_count"]]
scale = "standardize"

[features.max_levels]
charge = 3

[bounds]
lower = 0
upper = 365

[report]
by = ["charge"]
"""


def test_no_shared_column_names() -> None:
    schema = set(load_schema().names)
    assert not schema & set(custody_table(3))


# ------------------------------------------------------------------------------ spec
@pytest.mark.parametrize(
    ("raw", "message"),
    [
        (base(target="y"), "no date, so order must be given"),
        (base(target="y", order="date"), 'order = "date" needs table.date'),
        (base(target="y", order="row", colour=1), "unknown key table.colour"),
        (base(targit="y"), "unknown key table.targit (did you mean 'target'?)"),
        (base(order="row"), "table.target is missing"),
        (base(target="y", order="rows"), "table.order must be one of date, row, got 'rows'"),
        (
            {**base(target="y", order="row"), "features": {"numeric": ["y"]}},
            "the target 'y' cannot be a feature",
        ),
        (
            {**base(target="y", order="row"), "features": {"numeric": ["a"], "flags": ["a"]}},
            "feature 'a' is listed twice",
        ),
        (
            {
                **base(target="y", order="row"),
                "features": {"numeric": ["a"]},
                "bounds": {"lowr": 0},
            },
            "unknown key bounds.lowr (did you mean 'lower'?)",
        ),
        (
            {
                **base(target="y", order="row"),
                "features": {"flags": ["f"], "interactions": [["f", "g"]]},
            },
            "'g' is not a numeric or flag feature",
        ),
        (
            {
                **base(target="y", order="row"),
                "features": {"flags": ["f"], "transform": {"f": "log"}},
            },
            "features.transform.f: not a numeric feature",
        ),
        (
            {**base(target="y", order="row"), "columns": {"y": {"type": "string"}}},
            "columns.y.type = 'string' does not fit its role",
        ),
        (
            {**base(target="y", order="row", target_transform="log"), "bounds": {"lower": -1}},
            "outside the domain of target_transform = 'log'",
        ),
        (base(target="y", order="row", predict_at="p"), "predict_at needs a date column"),
        ({**base(target="y", order="row"), "bounds": {"offset": "lower"}}, "needs bounds.lower"),
    ],
)
def test_bad_generic_specs(raw: dict[str, object], message: str) -> None:
    with pytest.raises(DataError, match=None) as info:
        parse_generic_spec(raw)
    assert message in str(info.value)


def test_version_one_and_article234_profile_are_the_builtin_spec(tmp_path: Path) -> None:
    default = load_feature_spec(None)
    text = (
        Path(default.path)
        .read_text(encoding="utf-8")
        .replace("spec_version = 1", 'spec_version = 2\nprofile = "article234"')
    )
    assert 'profile = "article234"' in text
    (tmp_path / "v2.toml").write_text(text, encoding="utf-8")
    v2 = load_feature_spec(tmp_path / "v2.toml")
    assert dataclasses.replace(v2, path=default.path) == default
    assert v2.notes == ()


# ------------------------------------------------------------------------------ standardiser
def test_welford_matches_numpy_after_every_case() -> None:
    rng = np.random.default_rng(3)
    x = np.concatenate([[5.0, 5.0, 5.0], rng.normal(10, 3, 200), -rng.exponential(2, 50)])
    x[[10, 40]] = np.nan
    sc = RunningStandardiser(["x"])
    z = sc.transform(x[:, None])[:, 0]
    seen: list[float] = []
    for k, v in enumerate(x):
        if np.isnan(v):
            assert z[k] == 0.0
            continue
        seen.append(v)
        arr = np.array(seen)
        sd = arr.std(ddof=1) if len(set(seen)) > 1 else 1.0
        assert z[k] == pytest.approx((v - arr.mean()) / sd, rel=1e-10, abs=1e-12)
    assert z[:3].tolist() == [0.0, 0.0, 0.0]  # one distinct value so far: s_k = 1, x - m_k = 0


def test_standardisation_is_causal_by_truncation(tmp_path: Path) -> None:
    cols = custody_table(300, seed=1)
    spec = parse_generic_spec(
        {**base(id="booking", date="jail_in", target="days_held"),
         "features": {"numeric": ["priors_count", "age_at_booking"], "categorical": ["charge"],
                      "scale": "standardize"}}
    )  # fmt: skip
    full = read_generic(write_table(cols, tmp_path / "full.csv"), spec)
    order = np.argsort(np.array(cols["jail_in"], dtype="datetime64[D]"), kind="stable")
    m = 120
    keep = sorted(order[:m].tolist())  # the first m cases in replay order, nothing later
    short = {k: [v[i] for i in keep] for k, v in cols.items()}
    part = read_generic(write_table(short, tmp_path / "part.csv"), spec)
    phi_full = GenericFeaturiser(spec).transform(full.read_all()).phi
    phi_part = GenericFeaturiser(spec).transform(part.read_all()).phi
    assert np.array_equal(phi_full[:m], phi_part)


# ------------------------------------------------------------------------------ reading
@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".jsonl"])
def test_every_format_reads_the_same(tmp_path: Path, suffix: str) -> None:
    cols = custody_table(80)
    spec = load_feature_spec(write_spec(tmp_path / "s.toml", CUSTODY_SPEC))
    ref = read_generic(write_table(cols, tmp_path / "ref.csv"), spec).read_all()
    got = read_generic(write_table(cols, tmp_path / f"t{suffix}"), spec).read_all()
    for name in ("booking", "days_held", "priors_count", "felony", "charge"):
        assert got.column(name).to_pylist() == ref.column(name).to_pylist(), name
    truth = [v in ("yes", "Y", "true", "1", "是") for v in cols["felony"]]
    order = np.argsort(np.array(cols["jail_in"], dtype="datetime64[D]"), kind="stable")
    assert got.column("felony").to_pylist() == [truth[i] for i in order]


def test_hand_checked_features_without_dates(tmp_path: Path) -> None:
    # fractional and negative covariates, a string category, booleans in several spellings
    path = tmp_path / "m.csv"
    path.write_text(
        "months_served,score,court,remorse\n"
        "6,-1.5,East,是\n"
        "12,0.5,West,no\n"
        ",2.5,East,TRUE\n"
        "9,-1.5,North,0\n",
        encoding="utf-8",
    )
    spec = load_feature_spec(write_spec(tmp_path / "s.toml", """
[table]
order = "row"
target = "months_served"
[features]
numeric = ["score"]
flags = ["remorse"]
categorical = ["court"]
interactions = [["score", "remorse"]]
[features.max_levels]
court = 2
"""))  # fmt: skip
    stream = read_generic(path, spec)
    feat = GenericFeaturiser(spec)
    b = feat.transform(stream.read_all())
    assert feat.names == [
        "intercept", "score", "remorse", "score:remorse",
        "court=East", "court=West", "court=<other>",
    ]  # fmt: skip
    assert b.phi.tolist() == [
        [1, -1.5, 1, -1.5, 1, 0, 0],
        [1, 0.5, 0, 0.0, 0, 1, 0],
        [1, 2.5, 1, 2.5, 1, 0, 0],
        [1, -1.5, 0, -0.0, 0, 0, 1],
    ]
    assert b.case_id.tolist() == ["1", "2", "3", "4"]  # no id: the row number
    assert b.learn.tolist() == [True, True, False, True]  # an empty target: predicted only
    assert b.judgment_date is None
    # bit for bit, the zero signs included (-1.5 x 0 is -0.0), in a C-ordered matrix
    hand = np.array([
        [1, -1.5, 1, -1.5, 1, 0, 0],
        [1, 0.5, 0, 0.0, 0, 1, 0],
        [1, 2.5, 1, 2.5, 1, 0, 0],
        [1, -1.5, 0, -0.0, 0, 0, 1],
    ])  # fmt: skip
    assert b.phi.flags.c_contiguous
    assert b.phi.view(np.uint64).tolist() == hand.view(np.uint64).tolist()
    # into a buffer (the replay's ring): larger than the batch and full of garbage beforehand
    ring = np.full((6, 7), np.nan)
    again = GenericFeaturiser(spec).transform(stream.read_all(), out=ring)
    assert np.shares_memory(again.phi, ring)
    assert again.phi.view(np.uint64).tolist() == hand.view(np.uint64).tolist()


def test_bad_cells_are_file_row_column_errors(tmp_path: Path) -> None:
    cols = custody_table(10)
    cols["priors_count"][2] = -1
    cols["felony"][4] = "maybe"
    cols["jail_in"][6] = "2021-02-30"
    cols["booking"][8] = cols["booking"][1]
    cols["days_held"][3] = "lots"
    path = write_table(cols, tmp_path / "bad.csv")
    spec = load_feature_spec(write_spec(tmp_path / "s.toml", CUSTODY_SPEC))
    report = validate_generic(path, spec)
    got = [str(p) for p in report.problems]
    assert got == [  # (the file named as given)
        f"{path}:4:priors_count: must be >= 0, got -1",
        f"{path}:5:days_held: expected a number, got 'lots'",
        f"{path}:6:felony: expected a boolean (true|false/1|0/yes|no), got 'maybe'",
        f"{path}:8:jail_in: impossible date '2021-02-30'",
        f"{path}:10:booking: duplicate id 'B00001' (first at line 3)",
    ]
    with pytest.raises(DataError, match=r"bad.csv:4:priors_count: .* \(and 4 more errors"):
        read_generic(path, spec)


@pytest.mark.parametrize("suffix", [".csv", ".jsonl", ".parquet"])
def test_validate_counts_the_rows_of_a_table_with_errors(tmp_path: Path, suffix: str) -> None:
    # a CSV or JSON Lines table with any error said "0 rows": the count came from the Parquet
    # metadata only; the check reads every row anyway. Four rows: one bad target, one empty.
    cols = {"id": ["A", "B", "C", "D"], "when": ["2021-01-01", "2021-01-02", "2021-01-03",
            "2021-01-04"], "months": ["3", "x", "", "5"], "x": ["1", "2", "3", "4"]}  # fmt: skip
    path = write_table(cols, tmp_path / f"t{suffix}")
    spec = write_spec(
        tmp_path / "s.toml",
        '[table]\nid = "id"\ndate = "when"\ntarget = "months"\n[features]\nnumeric = ["x"]\n',
    )
    res = cli("validate", path, "--features", spec)
    assert res.exit_code != 0
    line = f"{tmp_path / 't'}{suffix}: 4 rows, 2 without a target (months); 1 error, 0 warnings"
    assert res.stdout.strip().splitlines()[-1] == line, res.output


def test_missing_column_suggests_the_closest(tmp_path: Path) -> None:
    path = write_table(custody_table(5), tmp_path / "t.csv")
    spec = parse_generic_spec(
        {**base(order="row", target="days_held"), "features": {"numeric": ["prior_count"]}}
    )
    with pytest.raises(
        DataError, match=r"t.csv:header:prior_count: missing column .*'priors_count'"
    ):
        read_generic(path, spec)


def test_log_target_domain_is_checked(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("y,x\n1,2\n0,3\n", encoding="utf-8")
    spec = parse_generic_spec(
        {**base(order="row", target="y", target_transform="log"), "features": {"numeric": ["x"]}}
    )
    with pytest.raises(DataError) as info:
        read_generic(path, spec).read_all()  # (no key column: found as the batch is read)
    assert str(info.value) == f"{path}:3:y: target_transform log needs values > 0, got 0"


def test_capped_target_bounds_are_transformed(tmp_path: Path) -> None:
    path = tmp_path / "cap.csv"
    path.write_text("prison_months,prior\n12,1\n3,0\n13,2\n", encoding="utf-8")
    spec = parse_generic_spec(
        {**base(order="row", target="prison_months", target_transform="log1p"),
         "features": {"numeric": ["prior"]}, "bounds": {"lower": 0, "upper": 12}}
    )  # fmt: skip
    stream = read_generic(path, spec)
    table = stream.read_all()  # (the warnings are complete once the stream has been read)
    assert [str(w) for w in stream.warnings] == [
        f"{path}:4:prison_months: warning: 13 months is above the upper bound 12"
    ]
    b = GenericFeaturiser(spec).transform(table)
    assert b.lower.tolist() == [0.0] * 3
    assert b.upper.tolist() == [math.log1p(12.0)] * 3
    assert b.y.tolist() == np.log1p([12.0, 3.0, 13.0]).tolist()
    assert b.y_original.tolist() == [12.0, 3.0, 13.0]


# ------------------------------------------------------------------------------ saturated link
@pytest.mark.parametrize(("L", "U"), [(-math.inf, 2.0), (0.5, math.inf), (-math.inf, math.inf)])
@pytest.mark.parametrize("z", [-3.0, 0.7, 4.0])
def test_one_sided_saturated_link_against_quadrature(L: float, U: float, z: float) -> None:
    sigma = 1.3
    t = np.linspace(-12, 12, 480_001)
    pdf = np.exp(-0.5 * t * t) / math.sqrt(2 * math.pi)
    expect = np.trapezoid(np.clip(z + sigma * t, L, U) * pdf, t)
    g, dg = saturated_link(z, L, U, sigma)
    assert g == pytest.approx(expect, abs=1e-7)
    h = 1e-4  # five-point stencil on the link's own value
    f = [saturated_link(z + k * h, L, U, sigma)[0] for k in (-2, -1, 1, 2)]
    fd = (f[0] - 8 * f[1] + 8 * f[2] - f[3]) / (12 * h)
    assert dg == pytest.approx(fd, rel=1e-7, abs=1e-9)


# ------------------------------------------------------------------------------ delayed labels
def test_event_order_ties_put_predictions_before_updates() -> None:
    dates = np.array([10, 12, 12])
    at = np.array([1, 10, 12])
    got = event_order(dates, at, np.array(["a", "b", "c"]))
    assert got == [
        ("predict", "a"),
        ("predict", "b"),  # at 10: a's label (dated 10) is not strictly earlier
        ("update", "a"),
        ("predict", "c"),  # at 12: before the updates dated 12 (its own included)
        ("update", "b"),
        ("update", "c"),
    ]


FIVE = (
    "ref,decided,filed,outcome\na,2020-01-10,2020-01-01,4\nb,2020-01-12,2020-01-10,8\n"
    "c,2020-01-12,2020-01-11,2\nd,2020-01-15,2020-01-12,6\ne,2020-01-20,2020-01-16,10\n"
)


def test_delayed_labels_five_cases_by_hand(tmp_path: Path) -> None:
    """Intercept-only linear model, classical rule, mu = 0.5, r0 = 1: the update is
    theta <- theta - (mu / r_k) * 2 (theta - y) = theta - (theta - y) / r_k with r_k = 1 + k.

    Updates in date order a, b, c, d, e: theta = 2, 4, 3.5, 4, 5.
    Predictions at filing: a (01-01) sees nothing: 0; b (01-10) sees nothing dated before 01-10:
    0; c (01-11) sees a: 2; d (01-12) sees a only (b and c are dated 01-12): 2; e (01-16) sees
    a-d: 4. The plain replay would predict 0, 2, 4, 3.5, 4; the final state is the same.
    """
    (tmp_path / "five.csv").write_text(FIVE, encoding="utf-8")
    spec_text = """
[table]
id = "ref"
date = "decided"
predict_at = "filed"
target = "outcome"
[features]
intercept = true
"""
    write_spec(tmp_path / "delayed.toml", spec_text)
    write_spec(tmp_path / "plain.toml", spec_text.replace('predict_at = "filed"\n', ""))
    cfg = {"classical": EngineConfig(model="linear", rule="classical", mu=0.5, r0=1.0)}
    for name, expect in (("delayed", [0, 0, 2, 2, 4]), ("plain", [0, 2, 4, 3.5, 4])):
        out = tmp_path / name
        m = replay_to_dir(tmp_path / "five.csv", out, cfg, features=tmp_path / f"{name}.toml")
        preds = pq.read_table(out / "predictions.parquet")
        assert preds.column("case_id").to_pylist() == list("abcde")
        assert preds.column("pred_classical").to_pylist() == pytest.approx(expect, abs=1e-12)
        state = json.loads((out / "state_classical.json").read_text())
        assert state["theta"] == pytest.approx([5.0], abs=1e-12)
        assert m["table"]["predict_at"] == (None if name == "plain" else "filed")


def test_delayed_labels_chunking_does_not_matter(tmp_path: Path) -> None:
    cols = custody_table(400, seed=5)
    rng = np.random.default_rng(9)
    days = np.array(cols["jail_in"], dtype="datetime64[D]")
    cols["booked"] = [str(d - int(k)) for d, k in zip(days, rng.integers(0, 90, 400), strict=True)]
    path = write_table(cols, tmp_path / "t.csv")
    spec = write_spec(
        tmp_path / "s.toml",
        CUSTODY_SPEC.replace('date = "jail_in"', 'date = "jail_in"\npredict_at = "booked"'),
    )
    cfg = {
        "proposed": EngineConfig(model="linear"),
        "classical": EngineConfig(model="linear", rule="classical"),
    }
    outs = []
    for bs in (7, 100_000):
        out = tmp_path / f"b{bs}"
        replay_to_dir(path, out, cfg, features=spec, batch_size=bs)
        outs.append(pq.read_table(out / "predictions.parquet"))
        assert (out / "state_proposed.json").exists()
    for a in cfg:
        assert outs[0].column(f"pred_{a}").to_pylist() == outs[1].column(f"pred_{a}").to_pylist()
    s7 = json.loads((tmp_path / "b7" / "state_proposed.json").read_text())
    s1 = json.loads((tmp_path / f"b{100_000}" / "state_proposed.json").read_text())
    assert s7["theta"] == s1["theta"]


# ------------------------------------------------------------------------------ resume, chunks
def test_resume_and_chunks_with_standardisation_equal_one_pass(tmp_path: Path) -> None:
    cols = custody_table(500, seed=2)
    order = np.argsort(np.array(cols["jail_in"], dtype="datetime64[D]"), kind="stable")
    cols = {k: [v[i] for i in order] for k, v in cols.items()}
    spec = write_spec(tmp_path / "s.toml", CUSTODY_SPEC)
    whole = write_table(cols, tmp_path / "whole.csv")
    first = write_table({k: v[:230] for k, v in cols.items()}, tmp_path / "first.csv")
    rest = write_table({k: v[230:] for k, v in cols.items()}, tmp_path / "rest.csv")
    fit(whole, tmp_path / "one.json", features=spec)
    fit(whole, tmp_path / "chunked.json", features=spec, batch_size=13)
    fit(first, tmp_path / "a.json", features=spec)
    fit(rest, tmp_path / "b.json", features=spec, resume=tmp_path / "a.json")
    one = json.loads((tmp_path / "one.json").read_text())
    for other in ("chunked.json", "b.json"):
        got = json.loads((tmp_path / other).read_text())
        assert got["featuriser"] == one["featuriser"]  # vocabulary and running statistics
        for a in one["algorithms"]:
            assert got["algorithms"][a]["theta"] == one["algorithms"][a]["theta"]
            assert got["algorithms"][a]["r"] == one["algorithms"][a]["r"]
    assert one["featuriser"]["scaler"]["n"] == [500.0, 500.0]


# ------------------------------------------------------------------------------ log targets
def test_log_target_recovers_a_multiplicative_mechanism(tmp_path: Path) -> None:
    """y = exp(1.5 + 0.4 x + 0.7 f) e^eps: percentage adjustments are additive on the log scale;
    the linear model on log y recovers (1.5, 0.4, 0.7)."""
    rng = np.random.default_rng(11)
    n = 20_000
    x = rng.normal(0, 1, n)
    f = rng.random(n) < 0.5
    y = np.exp(1.5 + 0.4 * x + 0.7 * f + rng.normal(0, 0.05, n))
    path = tmp_path / "mult.parquet"
    pq.write_table(pa.table({"term": y, "load": x, "flagged": f}), path)
    spec = write_spec(tmp_path / "s.toml", """
[table]
order = "row"
target = "term"
target_transform = "log"
[features]
numeric = ["load"]
flags = ["flagged"]
""")  # fmt: skip
    out = tmp_path / "r"
    replay_to_dir(path, out, {"proposed": EngineConfig(model="linear")}, features=spec)
    theta = json.loads((out / "state_proposed.json").read_text())["theta"]
    assert theta == pytest.approx([1.5, 0.4, 0.7], abs=0.03)
    preds = pq.read_table(out / "predictions.parquet")
    p = np.array(preds.column("pred_proposed").to_pylist())
    assert np.all(p > 0)  # exp of the log-scale prediction: on the original scale
    assert preds.column("y").to_pylist()[:3] == pytest.approx(y[:3].tolist(), rel=1e-15)
    tail = slice(n // 2, None)  # late predictions: medians exp(1.5 + 0.4 x + 0.7 f)
    med = np.exp(1.5 + 0.4 * x + 0.7 * f)
    assert np.median(np.abs(p[tail] / med[tail] - 1)) < 0.03


# ------------------------------------------------------------------------------ init + run
@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".jsonl"])
@pytest.mark.parametrize("dated", [True, False])
def test_init_then_run_end_to_end(tmp_path: Path, suffix: str, dated: bool) -> None:
    cols = custody_table(150, seed=4)
    cols["notes"] = [f"free text {i}" for i in range(150)]  # near-unique: left out
    cols["county"] = ["Lake"] * 150  # constant: left out
    if not dated:
        del cols["jail_in"]
    path = write_table(cols, tmp_path / f"custody{suffix}")
    spec = tmp_path / "spec.toml"
    res = cli("init", path, "--target", "days_held", "--out", spec)
    assert res.exit_code == 0, res.output
    text = spec.read_text(encoding="utf-8")
    assert all(line.startswith("#") or "#" in line for line in text.splitlines() if line)
    assert ('order = "date"' in text) == dated
    assert 'id = "booking"' in text
    assert 'scale = "standardize"' in text
    assert '# left out: "notes": near-unique' in text
    assert '# left out: "county": constant' in text
    top = max(cols["days_held"])
    assert f"# upper = {int(top) if top.is_integer() else top!r}  #" in text
    assert 'target_unit = "days"' in text
    out = tmp_path / "report"
    res = cli("run", path, "--features", spec, "--out", out, "--quiet")
    assert res.exit_code == 0, res.output
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "tier" not in md.lower()
    assert "Article 234" not in md
    assert ("## By year" in md) == dated
    assert "## By charge" in md
    assert "MAE (days)" in md
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["counts"]["n_cases"] == 150
    assert set(metrics["by"]) == {"charge"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["table"]["order"].startswith("date" if dated else "row")
    assert "Replay order: " + ("date" if dated else "row (file order)") in md


def test_init_refuses_a_text_target(tmp_path: Path) -> None:
    path = write_table(custody_table(5), tmp_path / "t.csv")
    res = cli("init", path, "--target", "charge")
    assert res.exit_code != 0
    assert "the target 'charge' must be numeric" in res.output
    res = cli("init", path, "--target", "day_held")
    assert "did you mean 'days_held'?" in res.output


# ------------------------------------------------------------------------------ warnings
def test_builtin_profile_warns_on_a_foreign_table(tmp_path: Path) -> None:
    rows = ["case_id,judgment_date,sentence_months,priors,age_years,charge,bail"]
    rows += [f"c{i},2020-01-{i % 28 + 1:02d},{200 + i},1,30,theft,0.5" for i in range(40)]
    path = tmp_path / "foreign.csv"
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    out = tmp_path / "r"
    res = cli("run", path, "--out", out, "--quiet")
    assert res.exit_code == 0, res.output
    assert "warning: 4 of the 7 columns of foreign.csv are not in the built-in schema" in res.output
    assert "warning: 40 of 40 cases (100%) fall outside their tier bounds" in res.output
    assert f"`sentencing init {shlex.quote(str(path))} --target COLUMN`" in res.output
    md = (out / "report.md").read_text(encoding="utf-8")
    assert md.splitlines()[2].startswith("> **warning:** 4 of the 7 columns")


def test_partial_spec_warns(tmp_path: Path) -> None:
    from sentencing_cli.data.paths import sample_dir

    spec = tmp_path / "cols.toml"
    spec.write_text('[columns]\n"案件编号" = "case_id"\n', encoding="utf-8")
    res = cli("replay", sample_dir() / "cases.csv", "--features", spec, "--out", tmp_path / "r")
    assert res.exit_code == 0, res.output
    assert f"warning: {spec} has no [features]: the model has an intercept only" in res.output
    assert f"warning: {spec} has no [bounds]: no offset" in res.output


# ------------------------------------------------------------------------------ documentation
ROOT = Path(__file__).resolve().parents[1]


def test_the_worked_example_of_docs_tables_md_runs(tmp_path: Path) -> None:
    import re

    text = (ROOT / "docs" / "tables.md").read_text(encoding="utf-8")
    example = text.split("## A worked example", 1)[1]
    table = re.search(r"```csv\n(.*?)```", example, re.S)
    spec = re.search(r"```toml\n(.*?)```", example, re.S)
    assert table is not None
    assert spec is not None
    (tmp_path / "parole.csv").write_text(table.group(1), encoding="utf-8")
    (tmp_path / "parole.toml").write_text(spec.group(1), encoding="utf-8")
    res = cli("init", tmp_path / "parole.csv", "--target", "months_inside")
    assert res.exit_code == 0, res.output
    for claim in (
        'id = "file_no"',
        'date = "lodged"',
        '# left out: "decided": a second date column',
        'flags = ["drug_offence", "violent"]',
        'categorical = ["employment", "region"]',
        "# upper = 12  #",
    ):
        assert claim in res.output, claim
    res = cli("validate", tmp_path / "parole.csv", "--features", tmp_path / "parole.toml")
    assert res.exit_code == 0, res.output
    assert (
        "parole.csv: 12 rows, 1 without a target (months_inside); 0 errors, 0 warnings"
        in res.output
    )
    out = tmp_path / "rep"
    res = cli("run", tmp_path / "parole.csv", "--features", tmp_path / "parole.toml", "--out", out)
    assert res.exit_code == 0, res.output
    assert "not learned from: empty_target 1" in res.output
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "Replay order: date (decided ascending, ties by file\\_no)." in md
    assert "## By region" in md


def test_no_file_cites_the_workplace_domain_notes() -> None:
    hits = []
    for path in [
        *ROOT.glob("sentencing_cli/**/*.py"),
        *ROOT.glob("**/*.md"),
        *ROOT.glob("**/*.toml"),
    ]:
        if ".git" in path.parts or "reports" in path.parts:
            continue
        if "DOMAIN" + ".md" in path.read_text(encoding="utf-8", errors="replace"):
            hits.append(str(path.relative_to(ROOT)))
    assert hits == []
    assert "## 3. One row of a case table (D3)" in (ROOT / "docs" / "domain.md").read_text()


def test_init_on_parquet_with_integer_case_numbers_and_a_numeric_report_column(
    tmp_path: Path,
) -> None:
    rng = np.random.default_rng(8)
    n = 60
    path = tmp_path / "t.parquet"
    pq.write_table(
        pa.table(
            {
                "case_no": np.arange(1000, 1000 + n),
                "fine_eur": rng.uniform(50, 900, n).round(2),
                "speed_over": rng.integers(1, 60, n),
                "repeat": rng.random(n) < 0.3,
            }
        ),
        path,
    )
    res = cli("init", path, "--target", "fine_eur")
    assert res.exit_code == 0, res.output
    assert 'id = "case_no"' in res.output
    assert 'order = "row"' in res.output
    assert 'numeric = ["speed_over"]' in res.output
    assert 'flags = ["repeat"]' in res.output
    spec = write_spec(tmp_path / "s.toml", """
[table]
id = "case_no"
order = "row"
target = "fine_eur"
target_unit = "euros"
[features]
numeric = ["speed_over"]
flags = ["repeat"]
[report]
by = ["repeat"]
""")  # fmt: skip
    out = tmp_path / "r"
    res = cli("run", path, "--features", spec, "--out", out, "--quiet")
    assert res.exit_code == 0, res.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["by"]["repeat"]) == {"true", "false"}
    assert "by_year" not in metrics
    assert "MAE (euros)" in (out / "report.md").read_text(encoding="utf-8")


def test_a_foreign_table_without_the_required_columns_points_to_init(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the command names the table as the user typed it (it named the bare file name, which
    # fails pasted from the folder the user is in when the table is elsewhere)
    (tmp_path / "in").mkdir()
    write_table(custody_table(5), tmp_path / "in" / "custody.csv")
    monkeypatch.chdir(tmp_path)
    res = cli("run", "in/custody.csv", "--out", "r")
    assert res.exit_code != 0
    assert "custody.csv:header:case_id: missing required column" in res.output
    assert "`sentencing init in/custody.csv --target COLUMN`" in res.output


@pytest.mark.parametrize(("sep", "word"), [(";", "semicolon"), ("\t", "tab")])
def test_a_semicolon_or_tab_separated_table_under_a_generic_spec_is_named_so(
    tmp_path: Path, sep: str, word: str
) -> None:
    # it listed every column of the spec as missing from the table's one column
    spec = write_spec(tmp_path / "s.toml", CUSTODY_SPEC)
    path = write_table(custody_table(5), tmp_path / "custody.csv")
    path.write_text(path.read_text(encoding="utf-8").replace(",", sep), encoding="utf-8")
    header = sep.join(custody_table(1))
    expected = (
        f"{path}:header:-: looks like a {word}-separated file; only commas are read:"
        f" save it as comma-separated CSV (the header is one column, {header!r})"
    )
    res = cli("validate", path, "--features", spec)
    assert res.exit_code == 1
    assert res.output.splitlines()[0] == expected
    assert "missing column" not in res.output
    res = cli("run", path, "--features", spec, "--out", tmp_path / "r")
    assert res.exit_code == 1
    assert res.stderr == f"error: {expected}\n"


def test_the_init_command_a_foreign_table_is_pointed_to_is_quoted(tmp_path: Path) -> None:
    path = write_table(custody_table(5), tmp_path / "it's $x.csv")
    res = cli("run", path, "--out", tmp_path / "r")
    assert res.exit_code != 0
    command = res.output.split("`")[1]
    assert shlex.split(command) == ["sentencing", "init", str(path), "--target", "COLUMN"]
    assert str(path).endswith("it's $x.csv")


@pytest.mark.parametrize("cut", [0, 1, 2, 37, 99, 100])
def test_welford_in_two_calls_equals_one_bit_for_bit(cut: int) -> None:
    rng = np.random.default_rng(cut)
    x = rng.normal(0, 1e3, (100, 3))
    x[rng.random((100, 3)) < 0.1] = np.nan
    one = RunningStandardiser(["a", "b", "c"])
    z1 = one.transform(x)
    two = RunningStandardiser(["a", "b", "c"])
    first = two.transform(x[:cut])
    resumed = RunningStandardiser.from_dict(json.loads(json.dumps(two.to_dict())))
    z2 = np.vstack([first, resumed.transform(x[cut:])])
    assert z1.tobytes() == z2.tobytes()
    assert one.to_dict() == resumed.to_dict()


def test_welford_stops_at_the_first_value_whose_statistics_overflow() -> None:
    # M after 1, 2: 0.5; then d = 1e200 - 1.5 and d * (1e200 - mean) ~ 6.7e399 = inf
    sc = RunningStandardiser(["a", "b"])
    x = np.array([[1.0, 0.0], [2.0, 0.0], [1e200, 0.0], [3.0, 0.0]])
    with pytest.raises(StatisticsOverflowError) as info:
        sc.transform(x)
    assert (info.value.column, info.value.index, info.value.value) == ("a", 2, 1e200)


@pytest.mark.parametrize(
    "command",
    [("replay",), ("replay", "--no-references"), ("run",), ("fit",)],
)
def test_overflowing_standardisation_is_a_file_row_column_error(
    tmp_path: Path, command: tuple[str, ...]
) -> None:
    # out of date order: the replay meets 1e200 third (after 1 and 2), in the file's line 2;
    # the sum of squares overflowed to inf and EngineState.to_json died on it (a traceback)
    (tmp_path / "t.csv").write_text(
        "id,when,months,x\nA,2021-01-03,3,1e200\nB,2021-01-01,4,1\nC,2021-01-02,5,2\n"
        "D,2021-01-04,6,3\n",
        encoding="utf-8",
    )
    spec = write_spec(
        tmp_path / "s.toml",
        '[table]\nid = "id"\ndate = "when"\ntarget = "months"\n'
        '[features]\nnumeric = ["x"]\nscale = "standardize"\n',
    )
    out = tmp_path / ("m.json" if command[0] == "fit" else "o")
    res = cli(command[0], tmp_path / "t.csv", "--features", spec, "--out", out, *command[1:])
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"error: {tmp_path / 't.csv'}:2:x: standardising 'x': ")
    assert lines[0].endswith(
        "at the value 1e+200 (too large to square); take its log first ([features.transform],"
        ' positive values only) or do not standardise (scale = "none")'
    )
    assert not out.exists()


@pytest.mark.filterwarnings("error")  # no Python warning (a missing CJK glyph) may escape
def test_init_and_run_with_awkward_headers(tmp_path: Path) -> None:
    path = tmp_path / "odd.csv"
    lines = ['"Sentence (days)",是否累犯,row,"say ""hi"""']
    lines += [
        f"{10 + i % 7},{'是' if i % 3 else '否'},{i % 4},{['a', 'b'][i % 2]}" for i in range(30)
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    spec = tmp_path / "odd.toml"
    res = cli("init", path, "--target", "Sentence (days)", "--out", spec)
    assert res.exit_code == 0, res.output
    text = spec.read_text(encoding="utf-8")
    assert 'flags = ["是否累犯"]' in text
    assert 'numeric = ["row"]' in text
    assert 'categorical = ["say \\"hi\\""]' in text
    res = cli("run", path, "--features", spec, "--out", tmp_path / "r", "--quiet")
    assert res.exit_code == 0, res.output
    coefs = json.loads((tmp_path / "r" / "metrics.json").read_text())["coefficients"]["proposed"]
    assert set(coefs) == {
        "intercept",
        "row",
        "是否累犯",
        'say "hi"=a',
        'say "hi"=b',
        'say "hi"=<other>',
    }


@pytest.mark.parametrize("model", ["linear", "saturated"])
def test_delayed_replay_equals_the_literal_event_stream(tmp_path: Path, model: str) -> None:
    """Reference: walk :func:`event_order` one event at a time (a prediction with the current
    theta, an update as a one-case replay) and compare with the snapshot implementation."""
    from sentencing_cli.engine.models import predict
    from sentencing_cli.engine.online import replay
    from sentencing_cli.engine.state import EngineState
    from sentencing_cli.pipeline.tables import replay_delayed

    cols = custody_table(120, seed=13)
    rng = np.random.default_rng(2)
    days = np.array(cols["jail_in"], dtype="datetime64[D]")
    cols["booked"] = [str(d - int(k)) for d, k in zip(days, rng.integers(0, 40, 120), strict=True)]
    text = CUSTODY_SPEC.replace('date = "jail_in"', 'date = "jail_in"\npredict_at = "booked"')
    spec = load_feature_spec(write_spec(tmp_path / "s.toml", text))
    stream = read_generic(write_table(cols, tmp_path / "t.csv"), spec, batch_size=17)
    feat = GenericFeaturiser(spec)
    batches = [feat.transform(t) for t in stream]
    cfg = EngineConfig(model=model, noise_sd=0.5)
    start = {"a": EngineState.initial(cfg, feat.dim)}
    got: list[np.ndarray] = []
    final = replay_delayed(
        batches,
        start,
        np.array(cols["booked"], dtype="datetime64[D]"),  # every predict_at, from the test's table
        sink=lambda b, p: got.append(p["a"]),
    )
    whole = {
        k: np.concatenate([getattr(b, k) for b in batches])
        for k in ("phi", "y", "lower", "upper", "learn", "judgment_date", "predict_at", "case_id")
    }
    events = event_order(
        whole["judgment_date"].astype(np.int64), whole["predict_at"].astype(np.int64),
        whole["case_id"],
    )  # fmt: skip
    index = {str(c): i for i, c in enumerate(whole["case_id"])}
    state = start["a"]
    expect = np.empty(len(index))
    for kind, cid in events:
        i = index[cid]
        if kind == "predict":
            expect[i] = predict(
                whole["phi"][i : i + 1], state.theta, model,
                lower=whole["lower"][i : i + 1], upper=whole["upper"][i : i + 1], sigma=0.5,
            )[0]  # fmt: skip
        else:
            state = replay(
                whole["phi"][i : i + 1], whole["y"][i : i + 1], state,
                lower=whole["lower"][i : i + 1], upper=whole["upper"][i : i + 1],
                learn=whole["learn"][i : i + 1],
            ).state  # fmt: skip
    assert np.concatenate(got).tobytes() == expect.tobytes()
    assert final["a"].theta.tobytes() == state.theta.tobytes()


def test_resume_without_ids_checks_dates_only_and_undated_tables_continue(tmp_path: Path) -> None:
    head = "served,when,score\n"
    (tmp_path / "a.csv").write_text(head + "3,2020-01-01,1\n5,2020-01-05,2\n", encoding="utf-8")
    (tmp_path / "b.csv").write_text(head + "4,2020-01-05,0\n6,2020-01-09,1\n", encoding="utf-8")
    (tmp_path / "old.csv").write_text(head + "4,2020-01-04,0\n", encoding="utf-8")
    dated = write_spec(tmp_path / "d.toml", """
[table]
date = "when"
target = "served"
[features]
numeric = ["score"]
scale = "standardize"
""")  # fmt: skip
    fit(tmp_path / "a.csv", tmp_path / "a.json", features=dated)
    # same date as the model's last case, row ids restart at 1: accepted (dates only)
    fit(tmp_path / "b.csv", tmp_path / "b.json", features=dated, resume=tmp_path / "a.json")
    with pytest.raises(DataError, match=r"the first case \(2020-01-04\) is dated before"):
        fit(tmp_path / "old.csv", tmp_path / "c.json", features=dated, resume=tmp_path / "a.json")
    undated = write_spec(tmp_path / "u.toml", """
[table]
order = "row"
target = "served"
[features]
numeric = ["score"]
scale = "standardize"
""")  # fmt: skip
    fit(tmp_path / "old.csv", tmp_path / "u1.json", features=undated)
    fit(tmp_path / "a.csv", tmp_path / "u2.json", features=undated, resume=tmp_path / "u1.json")
    scaler = json.loads((tmp_path / "u2.json").read_text())["featuriser"]["scaler"]
    assert scaler["n"] == [3.0]
    assert scaler["mean"] == [1.0]  # (0 + 1 + 2) / 3
    assert scaler["m2"] == [2.0]  # 1 + 0 + 1


def test_init_on_a_zero_one_target_declares_it_an_integer(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("reoffended,age\n" + "".join(f"{i % 2},{20 + i}\n" for i in range(20)))
    res = cli("init", path, "--target", "reoffended")
    assert res.exit_code == 0, res.output
    assert (
        '[columns."reoffended"]  # declared so that a bad cell is an error\ntype = "integer"'
        in (res.output)
    )
    path.write_text(
        "verdict,age\n" + "".join(f"{'yes' if i % 2 else 'no'},{i}\n" for i in range(9))
    )
    res = cli("init", path, "--target", "verdict")
    assert "the target 'verdict' must be numeric; its values look like boolean" in res.output


@given(st.lists(st.text(min_size=1, max_size=12), min_size=1, max_size=5, unique=True))
@settings(max_examples=60, deadline=None)
def test_init_quotes_any_column_name_as_toml(names: list[str]) -> None:
    import tomllib

    from sentencing_cli.data.infer import _list, _q

    doc = f"a = {_list(names)}\n[t.{_q(names[0])}]\nb = {_q(names[-1])}\n"
    parsed = tomllib.loads(doc)
    assert parsed["a"] == names
    assert parsed["t"] == {names[0]: {"b": names[-1]}}


def test_report_columns_are_capped_like_the_model(tmp_path: Path) -> None:
    n = 80
    path = tmp_path / "t.csv"
    rows = [f"{5 + i % 9},{i % 3},court{i % 40},desk{i % 50}" for i in range(n)]
    path.write_text("days,prior,court,desk\n" + "\n".join(rows) + "\n", encoding="utf-8")
    spec = write_spec(tmp_path / "s.toml", """
[table]
order = "row"
target = "days"
[features]
numeric = ["prior"]
categorical = ["court"]
[features.max_levels]
court = 5
[report]
by = ["court", "desk"]
""")  # fmt: skip
    out = tmp_path / "r"
    res = cli("run", path, "--features", spec, "--out", out, "--quiet")
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    # court: the model's 5 levels + <other>; desk (no feature): the first 32 levels + <other>
    assert sorted(m["by"]["court"]) == sorted([f"court{i}" for i in range(5)] + ["<other>"])
    assert len(m["by"]["desk"]) == 33
    assert m["by"]["court"]["<other>"]["proposed"]["n_cases"] == n - 5 * 2
    assert m["counts"]["levels_folded_into_other"] == {"court": 35, "desk": 18}


def test_references_run_on_generic_tables_on_the_tables_scale(tmp_path: Path) -> None:
    """The league's references (running mean/median, group_median by the declared group,
    hindsight OLS) are replayed on a generic table too, learned on the log1p scale and written
    back on the table's own: the running median of the past days held, checked by numpy."""
    src = write_table(custody_table(301), tmp_path / "custody.csv")
    spec = write_spec(tmp_path / "s.toml", CUSTODY_SPEC + 'group = "charge"\n')
    res = cli("replay", src, "--features", spec, "--out", tmp_path / "run", "--quiet")
    assert res.exit_code == 0, res.output
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["config"]["references"] == ["mean", "median", "group_median", "hindsight_ols"]
    preds = pq.read_table(tmp_path / "run" / "predictions.parquet").to_pydict()
    refs = pq.read_table(tmp_path / "run" / "references.parquet").to_pydict()
    y = np.array(preds["y"])
    charge = np.array(preds["by:charge"], dtype=object)
    for i in range(1, 301, 2):  # an odd number of past cases: the median is one of them
        assert refs["pred_median"][i] == pytest.approx(np.median(y[:i]), rel=1e-9)
        past = y[:i][charge[:i] == charge[i]]
        if past.size % 2 == 1:
            assert refs["pred_group_median"][i] == pytest.approx(np.median(past), rel=1e-9)
    res = cli("report", tmp_path / "run", "--quiet")
    assert res.exit_code == 0, res.output
    league = json.loads((tmp_path / "run" / "metrics.json").read_text())["league"]
    assert {r["name"] for r in league["rows"]} >= {"median", "group_median", "hindsight_ols"}
    text = (tmp_path / "run" / "report.md").read_text()
    assert "same `charge`" in text
    assert "bias (days)" in text


def test_generic_table_without_a_group_has_no_group_median(tmp_path: Path) -> None:
    src = write_table(custody_table(60), tmp_path / "custody.csv")
    spec = write_spec(tmp_path / "s.toml", CUSTODY_SPEC)
    res = cli("replay", src, "--features", spec, "--out", tmp_path / "run", "--quiet")
    assert res.exit_code == 0, res.output
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["config"]["references"] == ["mean", "median", "hindsight_ols"]


def test_by_columns_whose_names_share_a_slug_get_distinct_files(tmp_path: Path) -> None:
    # "法院" and "省份" used to both become "by_column.csv" (one table silently overwrote the
    # other); "a b" and "a/b" both spell "a_b" in a file name.
    n = 60
    cols = {
        "id": [f"K{i}" for i in range(n)],
        "months": [float(6 + i % 11) for i in range(n)],
        "priors": [i % 4 for i in range(n)],
        "法院": [["中院", "基层"][i % 2] for i in range(n)],
        "省份": [["广东", "浙江", "四川"][i % 3] for i in range(n)],
        "a b": [["x", "y"][i % 2] for i in range(n)],
        "a/b": [["p", "q", "r"][i % 3] for i in range(n)],
    }
    path = write_table(cols, tmp_path / "t.parquet")
    spec = write_spec(
        tmp_path / "s.toml",
        '[table]\nid = "id"\ntarget = "months"\norder = "row"\n[features]\nnumeric = ["priors"]\n'
        '[report]\nby = ["法院", "省份", "a b", "a/b"]\n',
    )
    res = cli("run", path, "--features", spec, "--out", tmp_path / "r", "--quiet")
    assert res.exit_code == 0, res.output
    tables = {p.name for p in (tmp_path / "r" / "tables").iterdir()}
    assert {"by_法院.csv", "by_省份.csv", "by_a_b.csv", "by_a_b_2.csv"} <= tables
    first = (tmp_path / "r" / "tables" / "by_a_b.csv").read_text(encoding="utf-8")
    second = (tmp_path / "r" / "tables" / "by_a_b_2.csv").read_text(encoding="utf-8")
    assert first.splitlines()[0].startswith("a b,")
    assert second.splitlines()[0].startswith("a/b,")
    figures = {p.stem for p in (tmp_path / "r" / "figures").iterdir()}
    assert {"criterion_by_法院", "criterion_by_省份", "criterion_by_a_b_2"} <= figures


def test_long_by_column_names_get_short_distinct_files_the_report_links(tmp_path: Path) -> None:
    # a 260-character name made `by_ccc....csv` longer than a file name may be (255 bytes):
    # the run failed, replay and all. Cut to 71 bytes + "_" + 8 hex digits of the name's hash.
    n = 40
    long_a, long_b, wide = "c" * 260, "c" * 259 + "d", "法" * 100  # (wide: 300 UTF-8 bytes)
    cols = {
        "id": [f"K{i}" for i in range(n)],
        "months": [float(6 + i % 11) for i in range(n)],
        "court": [["x", "y"][i % 2] for i in range(n)],
        long_a: [["p", "q"][i % 2] for i in range(n)],
        long_b: [["r", "s", "t"][i % 3] for i in range(n)],
        wide: [["u", "v"][i % 2] for i in range(n)],
    }
    path = write_table(cols, tmp_path / "t.parquet")
    by = ", ".join(json.dumps(c, ensure_ascii=False) for c in ("court", long_a, long_b, wide))
    spec = write_spec(
        tmp_path / "s.toml",
        '[table]\nid = "id"\ntarget = "months"\norder = "row"\n[features]\n'
        f'categorical = ["court"]\n[report]\nby = [{by}]\n',
    )
    res = cli("run", path, "--features", spec, "--out", tmp_path / "r", "--quiet")
    assert res.exit_code == 0, res.output

    def hashed(head: str, name: str) -> str:
        return f"{head}_{hashlib.sha256(name.encode()).hexdigest()[:8]}"

    slugs = {
        long_a: hashed("c" * 71, long_a),
        long_b: hashed("c" * 71, long_b),
        wide: hashed("法" * 23, wide),  # 69 bytes: a 24th character would cut at 72 > 71
    }
    assert len(set(slugs.values())) == 3
    tables = {p.name for p in (tmp_path / "r" / "tables").iterdir()}
    assert {"by_court.csv", *(f"by_{s}.csv" for s in slugs.values())} <= tables
    for name, slug in slugs.items():
        text = (tmp_path / "r" / "tables" / f"by_{slug}.csv").read_text(encoding="utf-8")
        assert text.splitlines()[0].startswith(f"{name},")
        assert (tmp_path / "r" / "figures" / f"criterion_by_{slug}.png").is_file()
    report = (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
    for slug in slugs.values():
        assert f"(figures/criterion_by_{slug}.png)" in report
    assert "(figures/criterion_by_court.png)" in report


@pytest.mark.parametrize("spilled", [False, True])
def test_replay_order_sorts_a_table_out_of_order_by_date_then_id(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, spilled: bool
) -> None:
    from sentencing_cli.data import generic

    if spilled:  # every table out of order goes through buckets of 6 rows on disk
        monkeypatch.setattr(generic, "GATHER_ROWS", 0)
        monkeypatch.setattr(generic, "BUCKET_ROWS", 6)
    rng = np.random.default_rng(5)
    ids = [f"k{int(i)}" for i in rng.permutation(47)]
    days = rng.integers(0, 6, 47).tolist()  # many ties on a date
    path = _keyed_csv(tmp_path / "t.csv", ids, days)
    spec = parse_generic_spec(base(id="case", date="day", target="y"))
    stream = read_generic(path, spec, batch_size=4)
    assert not stream.sorted_on_disk
    tables = list(stream)
    assert [t.num_rows for t in tables] == [4] * 11 + [3]
    # the reference: Python's sort of (date, id) pairs (ids compared as strings)
    expected = [i for _, i in sorted(zip(days, ids, strict=True))]
    assert pa.concat_tables(tables).column("case").to_pylist() == expected
    again = pa.concat_tables(list(stream)).column("case").to_pylist()  # read twice: the same
    assert again == expected
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".spill")]


def _keyed_csv(path: Path, ids: list[str], days: list[int]) -> Path:
    lines = ["case,day,y"] + [
        f"{i},{np.datetime64('2020-01-01') + d},1" for i, d in zip(ids, days, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("step", [1, 2, 3, 1 << 20])
def test_in_order_checks_ties_across_its_batches(tmp_path: Path, step: int) -> None:
    spec = parse_generic_spec(base(id="case", date="day", target="y"))

    def in_order(ids: list[str], days: list[int]) -> bool:
        path = _keyed_csv(tmp_path / "t.csv", ids, days)
        return read_generic(path, spec, batch_size=step).sorted_on_disk

    abcd = ["a", "b", "c", "d"]
    assert in_order(abcd, [1, 1, 1, 2])
    assert not in_order(["a", "b", "d", "c"], [1, 1, 1, 1])
    assert in_order(["a", "b", "d", "e"], [1, 1, 1, 2])
    assert not in_order(abcd, [1, 2, 1, 2])  # a date going back
    assert not in_order(["a", "b", "ab", "c"], [1, 1, 1, 1])  # "ab" sorts before "b"


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.one_of(st.none(), st.sampled_from(["a", "b", "c", "dd", "é", "x y"])), max_size=40),
    st.integers(1, 7),
)
def test_duplicate_ids_as_a_plain_dictionary_finds_them(ids: list[str | None], step: int) -> None:
    import tempfile

    from sentencing_cli.data.generic import check_generic

    rows = np.arange(len(ids)) + 1
    first: dict[str, int] = {}
    expected = []
    for row, v in zip(rows, ids, strict=True):  # the reference: a dict, in table order
        if v is None:
            continue
        if v in first:
            expected.append((int(row), v, int(first[v])))
        else:
            first[v] = int(row)
    spec = parse_generic_spec(base(id="case", target="y", order="row"))
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "t.parquet"
        pq.write_table(pa.table({"case": pa.array(ids, pa.string()), "y": [1.0] * len(ids)}), path)
        _stream, found, _ = check_generic(path, spec, batch_size=step)
    found = [p for p in found if "duplicate" in p.message]
    assert [(p.row, p.column) for p in found] == [(r, "case") for r, _, _ in expected]
    assert [p.message for p in found] == [
        f"duplicate id {v!r} (first at row {f})" for _, v, f in expected
    ]


def test_duplicate_ids_survive_hash_collisions(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sentencing_cli.data import keys
    from sentencing_cli.data.generic import check_generic

    # every id hashes alike: all are candidates, and only equal strings are reported
    monkeypatch.setattr(keys, "hash_strings", lambda arr: np.zeros(len(arr), np.uint64))
    spec = parse_generic_spec(base(id="case", target="y", order="row"))
    path = tmp_path / "t.csv"
    path.write_text("case,y\nx,1\ny,2\nz,3\ny,4\n", encoding="utf-8")
    _stream, found, _ = check_generic(path, spec, batch_size=3)
    assert [(p.row, p.message) for p in found] == [(4, "duplicate id 'y' (first at line 3)")]
    path.write_text("case,y\nx,1\ny,2\n", encoding="utf-8")
    stream, found, _ = check_generic(path, spec, batch_size=1)
    assert found == []
    assert stream is not None
    assert read_generic(path, spec, batch_size=1).read_all().num_rows == 2
