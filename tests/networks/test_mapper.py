"""The mapper inside h: the pose head learns odometry errors, the untrained belief is the odometry, training
on a subset of frames leaves the forward pass exact."""

import dataclasses
import math

import numpy as np
import torch

from shared.config import from_dict
from shared.networks import ModelConfig, build_model, build_observation, collate
from shared.networks.geometry import compose, relative, warp_egocentric
from shared.networks.mapper import PoseCorrection
from shared.networks.observation import patch_planes
from shared.world.config import WorldConfig
from shared.world.goal import GoalConfig, GoalEnv
from shared.world.sources import open_plans
from shared.world.world import ExploreWorld

CFG = from_dict(ModelConfig, {"observation": {"mode": "scan", "map_size": 32, "frames": 13}})
WORLD = {"scan_patch": {"enabled": True}, "local_map": {"enabled": False}}


def consecutive_views(n_pairs: int, seed: int = 0):
    """Real consecutive scan patches of a noise-free world and the true motion between them."""
    world = ExploreWorld(from_dict(WorldConfig, WORLD), open_plans("procedural:train"), seed=seed)
    env = GoalEnv(world, GoalConfig(grid=8))
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    prev, cur, motion, moves = [], [], [], []
    while len(prev) < n_pairs:
        _, _, term, trunc, info = env.step(int(rng.integers(64)))
        p, t = info["frames"]["scan_patch"], info["truth"]["frames"]["true_pose"]
        for k in range(1, len(p)):
            prev.append(p[k - 1])
            cur.append(p[k])
            motion.append(relative(torch.as_tensor(t[k - 1]), torch.as_tensor(t[k])).numpy())
            moves.append(np.eye(3)[int(info["frames"]["action"][k])])
        if term or trunc:
            env.reset(seed=seed + len(prev))
    sel = slice(0, n_pairs)
    return (patch_planes(torch.as_tensor(np.stack(prev[sel]))), patch_planes(torch.as_tensor(np.stack(cur[sel]))),
            torch.as_tensor(np.stack(motion[sel])).float(), torch.as_tensor(np.stack(moves[sel])).float())


def test_the_pose_head_can_overfit_a_batch_of_known_odometry_errors():
    torch.manual_seed(0)
    prev, cur, true_motion, moves = consecutive_views(64)
    g = torch.Generator().manual_seed(1)
    # LoCoBot-like odometry errors (1 cm, 0.5 deg per step), five times larger so they are visible on the patch
    error = torch.randn(64, 3, generator=g) * torch.tensor([0.05, 0.05, math.radians(2.5)])
    odometry = true_motion + error
    target = true_motion - odometry  # what the correction must add to the odometry's motion
    head = PoseCorrection(CFG)
    warped = warp_egocentric(prev, odometry, CFG.observation.patch_resolution_m)
    bumps = torch.zeros(64)
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)

    def loss():
        return (((head(warped, cur, odometry, moves, bumps) - target) / head.scale) ** 2).sum(-1).mean()

    first = float(loss().detach())  # the head starts at zero: the odometry's own error
    for _ in range(400):
        opt.zero_grad()
        value = loss()
        value.backward()
        opt.step()
    last = float(loss().detach())
    assert last < 0.1 * first, (first, last)


def scan_obs(spec, n=5, seed=0, carry=True):
    rng = np.random.default_rng(seed)
    pose = np.array([12.0, 11.0, 0.4], np.float32)
    odom = (pose + np.cumsum(rng.normal(0, [0.2, 0.2, 0.1], (n, 3)), 0)).astype(np.float32)
    frames = {"odometry": odom, "scan_patch": rng.integers(0, 3, (n, 18, 24)).astype(np.uint8),
              "action": rng.integers(0, 3, n).astype(np.int8), "collision": np.zeros(n, bool)}
    env = {"pose": odom[-1], "scan_patch": frames["scan_patch"][-1]}
    c = {"map": rng.random((2, 32, 32)).astype(np.float32), "pose": pose + np.float32([0.3, -0.2, 0.05]),
         "odom": pose, "ego": rng.random((2, 18, 24)).astype(np.float32)} if carry else None
    return build_observation(frames, env, c, spec)


def test_an_untrained_mapper_composes_the_odometry_motions_from_the_carried_belief():
    model = build_model(CFG).eval()
    obs = [scan_obs(model.spec, n, seed=n) for n in (1, 5, 13)]
    with torch.no_grad():
        _, root = model.initial_root(collate(obs, model.spec))
    for b, o in enumerate(obs):
        n = int(o["frame_mask"].sum())
        moved = relative(torch.as_tensor(o["prev_odom"]), torch.as_tensor(o["frame_odom"][n - 1]))
        expected = compose(torch.as_tensor(o["prev_pose"]), moved)  # zero corrections: belief o odometry motion
        got = root.frames.pose[b, -1]
        assert torch.allclose(got[:2], expected[:2].float(), atol=1e-4) and abs(float(got[2] - expected[2])) < 1e-4
    assert torch.equal(root.frames.correction, torch.zeros_like(root.frames.correction))


def test_training_on_a_subset_of_frames_keeps_the_forward_pass_exact():
    cfg = dataclasses.replace(CFG, mapper=dataclasses.replace(CFG.mapper, train_frames=2))
    torch.manual_seed(0)
    model = build_model(cfg)
    for p in model.representation.parameters():  # non-zero corrections and patch refinements
        p.data.add_(0.05 * torch.randn_like(p))
    obs = collate([scan_obs(model.spec, 13, seed=s) for s in range(3)], model.spec)
    model.eval()
    with torch.no_grad():
        ref = model.initial_root(obs)[1]
    model.train()
    root = model.root(obs)
    assert torch.allclose(root.heads.map_prob, ref.heads.map_prob, atol=1e-6)
    assert torch.allclose(root.frames.correction, ref.frames.correction, atol=1e-6)
    root.frames.correction.sum().backward()
    assert model.representation.pose_head.fc[-1].weight.grad.abs().sum() > 0
    assert int(model.representation.subset_draws) == 1  # in the state dict: a resumed learner draws the same
