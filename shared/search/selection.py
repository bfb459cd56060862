"""Action selection with cached per-node choices.

A node's pUCT (or Gumbel) choice depends only on its own statistics, which change only when the node
lies on a backup path (or, at a Gumbel root, when the simulation index moves on). So the search keeps
``tree.choice`` (the slot each node picks) and asks the selector to recompute it, in one batched call,
for exactly the nodes a simulation touched. The calling loop (see ``shared.search.search``)::

    selector.update(tree, tree.row_base, 0, new_nodes=empty)   # roots, before the first simulation
    for sim in range(num_simulations):
        ... walk tree.choice down, expand the leaf, back up ...
        selector.update(tree, touched_nodes, sim + 1, new_nodes=leaves)   # roots first, then the rest

``nodes`` always starts with the B root nodes, in row order; root-only rules (invalid-action masks,
sequential halving) are applied to those first B rows. ``new_nodes`` were just created: one visit, no
visited child, so their choice has a cheap exact form. An unvisited child's value score is 0 under
the parent-and-siblings and min-max transforms, so its pUCT score is exactly its prior term
``c * p``; the MuZero selector therefore scores only the (few) visited children, from compact
per-node lists, plus the best unvisited child, instead of all A children.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from shared.search.qtransforms import CompletedByMixValue, MinMax, NodeRows, ParentAndSiblings, QTransform
from shared.search.tree import F32, Tree, softmax


class ActionSelector(Protocol):
    """Recomputes cached choices. ``needs_bounds`` asks the tree for ±inf copies of Q, ``sparse`` for
    compact visited-children lists."""

    needs_bounds: bool
    sparse: bool

    def update(self, tree: Tree, nodes: np.ndarray, next_sim: int, new_nodes: np.ndarray) -> None:
        """Sets ``tree.choice`` of ``nodes`` [K] (the first B are the roots) and of ``new_nodes`` [F]
        for simulation ``next_sim``."""
        ...


_ELIGIBLE = np.array([-np.inf, 0.0], F32)


def _root_penalty(invalid_actions: np.ndarray | None) -> np.ndarray | None:
    """[B, A] float32: -inf at invalid actions, 0 elsewhere (added, cheaper than masking)."""
    if invalid_actions is None:
        return None
    return np.where(invalid_actions > 0, F32(-np.inf), F32(0.0)).astype(F32)


class MuZeroSelector:
    """MuZero's pUCT: ``argmax(qtransform + sqrt(N) * pb_c * p / (1 + n))`` with
    ``pb_c = pb_c_init + log((N + pb_c_base + 1) / pb_c_base)``; the mask applies at the root only;
    ties go to the lowest index (mctx's 1e-7 random tie-break is left out)."""

    def __init__(
        self,
        qtransform: QTransform,
        pb_c_init: float = 1.25,
        pb_c_base: float = 19652.0,
        invalid_actions: np.ndarray | None = None,
        sparse: bool | None = None,
    ):
        """``sparse`` (default: when exact) scores only visited children plus the best unvisited one;
        it needs a transform giving unvisited children 0 and ``pb_c_init > 0`` (so ``c > 0``)."""
        if pb_c_init < 0 or pb_c_base <= 0:
            raise ValueError(f"pb_c_init must be >= 0 and pb_c_base > 0, got {pb_c_init}, {pb_c_base}")
        self.qtransform = qtransform
        self.needs_bounds = qtransform.needs_bounds
        exact = isinstance(qtransform, (ParentAndSiblings, MinMax)) and pb_c_init > 0
        self.sparse = exact if sparse is None else (sparse and exact)
        self.pb_c_init, self.pb_c_base = F32(pb_c_init), F32(pb_c_base)
        self.penalty = _root_penalty(invalid_actions)
        # A new node's value scores are all exactly 0 under these transforms, so its score is c(1) * p.
        self.new_is_prior = isinstance(qtransform, (ParentAndSiblings, MinMax)) or (
            isinstance(qtransform, CompletedByMixValue) and qtransform.rescale_values
        )

    def _c(self, n: np.ndarray) -> np.ndarray:
        """[K] ``sqrt(N) * (pb_c_init + log((N + pb_c_base + 1) / pb_c_base))``."""
        return np.sqrt(n) * (self.pb_c_init + np.log((n + self.pb_c_base + F32(1.0)) / self.pb_c_base))

    def update(self, tree: Tree, nodes: np.ndarray, next_sim: int, new_nodes: np.ndarray) -> None:
        A = tree.num_actions
        if len(new_nodes):
            if self.new_is_prior:  # one visit, nothing visited: the score is 0 + c(1) * p / 1
                probs = tree.children_prior_probs[new_nodes]
                probs *= self._c(np.ones(1, F32))
                tree.choice[new_nodes] = new_nodes * A + probs.argmax(axis=1)
            else:
                nodes = np.concatenate([nodes, new_nodes])
        if self.sparse:
            self._update_sparse(tree, nodes, next_sim)
            return
        rows = NodeRows(tree, nodes)
        score = self._c(rows.node_visits)[:, None] * rows.probs
        score /= rows.visits + F32(1.0)
        score += self.qtransform(rows)
        if self.penalty is not None:
            score[: tree.batch_size] += self.penalty
        tree.choice[nodes] = nodes * A + score.argmax(axis=1)

    def _update_sparse(self, tree: Tree, nodes: np.ndarray, next_sim: int) -> None:
        B, A = tree.batch_size, tree.num_actions
        if self.penalty is not None and next_sim == 0:
            # Before the first simulation: invalid root actions are never the best unvisited child.
            tree.probs_unvisited[tree.row_base] += self.penalty
            tree.refresh_best_unvisited(tree.row_base)
        c = self._c(tree.node_visits[nodes])
        best_u = tree.best_unvisited[nodes]
        score_u = c * tree.best_unvisited_prob[nodes]  # exact pUCT score of the best unvisited child
        unsafe = np.flatnonzero(~tree.best_unvisited_safe[nodes])
        if len(unsafe):  # near-tied priors: score those rows' unvisited children densely
            unv = tree.probs_unvisited[nodes[unsafe]] * c[unsafe, None]
            best_u[unsafe] = unv.argmax(axis=1)
            score_u[unsafe] = unv.max(axis=1)
        width = int(tree.num_visited[nodes].max())
        if width == 0:
            tree.choice[nodes] = nodes * A + best_u
            return
        # [W, K] layout: reductions over the few visited children run along axis 0, vectorised over K
        # (numpy's row-wise reduce of short rows costs ~0.1 us per row).
        acts = tree.visited_actions[:width, nodes]  # pads repeat action 0, with action 0's true score
        slots = np.add(nodes * A, acts, order="C")
        n = tree.children_visits_flat[slots]
        score = tree.children_prior_probs.reshape(-1)[slots]
        score *= c
        score /= n + F32(1.0)
        v = tree.node_values[nodes]
        if isinstance(self.qtransform, ParentAndSiblings):
            q_hi = tree.children_q_hi.reshape(-1)[slots]
            lo = np.minimum(v, tree.children_q_lo.reshape(-1)[slots].min(axis=0))
            hi = np.maximum(v, q_hi.max(axis=0))
            vs = q_hi - lo
            vs /= np.maximum(hi - lo, F32(self.qtransform.epsilon))
            np.maximum(vs, F32(0.0), out=vs)
        else:  # MinMax
            vs = tree.children_q_flat[slots] - F32(self.qtransform.min_value)
            vs *= np.minimum(n, F32(1.0))
            vs /= F32(self.qtransform.max_value - self.qtransform.min_value)
        score += vs
        if self.penalty is not None:
            score[:, :B] += self.penalty[np.arange(B), acts[:, :B]]
        # Best overall; ties go to the lowest action index, as a dense argmax would.
        best = np.maximum(score.max(axis=0), score_u)
        tied = np.where(score == best, acts, A).min(axis=0)
        tree.choice[nodes] = nodes * A + np.minimum(tied, np.where(score_u == best, best_u, A))


class GumbelSelector:
    """Gumbel MuZero: sequential halving with Gumbel noise at the root, and the deterministic
    ``argmax(softmax(logits + completedQ) - n / (1 + sum n))`` at interior nodes."""

    def __init__(
        self,
        qtransform: QTransform,
        root_logits: np.ndarray,
        gumbel: np.ndarray,
        considered_table: np.ndarray,
        num_considered: np.ndarray,
        invalid_actions: np.ndarray | None = None,
    ):
        """root_logits [B, A] (already masked), gumbel [B, A], considered_table [M + 1, S] from
        ``seq_halving``, num_considered [B] int (min(M, valid actions))."""
        self.qtransform = qtransform
        self.needs_bounds = qtransform.needs_bounds
        centered = root_logits - root_logits.max(axis=1, keepdims=True)
        self.root_base = (gumbel + centered).astype(F32)  # [B, A] gumbel + logits - max(logits)
        num_considered = np.broadcast_to(np.asarray(num_considered, np.intp), root_logits.shape[:1])
        self.considered = considered_table[num_considered]  # [B, S] the visit count allowed per simulation
        self.penalty = _root_penalty(invalid_actions)
        self.sparse = False
        # With rescaling, an all-unvisited node's completed Q is exactly 0 everywhere.
        self.new_is_prior = isinstance(qtransform, CompletedByMixValue) and qtransform.rescale_values

    def root_scores(self, visits: np.ndarray, completed: np.ndarray, considered: np.ndarray) -> np.ndarray:
        """mctx's ``score_considered``: only children with ``considered`` visits are eligible."""
        score = np.maximum(F32(-1e9), self.root_base + completed)
        # + 0 where the visit count is the considered one, + -inf elsewhere (a table lookup beats masking).
        score += np.take(_ELIGIBLE, (visits == considered[:, None]).view(np.uint8))
        if self.penalty is not None:
            score += self.penalty
        return score

    def update(self, tree: Tree, nodes: np.ndarray, next_sim: int, new_nodes: np.ndarray) -> None:
        B, A = tree.batch_size, tree.num_actions
        if len(new_nodes):
            if self.new_is_prior:
                # Nothing visited: completed Q is (v - v) / eps = 0, so the score is softmax(logits) - 0.
                tree.choice[new_nodes] = new_nodes * A + tree.children_prior_probs[new_nodes].argmax(axis=1)
            else:
                nodes = np.concatenate([nodes, new_nodes])
        rows = NodeRows(tree, nodes)
        completed = self.qtransform(rows)
        if len(nodes) > B:
            inner = nodes[B:]
            probs = softmax(rows.logits[B:] + completed[B:])
            probs -= rows.visits[B:] / (rows.visits_sum[B:] + F32(1.0))[:, None]
            tree.choice[inner] = inner * A + probs.argmax(axis=1)
        if next_sim < self.considered.shape[1]:
            score = self.root_scores(rows.visits[:B], completed[:B], self.considered[:, next_sim])
            tree.choice[nodes[:B]] = nodes[:B] * A + score.argmax(axis=1)


__all__ = ["ActionSelector", "GumbelSelector", "MuZeroSelector"]
