"""The optimised selection paths give exactly the dense computation's choices."""

from __future__ import annotations

import numpy as np
import pytest

from shared.search.policies import mask_invalid_actions
from shared.search.qtransforms import CompletedByMixValue, MinMax, ParentAndSiblings
from shared.search.search import search
from shared.search.selection import GumbelSelector, MuZeroSelector
from shared.search.seq_halving import considered_visits_table
from shared.search.toy_model import ToyModel
from shared.search.tree import Tree
from tests.search.helpers import random_root


def _root_and_mask(A, seed, masked):
    model = ToyModel.random(A, seed=seed)
    root = random_root(model, 16, seed)
    invalid = np.random.default_rng(seed).random((16, A)) < 0.4 if masked else None
    logits = mask_invalid_actions(np.asarray(root.prior_logits), invalid)
    return model, type(root)(logits, root.value, root.embedding), invalid


@pytest.mark.parametrize("qtransform", [ParentAndSiblings(), MinMax(-1.0, 1.0)])
@pytest.mark.parametrize("pb_c_init", [1.25, 25.0])
@pytest.mark.parametrize("masked", [False, True])
def test_sparse_puct_equals_dense(qtransform, pb_c_init, masked):
    model, root, invalid = _root_and_mask(24, 3, masked)
    trees = []
    for sparse in (True, False):
        sel = MuZeroSelector(qtransform, pb_c_init, 19652.0, invalid, sparse=sparse)
        assert sel.sparse is sparse
        trees.append(search(root, model, sel, 48, max_depth=6 if masked else None))
    a, b = trees
    np.testing.assert_array_equal(a.choice[a.is_real], b.choice[b.is_real])
    np.testing.assert_array_equal(a.children_visits, b.children_visits)
    np.testing.assert_array_equal(a.node_values, b.node_values)


def test_sparse_handles_near_tied_priors():
    # Priors an ulp apart, the larger at the higher index: the cached best-unvisited child is marked
    # unsafe (c * p may round them equal, and then the lower index wins); the dense fallback decides.
    A, B = 8, 4
    model = ToyModel.random(A, seed=1)
    root = random_root(model, B)
    logits = np.zeros((B, A), np.float32)
    logits[:, 5] = np.float32(3e-7)
    logits[:, 2] = np.float32(1e-7)
    probe = Tree(B, A, 4, track_visited=True)
    probe.write_node(probe.row_base, logits, np.zeros(B, np.float32), np.zeros((B, 1), np.float32))
    probe.refresh_best_unvisited(probe.row_base)
    assert (probe.best_unvisited[probe.row_base] == 5).all()
    assert not probe.best_unvisited_safe[probe.row_base].any()
    trees = [
        search(
            type(root)(logits, root.value, root.embedding),
            model,
            MuZeroSelector(ParentAndSiblings(), sparse=s),
            20,
        )
        for s in (True, False)
    ]
    np.testing.assert_array_equal(trees[0].children_visits, trees[1].children_visits)
    np.testing.assert_array_equal(trees[0].choice, trees[1].choice)


@pytest.mark.parametrize("masked, max_depth", [(False, None), (True, None), (True, 2)])
def test_gumbel_new_node_shortcut_equals_full(masked, max_depth):
    model, root, invalid = _root_and_mask(20, 5, masked)
    gumbel = np.random.default_rng(0).gumbel(size=(16, 20)).astype(np.float32)
    valid = 20 - (invalid.sum(1) if masked else 0)
    trees = []
    for shortcut in (True, False):
        sel = GumbelSelector(
            CompletedByMixValue(),
            np.asarray(root.prior_logits),
            gumbel,
            considered_visits_table(8, 40),
            np.minimum(8, valid),
            invalid,
        )
        sel.new_is_prior = shortcut
        trees.append(search(root, model, sel, 40, max_depth))
    np.testing.assert_array_equal(trees[0].choice, trees[1].choice)
    np.testing.assert_array_equal(trees[0].children_visits, trees[1].children_visits)


@pytest.mark.parametrize("rescale", [True, False])
def test_muzero_with_mix_value_new_nodes(rescale):
    model, root, invalid = _root_and_mask(16, 7, True)
    trees = []
    for shortcut in (True, False):
        sel = MuZeroSelector(CompletedByMixValue(rescale_values=rescale), 1.25, 19652.0, invalid)
        assert not sel.sparse and sel.new_is_prior is rescale
        sel.new_is_prior = sel.new_is_prior and shortcut
        trees.append(search(root, model, sel, 30))
    np.testing.assert_array_equal(trees[0].choice, trees[1].choice)
    np.testing.assert_array_equal(trees[0].children_visits, trees[1].children_visits)
