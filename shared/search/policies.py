"""Search policies: MuZero (pUCT) and Gumbel MuZero, with mctx v0.0.71's semantics.

Both are stateless, batched functions::

    out = muzero_policy(root, recurrent_fn, num_simulations=30, rng=np.random.default_rng(0),
                        invalid_actions=mask)            # mask [B, A]: 1 / True = illegal
    out.action          # [B] actions to take
    out.action_weights  # [B, A] policy targets
    out.summary         # visit_counts, visit_probs, qvalues, value

Randomness (Dirichlet noise, Gumbel noise, action sampling) comes only from the numpy Generator.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.search.qtransforms import CompletedByMixValue, NodeRows, ParentAndSiblings, QTransform
from shared.search.search import search, to_numpy
from shared.search.selection import GumbelSelector, MuZeroSelector
from shared.search.seq_halving import considered_visits_table
from shared.search.tree import F32, TINY, Tree, softmax
from shared.search.types import PolicyOutput, RecurrentFn, RootFnOutput, SearchSummary

MIN_LOGIT = np.finfo(np.float32).min


def _invalid_mask(invalid_actions: Any, shape: tuple[int, int]) -> np.ndarray | None:
    if invalid_actions is None:
        return None
    mask = to_numpy(invalid_actions, shape, "invalid_actions")
    return mask > 0


def mask_invalid_actions(logits: np.ndarray, invalid: np.ndarray | None) -> np.ndarray:
    """Max-subtracted logits with float32's finfo.min at invalid actions (finite, so softmax never NaNs)."""
    if invalid is None:
        return logits
    out = logits - logits.max(axis=1, keepdims=True)
    out[invalid] = MIN_LOGIT
    return out


def summarize(tree: Tree) -> SearchSummary:
    """Root statistics, as mctx's ``Tree.summary``."""
    rb = tree.row_base
    counts = tree.children_visits[rb]
    total = counts.sum(axis=1, keepdims=True)
    probs = counts / np.maximum(total, F32(1.0))
    probs = np.where(total > 0, probs, F32(1.0 / tree.num_actions)).astype(F32)
    return SearchSummary(
        visit_counts=counts, visit_probs=probs, qvalues=tree.qvalues(rb), value=tree.node_values[rb].copy()
    )


def _check_common(num_simulations: int, rng: np.random.Generator) -> None:
    if not isinstance(num_simulations, (int, np.integer)) or num_simulations < 1:
        raise ValueError(f"num_simulations must be a positive integer, got {num_simulations!r}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")


def muzero_policy(
    root: RootFnOutput,
    recurrent_fn: RecurrentFn,
    num_simulations: int,
    rng: np.random.Generator,
    invalid_actions: Any = None,
    max_depth: int | None = None,
    *,
    qtransform: QTransform | None = None,
    dirichlet_fraction: float = 0.25,
    dirichlet_alpha: float = 0.3,
    pb_c_init: float = 1.25,
    pb_c_base: float = 19652.0,
    temperature: float = 1.0,
    leaf_value_weight: float = 1.0,
) -> PolicyOutput:
    """MuZero search. The root logits become ``log(max(softmax(logits) mixed with Dirichlet noise, tiny))``
    (even with ``dirichlet_fraction=0``), then masked; selection is pUCT with ``qtransform`` (default
    by parent and siblings). ``action_weights`` are the visit probabilities; the action is sampled from
    ``visit_probs ** (1 / temperature)`` (argmax with random tie-break at temperature 0). The
    Dirichlet draw is skipped when ``dirichlet_fraction == 0``. ``leaf_value_weight``: see ``search``."""
    _check_common(num_simulations, rng)
    if not 0.0 <= dirichlet_fraction <= 1.0:
        raise ValueError(f"dirichlet_fraction must be in [0, 1], got {dirichlet_fraction}")
    if temperature < 0:
        raise ValueError(f"temperature must be >= 0, got {temperature}")
    logits = to_numpy(root.prior_logits, tuple(np.shape(root.prior_logits)), "root.prior_logits")
    if logits.ndim != 2:
        raise ValueError(f"root.prior_logits: expected [B, A], got shape {logits.shape}")
    B, A = logits.shape
    invalid = _invalid_mask(invalid_actions, (B, A))
    probs = softmax(logits)
    if dirichlet_fraction > 0:
        if dirichlet_alpha <= 0:
            raise ValueError(f"dirichlet_alpha must be > 0, got {dirichlet_alpha}")
        noise = rng.dirichlet(np.full(A, dirichlet_alpha), size=B).astype(F32)
        probs = F32(1.0 - dirichlet_fraction) * probs + F32(dirichlet_fraction) * noise
    logits = mask_invalid_actions(np.log(np.maximum(probs, TINY)), invalid)

    selector = MuZeroSelector(qtransform or ParentAndSiblings(), pb_c_init, pb_c_base, invalid)
    tree = search(
        RootFnOutput(logits, root.value, root.embedding), recurrent_fn, selector, num_simulations, max_depth,
        leaf_value_weight,
    )
    summary = summarize(tree)

    action_logits = np.log(np.maximum(summary.visit_probs, TINY))
    action_logits -= action_logits.max(axis=1, keepdims=True)
    with np.errstate(over="ignore"):  # temperature 0: non-maximal logits overflow to -inf, as intended
        action_logits /= max(float(TINY), temperature)
    action = (action_logits + rng.gumbel(size=(B, A))).argmax(axis=1)  # Gumbel-max = categorical sample
    return PolicyOutput(action=action, action_weights=summary.visit_probs, summary=summary, tree=tree)


