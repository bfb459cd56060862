"""benchmarks/reward_fit.py: the offline fit of r(s, a) learns a goal ranking that is there to learn."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks.learner_step import synthetic_segments
from benchmarks.reward_fit import evaluate, fit, rank_figures
from deploy.config import load_train_config
from shared.networks.config import SupportConfig
from shared.networks.model import build_model
from shared.networks.support import Support

REPO = Path(__file__).resolve().parents[2]


def _roots(cfg, n, rng):
    seg = synthetic_segments(cfg, 1, rng)[0]
    spec_names = [name for name, _, _ in build_model(cfg.model).spec.obs_shapes()]
    a = cfg.model.num_actions
    gain = 0.002 * (np.arange(a) % 7).astype(np.float32)  # a ranking of goals the same in every state
    length = seg["action"].shape[0]
    return [{"obs": {k: seg[f"obs/{k}"][i % length] for k in spec_names}, "proxy": gain.copy(),
             "valid": np.ones(a, bool), "episode": i} for i in range(n)]


def test_rank_figures():
    f = rank_figures(np.array([0.1, 0.3, 0.2]), np.array([1.0, 3.0, 2.0]), np.ones(3, bool))
    assert abs(f["rho"] - 1) < 1e-9 and f["regret"] == 0.0 and f["target_std"] > f["pred_std"]
    f = rank_figures(np.array([0.3, 0.1, 0.2]), np.array([1.0, 3.0, 2.0]), np.array([True, True, False]))
    assert abs(f["rho"] + 1) < 1e-9 and f["regret"] == 2.0


def test_fit_learns_a_ranking_and_leaves_the_original_untouched():
    torch.manual_seed(0)
    cfg = load_train_config(REPO / "configs" / "smoke.yaml")
    rng = np.random.default_rng(0)
    roots = _roots(cfg, 6, rng)
    net = build_model(cfg.model).eval()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    narrow = Support(SupportConfig(max_value=0.1, bins=net.reward_support.bins))
    trained = copy.deepcopy(net)
    losses = fit(trained, narrow, roots[:4], steps=150, batch_roots=4, lr=3e-3, frozen=True, seed=0)
    assert np.mean(losses[-10:]) < np.mean(losses[:10])
    held = evaluate(trained, narrow, roots[4:], "proxy")
    assert held["rho"] > 0.8 and held["regret"] < 0.004 < held["regret_random"] + 0.004
    assert held["pred_std"] > 0.5 * held["target_std"]
    # frozen: only g moved; the caller's network is its own copy
    after = trained.state_dict()
    assert all(torch.equal(after[k], before[k]) for k in before if not k.startswith("dynamics."))
    assert not all(torch.equal(after[k], before[k]) for k in before if k.startswith("dynamics."))
    assert all(torch.equal(net.state_dict()[k], before[k]) for k in before)


def test_collected_true_gains_step_as_the_agents_real_step():
    """The copies take the step's planning map and pose correction (before 2026-12-25: the classical map)."""
    from types import SimpleNamespace

    from benchmarks.reward_fit import CollectingAgent
    from shared.world.goal_gain import GoalGainConfig
    from tests.world_goal.fakes import small_noisy_goal_env

    env = small_noisy_goal_env()
    am = env.world.agent_map
    kw = {"planning_map": np.stack([am.obstacle, am.explored]).astype(np.float32)[:, ::2, ::2],
          "pose_correction": (0.4, -0.3, 0.15)}
    step = SimpleNamespace(actions=np.array([3]), env_kwargs=[kw])

    class Inner:
        num_actions = 16

        def begin_episode(self, e, obs):
            pass

        def current_observation(self, e):
            return {"x": np.zeros(2)}

        def valid_actions(self, e):
            return np.ones(16, bool)

        def act(self, greedy=True):
            return step

    roots: list = []
    agent = CollectingAgent(Inner(), [env], 1, GoalGainConfig(enabled=True), roots, true_from=0)
    agent.begin_episode(0, {})
    assert agent.act() is step
    for goal in (0, 7, 12):
        assert roots[0]["true"][goal] == pytest.approx(copy.deepcopy(env).step(goal, **kw)[1])
