"""A vectorised sum-tree over a fixed number of leaves (one leaf per sampleable item).

Leaves hold non-negative masses (``priority ** alpha``); internal nodes hold the sums of their
children, so drawing a leaf with probability ``mass / total`` costs ``O(log n)``::

    tree = SumTree(capacity=1024)
    tree.set(np.array([3, 7]), np.array([1.0, 2.0]))
    leaves = tree.find(rng.uniform(0, tree.total, size=256))   # 256 draws, one numpy pass per level

Batched updates recompute each touched parent once per level, so a batch of B updates costs
``O(B log n)`` in numpy, not a Python loop per leaf.
"""

from __future__ import annotations

import numpy as np


class SumTree:
    """Sums over ``capacity`` leaves, stored as a flat array with the root at index 1."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._leaf0 = 1 << int(np.ceil(np.log2(max(capacity, 2))))
        self._depth = self._leaf0.bit_length() - 1
        self._nodes = np.zeros(2 * self._leaf0, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self._nodes[1])

    def get(self, leaves: np.ndarray) -> np.ndarray:
        """Masses of the given leaf indices."""
        return self._nodes[self._leaf0 + np.asarray(leaves, dtype=np.int64)]

    def set(self, leaves: np.ndarray, masses: np.ndarray) -> None:
        """Sets leaf masses (a later duplicate wins) and refreshes the sums above them."""
        leaves = np.asarray(leaves, dtype=np.int64).reshape(-1)
        masses = np.asarray(masses, dtype=np.float64).reshape(-1)
        if leaves.size == 0:
            return
        if leaves.min() < 0 or leaves.max() >= self.capacity:
            raise IndexError(f"leaf index outside [0, {self.capacity})")
        if not np.all(masses >= 0) or not np.all(np.isfinite(masses)):
            raise ValueError("sum-tree masses must be finite and >= 0")
        nodes = self._nodes
        nodes[self._leaf0 + leaves] = masses  # fancy assignment: the last duplicate wins
        idx = np.unique((self._leaf0 + leaves) >> 1)
        while idx.size and idx[0] >= 1:
            nodes[idx] = nodes[2 * idx] + nodes[2 * idx + 1]
            if idx[0] == 1:
                break
            idx >>= 1  # still sorted: dropping adjacent repeats is a unique without another sort
            if idx.size > 1:
                idx = idx[np.concatenate(([True], idx[1:] != idx[:-1]))]

    def find(self, values: np.ndarray) -> np.ndarray:
        """For each value in [0, total), the leaf whose cumulative mass interval contains it."""
        values = np.asarray(values, dtype=np.float64).copy()
        node = np.ones(values.shape, dtype=np.int64)
        nodes = self._nodes
        for _ in range(self._depth):
            left = 2 * node
            left_mass = nodes[left]
            go_right = (values >= left_mass) & (nodes[left + 1] > 0)
            values = np.where(go_right, values - left_mass, values)
            node = np.where(go_right, left + 1, left)
        leaves = node - self._leaf0
        # Floating-point slack can land on a zero-mass leaf at an interval's edge; such draws move to the
        # nearest leaf with mass on the left (rare, and only when masses differ by many orders).
        bad = nodes[node] <= 0
        if bad.any():
            nz = np.flatnonzero(nodes[self._leaf0 : self._leaf0 + self.capacity] > 0)
            if nz.size == 0:
                raise ValueError("cannot sample from a sum-tree with zero total mass")
            pos = np.clip(np.searchsorted(nz, leaves[bad]), 0, nz.size - 1)
            leaves[bad] = nz[pos]
        return leaves

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Stratified draws: one uniform per equal slice of the total mass (lower variance than i.i.d.)."""
        total = self.total
        if total <= 0:
            raise ValueError("cannot sample from a sum-tree with zero total mass")
        u = (np.arange(n) + rng.random(n)) * (total / n)
        return self.find(np.minimum(u, np.nextafter(total, 0)))