def gumbel_muzero_policy(
    root: RootFnOutput,
    recurrent_fn: RecurrentFn,
    num_simulations: int,
    rng: np.random.Generator,
    invalid_actions: Any = None,
    max_depth: int | None = None,
    *,
    qtransform: QTransform | None = None,
    max_num_considered_actions: int = 16,
    gumbel_scale: float = 1.0,
    leaf_value_weight: float = 1.0,
) -> PolicyOutput:
    """Gumbel MuZero search: sequential halving with Gumbel noise over
    ``min(max_num_considered_actions, valid actions)`` root candidates, deterministic interior
    selection, completed Q by mix value by default. The action is the best of the most visited
    candidates by ``gumbel + logits + completedQ``; ``action_weights = softmax(logits + completedQ)``
    (invalid actions get ~0). ``leaf_value_weight``: see ``search``."""
    _check_common(num_simulations, rng)
    if max_num_considered_actions < 0:
        raise ValueError(f"max_num_considered_actions must be >= 0, got {max_num_considered_actions}")
    logits = to_numpy(root.prior_logits, tuple(np.shape(root.prior_logits)), "root.prior_logits")
    if logits.ndim != 2:
        raise ValueError(f"root.prior_logits: expected [B, A], got shape {logits.shape}")
    B, A = logits.shape
    invalid = _invalid_mask(invalid_actions, (B, A))
    logits = mask_invalid_actions(logits, invalid)
    if gumbel_scale != 0:
        gumbel = F32(gumbel_scale) * rng.gumbel(size=(B, A)).astype(F32)
    else:
        gumbel = np.zeros((B, A), F32)
    num_valid = A - (invalid.sum(axis=1) if invalid is not None else np.zeros(B, np.intp))
    num_considered = np.minimum(max_num_considered_actions, num_valid)
    table = considered_visits_table(int(max_num_considered_actions), int(num_simulations))
    qtransform = qtransform or CompletedByMixValue()
    selector = GumbelSelector(qtransform, logits, gumbel, table, num_considered, invalid)
    tree = search(
        RootFnOutput(logits, root.value, root.embedding), recurrent_fn, selector, num_simulations, max_depth,
        leaf_value_weight,
    )
    summary = summarize(tree)

    completed = qtransform(NodeRows(tree, tree.row_base))
    considered = summary.visit_counts.max(axis=1)
    action = selector.root_scores(summary.visit_counts, completed, considered).argmax(axis=1)
    weights = softmax(mask_invalid_actions(logits + completed, invalid))
    return PolicyOutput(action=action, action_weights=weights, summary=summary, tree=tree)


__all__ = ["gumbel_muzero_policy", "mask_invalid_actions", "muzero_policy", "summarize"]
