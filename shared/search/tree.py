"""The batched search tree: preallocated flat arrays over (row, node) and (row, node, action).

Node ``n`` of batch row ``b`` lives at flat index ``b * stride + n`` with ``stride = num_simulations + 2``:
nodes ``0..S`` are real (node 0 is the root, node ``i`` is created by simulation ``i``) and node ``S + 1``
is a per-row *dummy*. Every unvisited child points at the row's dummy, the dummy points at itself, and
its edges carry reward 0 and discount 1. Rows whose simulation path has ended therefore keep walking
(and backing up) through their dummy with plain arithmetic, so no step needs a mask or ``np.where``.

Children arrays are ``[rows * stride, A]``; an edge (flat node ``f``, action ``a``) is the *slot*
``f * A + a`` of their 1-D views (``*_flat``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

F32 = np.float32
TINY = np.finfo(np.float32).tiny


def row_max(x: np.ndarray) -> np.ndarray:
    """Max over the last axis of a C-contiguous [K, A] array. min/max are exact in any order, and
    argmax + gather is ~4x faster than numpy's row-wise ``max(axis=1)`` on short rows."""
    return x.reshape(-1)[np.arange(0, x.size, x.shape[1]) + x.argmax(axis=1)]


def row_min(x: np.ndarray) -> np.ndarray:
    """Min over the last axis of a C-contiguous [K, A] array (see :func:`row_max`)."""
    return x.reshape(-1)[np.arange(0, x.size, x.shape[1]) + x.argmin(axis=1)]


def softmax(x: np.ndarray) -> np.ndarray:
    """float32 softmax over the last axis of [K, A], in jax.nn.softmax's order of operations."""
    e = np.exp(x - row_max(x)[:, None])
    e /= e.sum(axis=-1, keepdims=True)
    return e


def _tree_map(fn: Any, x: Any, *rest: Any) -> Any:
    """Applies ``fn`` to the leaves of tuples/lists/dicts (embeddings may be small pytrees)."""
    if isinstance(x, dict):
        return {k: _tree_map(fn, x[k], *(r[k] for r in rest)) for k in x}
    if isinstance(x, (tuple, list)):
        return type(x)(_tree_map(fn, *items) for items in zip(x, *rest))
    return fn(x, *rest)


def _empty_like_rows(x: Any, rows: int) -> Any:
    """A buffer of ``rows`` rows shaped like ``x[0]``: np.empty for numpy, ``x.new_empty`` for torch
    (same dtype and device), so the search never imports torch."""
    shape = (rows, *tuple(x.shape[1:]))
    if isinstance(x, np.ndarray):
        return np.empty(shape, dtype=x.dtype)
    if hasattr(x, "new_empty"):
        return x.new_empty(shape)
    raise TypeError(f"embedding leaf of type {type(x).__name__} is neither a numpy array nor a tensor")


