"""ExploreWorld: coverage and metrics, incremental maps, collisions, noise, the gym env, config checks."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import shared.world  # noqa: F401  (registers slamuzero/Explore-v0)
from shared.config import ConfigError, from_dict, undocumented_fields
from shared.world import (
    ExploreWorld,
    FloorPlan,
    LocalMapConfig,
    MapConfig,
    NoiseConfig,
    RangeSensorConfig,
    RobotConfig,
    WorldConfig,
    open_plans,
)
from shared.world.metrics import CoverageTracker
from shared.world.raycast import cast, prefix_mask, visible
from shared.world.robot import FORWARD, LEFT, RIGHT, commanded_motion
from tests.world_core.helpers import box_plan

OMNI = RangeSensorConfig(fov_deg=360.0, range_m=10.0, beams=360)


def test_coverage_of_a_fully_visible_room_and_a_cut_off_one():
    # room A (40x40 free cells) and, behind a solid wall, room B: B is not explorable from A
    free = np.zeros((42, 70), bool)
    free[1:41, 1:41] = True
    free[1:20, 43:69] = True
    plan = FloorPlan(free=free, resolution=0.05, name="ab")
    world = ExploreWorld(WorldConfig(sensor=OMNI))
    world.reset(plan=plan, start=(1.0, 1.0, 0.0))
    assert world.explorable_m2 == pytest.approx(40 * 40 * 0.0025)
    assert world.coverage == pytest.approx(1.0)
    assert world.covered_m2 == pytest.approx(4.0)
    assert not world.explored[1:20, 43:69].any()
    # from room B the denominator is B's area
    world.reset(plan=plan, start=(2.8, 0.5, 0.0))
    assert world.explorable_m2 == pytest.approx(19 * 26 * 0.0025)
    assert world.coverage == pytest.approx(1.0)


def test_coverage_of_the_sensor_disc():
    # a 360-degree sensor of 1 m range in a big room covers the disc of 1 m: pi m2 (to a cell's rounding)
    plan = box_plan(200, 200)
    cfg = WorldConfig(sensor=RangeSensorConfig(fov_deg=360.0, range_m=1.0, beams=720))
    world = ExploreWorld(cfg)
    world.reset(plan=plan, start=(5.0, 5.0, 0.0))
    assert world.covered_m2 == pytest.approx(math.pi, rel=0.02)
    assert world.coverage == pytest.approx(math.pi / (198 * 198 * 0.0025), rel=0.02)


def test_metrics_follow_the_protocol():
    t = CoverageTracker(explorable_m2=10.0, interval=25, horizon=100)
    for step in range(0, 61):
        t.update(step, min(1.0, step / 50), min(10.0, step / 5))
    m = t.summary(collisions=3, path_length=7.5)
    assert m["steps"] == [0, 25, 50, 75, 100]
    assert m["coverage_curve"] == [0.0, 0.5, 1.0, 1.0, 1.0]  # held after the episode ended at 60
    assert m["steps_to_90"] == 45
    # trapezoid: (0+.5)/2*25 + (.5+1)/2*25 + 1*50 = 6.25 + 18.75 + 50 = 75 -> / 100
    assert m["auc"] == pytest.approx(0.75)
    assert m["collisions"] == 3 and m["path_length"] == 7.5 and m["final_covered_m2"] == 10.0


def run_random(world: ExploreWorld, steps: int, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    infos = []
    for _ in range(steps):
        a = FORWARD if rng.random() < 0.6 else int(rng.integers(1, 3))
        *_, term, trunc, info = world.step(a)
        infos.append(info)
        if term or trunc:
            break
    return infos


def test_world_episode_and_metrics_on_procedural_houses():
    world = ExploreWorld(WorldConfig(max_steps=200), open_plans("procedural:train"), seed=3)
    obs = world.reset()
    assert set(obs) == {"scan", "odometry", "local_map", "scan_patch"}
    assert obs["scan"].shape == (64,) and obs["scan"].dtype == np.float32
    infos = run_random(world, 300)
    assert len(infos) == 200 and infos[-1]["steps"] == 200
    cov = [i["coverage"] for i in infos]
    assert all(b >= a for a, b in zip(cov, cov[1:]))  # coverage never decreases
    m = world.metrics()
    assert len(m["coverage_curve"]) == 9 and m["episode_steps"] == 200
    assert m["collisions"] == sum(i["collision"] for i in infos)
    assert 0 < m["final_coverage"] <= 1 and m["path_length"] > 0
    with pytest.raises(RuntimeError, match="call reset"):
        world.step(0)


def test_incremental_explored_mask_equals_a_recompute(kernel):
    world = ExploreWorld(WorldConfig(), open_plans("procedural:train"), seed=1)
    poses = []
    original = world._sense_at

    def recording_sense(true_poses, odom_poses):
        poses.extend(true_poses)
        original(true_poses, odom_poses)

    world._sense_at = recording_sense
    world.reset(seed=1)
    run_random(world, 150)
    pc, t, res = world._pc, world._table, world.plan.resolution
    scratch = np.zeros(pc.wall_padded.size, bool)
    prefix = prefix_mask(t.length)
    for x, y, th in poses:
        c, r = int(x / res), int(y / res)
        base = (r + pc.pad) * pc.width + c + pc.pad
        bins = t.fan(th, world._offset_bins)
        scratch[visible(cast(t, pc.wall_flat, pc.width, base, x - (c + .5) * res, y - (r + .5) * res, bins),
                        prefix)] = True
    p = pc.pad
    recomputed = scratch.reshape(pc.wall_padded.shape)[p:-p, p:-p]
    assert np.array_equal(recomputed, world.explored)
    assert world.coverage == pytest.approx((recomputed & world.explorable).sum() / world.explorable.sum())
    assert world.scans == len(poses)


def test_agent_map_equals_true_map_without_noise_and_drifts_with_it(kernel):
    plans = open_plans("procedural:train")
    off = WorldConfig(noise=NoiseConfig(actuation=False, odometry=False))  # noise is on by default
    exact = ExploreWorld(off, plans, seed=0)
    exact.reset(seed=2)
    run_random(exact, 150)
    assert np.array_equal(exact.agent_map.as_array(), exact.true_map())
    assert np.allclose(exact.odom_pose, exact.true_pose)

    # the general path (readings re-cast from the odometry pose) agrees with the truth but for a few
    # cells at the range's edge
    general = ExploreWorld(off, plans, seed=0)
    general.reset(seed=2)
    general._exact_odometry = False
    run_random(general, 150)
    diff = (general.agent_map.as_array() != general.true_map()).sum()
    assert diff <= 0.002 * general.true_map()[1].sum() + 3

    noisy = ExploreWorld(WorldConfig(noise=NoiseConfig(actuation=True, odometry=True)), plans, seed=0)
    noisy.reset(seed=2)
    run_random(noisy, 150)
    drift = np.hypot(*(noisy.odom_pose[:2] - noisy.true_pose[:2]))
    assert drift > 0.02
    truth, agent = noisy.true_map(), noisy.agent_map.as_array()
    assert (truth != agent).sum() > 5 * diff + 100


def disc_overlaps_wall(plan: FloorPlan, x: float, y: float, radius: float) -> bool:
    res = plan.resolution
    r, c = np.nonzero(~plan.free)
    # distance from (x, y) to each wall cell's square
    dx = np.maximum(np.abs(x - (c + 0.5) * res) - res / 2, 0)
    dy = np.maximum(np.abs(y - (r + 0.5) * res) - res / 2, 0)
    return bool((np.hypot(dx, dy) < radius).any())


def test_robot_never_enters_a_wall_and_collisions_are_counted():
    plan = box_plan(40, 60)
    cfg = WorldConfig(noise=NoiseConfig(actuation=True), local_map=LocalMapConfig(enabled=False))
    world = ExploreWorld(cfg, seed=0)
    world.reset(plan=plan, start=(1.5, 1.0, 0.0))
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(300):
        a = FORWARD if rng.random() < 0.8 else int(rng.integers(1, 3))
        *_, info = world.step(a)
        x, y, _ = world.plan_pose
        assert not disc_overlaps_wall(plan, x, y, 0.18)
        hits += info["collision"]
    assert hits > 20 and world.collisions == hits
    # driving straight at a wall stops short of it and counts one collision per blocked step
    world.reset(plan=plan, start=(1.5, 1.0, 0.0))
    before = world.collisions
    for _ in range(12):
        world.step(FORWARD)
    x = world.plan_pose[0]
    assert 2.95 - 0.18 - 0.1 < x <= 2.95 - 0.18
    assert world.collisions - before >= 3


def test_actuation_noise_statistics():
    robot, noise = RobotConfig(), NoiseConfig()
    rng = np.random.default_rng(0)
    fwd = np.array([commanded_motion(FORWARD, robot, noise, rng) for _ in range(4000)])
    assert fwd[:, 0].mean() == pytest.approx(0.246, abs=0.0005)
    assert fwd[:, 0].std() == pytest.approx(0.005, rel=0.1)
    assert fwd[:, 1].std() == pytest.approx(0.005, rel=0.1)
    left = np.array([commanded_motion(LEFT, robot, noise, rng) for _ in range(4000)])
    right = np.array([commanded_motion(RIGHT, robot, noise, rng) for _ in range(4000)])
    assert np.degrees(left[:, 2]).mean() == pytest.approx(-11.0, abs=0.1)
    assert np.degrees(right[:, 2]).mean() == pytest.approx(11.0, abs=0.1)
    assert np.degrees(right[:, 2]).std() == pytest.approx(1.0, rel=0.1)
    assert right[:, 1].std() == pytest.approx(0.02, rel=0.1)  # about 2 cm sideways drift
    assert commanded_motion(FORWARD, robot, None, rng) == (0.25, 0.0, 0.0)
    assert commanded_motion(LEFT, robot, None, rng)[2] == pytest.approx(-math.radians(10))
    with pytest.raises(ValueError, match="action"):
        commanded_motion(3, robot, None, rng)


def test_odometry_noise_drifts_in_open_space():
    plan = box_plan(400, 400)
    noise = NoiseConfig(actuation=False, odometry=True, odom_trans_std_m=0.01)  # exact motion, noisy odometry
    cfg = WorldConfig(noise=noise, local_map=LocalMapConfig(enabled=False))
    errors = []
    for seed in range(20):
        world = ExploreWorld(cfg, seed=seed)
        world.reset(plan=plan, start=(10.0, 10.0, 0.0))
        for _ in range(16):
            world.step(FORWARD)
        errors.append(world.odom_pose[:2] - world.true_pose[:2])
    err = np.array(errors)
    # 16 steps of independent 1 cm noise per axis: std about 4 cm in each axis, mean near zero
    assert 0.025 < err.std() < 0.06
    assert np.abs(err.mean(0)).max() < 0.03


def test_env_passes_check_env_and_is_reproducible():
    from gymnasium.utils.env_checker import check_env

    cfg = {"noise": {"actuation": True, "odometry": True}, "camera": {"rgb": True, "width": 64, "height": 64}}
    env = gym.make("slamuzero/Explore-v0", config=cfg, plans="procedural:val")
    check_env(env.unwrapped)
    assert set(env.observation_space.spaces) == {"scan", "odometry", "local_map", "rgb", "scan_patch"}

    def rollout(seed):
        e = gym.make("slamuzero/Explore-v0", config=cfg, plans="procedural:val")
        obs, info = e.reset(seed=seed)
        out = [obs["odometry"].copy(), obs["rgb"].copy()]
        for a in [0, 0, 1, 0, 2, 0, 0, 0]:
            obs, r, *_ = e.step(a)
            out += [obs["odometry"].copy(), obs["local_map"].copy(), np.array([r])]
        return out, info["plan"]

    a, pa = rollout(7)
    b, pb = rollout(7)
    c, _ = rollout(8)
    assert pa == pb and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_config_is_documented_and_validated():
    assert undocumented_fields(WorldConfig) == []
    with pytest.raises(ConfigError, match="world.sensor.fov"):
        from_dict(WorldConfig, {"sensor": {"fov": 90}}, "world")
    with pytest.raises(ConfigError, match="range_m"):
        RangeSensorConfig(range_m=0)
    with pytest.raises(ConfigError, match="goal_coverage"):
        WorldConfig(goal_coverage=1.5)
    with pytest.raises(ConfigError, match="anchor"):
        from_dict(LocalMapConfig, {"anchor": "top"})
    cfg = from_dict(WorldConfig, {"map": {"size": 240, "resolution": 0.1}, "max_steps": 500})
    assert cfg.map == MapConfig(240, 0.1) and cfg.max_steps == 500


def test_start_pose_must_be_free():
    world = ExploreWorld(WorldConfig())
    with pytest.raises(ValueError, match="start"):
        world.reset(plan=box_plan(), start=(0.05, 0.05, 0.0))


def test_the_coverage_auc_reward_sums_to_the_episode_s_auc_and_goal_mode_sums_its_steps():
    """world.reward = coverage_auc: step s (from t = s - 1) earns its gain x (T - t - 0.5) / T, so the
    undiscounted return is the trapezoid AUC of the per-step coverage less the first scan's coverage; early
    gains count more than late ones. 'coverage' (the default) is unchanged: the return is the coverage gained."""
    from shared.world.goal import GoalConfig, GoalEnv

    t_max = 150
    plans = open_plans("procedural:train")
    for reward in ("coverage", "coverage_auc"):
        world = ExploreWorld(WorldConfig(max_steps=t_max, reward=reward), plans, seed=5)
        world.reset(seed=5)
        rng = np.random.default_rng(0)
        cov, rewards, done = [world.coverage], [], False
        while not done:
            _, r, term, trunc, info = world.step(int(rng.integers(3)))
            cov.append(info["coverage"])
            rewards.append(r)
            done = term or trunc
        cov = np.array(cov)
        gains = np.diff(cov)
        assert len(rewards) == t_max and gains.sum() > 0.02
        if reward == "coverage":
            np.testing.assert_allclose(rewards, gains, atol=1e-12)
        else:
            auc = np.sum((cov[1:] + cov[:-1]) / 2) / t_max
            assert sum(rewards) == pytest.approx(auc - cov[0], abs=1e-9)
            weights = (t_max - np.arange(t_max) - 0.5) / t_max
            np.testing.assert_allclose(rewards, gains * weights, atol=1e-12)
    # goal mode: an interval's reward is the sum of its steps' rewards
    world = ExploreWorld(WorldConfig(max_steps=t_max, reward="coverage_auc"), plans, seed=5)
    env = GoalEnv(world, GoalConfig())
    env.reset(seed=5)
    steps_before, total = 0, 0.0
    for goal in (0, 63, 27):
        c0 = world.coverage
        _, r, *_, info = env.step(goal)
        cov = np.concatenate([[c0], info["truth"]["frames"]["coverage"]])
        t = steps_before + np.arange(len(cov) - 1)
        assert r == pytest.approx(float(np.sum(np.diff(cov) * (t_max - t - 0.5) / t_max)), abs=1e-6)  # float32 trace
        assert r <= world.coverage - c0 + 1e-12
        steps_before += info["low_level_steps"]
        total += r
    assert total > 0
    with pytest.raises(ConfigError, match="reward"):
        from_dict(WorldConfig, {"reward": "auc"})
