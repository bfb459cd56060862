"""Fixed Q bounds (search.qtransform: min_max) and fewer simulations while the model is weak (a schedule)."""

from __future__ import annotations

import numpy as np
import pytest

from actors.model import ConfiguredSearch
from deploy.config import load_train_config
from shared.config import ConfigError
from shared.search import MinMax, ParentAndSiblings, RootFnOutput, SearchConfig, run_search


def _bandit(rewards: np.ndarray):
    """Root children with fixed rewards and zero values: Q(a) = rewards[a]."""
    def recurrent_fn(emb, action):
        b = len(action)
        return rewards[action].astype(np.float32), np.full(b, 0.99, np.float32), np.zeros((b, len(rewards)),
                                                                                        np.float32), \
            np.zeros(b, np.float32), emb
    return recurrent_fn


def test_fixed_q_bounds_come_from_the_config():
    cfg = load_train_config("configs/smoke.yaml", ["search.qtransform=min_max", "search.qtransform_min_value=0",
                                                   "search.qtransform_max_value=1"])
    assert cfg.search.make_qtransform() == MinMax(0.0, 1.0)
    assert isinstance(load_train_config("configs/smoke.yaml").search.make_qtransform(), ParentAndSiblings)


def test_fixed_bounds_keep_small_q_differences_small():
    """Q differences of 0.01 (a weak reward model's noise): parent_and_siblings stretches them to [0, 1] and
    the visits pile on the argmax; fixed [0, 1] bounds leave the visits close to the prior's."""
    a = 8
    rewards = np.linspace(0.0, 0.01, a)
    root = RootFnOutput(np.zeros((1, a), np.float32), np.zeros(1, np.float32), np.zeros((1, 1), np.float32))
    visits = {}
    for name in ("parent_and_siblings", "min_max"):
        cfg = SearchConfig(num_simulations=64, dirichlet_fraction=0.0, qtransform=name, qtransform_min_value=0.0,
                           qtransform_max_value=1.0)
        out = run_search(cfg, root, _bandit(rewards), None, np.random.default_rng(0))
        visits[name] = out.summary.visit_counts[0]
    assert visits["parent_and_siblings"][-1] > 3 * visits["parent_and_siblings"][0]
    assert visits["min_max"].max() - visits["min_max"].min() <= 2  # ~uniform, like the (uniform) prior


def test_simulations_schedule_by_learner_step():
    cfg = SearchConfig(num_simulations=16, simulations_schedule=((0, 2), (100, 8), (300, 16)))
    assert [cfg.simulations_at(s) for s in (0, 99, 100, 299, 300, 10_000)] == [2, 2, 8, 8, 16, 16]
    assert SearchConfig(num_simulations=5).simulations_at(1000) == 5
    with pytest.raises(ConfigError, match="simulations_schedule"):
        SearchConfig(simulations_schedule=((10, 4), (5, 8)))
    with pytest.raises(ConfigError, match="simulations_schedule"):
        SearchConfig(simulations_schedule=((0, 0),))


def test_configured_search_follows_the_weights_version():
    cfg = SearchConfig(num_simulations=12, simulations_schedule=((0, 3), (50, 12)))
    search = ConfiguredSearch(cfg, steps_per_version=10)
    root_out = RootFnOutput(np.zeros((2, 4), np.float32), np.zeros(2, np.float32), np.zeros((2, 1), np.float32))

    def visits() -> float:
        from actors.agent import RootOutput

        root = RootOutput(root_out.value, root_out.prior_logits, root_out.embedding, None)
        return float(search(root, _bandit(np.zeros(4)), np.zeros((2, 4), bool), np.random.default_rng(0),
                            greedy=False).visit_counts[0].sum())

    assert visits() == 12  # before any version: num_simulations (evaluation keeps it)
    search.at_version(4)  # learner step 40
    assert visits() == 3 and search.greedy_cfg.num_simulations == 3
    search.at_version(5)  # learner step 50
    assert visits() == 12


