"""Embeddings are opaque: torch tensors and tuples work like numpy arrays, with identical results."""

from __future__ import annotations

import numpy as np
import pytest

from shared.search import RootFnOutput, gumbel_muzero_policy, muzero_policy
from shared.search.toy_model import ToyModel
from tests.search.helpers import random_root

torch = pytest.importorskip("torch")


def _torch_fn(model):
    """The toy model on torch tensors: same numpy arithmetic, torch in and out (outputs as tensors too)."""

    def fn(emb, action):
        assert isinstance(emb, torch.Tensor) and isinstance(action, np.ndarray)
        r, d, lg, v, nxt = model(emb.numpy(), action)
        return (
            torch.from_numpy(r),
            torch.from_numpy(d),
            torch.from_numpy(lg),
            torch.from_numpy(v),
            torch.from_numpy(nxt),
        )

    return fn


@pytest.mark.parametrize("policy", [muzero_policy, gumbel_muzero_policy])
def test_torch_embeddings_match_numpy(policy):
    model = ToyModel.random(16, seed=5)
    root = random_root(model, 8)
    invalid = np.random.default_rng(0).random((8, 16)) < 0.3
    ref = policy(root, model, 20, np.random.default_rng(4), invalid)
    troot = RootFnOutput(
        torch.from_numpy(np.asarray(root.prior_logits)),
        torch.from_numpy(np.asarray(root.value)),
        torch.from_numpy(root.embedding),
    )
    out = policy(troot, _torch_fn(model), 20, np.random.default_rng(4), torch.from_numpy(invalid))
    assert isinstance(out.tree.embeddings, torch.Tensor)
    np.testing.assert_array_equal(out.summary.visit_counts, ref.summary.visit_counts)
    np.testing.assert_array_equal(out.action_weights, ref.action_weights)
    np.testing.assert_array_equal(out.summary.value, ref.summary.value)
    np.testing.assert_array_equal(out.action, ref.action)


def test_tuple_embeddings():
    model = ToyModel.random(6, seed=2)
    root = random_root(model, 4)

    def fn(emb, action):
        h, step = emb
        r, d, lg, v, nxt = model(h, action)
        return r, d, lg, v, (nxt, step + 1)

    troot = RootFnOutput(root.prior_logits, root.value, (root.embedding, np.zeros(4, np.int64)))
    out = muzero_policy(troot, fn, 12, np.random.default_rng(0))
    ref = muzero_policy(root, model, 12, np.random.default_rng(0))
    np.testing.assert_array_equal(out.summary.visit_counts, ref.summary.visit_counts)
    steps = out.tree.embeddings[1][out.tree.is_real & (out.tree.node_visits > 0)]
    assert steps.max() == out.tree.max_tree_depth
