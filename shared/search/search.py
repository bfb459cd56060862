"""The batched search loop (mctx's ``search``): simulate, expand, back up, ``num_simulations`` times.

Semantics (mctx v0.0.71):
- Building the tree counts one visit: the root ends at ``1 + num_simulations`` visits. A new node starts
  at one visit with its raw value as node value; node values are running means including that value.
- A simulation walks from the root by the selector's choices until it picks an unvisited action or
  reaches ``max_depth`` edges; there the (parent, action) pair is expanded with one batched
  ``recurrent_fn`` call. Simulation ``i`` creates node ``i``. When ``max_depth`` binds on a visited child,
  that child is expanded again: new priors and raw value, node value reset, one more visit.
- The leaf value goes up with ``G = r + discount * G``; each parent's value becomes
  ``(value * visits + G) / (visits + 1)`` and each edge stores its child's new value.

All steps are vectorised over the batch; rows whose walk ended keep moving through their dummy node
(see ``tree.py``), so the per-depth loops need no masks.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.search.selection import ActionSelector
from shared.search.tree import F32, Tree
from shared.search.types import RecurrentFn, RootFnOutput


def to_numpy(x: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """float32 numpy view of a model output (numpy or torch on any device), shape-checked."""
    if not isinstance(x, np.ndarray) and hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    arr = np.asarray(x, dtype=F32)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    return arr


def _simulate(tree: Tree, max_levels: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Walks all rows down the cached choices for at most ``max_levels`` edges. Returns the visited
    nodes [L + 1, B] (the row's dummy after its path ends), the slots taken [L, B], and L."""
    B = tree.batch_size
    nodes = np.empty((max_levels + 1, B), np.intp)
    slots = np.empty((max_levels, B), np.intp)
    nodes[0] = cur = tree.row_base
    dummy, choice, children = tree.dummy, tree.choice, tree.children_index_flat
    levels = max_levels
    for level in range(max_levels):
        slot = np.take(choice, cur, out=slots[level])
        cur = np.take(children, slot, out=nodes[level + 1])
        if (cur == dummy).all():
            levels = level + 1
            break
    return nodes[: levels + 1], slots[:levels], levels


