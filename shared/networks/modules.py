"""The default h, q, f and g (see protocols.py for the calling convention)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import ResBlock, conv_block, deconv_block, downsampler, mlp_head, pose_planes, position_plane
from .config import ModelConfig, downsample_steps
from .support import Support


class Encoder(nn.Module):
    """h of map mode (debugging: it reads the world's classical map): stride-2 convs from the previous
    network map and the classical map down to S x S; the odometry pose joins as constant planes."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        o, s, e = cfg.observation, cfg.hidden_size, cfg.encoder_channels
        self.map_branch = downsampler(4, e, downsample_steps(o.map_size, s))
        self.position = cfg.pose_position_plane
        self.fuse = conv_block(e + 4 + self.position, cfg.hidden_channels)
        self.blocks = nn.Sequential(*[ResBlock(cfg.hidden_channels) for _ in range(cfg.repr_blocks)])
        self.size = s

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        feats = [self.map_branch(torch.cat([obs["prev_map"], obs["occ_map"]], 1)), pose_planes(obs["pose4"], self.size)]
        if self.position:
            feats.append(position_plane(obs["pose4"], self.size))
        return self.blocks(self.fuse(torch.cat(feats, 1)))


class SlamDecoder(nn.Module):
    """q: deconvolutions from S to M with 2 logit channels (obstacle, explored); conv + FC pose head."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        c, s, h = cfg.hidden_channels, cfg.hidden_size, cfg.head_channels
        e = cfg.decoder_channels or cfg.encoder_channels
        steps = downsample_steps(cfg.observation.map_size, s)
        layers: list[nn.Module] = []
        ch = c
        for _ in range(steps):
            layers.append(deconv_block(ch, e))
            ch = e
        layers.append(nn.Conv2d(ch, 2, 3, padding=1))
        self.map_head = nn.Sequential(*layers)
        self.pose_head = nn.Sequential(conv_block(c, h, kernel=1), mlp_head(h * s * s, cfg.fc_hidden, 4))

    def forward(self, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.map_head(hidden), self.pose_head(hidden)


class MapPrediction(nn.Module):
    """f for SLAMuZero: reads the decoded map and pose; a size-keeping conv, then down to S, then FC. With
    ``model.gain_input`` also one 1x1 read-out plane of the hidden state, which holds the goal-gain estimate at
    the root (and g's carried version of it after steps), joined at S x S before the FC heads."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        h, s = cfg.head_channels, cfg.hidden_size
        self.position = cfg.pose_position_plane
        self.trunk = nn.Sequential(
            conv_block(2 + 4 + self.position, h), downsampler(h, h, downsample_steps(cfg.observation.map_size, s))
        )
        self.readout = nn.Conv2d(cfg.hidden_channels, 1, 1) if cfg.gain_input else None
        width = (h + (self.readout is not None)) * s * s
        self.policy = mlp_head(width, cfg.fc_hidden, cfg.num_actions)
        self.value = mlp_head(width, cfg.fc_hidden, cfg.value_support.bins)

    def forward(
        self, hidden: torch.Tensor, map_prob: torch.Tensor | None, pose4: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if map_prob is None or pose4 is None:
            raise ValueError("MapPrediction needs the decoded map and pose (kind 'slamuzero')")
        m = map_prob.shape[-1]
        planes = [map_prob, pose_planes(pose4, m)] + ([position_plane(pose4, m)] if self.position else [])
        x = self.trunk(torch.cat(planes, 1))
        if self.readout is not None:
            x = torch.cat([x, self.readout(hidden)], 1)
        return self.policy(x), self.value(x)


class HiddenPrediction(nn.Module):
    """f for MuZero: 1x1 conv on the hidden state, then FC heads."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        h, s = cfg.head_channels, cfg.hidden_size
        self.trunk = conv_block(cfg.hidden_channels, h, kernel=1)
        self.policy = mlp_head(h * s * s, cfg.fc_hidden, cfg.num_actions)
        self.value = mlp_head(h * s * s, cfg.fc_hidden, cfg.value_support.bins)

    def forward(
        self, hidden: torch.Tensor, map_prob: torch.Tensor | None = None, pose4: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.trunk(hidden)
        return self.policy(x), self.value(x)


def action_planes(action: torch.Tensor, cfg: ModelConfig) -> torch.Tensor:
    """LongTensor [B] -> [B, P, S, S]: a/(A-1) constant plane and/or the goal cell's one-hot on S x S."""
    b, s, a = action.shape[0], cfg.hidden_size, cfg.num_actions
    planes = []
    if cfg.action_encoding in ("scalar", "both"):
        scaled = action.float() / max(a - 1, 1)
        planes.append(scaled[:, None, None, None].expand(b, 1, s, s))
    if cfg.action_encoding in ("spatial", "both"):
        planes.append(goal_plane(action, cfg))
    return torch.cat(planes, 1)


def goal_plane(action: torch.Tensor, cfg: ModelConfig) -> torch.Tensor:
    """LongTensor [B] -> [B, 1, S, S]: the goal cell's one-hot on the hidden state's S x S grid."""
    b, s, a, g = action.shape[0], cfg.hidden_size, cfg.num_actions, cfg.action_grid
    onehot = F.one_hot(action, a).float().view(b, 1, g, g)
    # Nearest upsampling keeps the cell exact; averaging when S < G keeps every goal visible.
    return F.interpolate(onehot, size=(s, s)) if s >= g else F.adaptive_avg_pool2d(onehot, s) * (g / s) ** 2


class ResDynamics(nn.Module):
    """g: action planes concatenated to the hidden state, a conv, residual blocks; a reward head."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        c, h, s = cfg.hidden_channels, cfg.head_channels, cfg.hidden_size
        p = {"scalar": 1, "spatial": 1, "both": 2}[cfg.action_encoding]
        self.cfg = cfg
        self.fuse = conv_block(c + p, c)
        self.blocks = nn.Sequential(*[ResBlock(c) for _ in range(cfg.dynamics_blocks)])
        self.reward = nn.Sequential(
            conv_block(c, h, kernel=1), mlp_head(h * s * s, cfg.fc_hidden, cfg.reward_support.bins)
        )
        # model.gain_read: logits + w * (gain channel at the goal's cell) + b, per bin; w starts at
        # gain_read_slope * (bin point / limit), which tilts the MLP's bins up as the estimate grows
        self.gain_read = nn.Linear(1, cfg.reward_support.bins) if cfg.gain_read else None
        if self.gain_read is not None:
            slope = cfg.gain_read_slope * torch.linspace(-1.0, 1.0, cfg.reward_support.bins)[:, None]
            with torch.no_grad():
                self.gain_read.weight.copy_(slope)
            nn.init.zeros_(self.gain_read.bias)
        # model.gain_read_shift: the distribution translated by shift * exp(u) * channel (u from 0: Adam's
        # ~lr steps then change w by ~0.1 % each, where they would swamp a raw weight of ~0.01)
        self.gain_shift_u = nn.Parameter(torch.zeros(1)) if cfg.gain_read and cfg.gain_read_shift > 0 else None
        self.support = Support(cfg.reward_support) if self.gain_shift_u is not None else None
        self._read = True

    @contextlib.contextmanager
    def read_off(self) -> Iterator[None]:
        """Within it, r(s, a) without the gain read-out (the value probe's measure of the read-out's part)."""
        self._read = False
        try:
            yield
        finally:
            self._read = True

    def forward(self, hidden: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.blocks(self.fuse(torch.cat([hidden, action_planes(action, self.cfg)], 1)))
        reward = self.reward(x)
        if self.gain_read is not None and self._read:
            cell = goal_plane(action, self.cfg)[:, 0]
            v = (hidden[:, -1] * cell).flatten(1).sum(1, keepdim=True) / cell.flatten(1).sum(1, keepdim=True)
            reward = reward + self.gain_read(v)
            if self.gain_shift_u is not None:
                w = self.cfg.gain_read_shift * self.gain_shift_u.exp()
                reward = self.support.translate_logits(reward, w * v[:, 0])
        return x, reward
