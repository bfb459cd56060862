"""The mapper's targets: belief-frame pose and map, per-frame corrections of the odometry's motion."""

import math

import numpy as np
import pytest
import torch

from learner.slam_targets import belief_maps, belief_poses, correction_targets, per_sample_mean
from shared.networks.geometry import accumulate, compose, relative, wrap


def test_no_drift_means_the_truth_is_the_target():
    prev = torch.tensor([[5.0, 6.0, 0.3]])
    true = torch.tensor([[[5.0, 6.0, 0.3], [6.0, 6.5, 0.9]]])
    assert torch.allclose(belief_poses(prev, prev, true), true, atol=1e-6)
    maps = (torch.rand(1, 2, 2, 16, 16) < 0.3).to(torch.uint8)
    assert torch.equal(belief_maps(maps, prev, prev, 12.0), maps.float())


def test_an_inherited_drift_moves_the_targets_into_the_belief_frame():
    true_prev = torch.tensor([[5.0, 6.0, 0.0]])
    prev = torch.tensor([[5.75, 6.0, 0.0]])  # the belief is one map cell (0.75 m) too far along +x
    true = torch.tensor([[[5.0, 6.0, 0.0], [7.0, 6.0, 0.5]]])
    got = belief_poses(prev, true_prev, true)
    assert torch.allclose(got[0, :, 0], torch.tensor([5.75, 7.75])) and torch.allclose(got[0, :, 2], true[0, :, 2])
    maps = torch.zeros(1, 1, 2, 32, 32, dtype=torch.uint8)
    maps[0, 0, :, 10, 12] = 1
    shifted = belief_maps(maps, prev, true_prev, 24.0)
    assert shifted[0, 0, 0, 10, 13] == pytest.approx(1.0) and float(shifted.sum()) == pytest.approx(2.0)
    # a heading drift rotates the truth about the belief: the robot's own cell stays, others move
    rot_prev = torch.tensor([[6.375, 6.375, math.pi / 2]])
    rot_true = torch.tensor([[6.375, 6.375, 0.0]])
    maps = torch.zeros(1, 1, 2, 32, 32, dtype=torch.uint8)
    maps[0, 0, 0, 8, 12] = 1  # 4 cells to the robot's +x (robot in cell (8, 8))
    rotated = belief_maps(maps, rot_prev, rot_true, 24.0)[0, 0, 0]
    assert divmod(int(rotated.argmax()), 32) == (12, 8) and float(rotated.max()) > 0.99  # now 4 cells along +y


def test_correction_targets_are_the_odometry_errors_of_each_motion():
    g = torch.Generator().manual_seed(0)
    b, f = 3, 5
    start = torch.tensor([[12.0, 12.0, 0.2], [8.0, 10.0, -2.0], [15.0, 9.0, 3.0]])
    true_motion = torch.randn(b, f, 3, generator=g) * torch.tensor([0.25, 0.02, 0.15])
    error = torch.randn(b, f, 3, generator=g) * torch.tensor([0.01, 0.01, math.radians(0.5)])
    true = accumulate(start, true_motion)
    odom_start = start + torch.tensor([0.3, -0.2, 0.05])  # the odometry has drifted before the interval
    odom = accumulate(odom_start, true_motion + error)
    mask = torch.tensor([[1, 1, 1, 1, 1], [1, 1, 1, 0, 0], [1, 0, 0, 0, 0]], dtype=torch.bool)
    odom = torch.where(mask[..., None], odom, odom[:, :1].expand(-1, f, -1))  # padding (not read)
    target = correction_targets(torch.cat([start[:, None], true], 1), odom_start, odom, mask)
    assert target.shape == (int(mask.sum()), 3)
    assert torch.allclose(target, -error[mask], atol=1e-5)
    # the odometry's motions plus the targets compose to the true chain, whatever the drift before
    odom_motion = relative(torch.cat([odom_start[:1, None], odom[:1, :-1]], 1), odom[:1])
    fixed = accumulate(start[:1], odom_motion + target[:5][None])
    assert torch.allclose(fixed[..., :2], true[:1, :, :2], atol=1e-4)
    assert torch.allclose(wrap(fixed[..., 2] - true[:1, :, 2]), torch.zeros(1, 5), atol=1e-5)
    assert torch.allclose(per_sample_mean(torch.ones(int(mask.sum())), mask), torch.ones(3))
    assert compose(start, torch.zeros(3, 3)).shape == (3, 3)


def test_the_learner_refuses_windows_without_the_frames_true_poses(tiny, tiny_batch):
    import dataclasses

    from learner.trainer import Trainer

    model_cfg, learner_cfg = tiny
    bad = dataclasses.replace(tiny_batch, aux={"frame_true_pose": np.zeros_like(tiny_batch.aux["frame_true_pose"])})
    with pytest.raises(ValueError, match="frame_targets"):
        Trainer(model_cfg, learner_cfg).train_step(bad)
    with pytest.raises(KeyError, match="aux/frame_true_pose"):
        Trainer(model_cfg, learner_cfg).train_step(dataclasses.replace(tiny_batch, aux={}))