def search(
    root: RootFnOutput,
    recurrent_fn: RecurrentFn,
    selector: ActionSelector,
    num_simulations: int,
    max_depth: int | None = None,
    leaf_value_weight: float = 1.0,
) -> Tree:
    """Runs the search and returns the filled tree. ``root.prior_logits`` must already carry any root
    noise and masking; the selector holds the root mask and selection rule.

    ``leaf_value_weight`` w < 1 shrinks each new node's value toward its parent's:
    ``w * v(s') + (1 - w) * value(parent)``, where the parent's value is its own shrunk expansion value
    (the root keeps the network's). At w = 0 every node carries the root's value, so Q ranks a node's
    children by their rewards alone; w = 1 is mctx exactly. For a model whose v(s') varies across actions
    more than its outcome does (the value probe's ``next_value_std``)."""
    logits = to_numpy(root.prior_logits, tuple(np.shape(root.prior_logits)), "root.prior_logits")
    if logits.ndim != 2:
        raise ValueError(f"root.prior_logits: expected [B, A], got shape {logits.shape}")
    B, A = logits.shape
    if B < 1 or A < 1:
        raise ValueError(f"root.prior_logits: need at least one row and one action, got shape {logits.shape}")
    value = to_numpy(root.value, (B,), "root.value")
    if num_simulations < 1:
        raise ValueError(f"num_simulations must be >= 1, got {num_simulations}")
    max_depth = num_simulations if max_depth is None else max_depth
    if max_depth < 1:
        raise ValueError(f"max_depth must be >= 1, got {max_depth}")
    if not 0.0 <= leaf_value_weight <= 1.0:
        raise ValueError(f"leaf_value_weight must be in [0, 1], got {leaf_value_weight}")
    shrink = leaf_value_weight < 1.0

    tree = Tree(B, A, num_simulations, q_bounds=selector.needs_bounds, track_visited=selector.sparse)
    rb = tree.row_base
    tree.write_node(rb, logits, value, root.embedding)
    if tree.track_visited:
        tree.refresh_best_unvisited(rb)
    selector.update(tree, rb, 0, rb[:0])

    rows = np.arange(B)
    is_real = tree.is_real
    for sim in range(num_simulations):
        # Selection: walk down; the parent is the last real node before the dummy (or at max_depth).
        max_levels = min(max_depth, tree.max_tree_depth + 1)
        path, slots, levels = _simulate(tree, max_levels)
        last = np.minimum((path[1:] != tree.dummy).sum(axis=0), levels - 1)  # [B] parent level
        flat_last = last * B + rows
        parent = path.reshape(-1)[flat_last]
        slot = slots.reshape(-1)[flat_last]
        existing = path[1:].reshape(-1)[flat_last]
        fresh = existing == tree.dummy  # [B] False where max_depth made us re-expand a visited child
        all_new = bool(fresh.all())
        leaf = rb + (sim + 1) if all_new else np.where(fresh, rb + (sim + 1), existing)
        action = slot - parent * A

        # Expansion: one batched model call.
        out = recurrent_fn(tree.gather_embedding(parent), action)
        if not isinstance(out, tuple) or len(out) != 5:
            raise ValueError(
                "recurrent_fn must return (reward, discount, prior_logits, value, next_embedding)"
            )
        reward = to_numpy(out[0], (B,), "recurrent_fn reward")
        discount = to_numpy(out[1], (B,), "recurrent_fn discount")
        leaf_logits = to_numpy(out[2], (B, A), "recurrent_fn prior_logits")
        leaf_value = to_numpy(out[3], (B,), "recurrent_fn value")
        if shrink:
            leaf_value = F32(leaf_value_weight) * leaf_value + F32(1.0 - leaf_value_weight) * tree.raw_values[parent]
        tree.write_node(leaf, leaf_logits, leaf_value, out[4], all_new)
        tree.children_index_flat[slot] = leaf
        tree.children_rewards_flat[slot] = reward
        tree.children_discounts_flat[slot] = discount
        tree.parents[leaf] = parent
        tree.action_from_parent[leaf] = action
        tree.depth[leaf] = last + 1
        tree.max_tree_depth = max(tree.max_tree_depth, int(last.max()) + 1)

        # Backup: the G recursion runs over levels on [B] vectors; everything else is one batched op.
        children = path[1:].copy()
        children.reshape(-1)[flat_last] = leaf
        _backup(tree, path[:-1], slots, children, leaf, levels)

        if all_new:
            tree.record_first_visits(parent, slot, leaf)
            new_nodes = leaf
            touched = path[:-1].reshape(-1)
        else:
            tree.record_first_visits(parent[fresh], slot[fresh], leaf)
            new_nodes = leaf[fresh]
            touched = np.concatenate([path[:-1].reshape(-1), leaf[~fresh]])
        # Roots stay first in `touched` (level 0 of the path); new leaves have no visited child yet.
        selector.update(tree, touched[is_real[touched]], sim + 1, new_nodes)
    return tree


def _backup(
    tree: Tree, parents: np.ndarray, slots: np.ndarray, children: np.ndarray, leaf: np.ndarray, levels: int
) -> None:
    """Backs the leaf values up along the paths [L, B] (dummy parents pass values through unchanged)."""
    reward = tree.children_rewards_flat[slots]
    discount = tree.children_discounts_flat[slots]
    returns = np.empty_like(reward)
    g = tree.node_values[leaf]
    for level in range(levels - 1, -1, -1):
        out = returns[level]
        np.multiply(discount[level], g, out=out)
        out += reward[level]  # r + discount * G, in mctx's order
        g = out
    p, s = parents.reshape(-1), slots.reshape(-1)
    count = tree.node_visits[p]
    tree.node_values[p] = (tree.node_values[p] * count + returns.reshape(-1)) / (count + F32(1.0))
    tree.node_visits[p] = count + F32(1.0)
    child_value = tree.node_values[children.reshape(-1)]
    tree.children_values_flat[s] = child_value
    visits = tree.children_visits_flat[s] + F32(1.0)
    tree.children_visits_flat[s] = visits
    tree.visits_sum[p] += F32(1.0)
    tree.visits_max[p] = np.maximum(tree.visits_max[p], visits)
    q = reward.reshape(-1) + discount.reshape(-1) * child_value
    tree.children_q_flat[s] = q
    if tree.q_bounds:
        tree.children_q_lo.reshape(-1)[s] = q
        tree.children_q_hi.reshape(-1)[s] = q


__all__ = ["search", "to_numpy"]
