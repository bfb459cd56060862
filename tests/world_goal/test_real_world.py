"""Goal mode, baselines and the renderer on the real ExploreWorld (small procedural houses, fast)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shared.world.baselines import FrontierAgent, RandomGoalAgent
from shared.world.config import MapConfig, NoiseConfig, WorldConfig
from shared.world.evaluate import run_episodes
from shared.world.goal import TURN_INCREASING_THETA, GoalConfig, GoalEnv
from shared.world.sources import open_plans
from shared.world.topdown import render_env, true_free_on_map
from shared.world.world import ExploreWorld

SMALL = {"min_extent_m": 6.0, "max_extent_m": 8.0}
WCFG = WorldConfig(map=MapConfig(size=240))  # 12 m: holds an 8 m house from any start


@pytest.fixture(scope="module")
def plans():
    return open_plans("procedural:val", **SMALL)


def test_turn_convention_matches_the_world(plans):
    world = ExploreWorld(dataclasses.replace(WCFG, noise=NoiseConfig(actuation=False, odometry=False)), plans)
    world.reset(seed=0, plan=plans.get(0))
    th = float(world.odom_pose[2])
    world.step(TURN_INCREASING_THETA)
    d = (float(world.odom_pose[2]) - th + math.pi) % (2 * math.pi) - math.pi
    assert d == pytest.approx(math.radians(WCFG.robot.turn_deg))


def test_goal_env_on_the_real_world(plans):
    env = GoalEnv(ExploreWorld(WCFG, plans), GoalConfig(grid=8))
    obs = env.reset(seed=1, plan=plans.get(1))
    assert obs["agent_map"].shape == (2, 240, 240) and obs["pose"].shape == (3,)
    cov0, total = env.world.coverage, 0.0
    for goal in (0, 63, 7, 56, 27):
        before = env.world.coverage
        known = int(env.world.agent_map.explored.sum())
        obs, reward, term, trunc, info = env.step(goal)
        total += reward
        # agent-side progress: what the agent's own map learned in the interval
        assert info["map_gain_cells"] == int(env.world.agent_map.explored.sum()) - known >= 0
        n = info["low_level_steps"]
        assert reward == pytest.approx(env.world.coverage - before, abs=1e-12)
        assert info["frames"]["scan"].shape[0] == n and info["frames"]["local_map"].shape[0] == n
        assert info["truth"]["frames"]["true_pose"].shape == (n, 3)
        np.testing.assert_allclose(info["frames"]["odometry"][-1], obs["odometry"])
    assert total == pytest.approx(env.world.coverage - cov0, abs=1e-9) and total > 0.05
    # The goal is reached on the agent's map without ground truth: the robot ends near the (stand-in) target.
    _, _, _, _, info = env.step((120, 120), stop_when_explored=False)
    for _ in range(4):
        if info["planner"] in ("reached", "unreachable"):
            break
        _, _, _, _, info = env.step((120, 120))
    assert info["planner"] == "reached"
    r, c = env.robot_rc()
    tr, tc = info["target_cell"]
    assert math.hypot(r - tr, c - tc) <= GoalConfig().goal_tolerance_m / 0.05 + 1e-6


def test_frontier_covers_a_small_house_and_beats_random(plans):
    # 8 episodes: on 4 the AUCs were within 0.002 of each other (seeded, so deterministic, but a coin flip
    # for any planner change); on 8 frontier leads by 0.01-0.03.
    exact = dataclasses.replace(WCFG, noise=NoiseConfig(actuation=False, odometry=False))  # as measured
    kw = {"episodes": 8, "steps": 300, "seed": 0, "world_cfg": exact}
    frontier = run_episodes(lambda: FrontierAgent(), plans, name="frontier", **kw)
    random = run_episodes(lambda: RandomGoalAgent(), plans, name="random", **kw)
    assert frontier[0].final_coverage >= 0.9 and frontier[0].steps_to_90 is not None
    f = np.mean([r.final_coverage for r in frontier])
    r = np.mean([r.final_coverage for r in random])
    assert f > r + 0.03, (f, r)
    assert np.mean([x.auc for x in frontier]) > np.mean([x.auc for x in random])
    for res in frontier:  # failures are counted, not hidden: outcomes sum to the decisions
        assert sum(res.planner.values()) == res.decisions


def test_render_env_draws_the_house(plans):
    env = GoalEnv(ExploreWorld(WCFG, plans), GoalConfig())
    env.reset(seed=2, plan=plans.get(2))
    _, _, _, _, info = env.step(20)
    free = true_free_on_map(env.world)
    # The true free space on the map grid contains the robot's true cell and matches the plan's area.
    r, c = (int(v) for v in env.world.grid.world_to_cell(env.world.true_pose[:2]))
    assert free[r, c]
    assert free.sum() * 0.05**2 == pytest.approx(env.world.plan.free_m2, rel=0.02)
    img = render_env(env, trajectory=info["truth"]["frames"]["true_pose"], scale=2.0)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[1] > img.shape[0]


def test_rgb_frames_are_stacked(plans):
    from shared.world.config import CameraConfig

    cfg = WorldConfig(map=MapConfig(size=240), camera=CameraConfig(rgb=True, depth=True, width=64, height=64))
    env = GoalEnv(ExploreWorld(cfg, plans), GoalConfig(max_low_level_steps=5))
    env.reset(seed=0, plan=plans.get(0))
    _, _, _, _, info = env.step(9)
    n = info["low_level_steps"]
    assert info["frames"]["rgb"].shape == (n, 64, 64, 3) and info["frames"]["rgb"].dtype == np.uint8
    assert info["frames"]["depth"].shape == (n, 64, 64)
    # Frames are copies, one per step: the robot moved or turned, so the views differ.
    assert n == 1 or not np.array_equal(info["frames"]["rgb"][0], info["frames"]["rgb"][-1])
