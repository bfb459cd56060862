"""SLAMuZero's h on per-frame sensing: Active Neural SLAM's mapper, then an encoder of its map and pose.

For the F frames of a decision (a validity mask pads shorter intervals), batched over envs and frames::

    ego_t    = egocentric prediction of frame t               [2, R, C] obstacle / explored probabilities
    odo_t    = relative(odom_{t-1}, odom_t)                    the odometry's motion (odom_{-1} = prev_odom)
    corr_t   = pose head([warp(ego_{t-1}, odo_t), ego_t], odo_t)   a correction of that motion
    pose_t   = accumulate(prev_pose, odo + corr)_t              the belief, composed along the frames
    map      = max(prev_map, register(ego_t at pose_t for all t))
    hidden   = encoder(map, pose_{F-1})

ego_{-1} is the previous decision's last prediction (``prev_ego``), prev_pose its belief: both are the
agent's carry, built by this network, never ground truth. The per-frame nets run only on the real frames
(flattened, no loop over frames); the poses compose with two cumulative sums (geometry.accumulate).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import ResBlock, conv_block, downsampler, pose_planes, position_plane
from .config import ModelConfig, downsample_steps
from .geometry import accumulate, register, relative, warp_egocentric, window_cells, wrap
from .manhattan import heading_fix
from .motion_prior import MotionPrior
from .observation import pose_features


class FrameOutputs(NamedTuple):
    """Per-frame results of the mapper (N = number of real frames, in row-major (env, frame) order)."""

    mask: torch.Tensor  # [B, F] bool
    ego: torch.Tensor  # [N, 2, R, C] egocentric predictions (probabilities)
    odometry_motion: torch.Tensor  # [N, 3] the odometry's motion into each frame
    correction: torch.Tensor  # [N, 3] the predicted correction of that motion (metres, radians)
    pose: torch.Tensor  # [B, F, 3] the corrected pose of each frame (padding repeats the last)
    moves: torch.Tensor  # [N, 3] the commanded forward / left / right moves into each frame
    bumps: torch.Tensor  # [N] the forward moves the bump sensor stopped
    start: torch.Tensor  # [B, 3] the believed previous pose the chain starts from (prev_pose, Manhattan-turned)


class Represented(NamedTuple):
    """What h returns when it builds the map itself (a plain Tensor otherwise: see protocols.py)."""

    hidden: torch.Tensor  # [B, C, S, S] before min-max rescaling
    map_prob: torch.Tensor | None  # [B, 2, M, M] the registered map (SLAMuZero); None for MuZero
    pose: torch.Tensor | None  # [B, 3] the corrected pose at the decision
    frames: FrameOutputs | None


def registration_window(cfg: ModelConfig) -> int:
    """Map cells per side of a patch's registration window (geometry.window_cells)."""
    o = cfg.observation
    return window_cells(o.patch_rows, o.patch_cols, o.patch_resolution_m, o.pose_scale_m / o.map_size)


