"""phi filled from the dense stack whatever its layout (padded rows, a transposed or a float32
stack, a buffer reused for a smaller or a larger batch), against phi built here by hand in numpy."""

from __future__ import annotations

import numpy as np
import pytest

from sentencing_cli.data.phi import DENSE_PAD, dense_stack, fill_phi


def by_hand(dense: np.ndarray, slots: np.ndarray, offsets: np.ndarray, dim: int) -> np.ndarray:
    n = dense.shape[1]
    phi = np.zeros((n, dim))
    phi[:, : dense.shape[0]] = np.asarray(dense, np.float64).T
    for c, off in enumerate(offsets):
        rows = np.flatnonzero(slots[c] >= 0)
        phi[rows, off + slots[c, rows]] = 1.0
    return phi


def example(rng: np.random.Generator, n: int, k: int = 5) -> tuple[np.ndarray, np.ndarray]:
    dense = rng.integers(0, 4, size=(k, n)).astype(np.float64)
    slots = rng.integers(-1, 3, size=(2, n))
    return dense, slots


@pytest.mark.parametrize("layout", ["padded", "contiguous", "transposed", "float32"])
def test_phi_is_the_same_from_every_layout_of_the_stack(layout: str) -> None:
    rng = np.random.default_rng(1)
    dense, slots = example(rng, 37)
    offsets = np.array([5, 9])
    expected = by_hand(dense, slots, offsets, 13)
    if layout == "padded":
        given = dense_stack(5, 37)
        given[:] = dense
        assert given.strides == ((37 + DENSE_PAD) * 8, 8)
    elif layout == "contiguous":
        given = dense.copy()
    elif layout == "transposed":
        given = np.asfortranarray(dense)  # (columns contiguous: copied before the fill)
    else:
        given = dense.astype(np.float32)
    assert np.array_equal(fill_phi(None, given, slots, offsets, 13), expected)


def test_the_stack_buffer_serves_a_smaller_batch_and_grows_for_a_larger_one() -> None:
    rng = np.random.default_rng(2)
    first = dense_stack(5, 40)
    smaller = dense_stack(5, 11, first.base)
    assert smaller.base is first.base
    larger = dense_stack(5, 90, first.base)
    assert larger.base is not first.base
    assert larger.shape == (5, 90)
    out = np.empty((90, 13))
    for stack in (smaller, larger):  # each filled, its phi built through the same buffer
        dense, slots = example(rng, stack.shape[1])
        stack[:] = dense
        phi = fill_phi(out, stack, slots, np.array([5, 9]), 13)
        assert np.array_equal(phi, by_hand(dense, slots, np.array([5, 9]), 13))
