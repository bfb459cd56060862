"""mctx-style known-answer tests on bandits and the toy model."""

from __future__ import annotations

import numpy as np
import pytest

from shared.search import RootFnOutput, gumbel_muzero_policy, muzero_policy
from shared.search.toy_model import ToyModel
from tests.search.helpers import Bandit, random_root

POLICIES = ["muzero", "gumbel"]


def _run(policy, root, fn, sims, seed=0, invalid=None, **kw):
    rng = np.random.default_rng(seed)
    if policy == "muzero":
        return muzero_policy(root, fn, sims, rng, invalid, **kw)
    return gumbel_muzero_policy(root, fn, sims, rng, invalid, **kw)


@pytest.mark.parametrize("policy", POLICIES)
def test_bandit_best_arm_draws_most_visits(policy):
    means = np.array([0.0, 0.2, 0.9, 0.4, 0.1, 0.3, 0.5, 0.05], np.float32)
    B, A = 4, len(means)
    root = RootFnOutput(np.zeros((B, A), np.float32), np.zeros(B, np.float32), np.zeros((B, 1), np.float32))
    bandit = Bandit(means)
    # pb_c_init=5: at 1.25, normalised Q makes pUCT greedy, and with equal priors the tie goes to arm 1
    # (mctx breaks it with 1e-7 noise instead); mctx gives these very counts at 5.
    kw = {"dirichlet_fraction": 0.0, "pb_c_init": 5.0} if policy == "muzero" else {"gumbel_scale": 0.0}
    out = _run(policy, root, bandit, 40, **kw)
    assert bandit.calls == 40  # one batched model call per simulation
    counts = out.summary.visit_counts
    assert (counts.argmax(axis=1) == 2).all()
    assert (counts.sum(axis=1) == 40).all()
    if policy == "muzero":
        np.testing.assert_array_equal(counts[0], [3, 3, 15, 4, 3, 4, 5, 3])  # mctx v0.0.71's counts
    assert (out.action == 2).all() if policy == "gumbel" else (out.action_weights.argmax(axis=1) == 2).all()
    np.testing.assert_allclose(out.summary.qvalues[:, 2], 0.9, rtol=1e-6)
    # The root value is the running mean of its raw value (0) and every backed-up reward.
    expected = (counts * means).sum(axis=1) / 41
    np.testing.assert_allclose(out.summary.value, expected, rtol=1e-5)


@pytest.mark.parametrize("policy", POLICIES)
def test_invalid_actions_never_chosen(policy):
    model = ToyModel.random(12, seed=3)
    B = 8
    rng = np.random.default_rng(5)
    invalid = rng.random((B, 12)) < 0.5
    invalid[:, 0] = False  # at least one valid action per row
    for seed in range(3):
        out = _run(policy, random_root(model, B, seed), model, 24, seed=seed, invalid=invalid)
        assert (out.summary.visit_counts[invalid] == 0).all()
        assert not invalid[np.arange(B), out.action].any()
        assert (out.action_weights[invalid] < 1e-6).all()


@pytest.mark.parametrize("policy", POLICIES)
def test_single_valid_action(policy):
    model = ToyModel.random(6, seed=4)
    B = 5
    invalid = np.ones((B, 6), bool)
    valid = np.arange(B) % 6
    invalid[np.arange(B), valid] = False
    out = _run(policy, random_root(model, B), model, 10, invalid=invalid)
    assert (out.action == valid).all()
    assert (out.summary.visit_counts[np.arange(B), valid] == 10).all()
    np.testing.assert_allclose(out.action_weights[np.arange(B), valid], 1.0, atol=1e-6)


@pytest.mark.parametrize("policy", POLICIES)
@pytest.mark.parametrize("max_depth", [1, 2])
def test_max_depth_binds(policy, max_depth):
    model = ToyModel.random(3, seed=2)  # few actions: the tree must go deep unless cut off
    B, S = 4, 40
    out = _run(policy, random_root(model, B), model, S, max_depth=max_depth)
    tree = out.tree
    real = tree.is_real & (tree.node_visits > 0)
    assert tree.depth[real].max() == max_depth
    assert (out.summary.visit_counts.sum(axis=1) == S).all()
    assert (tree.node_visits[tree.row_base] == S + 1).all()
    if max_depth == 1:
        # Re-expanded children: the node value was reset to the raw value of the latest expansion, and its
        # visit count equals the edge's count.
        kids = tree.children_index[tree.row_base]
        visited = out.summary.visit_counts > 0
        np.testing.assert_array_equal(tree.node_visits[kids[visited]], out.summary.visit_counts[visited])
        np.testing.assert_array_equal(tree.node_values[kids[visited]], tree.raw_values[kids[visited]])
        assert (out.summary.visit_counts > 1).any()
        # Fewer new nodes than simulations: the rest re-expanded existing children.
        assert (visited.sum(axis=1) <= 3).all()


