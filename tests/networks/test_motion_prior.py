"""The pose head's motion prior: a least-squares fusion of commanded moves and odometry (no Ray, no world)."""

import math

import pytest
import torch

from shared.config import ConfigError, from_dict
from shared.networks import ModelConfig, build_model
from shared.networks.motion_prior import MotionPrior, mirror


def frames(n: int, seed: int):
    """Single-move frames with LoCoBot-like noise: the true motion is the command with actuation noise, the
    odometry the true motion plus its own noise; a few forward moves are stopped by a wall (bumps)."""
    g = torch.Generator().manual_seed(seed)
    action = torch.randint(0, 3, (n,), generator=g)
    moves = torch.nn.functional.one_hot(action, 3).double()
    bumps = ((action == 0) & (torch.rand(n, generator=g, dtype=torch.float64) < 0.05)).double()
    fwd = torch.where(action == 0, 0.246 + 0.005 * torch.randn(n, generator=g, dtype=torch.float64),
                      0.02 * torch.randn(n, generator=g, dtype=torch.float64))
    fwd = torch.where(bumps > 0, 0.1 * torch.rand(n, generator=g, dtype=torch.float64), fwd)
    side = torch.where(action == 0, 0.005, 0.02) * torch.randn(n, generator=g, dtype=torch.float64)
    turn = torch.where(action == 0, 0.0, torch.where(action == 1, -1.0, 1.0) * math.radians(11))
    turn = turn + torch.where(action == 0, math.radians(0.5), math.radians(1.0)) * torch.randn(
        n, generator=g, dtype=torch.float64)
    true = torch.stack([fwd, side, turn], -1)
    odom = true + torch.randn(n, 3, generator=g, dtype=torch.float64) * torch.tensor([0.01, 0.01, math.radians(0.5)])
    return odom, moves, bumps, true - odom


def nmse(prior, data):
    odom, moves, bumps, target = data
    return (((prior(odom, moves, bumps) - target) ** 2).mean(0) / (target ** 2).mean(0)).tolist()


def test_fitted_on_noisy_moves_it_beats_the_odometry_as_a_kalman_update_would():
    prior = MotionPrior(decay=1.0, min_frames=0)
    for seed in range(4):
        prior.observe(*frames(4000, seed))
    x, y, theta = nmse(prior, frames(8000, 99))
    # The Gaussian (Kalman) optimum per frame: forward and lateral 1/(1 + 4) = 0.2 on forward moves (actuation
    # 0.5 cm against odometry 1 cm), 0.8 on turns (drift 2 cm); heading 1/2 on forward moves, 4/5 on turns.
    # Two thirds of these frames are turns: x, y ~ (0.2 + 2 * 0.8) / 3 = 0.6, theta ~ (0.5 + 2 * 0.8) / 3 = 0.7.
    assert 0.55 < x < 0.65 and 0.55 < y < 0.65 and 0.65 < theta < 0.75, (x, y, theta)


def test_it_trusts_the_odometry_until_it_has_seen_enough_frames():
    prior = MotionPrior(decay=1.0, min_frames=1000)
    odom, moves, bumps, target = frames(400, 0)
    prior.observe(odom, moves, bumps, target)  # 800 pairs with the mirrored ones
    assert float(prior.frames) == 800 and not prior(odom, moves, bumps).any()
    prior.observe(odom, moves, bumps, target)
    assert prior(odom, moves, bumps).abs().sum() > 0


def test_its_corrections_are_exactly_mirror_equivariant():
    prior = MotionPrior(decay=0.99, min_frames=0)
    data = frames(3000, 1)
    prior.observe(*data)
    odom, moves, bumps, _ = frames(500, 2)
    m_odom, m_moves = mirror(odom, moves)
    flip = torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)
    assert torch.allclose(prior(m_odom, m_moves, bumps), prior(odom, moves, bumps) * flip, atol=1e-10)


def test_the_fit_travels_in_the_state_dict_and_the_loss_cannot_move_it():
    cfg = from_dict(ModelConfig, {"observation": {"mode": "scan", "map_size": 32, "frames": 13}})
    model = build_model(cfg)
    prior = model.representation.pose_head.prior
    prior.observe(*frames(3000, 3))
    state = model.state_dict()
    assert "representation.pose_head.prior.weight" in state
    assert not any("prior" in name for name, _ in model.named_parameters())  # least squares, not SGD
    other = build_model(cfg)
    other.load_state_dict(state)
    odom, moves, bumps, _ = frames(50, 4)
    assert torch.equal(other.representation.pose_head.prior(odom, moves, bumps), prior(odom, moves, bumps))
    off = build_model(from_dict(ModelConfig, {"observation": {"mode": "scan", "map_size": 32, "frames": 13},
                                              "mapper": {"motion_prior": False}}))
    assert off.representation.pose_head.prior is None


@pytest.mark.parametrize("field,value", [("prior_decay", 0.0), ("prior_decay", 1.5), ("prior_ridge", -1.0),
                                         ("prior_min_frames", -1)])
def test_bad_prior_settings_name_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        from_dict(ModelConfig, {"mapper": {field: value}})
