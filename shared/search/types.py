"""Inputs and outputs of the batched search (the mctx-style API).

Shapes: ``B`` batch rows, ``A`` actions. Arrays are numpy ``float32`` unless noted; embeddings are opaque
(numpy arrays, torch tensors on any device, or tuples/lists/dicts of them, each with leading dim ``B``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from shared.search.tree import Tree

Embedding = Any
"""An array-like with leading dim B that supports ``x[index_array]`` and ``x[index_array] = y``, or a
tuple/list/dict of such."""


@dataclass(frozen=True)
class RootFnOutput:
    """The network's output at the root."""

    prior_logits: Any  # [B, A] float32 policy logits
    value: Any  # [B] float32 value estimate
    embedding: Embedding  # [B, ...] hidden state, numpy or torch


class RecurrentFn(Protocol):
    """One batched model step, called once per simulation::

        reward, discount, prior_logits, value, next_embedding = recurrent_fn(embedding, action)

    ``embedding`` is gathered from the tree (same type as the root's), ``action`` is an int64 numpy array
    [B]. Returns reward [B], discount [B], prior_logits [B, A], value [B] (numpy or torch; converted to
    float32 numpy) and next_embedding [B, ...] of the root embedding's type.
    """

    def __call__(self, embedding: Embedding, action: np.ndarray) -> tuple[Any, Any, Any, Any, Embedding]: ...


@dataclass(frozen=True)
class SearchSummary:
    """Statistics of the root's children after the search (mctx's ``SearchSummary``)."""

    visit_counts: np.ndarray  # [B, A] float32, root child visits; sums to num_simulations per row
    visit_probs: np.ndarray  # [B, A] float32, visit_counts / sum (uniform 1/A where the sum is 0)
    qvalues: np.ndarray  # [B, A] float32, reward + discount * child value; 0 for unvisited children
    value: np.ndarray  # [B] float32, the root's search value (running mean incl. its raw value)


@dataclass(frozen=True)
class PolicyOutput:
    """What a search policy returns."""

    action: np.ndarray  # [B] int64, the action to take
    action_weights: np.ndarray  # [B, A] float32, policy training target
    summary: SearchSummary  # root statistics
    tree: Tree  # the full search tree (preallocated arrays), for inspection


__all__ = ["Embedding", "PolicyOutput", "RecurrentFn", "RootFnOutput", "SearchSummary"]