class EgoScan(nn.Module):
    """Scan mode's egocentric prediction: the patch itself (a learnable gain, 0.98 / 0.02 at the start) plus a
    small residual conv net (zero at the start) that learns what the scan misses (gaps between beams, the
    coarse map's notion of a wall). A 3x3 then a 1x1 conv: per-frame work is most of the mapper's cost."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        c = cfg.mapper.ego_channels
        self.gain = nn.Parameter(torch.full((1, 2, 1, 1), 4.0))
        self.net = nn.Sequential(nn.Conv2d(2, c, 3, padding=1), nn.ReLU(), nn.Conv2d(c, 2, 1))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, patch: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.gain * (2 * patch - 1) + self.net(patch))


class EgoRgb(nn.Module):
    """RGB mode's egocentric prediction: the learned projection of a first-person image onto the patch
    (Active Neural SLAM: conv encoder, FC, deconvolution to the patch)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        o, e = cfg.observation, cfg.encoder_channels
        self.rows, self.cols = o.patch_rows // 2, o.patch_cols // 2
        self.encoder = nn.Sequential(downsampler(3, e, int(round(math.log2(o.rgb_size // 8)))), nn.Flatten())
        self.proj = nn.Sequential(nn.Linear(e * 64, cfg.fc_hidden * 2), nn.ReLU(),
                                  nn.Linear(cfg.fc_hidden * 2, e * self.rows * self.cols), nn.ReLU())
        self.e = e
        self.decode = nn.Sequential(nn.ConvTranspose2d(e, e, 4, stride=2, padding=1), nn.ReLU(),
                                    nn.Conv2d(e, 2, 3, padding=1))

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        x = self.proj(self.encoder(rgb)).view(-1, self.e, self.rows, self.cols)
        return torch.sigmoid(self.decode(x))


class PoseCorrection(nn.Module):
    """The pose head: from the previous view warped by the odometry's motion next to the current view, that
    motion, the moves the robot commanded in between and its bumps, the correction (dx, dy, dtheta) of the
    motion. Two parts add up: the motion prior (motion_prior.py: the commands fused with the odometry, a
    least-squares linear map, since LoCoBot's actuation noise of 0.5 cm forward is smaller than its odometry
    noise of 1 cm) and a conv net on the views trained by the loss on what the prior leaves (its last layer
    starts at zero: the untrained mapper trusts the odometry)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        o, c = cfg.observation, cfg.mapper.pose_channels
        self.convs = nn.Sequential(
            nn.Conv2d(4, c, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c, c, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c, c, 3, stride=2, padding=1), nn.ReLU(),
        )
        with torch.no_grad():
            n = self.convs(torch.zeros(1, 4, o.patch_rows, o.patch_cols)).numel()
        self.fc = nn.Sequential(nn.Linear(n + 7, cfg.fc_hidden), nn.ReLU(), nn.Linear(cfg.fc_hidden, 3))
        nn.init.zeros_(self.fc[-1].weight)
        nn.init.zeros_(self.fc[-1].bias)
        mp = cfg.mapper
        unit = [mp.correction_scale_m, mp.correction_scale_m, math.radians(mp.correction_scale_deg)]
        self.register_buffer("scale", torch.tensor(unit), persistent=False)
        self.prior = MotionPrior(mp.prior_decay, mp.prior_ridge, mp.prior_min_frames) if mp.motion_prior else None

    def forward(self, warped_prev: torch.Tensor, current: torch.Tensor, motion: torch.Tensor,
                moves: torch.Tensor, bumps: torch.Tensor) -> torch.Tensor:
        """[N, 2, R, C] x 2, motion [N, 3], moves [N, 3] and bumps [N] (counts) -> correction [N, 3] in
        metres and radians."""
        x = self.convs(torch.cat([warped_prev, current], 1)).flatten(1)
        unit = torch.stack([motion[:, 0] / 0.25, motion[:, 1] / 0.25, motion[:, 2] / math.radians(10)], -1)
        learned = self.fc(torch.cat([x, unit, moves, bumps[:, None]], 1)) * self.scale
        return learned if self.prior is None else learned + self.prior(motion, moves, bumps)


class MapEncoder(nn.Module):
    """The hidden state from the registered map and the corrected pose (constant planes, optionally the
    robot's position as a plane): stride-2 convs to S, a fuse conv, residual blocks."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        o, s, e = cfg.observation, cfg.hidden_size, cfg.encoder_channels
        self.map_branch = downsampler(2, e, downsample_steps(o.map_size, s))
        self.position = cfg.pose_position_plane
        self.fuse = conv_block(e + 4 + self.position, cfg.hidden_channels)
        self.blocks = nn.Sequential(*[ResBlock(cfg.hidden_channels) for _ in range(cfg.repr_blocks)])
        self.size = s

    def forward(self, map_prob: torch.Tensor, pose4: torch.Tensor) -> torch.Tensor:
        feats = [self.map_branch(map_prob), pose_planes(pose4, self.size)]
        if self.position:
            feats.append(position_plane(pose4, self.size))
        return self.blocks(self.fuse(torch.cat(feats, 1)))


class SlamRepresentation(nn.Module):
    """h of SLAMuZero in scan/rgb mode: the mapper (module docstring) and the map encoder."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        o = cfg.observation
        self.cfg = cfg
        self.rgb = o.mode == "rgb"
        self.ego = EgoRgb(cfg) if self.rgb else EgoScan(cfg)
        self.pose_head = PoseCorrection(cfg)
        self.encoder = MapEncoder(cfg)
        self.window = registration_window(cfg)
        self.train_frames = cfg.mapper.train_frames
        self.manhattan = cfg.mapper.manhattan
        # draws of the frame subsets so far: in the state dict, so a resumed learner draws the same subsets
        self.register_buffer("subset_draws", torch.zeros((), dtype=torch.long))

    def _grad_rows(self, mask: torch.Tensor) -> torch.Tensor | None:
        """In training, the real frames (rows of mask's real entries) whose per-frame nets get gradients: at most
        ``mapper.train_frames`` per window, at random. None = all of them (inference, or train_frames = 0)."""
        if not (self.training and self.train_frames and torch.is_grad_enabled()):
            return None
        gen = torch.Generator(device=mask.device).manual_seed(7919 * int(self.subset_draws) + 1)
        self.subset_draws += 1
        keys = torch.rand(mask.shape, generator=gen, device=mask.device).masked_fill(~mask, 2.0)  # padding last
        rank = keys.argsort(1).argsort(1)
        return (rank < self.train_frames)[mask]

    @staticmethod
    def _per_frame(net: nn.Module, rows: torch.Tensor | None, *inputs: torch.Tensor) -> torch.Tensor:
        """``net(*inputs)`` over the real frames; with ``rows``, only those rows carry gradients (the rest are
        computed without: the forward values, hence the registered map, are exact either way)."""
        if rows is None:
            return net(*inputs)
        with torch.no_grad():
            out = net(*inputs)
        idx = rows.nonzero()[:, 0]
        return out.index_put((idx,), net(*(x[idx] for x in inputs)))

    def forward(self, obs: dict[str, torch.Tensor]) -> Represented:
        cfg, o = self.cfg, self.cfg.observation
        mask = obs["frame_mask"]
        b = mask.shape[0]
        sensed = obs["rgb"] if self.rgb else obs["patch"]
        rows = self._grad_rows(mask)
        ego = self._per_frame(self.ego, rows, sensed[mask])  # [N, 2, R, C]: real frames only
        full = torch.zeros(b, mask.shape[1], *ego.shape[1:], dtype=ego.dtype, device=ego.device)
        full = full.index_put((mask,), ego)
        # each frame's previous view: the frame before it, or the carried view of the previous decision
        prev = torch.cat([obs["prev_ego"][:, None], full[:, :-1]], 1)[mask]
        odom = obs["frame_odom"]
        motion = relative(torch.cat([obs["prev_odom"][:, None], odom[:, :-1]], 1), odom)  # [B, F, 3]
        moved = motion[mask]
        warped = warp_egocentric(prev.detach(), moved, o.patch_resolution_m)
        moves, bumps = obs["frame_moves"][mask], obs["frame_bumps"][mask]
        # (patches detached: the pose loss does not shape them)
        correction = self._per_frame(self.pose_head, rows, warped, ego.detach(), moved, moves, bumps)
        corrected = motion.index_put((mask,), moved + correction)
        corrected = torch.where(mask[..., None], corrected, torch.zeros_like(corrected))
        start = obs["prev_pose"]
        if self.manhattan:  # turn the chain's start so the frames' walls sit at right angles (manhattan.py)
            with torch.no_grad():
                draft = accumulate(start, corrected.detach())
                mp = cfg.mapper
                turn = heading_fix(obs["frame_walls"], draft[..., 2], mask, mp.manhattan_gain, mp.manhattan_max_deg,
                                   mp.manhattan_min_confidence)
            start = torch.cat([start[:, :2], wrap(start[:, 2:] + turn[:, None])], 1)
        poses = accumulate(start, corrected)  # [B, F, 3]
        batch_index = torch.arange(b, device=mask.device)[:, None].expand_as(mask)[mask]
        # Registration at the (detached) belief: the pose head learns from its own per-frame targets, the
        # patches from the map loss through the differentiable warp.
        seen = register(ego, poses[mask].detach(), batch_index, b, o.map_size, o.pose_scale_m,
                        o.patch_resolution_m, self.window, cfg.mapper.supersample)
        map_prob = torch.maximum(obs["prev_map"], seen)
        pose = poses[:, -1]
        hidden = self.encoder(map_prob, pose_features(pose, o.pose_scale_m))
        frames = FrameOutputs(mask, ego, moved, correction, poses, moves, bumps, start)
        return Represented(hidden, map_prob, pose, frames)


class FrameEncoder(nn.Module):
    """h of the MuZero ablation on scan/rgb sensing: each frame's view encoded with its odometry pose,
    averaged over the real frames, projected onto the S x S hidden state with the decision's odometry pose
    as planes. No mapper, no map, no memory beyond the interval: nothing it did not build."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        o, e, s = cfg.observation, cfg.encoder_channels, cfg.hidden_size
        self.rgb = o.mode == "rgb"
        steps = int(round(math.log2(o.rgb_size // 8))) if self.rgb else 2
        self.view = nn.Sequential(downsampler(3 if self.rgb else 2, e, steps), nn.AdaptiveAvgPool2d(2), nn.Flatten())
        self.frame = nn.Sequential(nn.Linear(4 * e + 4 + 3, cfg.fc_hidden), nn.ReLU())
        self.proj = nn.Linear(cfg.fc_hidden, e * s * s)
        self.position = cfg.pose_position_plane
        self.fuse = conv_block(e + 4 + self.position, cfg.hidden_channels)
        self.blocks = nn.Sequential(*[ResBlock(cfg.hidden_channels) for _ in range(cfg.repr_blocks)])
        self.e, self.size = e, s

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        mask = obs["frame_mask"]
        sensed = obs["rgb"] if self.rgb else obs["patch"]
        per_frame = [self.view(sensed[mask]), obs["frame_pose4"][mask], obs["frame_moves"][mask]]
        feats = self.frame(torch.cat(per_frame, 1))  # [N, D]
        b = mask.shape[0]
        pooled = torch.zeros(b, feats.shape[1], dtype=feats.dtype, device=feats.device)
        pooled = pooled.index_add(0, torch.arange(b, device=mask.device)[:, None].expand_as(mask)[mask], feats)
        pooled = pooled / mask.sum(1, keepdim=True).clamp_min(1)
        x = F.relu(self.proj(pooled)).view(b, self.e, self.size, self.size)
        last = obs["frame_pose4"][torch.arange(b, device=mask.device), mask.sum(1).clamp_min(1) - 1]
        planes = [x, pose_planes(last, self.size)] + ([position_plane(last, self.size)] if self.position else [])
        return self.blocks(self.fuse(torch.cat(planes, 1)))