def test_unbounded_depth_goes_deeper():
    model = ToyModel.random(3, seed=2)
    out = _run("muzero", random_root(model, 4), model, 40)
    assert out.tree.max_tree_depth > 2


@pytest.mark.parametrize("policy", POLICIES)
def test_deterministic_under_fixed_generator(policy):
    model = ToyModel.random(10, seed=6)
    root = random_root(model, 6)
    a = _run(policy, root, model, 20, seed=11)
    b = _run(policy, root, model, 20, seed=11)
    np.testing.assert_array_equal(a.action, b.action)
    np.testing.assert_array_equal(a.action_weights, b.action_weights)
    np.testing.assert_array_equal(a.summary.visit_counts, b.summary.visit_counts)
    np.testing.assert_array_equal(a.summary.value, b.summary.value)
    others = [_run(policy, root, model, 20, seed=s) for s in range(12, 16)]
    assert any(not np.array_equal(o.summary.visit_counts, a.summary.visit_counts) for o in others)


def test_dirichlet_noise_changes_only_the_root_prior():
    model = ToyModel.random(10, seed=7)
    B, S = 6, 25
    root = random_root(model, B)
    out = _run("muzero", root, model, S, seed=3, dirichlet_fraction=0.25, dirichlet_alpha=0.3)
    tree = out.tree
    # The root prior is log(max(0.75 * softmax + 0.25 * Dirichlet, tiny)) from the first draw of the rng.
    noise = np.random.default_rng(3).dirichlet(np.full(10, 0.3), size=B).astype(np.float32)
    logits = np.asarray(root.prior_logits)
    probs = np.exp(logits - logits.max(1, keepdims=True))
    probs /= probs.sum(1, keepdims=True)
    expected = np.log(np.float32(0.75) * probs + np.float32(0.25) * noise)
    np.testing.assert_allclose(tree.children_prior_logits[tree.row_base], expected, atol=1e-5)
    assert np.abs(tree.children_prior_logits[tree.row_base] - logits).max() > 0.1
    # Every interior node keeps the model's own prior for its embedding.
    nodes = np.flatnonzero(tree.is_real & (tree.node_visits > 0) & (tree.parents >= 0))
    assert len(nodes) == B * S
    np.testing.assert_allclose(tree.children_prior_logits[nodes], tree.embeddings[nodes] @ model.W_logits, atol=1e-6)
    clean = _run("muzero", root, model, S, seed=3, dirichlet_fraction=0.0)
    assert not np.array_equal(clean.summary.visit_counts, out.summary.visit_counts)


def test_ties_go_to_the_lowest_index():
    B, A = 2, 5
    root = RootFnOutput(np.zeros((B, A), np.float32), np.zeros(B, np.float32), np.zeros((B, 1), np.float32))
    out = _run("muzero", root, Bandit(np.zeros(A)), 5, dirichlet_fraction=0.0)
    # Equal scores everywhere: the first simulation takes action 0, then the unvisited ones in order.
    np.testing.assert_array_equal(
        out.tree.action_from_parent[out.tree.row_base[:, None] + np.arange(1, 6)],
        np.tile(np.arange(A), (B, 1)),
    )


def test_summary_semantics_on_the_toy_model():
    model = ToyModel.random(8, seed=8)
    out = _run("muzero", random_root(model, 3), model, 16)
    s = out.summary
    assert s.visit_counts.dtype == s.qvalues.dtype == s.value.dtype == out.action_weights.dtype == np.float32
    np.testing.assert_allclose(s.visit_probs, s.visit_counts / 16)
    assert (s.qvalues[s.visit_counts == 0] == 0).all()
    np.testing.assert_array_equal(out.action_weights, s.visit_probs)


def test_temperature_zero_takes_the_most_visited():
    model = ToyModel.random(8, seed=9)
    out = _run("muzero", random_root(model, 6), model, 31, temperature=0.0)
    counts = out.summary.visit_counts
    assert (counts[np.arange(6), out.action] == counts.max(axis=1)).all()


def test_bad_inputs_name_the_field():
    model = ToyModel.random(4, seed=1)
    root = random_root(model, 2)
    with pytest.raises(ValueError, match="invalid_actions"):
        muzero_policy(root, model, 4, np.random.default_rng(0), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="root.value"):
        muzero_policy(RootFnOutput(root.prior_logits, np.zeros(3), root.embedding), model, 4, np.random.default_rng(0))
    with pytest.raises(ValueError, match="num_simulations"):
        gumbel_muzero_policy(root, model, 0, np.random.default_rng(0))
    with pytest.raises(TypeError, match="Generator"):
        muzero_policy(root, model, 4, 0)

    def bad_fn(emb, action):
        r, d, lg, v, e = model(emb, action)
        return r, d, lg[:, :3], v, e

    with pytest.raises(ValueError, match="prior_logits"):
        muzero_policy(root, bad_fn, 4, np.random.default_rng(0))
