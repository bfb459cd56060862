"""The gain-greedy baseline: the goal with the largest own-map gain estimate, acted on without learning."""

from __future__ import annotations

import numpy as np

from shared.world.baselines import GainGreedyAgent, RandomGoalAgent, make_baseline
from shared.world.evaluate import run_episodes
from shared.world.goal import GoalConfig, GoalEnv
from tests.search_quality.test_goal_gain import TruthWorld
from tests.world_goal.test_evaluate import two_rooms


class _Env:
    """What the agent reads of a GoalEnv: last_info, episode_seed, num_actions."""

    def __init__(self, info: dict | None = None):
        self.last_info, self.episode_seed, self.num_actions = info or {}, 0, 4


def test_picks_the_largest_estimate_bans_goals_that_gained_nothing_and_falls_back_to_random():
    agent = GainGreedyAgent(seed=0)
    env = _Env()
    agent.reset(env)
    assert agent.act({"goal_gains": np.array([0.5, 2.0, 1.0, 0.0], np.float32)}, env) == 1
    env.last_info = {"reward": 0.0, "planner": "reached"}  # goal 1's interval sensed nothing: banned
    assert agent.act({"goal_gains": np.array([0.5, 2.0, 1.0, 0.0], np.float32)}, env) == 2
    env.last_info = {"reward": 0.01, "planner": "reached"}  # goal 2 gained: kept
    assert agent.act({"goal_gains": np.array([0.5, 2.0, 1.0, 0.0], np.float32)}, env) == 2
    assert agent.fallbacks == 0 and agent.banned == {1}
    picks = {agent.act({"goal_gains": np.zeros(4, np.float32)}, env) for _ in range(40)}
    assert agent.fallbacks == 40 and len(picks) > 1  # nothing left to gain: random goals
    agent.reset(env)
    assert agent.banned == set() and agent.fallbacks == 0
    ties = {agent.act({"goal_gains": np.array([1.0, 0.0, 1.0, 1.0], np.float32)}, _Env()) for _ in range(40)}
    assert ties == {0, 2, 3}  # equal estimates: one of them at random, not always the first
    assert isinstance(make_baseline("gain-greedy"), GainGreedyAgent)


def test_computes_the_estimate_itself_without_goal_gain_estimate_and_beats_random_goals():
    def make_env(estimate):
        world = TruthWorld(two_rooms(), start_rc=(20, 10), range_m=1.0, max_steps=250)
        return GoalEnv(world, GoalConfig(grid=4, gain_estimate=estimate))

    finals = {}
    for name, agent, estimate in (("greedy", GainGreedyAgent, False), ("greedy_obs", GainGreedyAgent, True),
                                  ("random", RandomGoalAgent, False)):
        res = run_episodes(lambda a=agent: a(seed=1), None, episodes=2, steps=250, seed=3, name=name,
                           make_env=lambda e=estimate: make_env(e))
        finals[name] = [r.final_coverage for r in res]
    # the same agent whether the env observed the estimate or the agent computed it
    assert finals["greedy"] == finals["greedy_obs"]
    assert np.mean(finals["greedy"]) >= 0.85
    assert np.mean(finals["greedy"]) > np.mean(finals["random"])
