"""The wall compass (the robot's own scan) and the Manhattan heading fix of the mapper."""

import math

import numpy as np
import pytest
import torch

from shared.config import ConfigError, from_dict
from shared.networks import ModelConfig, ObservationSpec, build_model, build_observation, collate
from shared.networks.geometry import np_wrap
from shared.networks.manhattan import heading_fix
from shared.world.walls import WallCompass

from .helpers import goal_env, random_intervals

OFFSETS = np.linspace(-math.pi / 4, math.pi / 4, 64)  # the 90 deg fan, left to right


def wall_scan(alpha: float, distance: float, max_range: float = 3.2):
    """Ranges to an infinite straight wall whose direction is alpha (robot frame), ``distance`` m ahead."""
    normal = alpha + math.pi / 2  # the wall's normal, pointing away from the robot when cos(normal - 0) > 0
    if math.cos(normal) < 0:
        normal += math.pi
    cos = np.cos(OFFSETS - normal)
    r = np.where(cos > 1e-6, distance / np.maximum(cos, 1e-6), np.inf)
    hit = r <= max_range
    return np.where(hit, r, max_range), hit


def phi_of(v):
    return math.atan2(float(v[1]), float(v[0])) / 4


@pytest.mark.parametrize("alpha_deg", [-30.0, -7.0, 0.0, 12.5, 44.0, 80.0])
def test_the_compass_reads_a_wall_s_direction_modulo_90_degrees(alpha_deg):
    ranges, hit = wall_scan(math.radians(alpha_deg), 1.5)
    v = WallCompass(OFFSETS)(ranges, hit)
    assert np.hypot(*v) == pytest.approx(1.0, abs=1e-5)  # one straight wall: every segment agrees
    expected = np_wrap(4 * math.radians(alpha_deg)) / 4
    assert abs(np_wrap(4 * (phi_of(v) - expected)) / 4) < math.radians(0.01)


def test_no_walls_in_range_give_no_reading():
    v = WallCompass(OFFSETS)(np.full(64, 3.2), np.zeros(64, bool))
    assert v.tolist() == [0.0, 0.0]


def test_on_real_houses_the_compass_at_the_true_heading_sits_on_the_building_s_axes():
    """Noisy goal mode, random goals: wrap_45(phi + true heading) is the ray table's direction error only;
    against the odometry's heading it is the odometry's heading drift modulo 90 degrees."""
    env = goal_env(3, noise=True, wall_compass=True)
    at_truth, drift, measured = [], [], []
    for step in random_intervals(env, 3, 30)[1:]:
        f, t = step["info"]["frames"], step["info"]["truth"]["frames"]
        for k in range(len(f["odometry"])):
            v = f["scan_walls"][k]
            if np.hypot(*v) < 0.5:
                continue
            phi = phi_of(v)
            at_truth.append(np_wrap(4 * (phi + t["true_pose"][k][2])) / 4)
            drift.append(np_wrap(f["odometry"][k][2] - t["true_pose"][k][2]))
            measured.append(np_wrap(4 * (phi + f["odometry"][k][2])) / 4)
    assert len(at_truth) > 200
    assert np.degrees(np.median(np.abs(at_truth))) < 1.0
    assert np.degrees(np.sqrt(np.mean((np.array(measured) - np.array(drift)) ** 2))) < 1.5


def compass_for(true_heading: torch.Tensor) -> torch.Tensor:
    """Unit compass readings of walls on the map's axes seen at the true headings [B, F] -> [B, F, 2]."""
    four = -4.0 * true_heading  # phi = -theta_true (mod 90)
    return torch.stack([torch.cos(four), torch.sin(four)], -1)


