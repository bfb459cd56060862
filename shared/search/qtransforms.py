"""Q-value transforms (mctx's qtransforms), evaluated for many nodes at once.

A transform maps the children of K nodes to value scores ``[K, A]``. Each is a frozen dataclass whose
``__call__(rows)`` reads a :class:`NodeRows` (lazily gathered tree rows), e.g.::

    rows = NodeRows(tree, nodes)               # nodes: flat node indices [K]
    scores = ParentAndSiblings()(rows)         # [K, A] float32 in [0, 1]

Masks are plain arithmetic (``min(visits, 1)``, ±inf sentinels) rather than ``np.where``, which is
several times slower on the random masks a search produces; each formula is written in mctx's order of
float32 operations so results agree bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from shared.config import ConfigError
from shared.search.tree import F32, TINY, Tree, row_max, row_min


class NodeRows:
    """Tree data of K nodes, gathered on first use and shared by transform and selector."""

    def __init__(self, tree: Tree, nodes: np.ndarray):
        self.tree, self.nodes = tree, nodes

    @cached_property
    def visits(self) -> np.ndarray:  # [K, A] child visit counts
        return self.tree.children_visits[self.nodes]

    @cached_property
    def visited(self) -> np.ndarray:  # [K, A] 1.0 where visited, else 0.0
        return np.minimum(self.visits, F32(1.0))

    @cached_property
    def q(self) -> np.ndarray:  # [K, A] child Q, 0 where unvisited
        return self.tree.children_q[self.nodes]

    @cached_property
    def q_lo(self) -> np.ndarray:  # [K, A] child Q, +inf where unvisited
        return self.tree.children_q_lo[self.nodes]

    @cached_property
    def q_hi(self) -> np.ndarray:  # [K, A] child Q, -inf where unvisited
        return self.tree.children_q_hi[self.nodes]

    @cached_property
    def logits(self) -> np.ndarray:  # [K, A]
        return self.tree.children_prior_logits[self.nodes]

    @cached_property
    def probs(self) -> np.ndarray:  # [K, A] softmax(logits)
        return self.tree.children_prior_probs[self.nodes]

    @cached_property
    def node_value(self) -> np.ndarray:  # [K]
        return self.tree.node_values[self.nodes]

    @cached_property
    def node_visits(self) -> np.ndarray:  # [K]
        return self.tree.node_visits[self.nodes]

    @cached_property
    def raw_value(self) -> np.ndarray:  # [K]
        return self.tree.raw_values[self.nodes]

    @cached_property
    def visits_sum(self) -> np.ndarray:  # [K] sum of child visits
        return self.tree.visits_sum[self.nodes]

    @cached_property
    def visits_max(self) -> np.ndarray:  # [K] max child visits
        return self.tree.visits_max[self.nodes]


@dataclass(frozen=True)
class ParentAndSiblings:
    """Q normalised by the min and max over the node's value and its visited children's Q; unvisited -> 0."""

    epsilon: float = 1e-8
    needs_bounds = True  # uses the tree's ±inf sentinel copies of Q

    def __call__(self, rows: NodeRows) -> np.ndarray:
        v = rows.node_value
        lo = np.minimum(v, row_min(rows.q_lo))
        hi = np.maximum(v, row_max(rows.q_hi))
        den = np.maximum(hi - lo, F32(self.epsilon))
        # Unvisited children hold -inf in q_hi, so the final max(., 0) gives them mctx's (lo - lo) / den = 0;
        # visited ones satisfy q >= lo, so the max leaves them untouched.
        out = rows.q_hi - lo[:, None]
        out /= den[:, None]
        return np.maximum(out, F32(0.0), out=out)


@dataclass(frozen=True)
class MinMax:
    """Q normalised by fixed bounds: ``(q - min_value) / (max_value - min_value)``; unvisited -> 0."""

    min_value: float
    max_value: float
    needs_bounds = False

    def __post_init__(self) -> None:
        if not self.max_value > self.min_value:
            raise ConfigError(
                f"qtransform min_max: max_value {self.max_value} must exceed min_value {self.min_value}"
            )

    def __call__(self, rows: NodeRows) -> np.ndarray:
        out = rows.q - F32(self.min_value)
        out *= rows.visited
        out /= F32(self.max_value - self.min_value)
        return out


@dataclass(frozen=True)
class CompletedByMixValue:
    """Gumbel MuZero's completed Q: unvisited children take the mixed value, then optional min-max
    rescaling over all actions, then scaling by ``(maxvisit_init + max visits) * value_scale``."""

    value_scale: float = 0.1
    maxvisit_init: float = 50.0
    rescale_values: bool = True
    use_mixed_value: bool = True
    epsilon: float = 1e-8
    needs_bounds = False

    def __call__(self, rows: NodeRows) -> np.ndarray:
        q, vis = rows.q, rows.visited  # q is exactly 0 at unvisited children
        if self.use_mixed_value:
            n = rows.visits_sum
            probs = np.maximum(rows.probs, TINY)
            sum_probs = (probs * vis).sum(axis=1)
            # Rows with no visited child have sum 0; any positive divisor gives their zeros. Unvisited
            # terms are (p * 0) / sum = 0 already, as mctx's where(visited, ., 0) makes them.
            wq = probs * q
            wq /= np.maximum(sum_probs, TINY)[:, None]
            weighted_q = wq.sum(axis=1)
            value = (rows.raw_value + n * weighted_q) / (n + F32(1.0))
        else:
            value = rows.raw_value
        # where(visited, q, value) as arithmetic: q + value * 0 == q, and 0 + value * 1 == value.
        completed = F32(1.0) - vis
        completed *= value[:, None]
        completed += q
        if self.rescale_values:
            lo = row_min(completed)[:, None]
            hi = row_max(completed)[:, None]
            completed -= lo
            completed /= np.maximum(hi - lo, F32(self.epsilon))
        scale = (F32(self.maxvisit_init) + rows.visits_max) * F32(self.value_scale)
        return scale[:, None] * completed


QTransform = ParentAndSiblings | MinMax | CompletedByMixValue

QTRANSFORM_NAMES = ("parent_and_siblings", "min_max", "mix_value")


def make_qtransform(
    name: str | QTransform,
    min_value: float = -1.0,
    max_value: float = 1.0,
    value_scale: float = 0.1,
    maxvisit_init: float = 50.0,
) -> QTransform:
    """A transform from its name ('parent_and_siblings', 'min_max', 'mix_value') or passes one through."""
    if isinstance(name, (ParentAndSiblings, MinMax, CompletedByMixValue)):
        return name
    if name == "parent_and_siblings":
        return ParentAndSiblings()
    if name == "min_max":
        return MinMax(min_value, max_value)
    if name == "mix_value":
        return CompletedByMixValue(value_scale=value_scale, maxvisit_init=maxvisit_init)
    raise ConfigError(f"qtransform: unknown transform {name!r} (known: {', '.join(QTRANSFORM_NAMES)})")


__all__ = [
    "QTRANSFORM_NAMES",
    "CompletedByMixValue",
    "MinMax",
    "NodeRows",
    "ParentAndSiblings",
    "QTransform",
    "make_qtransform",
]
