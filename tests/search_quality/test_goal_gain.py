"""shared/world/goal_gain.py: the per-goal gain target, on a fake house and on the real world."""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import pytest

from actors.value_probe import spearman, true_outcomes
from shared.config import ConfigError
from shared.world.goal import GoalConfig, GoalEnv
from shared.world.goal_gain import GoalGainConfig, _descend, goal_gains
from tests.world_goal.fakes import FakeWorld
from tests.world_goal.test_evaluate import two_rooms

CFG = GoalGainConfig(enabled=True, cell_m=0.1, plan_cell_m=0.1)  # the fake house is 4 m wide: finer grids


class TruthWorld(FakeWorld):
    """FakeWorld (map frame = plan frame) with the ground-truth attributes the target reads."""

    def reset(self, seed=None, plan=None):
        self.explorable = self.free
        self.map_origin_m = np.zeros(2)
        self.plan = SimpleNamespace(name="fake", resolution=self.grid.resolution)
        self.explorable_m2 = float(self.free.sum()) * self.grid.resolution**2
        return super().reset(seed, plan)


def _env(start=(20, 10), range_m=1.0):
    env = GoalEnv(TruthWorld(two_rooms(), start_rc=start, range_m=range_m, max_steps=400), GoalConfig(grid=4))
    env.reset(seed=0)
    return env


def test_gains_are_coverage_fractions_and_leave_the_episode_alone():
    env = _env()
    before = (env.world.steps, env.world.coverage, env.world.agent_map.explored.copy(), env.world.explored.copy())
    g = goal_gains(env, CFG)
    assert g.shape == (16,) and g.dtype == np.float32 and np.isfinite(g).all()
    assert g.min() >= 0 and g.max() <= 1 - env.world.coverage + 1e-6
    assert (env.world.steps, env.world.coverage) == before[:2]
    np.testing.assert_array_equal(env.world.agent_map.explored, before[2])
    np.testing.assert_array_equal(env.world.explored, before[3])


def test_an_explored_room_gains_nothing_and_the_other_room_does():
    env = _env(start=(20, 40), range_m=1.0)  # the top room, 1.4 m from the door (rows 40-44, columns 60-70)
    w = env.world
    w.explored[:42] = True  # pretend the top room (and the doorway) is fully explored
    w.agent_map.explored[:42] = True
    g = goal_gains(env, CFG).reshape(4, 4)
    assert g[:2, :2].max() == 0  # the top left: nothing new within 1 m of any path there
    assert g[2:].max() > 0.01  # through the door, into the bottom room
    assert g[1, 3] > 0  # beside the door: the sensor reaches through it


def dataclasses_replace(cfg, **kw):
    import dataclasses

    return dataclasses.replace(cfg, **kw)


def test_the_agent_map_variant_reads_no_ground_truth():
    env = _env()
    agent = goal_gains(env, dataclasses_replace(CFG, truth=False))
    truth = goal_gains(env, CFG)
    env.world.explored[:] = True  # ground truth says everything is seen: the truth variant gains nothing
    np.testing.assert_array_equal(goal_gains(env, dataclasses_replace(CFG, truth=False)), agent)
    assert goal_gains(env, CFG).max() == 0 and truth.max() > 0


def test_the_proxy_ranks_goals_like_their_true_gains_on_the_fake_house():
    env = _env()
    rhos = []
    rng = np.random.default_rng(0)
    for _ in range(4):
        gains = true_outcomes(env, None, np.arange(16), 0, 0.99)
        rhos.append(spearman(goal_gains(env, CFG), gains))
        env.step(int(rng.integers(16)))
    assert np.nanmean(rhos) > 0.3, rhos


def test_descend_follows_the_field_to_its_minimum():
    dist = np.add.outer(np.arange(5.0), np.arange(5.0))  # Manhattan-like bowl with its minimum at (0, 0)
    paths = _descend(dist, np.array([[4, 4], [0, 3]]), 12)
    assert tuple(paths[0, -1]) == (0, 0) and tuple(paths[1, -1]) == (0, 0)
    d = dist[paths[..., 0], paths[..., 1]]
    assert (np.diff(d, axis=1) <= 0).all()  # never uphill


