"""group_median given its groups as codes (``GroupCodes``, what a dictionary column holds) instead
of a label per case: the same predictions and states, checked against medians computed here by
hand (``statistics.median`` over each group's past targets)."""

from __future__ import annotations

import statistics

import numpy as np
import pyarrow as pa

from sentencing_cli.engine.config import EngineConfig
from sentencing_cli.engine.references import GroupCodes, MedianState, group_median
from sentencing_cli.pipeline import replay as rp


def by_hand(
    y: np.ndarray, learn: np.ndarray, labels: list[str], past: dict[str, list[float]]
) -> list[float]:
    """Each case's group median of the past learned targets; the overall one for a group's
    first case; 0 with no past target at all."""
    groups = {k: list(v) for k, v in past.items()}
    overall = [v for vs in past.values() for v in vs]
    out = []
    for value, ok, g in zip(y.tolist(), learn.tolist(), labels, strict=True):
        if groups.get(g):
            out.append(statistics.median(groups[g]))
        elif overall:
            out.append(statistics.median(overall))
        else:
            out.append(0.0)
        if ok:
            groups.setdefault(g, []).append(value)
            overall.append(value)
    return out


def test_codes_with_a_label_no_case_has() -> None:
    y = np.array([10.0, 2.0, 20.0, 4.0])
    coded = GroupCodes(np.array([0, 1, 0, 1]), ("a", "b", "c"))  # "c": in the dictionary only
    pred, states, overall = group_median(y, np.ones(4, bool), coded, {}, MedianState())
    assert pred.tolist() == [0.0, 10.0, 10.0, 2.0]  # by hand (see group_median's doctest)
    assert sorted(states) == ["a", "b"]  # no state for a group without cases
    assert states["a"].to_dict() == {"values": [10.0, 20.0], "counts": [1, 1]}
    assert overall.size == 4


def test_a_none_label_is_the_empty_group() -> None:
    past = {"": MedianState(np.array([5.0]), np.array([1])), "x": MedianState()}
    coded = GroupCodes(np.array([0, 1, 0]), (None, "x"))
    y = np.array([7.0, 1.0, 9.0])
    pred, states, _ = group_median(y, np.ones(3, bool), coded, past, MedianState())
    # case 0 in "" (past {5}): 5; case 1 in "x" (no past of its own): the overall median of
    # the cases learned so far, {7}; case 2 in "" (past {5, 7}): 6
    assert pred.tolist() == [5.0, 7.0, 6.0]
    assert states[""].to_dict() == {"values": [5.0, 7.0, 9.0], "counts": [1, 1, 1]}


def test_codes_and_labels_agree_with_medians_by_hand() -> None:
    rng = np.random.default_rng(12)
    names = (None, "minor", "serious", "grave", "unused")
    states: dict[str, MedianState] = {}
    overall = MedianState()
    states_l: dict[str, MedianState] = {}
    overall_l = MedianState()
    past: dict[str, list[float]] = {}
    for _ in range(5):  # five batches, the states carried over
        n = int(rng.integers(0, 40))
        codes = rng.integers(0, 4, n)
        y = rng.integers(0, 12, n).astype(float)
        learn = rng.uniform(size=n) > 0.2
        labels = ["" if names[c] is None else names[c] for c in codes]
        expected = by_hand(y, learn, labels, past)
        for g, value, ok in zip(labels, y.tolist(), learn.tolist(), strict=True):
            if ok:
                past.setdefault(g, []).append(value)
        pred, states, overall = group_median(y, learn, GroupCodes(codes, names), states, overall)
        objects = np.array([names[c] for c in codes], dtype=object)
        pred_l, states_l, overall_l = group_median(y, learn, objects, states_l, overall_l)
        assert pred.tolist() == expected
        assert pred.tobytes() == pred_l.tobytes()
        assert {k: v.to_dict() for k, v in states.items()} == {
            k: v.to_dict() for k, v in states_l.items()
        }
        assert overall.to_dict() == overall_l.to_dict()


def test_a_case_batch_gives_its_tier_as_codes_and_a_stopped_replay_slices_them() -> None:
    tier = pa.DictionaryArray.from_arrays(
        pa.array([0, 2, 0, 2, 1], pa.int8()), pa.array(["minor", "serious", "grave"])
    )
    from sentencing_cli.data.features import CaseBatch

    batch = CaseBatch(
        case_id=pa.array(list("abcde")), judgment_date=None, phi=np.ones((5, 1)),
        y=np.array([3.0, 30.0, 5.0, 40.0, 8.0]), lower=np.ones(5), upper=np.full(5, 99.0),
        learn=np.ones(5, bool), sentence_type=None, tier=tier, province=None, oracle=None,
        row=np.arange(1, 6),
    )  # fmt: skip
    groups = rp.batch_groups(batch)
    assert isinstance(groups, GroupCodes)
    assert [groups.labels[c] for c in groups.codes] == ["minor", "grave", "minor", "grave",
                                                        "serious"]  # fmt: skip
    state = rp.initial_states({"group_median": EngineConfig(rule="group_median")}, 1)
    whole = rp._replay_one(batch, state["group_median"])
    first = rp._replay_one(batch, state["group_median"], 3)  # (the divergence report's replay)
    # by hand: a: 0 (nothing past); c (grave, first): the median of {3}; c (minor): its {3};
    # then grave {30}; serious, first: the median of {3, 30, 5, 40} = 17.5
    assert whole.predictions.tolist() == [0.0, 3.0, 3.0, 30.0, 17.5]
    assert first.predictions.tolist() == [0.0, 3.0, 3.0]
