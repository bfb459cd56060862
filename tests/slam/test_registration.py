"""Registration with the true pose reproduces the classical map (noise-free world: odometry = truth).

Tolerances, measured on these houses (procedural train seeds 0-3, 30 random goals, frames sampled as in
configs/local.yaml): network map (32 x 32, 0.75 m) IoU against the world's agent map downscaled the same way
obstacle 0.92 / explored 0.90 on average, 0.84 / 0.82 at worst; the fine planning map (0.1 m) against the
agent map at 0.1 m: 99 % of its wall cells within one cell, 96 % of the fine map's walls within one cell of
one, explored IoU 0.96 (seeds 0, 1). The network map's explored channel is the mean of 2 x 2 bilinear samples per
cell, the classical one "at least half the 15 x 15 fine cells seen", hence the gap.
"""

import cv2
import numpy as np
import pytest
import torch

from actors.slam_carry import env_rows, next_carry, register_fine
from shared.config import from_dict
from shared.networks import ModelConfig, ObservationSpec, build_model, build_observation, root_inference
from shared.networks.geometry import register, window_cells
from shared.networks.observation import sample_frame_indices
from shared.world.maps import downscale
from shared.world.scanpatch import patch_channels
from shared.world.slam_metrics import map_iou

from .helpers import goal_env, random_intervals

M, FRAMES, SEEDS = 32, 13, (0, 1, 2, 3)
CFG = from_dict(ModelConfig, {"observation": {"mode": "scan", "map_size": M, "frames": FRAMES}})


@pytest.fixture(scope="module")
def episodes():
    out = []
    for seed in SEEDS:
        env = goal_env(seed)
        out.append((env, random_intervals(env, seed, 30)))
    return out


def observed(steps):
    """Every frame a decision observes (as build_observation samples them) with its true pose."""
    patches, poses = [steps[0]["obs"]["scan_patch"][None]], [steps[0]["obs"]["pose"][None]]
    for s in steps[1:]:
        idx = sample_frame_indices(len(s["info"]["frames"]["odometry"]), FRAMES)
        patches.append(s["info"]["frames"]["scan_patch"][idx])
        poses.append(s["info"]["truth"]["frames"]["true_pose"][idx])
    return np.concatenate(patches), np.concatenate(poses).astype(np.float32)


def test_scans_registered_at_the_true_poses_are_the_classical_map(episodes):
    ious = []
    for env, steps in episodes:
        patches, poses = observed(steps)
        assert np.allclose(env.world.odom_pose, env.world.true_pose)  # noise off: the odometry is the truth
        window = window_cells(18, 24, 0.1875, 24.0 / M)
        reg = register(torch.as_tensor(patch_channels(patches)), torch.as_tensor(poses),
                       torch.zeros(len(poses), dtype=torch.long), 1, M, 24.0, 0.1875, window, 2)[0].numpy()
        ious.append(map_iou(reg, downscale(env.world.agent_map.as_array(), M)))
    mean = {k: np.mean([i[k] for i in ious]) for k in ious[0]}
    assert all(i["iou_obstacle"] > 0.8 and i["iou_explored"] > 0.8 for i in ious), ious
    assert mean["iou_obstacle"] > 0.88 and mean["iou_explored"] > 0.87, mean


def test_the_untrained_network_run_as_an_agent_rebuilds_the_classical_map(episodes):
    """The whole input path (observation, mapper, carry) in a noise-free world: the belief stays the odometry
    (corrections start at zero), so the network's map is the scans registered at the true poses."""
    torch.manual_seed(0)
    model = build_model(CFG).eval()
    spec = ObservationSpec.from_config(CFG)
    for env, steps in episodes[:2]:
        carry = None
        for s in steps:
            frames = None if s["info"] is None else s["info"]["frames"]
            o = build_observation(frames, s["obs"], carry, spec)
            carry = next_carry(o, env_rows(root_inference(model, [o]), 0), spec, carry)
        assert np.allclose(carry["pose"][:2], env.world.true_pose[:2], atol=1e-3)
        iou = map_iou(carry["map"], downscale(env.world.agent_map.as_array(), M))
        assert iou["iou_obstacle"] > 0.8 and iou["iou_explored"] > 0.8, iou
        # the fine planning map against the classical map at its resolution (0.1 m = 2 world cells), at the
        # planner's obstacle threshold in configs/local.yaml (0.75): its walls are ~2 cells thick where the
        # classical map's are one (the union of many 0.1875 m rasterisations), so count within one cell
        classical = downscale(env.world.agent_map.as_array(), 240).astype(bool)
        fine = carry["planning_map"] >= 0.75
        near = cv2.dilate(classical[0].astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        fine_near = cv2.dilate(fine[0].astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        recall = (classical[0] & fine_near).sum() / classical[0].sum()
        precision = (fine[0] & near).sum() / fine[0].sum()
        explored = (classical[1] & fine[1]).sum() / (classical[1] | fine[1]).sum()
        assert recall > 0.97 and precision > 0.9 and explored > 0.9, (recall, precision, explored)


def test_the_fine_map_places_a_patch_where_the_network_map_does():
    spec = ObservationSpec.from_config(CFG)
    rng = np.random.default_rng(0)
    ego = patch_channels(rng.integers(0, 3, (18, 24)).astype(np.uint8))
    for pose in ([12.0, 12.0, 0.0], [8.3, 15.1, 2.2], [16.0, 7.5, -1.0]):
        fine = np.zeros((2, 240, 240), np.float32)
        register_fine(fine, ego, np.array(pose), spec, 0.1)
        coarse = register(torch.as_tensor(ego[None]), torch.tensor([pose], dtype=torch.float32),
                          torch.zeros(1, dtype=torch.long), 1, 48, 24.0, 0.1875, window_cells(18, 24, 0.1875, 0.5),
                          4)[0].numpy()
        # both explored footprints, compared at the 0.5 m grid
        a = downscale((fine > 0.5).astype(np.uint8), 48)[1].astype(bool)
        b = coarse[1] >= 0.5
        assert (a & b).sum() / (a | b).sum() > 0.8, pose