def test_the_fix_turns_a_drifted_belief_back_to_the_walls_and_trusts_no_large_or_weak_residual():
    true = torch.tensor([[0.3, 0.31, 0.33], [1.2, 1.1, 1.0], [2.0, 2.0, 2.0], [0.0, 0.0, 0.0]])
    walls = compass_for(true)
    walls[3] *= 0.2  # weak readings: left out
    drift = torch.tensor([math.radians(3.0), math.radians(-5.0), math.radians(20.0), math.radians(4.0)])
    belief = true + drift[:, None]
    mask = torch.tensor([[True, True, True], [True, True, False], [True, True, True], [True, True, True]])
    fix = heading_fix(walls, belief, mask, gain=0.9, max_deg=8.0, min_confidence=0.5)
    assert float(fix[0]) == pytest.approx(-0.9 * float(drift[0]), abs=1e-5)
    assert float(fix[1]) == pytest.approx(-0.9 * float(drift[1]), abs=1e-5)  # the padded frame does not count
    assert fix[2] == 0 and fix[3] == 0  # 20 deg: not trusted; weak walls: nothing to go by
    # a 90 deg-periodic world: a belief 87 deg off is 3 deg from the next axis
    far = heading_fix(walls[:1], true[:1] + math.radians(87), mask[:1], 1.0, 8.0, 0.5)
    assert float(far[0]) == pytest.approx(math.radians(3.0), abs=1e-5)  # 87 = 90 - 3: turned up by 3


def manhattan_cfg(**mapper):
    return from_dict(ModelConfig, {"observation": {"mode": "scan", "map_size": 32, "frames": 13},
                                   "mapper": {"manhattan": True, **mapper}})


def test_the_mapper_starts_its_chain_from_the_turned_belief_and_reports_it():
    env = goal_env(4, noise=True, wall_compass=True)
    steps = random_intervals(env, 4, 6)
    on, off = build_model(manhattan_cfg()).eval(), build_model(manhattan_cfg(manhattan_gain=0.0)).eval()
    spec = ObservationSpec.from_config(manhattan_cfg())
    prev = steps[-2]
    odom = prev["obs"]["pose"].astype(np.float32)
    carry = {"map": np.zeros((2, 32, 32), np.float32), "pose": odom + np.float32([0, 0, math.radians(4.0)]),
             "odom": odom, "ego": np.zeros((2, 18, 24), np.float32)}  # the belief 4 deg off the odometry
    o = build_observation(steps[-1]["info"]["frames"], steps[-1]["obs"], carry, spec)
    truth = steps[-1]["info"]["truth"]["frames"]["true_pose"]
    with torch.no_grad():
        a = on.representation(collate([o], spec))
        b = off.representation(collate([o], spec))
    # gain 0: the belief as carried (up to the heading's wrap into (-pi, pi], which may move the last bit)
    torch.testing.assert_close(b.frames.start[0], torch.as_tensor(o["prev_pose"]), atol=1e-6, rtol=0)
    turned = float(a.frames.start[0, 2] - b.frames.start[0, 2])
    assert abs(turned) > math.radians(1.0)
    err_on = abs(np_wrap(float(a.pose[0, 2]) - truth[-1][2]))
    err_off = abs(np_wrap(float(b.pose[0, 2]) - truth[-1][2]))
    assert err_on < err_off
    assert torch.allclose(a.pose[0, :2], b.pose[0, :2], atol=1.0)  # a turn of the chain, not a jump


def test_the_observation_needs_the_compass_and_the_config_names_what_is_missing():
    spec = ObservationSpec.from_config(manhattan_cfg())
    assert ("frame_walls", (13, 2), "float32") in spec.obs_shapes()
    env = goal_env(4, noise=True)  # no compass
    steps = random_intervals(env, 4, 1)
    with pytest.raises(KeyError, match="wall_compass"):
        build_observation(steps[1]["info"]["frames"], steps[1]["obs"], None, spec)
    with pytest.raises(ConfigError, match="manhattan_gain"):
        manhattan_cfg(manhattan_gain=1.5)
    with pytest.raises(ConfigError, match="manhattan_max_deg"):
        manhattan_cfg(manhattan_max_deg=0.0)


def test_training_configs_refuse_the_fix_without_the_compass_or_outside_scan_slamuzero():
    from deploy.config import load_train_config

    with pytest.raises(ConfigError, match="world.wall_compass"):
        load_train_config("configs/local.yaml", ["world.wall_compass=false"])
    with pytest.raises(ConfigError, match="model.mapper.manhattan"):
        load_train_config("configs/local.yaml", ["model.observation.mode=rgb", "world.camera.rgb=true"])
    cfg = load_train_config("configs/local.yaml", ["model.kind=muzero", "actors.planning_map=agent"])
    assert "frame_walls" not in ObservationSpec.from_config(cfg.model).names  # no mapper: nothing reads it