def test_rollout_worker_tells_the_agent_the_weights_version():
    from actors.rollout import RolloutWorker

    seen = []

    class Agent:
        num_envs = 0

        def set_weights(self, w):
            pass

        def on_weight_version(self, v):
            seen.append(v)

    class Variables:
        version = 3

        def get_variables(self):
            return self.version, {}

    from actors.config import ActorsConfig
    from shared.types import SegmentLayout

    variables = Variables()
    worker = RolloutWorker([], None, Agent(), lambda e, i: {}, None, variables, ActorsConfig(), SegmentLayout())
    variables.version = 7
    worker.update()
    worker.update()  # same version: nothing new
    assert seen == [3, 7]


def _noisy_value_bandit(rewards: np.ndarray, values: np.ndarray):
    """Depth-one children with rewards r(a) and values v(s'_a) that do not rank the actions."""
    def recurrent_fn(emb, action):
        b = len(action)
        return (rewards[action].astype(np.float32), np.full(b, 0.5, np.float32),
                np.zeros((b, len(rewards)), np.float32), values[action].astype(np.float32), emb)
    return recurrent_fn


def test_leaf_value_weight_shrinks_new_values_toward_the_parent():
    """w = 1 is the plain search; w = 0 puts the root's value at every new node, so Q = r + discount * v(root)
    ranks the root's children by reward; w = 0.5 is halfway, on the raw values and on Q."""
    a = 6
    rewards = np.linspace(0.0, 0.05, a)
    values = np.array([0.9, 0.1, 0.7, 0.0, 0.5, 0.2])  # noise that swamps the reward differences
    v_root = 0.4
    root = RootFnOutput(np.zeros((1, a), np.float32), np.full(1, v_root, np.float32), np.zeros((1, 1), np.float32))
    out = {}
    for w in (1.0, 0.5, 0.0):
        # Gumbel's first halving round visits each of the a candidates once
        cfg = SearchConfig(policy="gumbel", num_simulations=a, max_num_considered_actions=a, gumbel_scale=0.0,
                           leaf_value_weight=w)
        out[w] = run_search(cfg, root, _noisy_value_bandit(rewards, values), None, np.random.default_rng(0))
    for w, o in out.items():
        assert (o.summary.visit_counts[0] == 1).all()  # one visit each: Q is the expansion's
        np.testing.assert_allclose(o.tree.raw_values[o.tree.children_index[o.tree.row_base[0]]],
                                   w * values + (1 - w) * v_root, atol=1e-6)
        np.testing.assert_allclose(o.summary.qvalues[0], rewards + 0.5 * (w * values + (1 - w) * v_root),
                                   atol=1e-6)
    assert np.argsort(out[0.0].summary.qvalues[0]).tolist() == list(range(a))
    assert np.argmax(out[1.0].summary.qvalues[0]) == 0  # the noisy value decides the plain search's Q


def test_leaf_value_weight_shrinks_toward_the_shrunk_parent_at_depth():
    """A chain: each node's value is w * v(s') + (1 - w) * its parent's shrunk value, so at w = 0 the root's
    value reaches every depth."""
    v_root, v_leaf = 0.3, 0.9
    def recurrent_fn(emb, action):
        b = len(action)
        return (np.zeros(b, np.float32), np.ones(b, np.float32), np.zeros((b, 1), np.float32),
                np.full(b, v_leaf, np.float32), emb)
    root = RootFnOutput(np.zeros((1, 1), np.float32), np.full(1, v_root, np.float32), np.zeros((1, 1), np.float32))
    for w in (0.0, 0.5):
        cfg = SearchConfig(num_simulations=3, dirichlet_fraction=0.0, leaf_value_weight=w)
        tree = run_search(cfg, root, recurrent_fn, None, np.random.default_rng(0)).tree
        expected, u = [], v_root
        for _ in range(3):
            u = w * v_leaf + (1 - w) * u
            expected.append(u)
        np.testing.assert_allclose(tree.raw_values[1:4], expected, atol=1e-6)


def test_leaf_value_weight_is_checked():
    with pytest.raises(ConfigError, match="leaf_value_weight"):
        SearchConfig(leaf_value_weight=1.5)
    cfg = load_train_config("configs/smoke.yaml", ["search.leaf_value_weight=0.25"])
    assert cfg.search.leaf_value_weight == 0.25