def test_real_world_gains_are_cheap_enough_and_sane():
    import time

    from deploy.algorithms import get_algorithm
    from deploy.config import load_train_config
    from shared.world.sources import open_plans

    cfg = load_train_config("configs/local.yaml")
    plans = open_plans("procedural:val")
    env = get_algorithm("muzero").make_env(cfg, plans, 0)
    env.reset(seed=0, plan=plans.get(0))
    env.step(10)
    t0 = time.perf_counter()
    g = goal_gains(env, GoalGainConfig(enabled=True))
    dt = time.perf_counter() - t0
    assert g.shape == (64,) and np.isfinite(g).all() and 0 <= g.min() and g.max() < 0.5
    assert g.std() > 0  # goals differ
    assert dt < 2.0  # ~30 ms on an idle core; generous for a loaded 2-core machine
    assert copy.deepcopy(env).step(int(np.argmax(g)))[1] >= 0


def test_fading_rays_in_unknown_space_discount_what_lies_deep_in_it():
    env = _env()
    own = dataclasses_replace(CFG, truth=False)
    clear = goal_gains(env, own)
    fades = [goal_gains(env, dataclasses_replace(own, unknown_fade_m=m)) for m in (0.1, 0.3, 1.0, 1e6)]
    for shorter, longer in zip(fades, fades[1:], strict=False):  # a longer fade sees at least as much
        assert (shorter <= longer + 1e-7).all() and shorter.sum() < longer.sum()
    assert (fades[0] < clear).any() and (fades[0] > 0).any()  # the cells next to the known area still count
    np.testing.assert_allclose(fades[-1], clear, rtol=1e-4)  # a fade far longer than the range: transparent
    # with truth the true walls block: the fade does not apply
    np.testing.assert_array_equal(goal_gains(env, dataclasses_replace(CFG, unknown_fade_m=0.1)), goal_gains(env, CFG))


def test_a_ray_fades_by_the_unknown_it_crossed_and_a_cell_keeps_its_best_ray():
    from shared.world.goal_gain import _rays_numpy

    # one goal, one point at (0, 0) on a 1 x 4 strip, one ray along the row through samples at cells 1, 2, 3
    blocks, origins, angles = np.zeros((4, 4), bool), np.zeros((1, 1, 2)), np.zeros((1, 1, 1))
    use, own, samples = np.ones((1, 1), bool), np.zeros((1, 1), np.int64), np.array([1.0, 2.0, 3.0])
    unknown = np.zeros((4, 4))
    unknown[0, 1:] = [1.0, 0.5, 1.0]
    got = _rays_numpy(origins, angles, use, own, samples, blocks, unknown, 1, through=0.5)
    # weights 1, 0.5 (after a fully unknown cell), 0.5 * (1 - 0.5 * 0.5) = 0.375
    assert got[0] == pytest.approx(1.0 * 1 + 0.5 * 0.5 + 1.0 * 0.375)
    assert _rays_numpy(origins, angles, use, own, samples, blocks, unknown, 1)[0] == pytest.approx(2.5)
    # a second ray over the same cells: each cell counts once, with its largest weight
    twice = _rays_numpy(np.zeros((1, 2, 2)), np.zeros((1, 2, 1)), np.ones((1, 2), bool), np.zeros((1, 2), np.int64),
                        samples, blocks, unknown, 1, through=0.5)
    assert twice[0] == pytest.approx(got[0])


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="goal_gain.unknown_fade_m"):
        GoalGainConfig(unknown_fade_m=-1.0)
    with pytest.raises(ConfigError, match="goal.gain_estimate_fade_m"):
        GoalConfig(gain_estimate_fade_m=float("nan"))
    with pytest.raises(ConfigError, match="goal_gain.rays"):
        GoalGainConfig(rays=0)
    with pytest.raises(ConfigError, match="cell_m"):
        GoalGainConfig(cell_m=0)
