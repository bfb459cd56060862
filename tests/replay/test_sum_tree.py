"""The vectorised sum-tree against plain numpy cumulative sums."""

from __future__ import annotations

import numpy as np
import pytest

from replay.sum_tree import SumTree


@pytest.mark.parametrize("capacity", [1, 5, 64, 1000])
def test_totals_and_find_match_cumsum(capacity):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    masses = np.zeros(capacity)
    for _ in range(5):
        idx = rng.integers(0, capacity, size=max(1, capacity // 3))
        val = rng.random(idx.size) * (rng.random(idx.size) > 0.3)
        tree.set(idx, val)
        masses[idx] = val  # numpy's fancy assignment: last duplicate wins, as in the tree
        assert tree.total == pytest.approx(masses.sum(), rel=1e-12, abs=1e-12)
    if masses.sum() == 0:
        masses[0] = 1.0
        tree.set([0], [1.0])
    u = rng.random(500) * masses.sum()
    expected = np.searchsorted(np.cumsum(masses), u, side="right")
    np.testing.assert_array_equal(tree.find(u), expected)
    assert np.all(masses[tree.find(u)] > 0)


def test_sample_frequencies_follow_masses():
    tree = SumTree(4)
    tree.set(np.arange(4), [1.0, 0.0, 3.0, 4.0])
    rng = np.random.default_rng(0)
    counts = np.bincount(np.concatenate([tree.sample(rng, 100) for _ in range(200)]), minlength=4)
    np.testing.assert_allclose(counts / counts.sum(), [0.125, 0.0, 0.375, 0.5], atol=0.01)
    assert counts[1] == 0


def test_bad_input_rejected():
    tree = SumTree(3)
    with pytest.raises(IndexError):
        tree.set([3], [1.0])
    with pytest.raises(ValueError):
        tree.set([0], [np.nan])
    with pytest.raises(ValueError):
        tree.sample(np.random.default_rng(0), 4)


@pytest.mark.parametrize("capacity", [2, 7, 300])
def test_every_internal_node_is_the_sum_of_its_children(capacity):
    """Batched updates refresh each touched parent once per level; none may be skipped."""
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    for _ in range(20):
        idx = rng.integers(0, capacity, size=rng.integers(1, 2 * capacity))  # unsorted, with repeats
        tree.set(idx, rng.random(idx.size))
        nodes = tree._nodes
        inner = np.arange(1, tree._leaf0)
        np.testing.assert_allclose(nodes[inner], nodes[2 * inner] + nodes[2 * inner + 1], rtol=1e-12, atol=0)
