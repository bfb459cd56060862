"""SegmentIndex: one combined evict-and-add update gives the state of a removal followed by an add."""

from __future__ import annotations

import numpy as np
import pytest

from replay.index import SegmentIndex


def _state(index: SegmentIndex) -> tuple:
    seqs = index.seqs()
    return (
        seqs,
        index.priorities(seqs).tolist(),
        index.count,
        index.nbytes,
        index.max_priority,
        index.tree._nodes.tolist(),
    )


@pytest.mark.parametrize("batch", [1, 3, 8])
def test_replace_matches_remove_then_add(batch):
    rng = np.random.default_rng(batch)
    a, b = SegmentIndex(8, 4, 0.6), SegmentIndex(8, 4, 0.6)
    next_seq = 0
    for _ in range(12):
        seqs = list(range(next_seq, next_seq + batch))
        next_seq += batch
        prios = [rng.random(4) * (rng.random(4) > 0.25) for _ in seqs]  # some invalid (0) steps
        sizes = rng.integers(1, 100, batch).tolist()
        evict = a.oldest(max(0, len(a) + batch - a.capacity))
        a.remove(evict)
        a.add(seqs, prios, sizes)
        b.replace(b.oldest(max(0, len(b) + batch - b.capacity)), seqs, prios, sizes)
        assert _state(a) == _state(b)
        assert len(b) == min(next_seq, 8)
        live = np.array(b.priorities(b.seqs()))
        assert b.total == pytest.approx(np.where(live > 0, live**0.6, 0).sum(), rel=1e-12)
        assert b.count == np.count_nonzero(live)


def test_replace_refuses_more_than_fits_and_non_oldest():
    index = SegmentIndex(2, 1, 1.0)
    index.add([0, 1], [np.ones(1), np.ones(1)], [1, 1])
    with pytest.raises(IndexError):
        index.replace([], [2], [np.ones(1)], [1])
    with pytest.raises(AssertionError):
        index.replace([1], [2], [np.ones(1)], [1])
