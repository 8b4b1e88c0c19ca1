"""phi computed from the column buffers in one compiled call (``Featuriser._phi_from_columns``,
``data/phi.py``'s ``fill_phi_columns``) is the matrix of the feature-by-feature path
(``_phi_by_column``) bit for bit: integer, float and boolean columns with and without empty
cells, every derived feature, interactions of features that are not features themselves,
tables sliced at any row (bitmaps not starting on a byte) or in several chunks. And the replay's
second featuriser, given what the first derived (``Known``), makes the same batches."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from sentencing_cli.data.features import (
    DERIVED_FLAGS,
    DERIVED_NUMERIC,
    FeatureSpec,
    Featuriser,
    Known,
    case_tier_codes,
    load_feature_spec,
)

INTS = ("victims_slight", "victims_minor", "victims_serious", "victims_dead", "disability_grade")
BOOLS = ("surrender", "confession", "weapon", "cruel_means", "recidivist", "accessory")

#: Every derived feature, integer and boolean columns, a float column (a statutory bound) and
#: interactions, two of whose operands (victims_dead, weapon) are no feature of their own.
SPEC = FeatureSpec(
    numeric=("victims_slight", "victims_minor", "statutory_min_months", *DERIVED_NUMERIC),
    flags=("surrender", "confession", "cruel_means", *DERIVED_FLAGS),
    interactions=(
        ("tier_serious", "surrender"),
        ("victims_dead", "weapon"),
        ("disability_severity", "minor_offender"),
        ("statutory_min_months", "confession"),
    ),
    categorical=("province",),
    max_levels={"province": 3},
)


def table(rng: np.random.Generator, n: int, start: int = 0, empty: float = 0.3) -> pa.Table:
    """A canonical table of ``n`` random cases, about ``empty`` of most cells empty."""

    def mask() -> np.ndarray:
        return rng.random(n) < empty

    cols: dict[str, pa.Array] = {
        "case_id": pa.array([f"c{start + i:07d}" for i in range(n)]),
        "judgment_date": pa.array(np.full(n, 18000, np.int32), pa.date32()),
        "sentence_months": pa.array(rng.integers(1, 100, n).astype(float), mask=mask()),
        "sentence_type": pa.array(rng.choice(["fixed_term", "life", None], n).tolist()),
        "province": pa.array(rng.choice(["A", "B", "C", "D", "E", None], n).tolist()),
        "defendant_age": pa.array(rng.integers(10, 90, n), pa.int64(), mask=mask()),
        "statutory_min_months": pa.array(rng.random(n) * 30, mask=mask()),
        "statutory_max_months": pa.array(30 + rng.random(n) * 30, mask=mask()),
        "row": pa.array(np.arange(start, start + n) + 1, pa.int64()),
    }
    for c in INTS:
        values = rng.integers(0, 12 if c == "disability_grade" else 3, n)
        cols[c] = pa.array(values, pa.int64(), mask=mask() if c != "victims_minor" else None)
    for c in BOOLS:
        cols[c] = pa.array(rng.random(n) < 0.4, pa.bool_(), mask=mask() if c != "weapon" else None)
    return pa.table(cols)


def by_column(feat: Featuriser, t: pa.Table) -> np.ndarray:
    slots = np.stack([feat._slots(c, t.column(c), grow=False) for c in feat.spec.categorical])
    offsets = np.array([feat._offsets[c] for c in feat.spec.categorical])
    return feat._phi_by_column(t, case_tier_codes(t), slots, offsets, None)


@pytest.mark.parametrize("empty", [0.0, 0.3, 1.0])
def test_phi_from_the_columns_is_phi_by_column(empty: float) -> None:
    rng = np.random.default_rng(7)
    t = table(rng, 203, empty=empty)
    feat = Featuriser(SPEC)
    batch = feat.transform(t)
    expected = by_column(feat, t)
    assert batch.phi.tobytes() == expected.tobytes()
    assert feat._stack is not None  # (the compiled path made it)
    # and phi is what the features say, here by hand for a few
    names = feat.names
    dead = t.column("victims_dead").fill_null(0).to_numpy().astype(float)
    weapon = t.column("weapon").to_numpy(zero_copy_only=False).astype(float)
    assert np.array_equal(batch.phi[:, names.index("victims_dead:weapon")], dead * weapon)
    grade = t.column("disability_grade").to_numpy(zero_copy_only=False)
    severity = np.where(np.isnan(grade.astype(float)), 0.0, 11.0 - grade.astype(float))
    assert np.array_equal(batch.phi[:, names.index("disability_severity")], severity)


@pytest.mark.parametrize("start", [1, 3, 8, 13])
def test_sliced_and_chunked_tables_read_their_own_rows(start: int) -> None:
    rng = np.random.default_rng(start)
    whole = table(rng, 150)
    sliced = whole.slice(start, 100)  # (bitmaps from bit `start` of their first byte)
    chunked = pa.concat_tables([whole.slice(0, 37), whole.slice(37, 63)])
    assert chunked.column("surrender").num_chunks == 2
    for t in (sliced, chunked):
        feat = Featuriser(SPEC)
        got = feat._phi_from_columns(
            t,
            case_tier_codes(t),
            np.full((1, t.num_rows), -1),
            np.array([feat._offsets["province"]]),
            None,
        )
        assert got is not None
        expected = by_column(Featuriser(SPEC), t)[:, : feat._offsets["province"]]
        assert got[:, : feat._offsets["province"]].tobytes() == expected.tobytes()


def test_the_bundled_spec_and_a_buffer_reused_for_batches_of_other_sizes() -> None:
    rng = np.random.default_rng(3)
    spec = load_feature_spec(None)
    missing = [c for c in spec.flags if c not in DERIVED_FLAGS]
    feat, other = Featuriser(spec), Featuriser(spec)
    out = np.empty((300, feat.dim))
    for n in (300, 17, 250):
        t = table(rng, n)
        for c in missing:
            if c not in t.column_names:
                t = t.append_column(c, pa.array(rng.random(n) < 0.5, mask=rng.random(n) < 0.2))
        phi = feat.transform(t, out=out).phi
        assert (
            phi.tobytes()
            == other._phi_by_column(
                t,
                case_tier_codes(t),
                np.stack([other._slots("province", t.column("province"))]),
                np.array([other._offsets["province"]]),
                None,
            ).tobytes()
        )


def test_an_integer_not_exact_in_float64_falls_back_and_raises_as_before() -> None:
    rng = np.random.default_rng(4)
    t = table(rng, 20, empty=0.0)
    values = t.column("victims_slight").to_numpy().copy()
    values[5] = 2**53 + 1
    t = t.set_column(t.column_names.index("victims_slight"), "victims_slight", pa.array(values))
    feat = Featuriser(SPEC)
    slots, offsets = np.full((1, 20), -1), np.array([feat._offsets["province"]])
    assert feat._phi_from_columns(t, case_tier_codes(t), slots, offsets, None) is None
    with pytest.raises(pa.ArrowInvalid, match="not in range"):
        feat.transform(t)
    values[5] = 2**53  # exact: the compiled path takes it
    t = t.set_column(t.column_names.index("victims_slight"), "victims_slight", pa.array(values))
    assert feat._phi_from_columns(t, case_tier_codes(t), slots, offsets, None) is not None


def test_a_featuriser_given_what_another_derived_makes_the_same_batches() -> None:
    rng = np.random.default_rng(5)
    first, again = Featuriser(SPEC), Featuriser(SPEC)
    before = {c: len(v) for c, v in first.vocabulary.items()}
    for i in range(4):  # (new provinces come in later batches; slots fill, then <other>)
        t = table(rng, 40 + i, start=100 * i)
        b1 = first.transform(t)
        known = Known.of(b1, first, before)
        b2 = again.transform(t, known=Known(known.table(), known.levels))
        for name in ("phi", "y", "lower", "upper", "learn", "offset", "oracle", "row", "slots"):
            x, y = getattr(b1, name), getattr(b2, name)
            assert (x is None and y is None) or np.asarray(x).tobytes() == np.asarray(y).tobytes()
        assert b1.arrow("tier").equals(b2.arrow("tier"))
        assert again.vocabulary == first.vocabulary
        assert list(again.vocabulary["province"]) == list(first.vocabulary["province"])
    assert again.to_dict() == first.to_dict()
    with pytest.raises(ValueError, match="known arrays of 43 cases for a batch of 7"):
        again.transform(t.slice(0, 7), known=known)


@pytest.mark.parametrize("start", [0, 5])
def test_the_flag_columns_are_the_flags_in_phi(start: int) -> None:
    rng = np.random.default_rng(6)
    t = table(rng, 120).slice(start)
    feat = Featuriser(SPEC)
    batch = feat.transform(t)
    assert set(batch.flag_columns) == set(SPEC.flags)  # (the compiled path: all of them)
    for name in SPEC.flags:
        in_phi = batch.phi[:, feat.names.index(name)] != 0.0
        given = batch.flag_columns[name]
        assert given.null_count == 0
        assert np.array_equal(given.to_numpy(zero_copy_only=False), in_phi), name
    # a column of a type the compiled path does not read (int32): phi by column, the derived
    # flags left to phi
    col = t.column("victims_slight").cast(pa.int32())
    other = t.set_column(t.column_names.index("victims_slight"), "victims_slight", col)
    batch = feat.transform(other)
    assert feat._plan(other) is None
    k = feat._offsets["province"]  # (the dense features: the slots depend on the vocabulary)
    assert batch.phi[:, :k].tobytes() == by_column(Featuriser(SPEC), other)[:, :k].tobytes()
    assert set(batch.flag_columns) == {"surrender", "confession", "cruel_means"}
    batch = feat.transform(t)  # (and back)
    assert set(batch.flag_columns) == set(SPEC.flags)


@pytest.mark.parametrize("offset", [None, "lower"])
def test_the_learned_rows_only_and_the_fit_on_them(offset: str | None) -> None:
    from dataclasses import replace

    from sentencing_cli.engine.references import NormalEquations
    from sentencing_cli.pipeline.replay import fit_hindsight, initial_states

    rng = np.random.default_rng(8)
    tables = [table(rng, n, start=1000 * i) for i, n in enumerate((90, 1, 60, 75))]
    spec = replace(SPEC, offset=offset)
    full, packed = Featuriser(spec), Featuriser(spec)
    ne = NormalEquations(full.dim)
    ne.CHUNK = 16  # (chunks across batches: the order of the rows matters)
    batches = []
    for t in tables:
        b = full.transform(t)
        p = packed.transform(t, learned_only=True)
        assert p.phi_learned_only
        assert not b.phi_learned_only
        assert p.phi.shape[0] == int(b.learn.sum()) < t.num_rows or t.num_rows == 1
        assert p.phi.tobytes() == b.phi[b.learn].tobytes()
        assert p.y.tobytes() == b.y.tobytes()
        assert p.learn.tobytes() == b.learn.tobytes()
        ne.add(b.phi, b.y, b.learn, b.offset if b.offset is not None else 0.0)
        batches.append(p)
    from sentencing_cli.engine.config import engine_configs, reference_configs

    refs = {"hindsight_ols": reference_configs(engine_configs())["hindsight_ols"]}
    states = initial_states(refs, full.dim)
    NormalEquations.CHUNK, chunk = 16, NormalEquations.CHUNK
    try:
        fitted = fit_hindsight(iter(batches), states)
    finally:
        NormalEquations.CHUNK = chunk
    assert fitted["hindsight_ols"].theta.tobytes() == ne.solve().tobytes()


@pytest.mark.parametrize("offset", [None, "lower", "statutory_max_months"])
def test_the_replay_spills_only_the_columns_its_featuriser_reads(offset: str | None) -> None:
    from dataclasses import replace

    from sentencing_cli.pipeline.replay import _replay_columns

    spec = replace(SPEC, offset=offset)
    rng = np.random.default_rng(9)
    t = table(rng, 64).append_column("true_mean_months", pa.array(rng.random(64)))
    t = t.append_column("defendant_sex", pa.array(["m"] * 64))
    first, again = Featuriser(spec), Featuriser(spec)
    before = {c: len(v) for c, v in first.vocabulary.items()}
    b1 = first.transform(t)
    known = Known.of(b1, first, before)
    kept = t.select(_replay_columns(spec)(t))
    assert "sentence_months" not in kept.column_names
    assert "defendant_sex" not in kept.column_names
    assert ("statutory_max_months" in kept.column_names) == (offset == "statutory_max_months")
    b2 = again.transform(kept, known=known)
    for name in ("phi", "y", "lower", "upper", "learn", "offset", "oracle", "row"):
        x, y = getattr(b1, name), getattr(b2, name)
        assert (x is None and y is None) or np.asarray(x).tobytes() == np.asarray(y).tobytes()
    for name in ("case_id", "sentence_type", "province", "tier"):
        assert b1.arrow(name).equals(b2.arrow(name))
    assert list(b1.flag_columns) == list(b2.flag_columns)