class Tree:
    """Search state for ``B`` rows; all fields are flat numpy arrays (see the module doc)."""

    def __init__(
        self,
        batch_size: int,
        num_actions: int,
        num_simulations: int,
        q_bounds: bool = False,
        track_visited: bool = False,
    ):
        B, A, S = batch_size, num_actions, num_simulations
        self.batch_size, self.num_actions, self.num_simulations = B, A, S
        self.stride = S + 2
        self.dummy_local = S + 1
        rows = B * self.stride
        self.row_base = np.arange(B, dtype=np.intp) * self.stride  # [B] flat index of each row's root
        self.dummy = self.row_base + self.dummy_local  # [B] flat index of each row's dummy
        self.is_real = np.ones(rows, dtype=bool)  # [rows] False at dummies
        self.is_real[self.dummy] = False

        self.node_visits = np.zeros(rows, F32)  # [rows] visit count (float32: exact, no int promotion)
        self.node_values = np.zeros(rows, F32)  # [rows] running mean of backed-up values incl. raw value
        self.raw_values = np.zeros(rows, F32)  # [rows] network value at expansion
        self.parents = np.full(rows, -1, np.intp)  # [rows] flat parent index, -1 for root/unused
        self.action_from_parent = np.full(rows, -1, np.intp)  # [rows]
        self.depth = np.zeros(rows, np.intp)  # [rows] edges from the root
        # [rows] cached selection: the slot (f * A + a) this node picks next; dummies pick their slot 0.
        self.choice = np.arange(rows, dtype=np.intp) * A

        # [rows, A] flat child index; unvisited -> the row's dummy.
        self.children_index = np.repeat(self.dummy, A * self.stride).reshape(rows, A)
        self.children_prior_logits = np.zeros((rows, A), F32)
        self.children_prior_probs = np.zeros((rows, A), F32)  # softmax of the logits, cached
        self.children_visits = np.zeros((rows, A), F32)
        self.children_rewards = np.zeros((rows, A), F32)
        self.children_discounts = np.zeros((rows, A), F32)
        self.children_discounts[self.dummy] = 1.0  # dummy edges pass the backed-up value through
        self.children_values = np.zeros((rows, A), F32)
        self.children_q = np.zeros((rows, A), F32)  # reward + discount * value; 0 while unvisited
        self.visits_sum = np.zeros(rows, F32)  # [rows] sum of child visits (integers: exact in any order)
        self.visits_max = np.zeros(rows, F32)  # [rows] max child visits (only grows)
        self.q_bounds = q_bounds
        if q_bounds:  # q with +inf / -inf for unvisited children: min/max over visited ones, no masks
            self.children_q_lo = np.full((rows, A), np.inf, F32)
            self.children_q_hi = np.full((rows, A), -np.inf, F32)
        self.track_visited = track_visited
        if track_visited:  # compact per-node lists of visited children, for pUCT's sparse fast path
            width = max(1, min(A, S))
            self.visited_actions = np.zeros((width, rows), np.intp)  # [W, rows] in first-visit order; pad 0
            self.num_visited = np.zeros(rows, np.intp)  # [rows] length of each list
            # [rows, A] prior probs of unvisited children, -inf once visited (and at invalid root actions)
            self.probs_unvisited = np.zeros((rows, A), F32)
            # The best unvisited child by prior (first index on ties), its prior, and whether every other
            # unvisited child's prior is clearly lower (so that c * p keeps it strictly best for any c > 0).
            self.best_unvisited = np.zeros(rows, np.intp)
            self.best_unvisited_prob = np.full(rows, -np.inf, F32)
            self.best_unvisited_safe = np.zeros(rows, bool)
            self._col = np.arange(A)
        self.embeddings: Any = None  # [rows, ...] buffer, created from the root embedding
        self.max_tree_depth = 0

        self.children_index_flat = self.children_index.reshape(-1)
        self.children_visits_flat = self.children_visits.reshape(-1)
        self.children_rewards_flat = self.children_rewards.reshape(-1)
        self.children_discounts_flat = self.children_discounts.reshape(-1)
        self.children_values_flat = self.children_values.reshape(-1)
        self.children_q_flat = self.children_q.reshape(-1)

    # -- embeddings ------------------------------------------------------------------------------
    def write_embedding(self, nodes: np.ndarray, emb: Any) -> None:
        if self.embeddings is None:
            rows = self.batch_size * self.stride
            self.embeddings = _tree_map(lambda x: _empty_like_rows(x, rows), emb)

        def put(buf: Any, x: Any) -> None:
            buf[nodes] = x

        _tree_map(put, self.embeddings, emb)

    def gather_embedding(self, nodes: np.ndarray) -> Any:
        return _tree_map(lambda buf: buf[nodes], self.embeddings)

    # -- node updates ----------------------------------------------------------------------------
    def write_node(
        self, nodes: np.ndarray, prior_logits: np.ndarray, value: np.ndarray, emb: Any, all_new: bool = True
    ) -> None:
        """(Re-)expands ``nodes`` [B]: new priors and raw value; the node value restarts at the raw value.
        ``all_new=False`` when some nodes are re-expanded (max_depth) and may have visited children."""
        probs = softmax(prior_logits)
        self.children_prior_logits[nodes] = prior_logits
        self.children_prior_probs[nodes] = probs
        if self.track_visited:
            if not all_new:
                probs = np.where(self.children_visits[nodes] > 0, F32(-np.inf), probs)
            self.probs_unvisited[nodes] = probs  # the caller refreshes the best-unvisited cache
        self.raw_values[nodes] = value
        self.node_values[nodes] = value
        self.node_visits[nodes] += 1.0
        self.write_embedding(nodes, emb)

    def record_first_visits(self, parents: np.ndarray, slots: np.ndarray, leaves: np.ndarray) -> None:
        """Marks the edges (flat parent [F], slot [F]) as visited in the compact lists (unique parents) and
        refreshes the best-unvisited cache of those parents and of the just written ``leaves``."""
        if not self.track_visited:
            return
        self.probs_unvisited.reshape(-1)[slots] = -np.inf
        count = self.num_visited[parents]
        self.visited_actions[count, parents] = slots - parents * self.num_actions
        self.num_visited[parents] = count + 1
        self.refresh_best_unvisited(np.concatenate([parents, leaves]))

    def refresh_best_unvisited(self, nodes: np.ndarray, probs: np.ndarray | None = None) -> None:
        """Recomputes the best-unvisited cache of ``nodes`` from ``probs_unvisited`` (or ``probs``, its rows).

        pUCT scores an unvisited child ``c * p``. Rounding is monotone, so the first max of ``p`` stays a max
        of ``c * p``; it stays the *first* max unless a lower-index child's prior is within a few ulps,
        which marks the node unsafe (the selector then scores its row densely).
        """
        pu = self.probs_unvisited[nodes] if probs is None else probs
        best = pu.argmax(axis=1)
        p = pu.reshape(-1)[np.arange(0, pu.size, pu.shape[1]) + best]
        lower = row_max(np.where(self._col < best[:, None], pu, F32(-np.inf)))
        safe = (lower < p * F32(1.0 - 2.0**-20)) & (p > F32(1e-30))
        safe |= p == -np.inf  # nothing unvisited: argmax of all -inf is 0 either way
        self.best_unvisited[nodes] = best
        self.best_unvisited_prob[nodes] = p
        self.best_unvisited_safe[nodes] = safe

    def qvalues(self, nodes: np.ndarray) -> np.ndarray:
        """[K, A] reward + discount * child value (0 for unvisited children)."""
        return self.children_rewards[nodes] + self.children_discounts[nodes] * self.children_values[nodes]


__all__ = ["F32", "TINY", "Tree", "row_max", "row_min", "softmax"]
