"""Small building blocks shared by the default networks.

GroupNorm rather than BatchNorm: it does not depend on the batch, so the learner (batch 64, train
mode) and the actors (batch of N envs, or 1) compute the same function with no running statistics
to keep in sync through the weights broadcast.
"""

from __future__ import annotations

import torch
from torch import nn


def norm(channels: int) -> nn.GroupNorm:
    groups = next(g for g in (8, 4, 2, 1) if channels % g == 0)
    return nn.GroupNorm(groups, channels)


def conv_block(c_in: int, c_out: int, stride: int = 1, kernel: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=kernel // 2, bias=False), norm(c_out), nn.ReLU()
    )


def deconv_block(c_in: int, c_out: int) -> nn.Sequential:
    """Doubles the spatial size."""
    return nn.Sequential(
        nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1, bias=False), norm(c_out), nn.ReLU()
    )


class ResBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.n1 = norm(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.n2 = norm(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.n1(self.conv1(x)))
        return torch.relu(x + self.n2(self.conv2(y)))


def downsampler(c_in: int, c_mid: int, steps: int) -> nn.Sequential:
    """``steps`` stride-2 convs (a stride-1 conv when steps == 0)."""
    layers: list[nn.Module] = []
    c = c_in
    for _ in range(max(steps, 1)):
        layers.append(conv_block(c, c_mid, stride=2 if steps else 1))
        c = c_mid
    return nn.Sequential(*layers)


def mlp_head(features: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Flatten(), nn.Linear(features, hidden), nn.ReLU(), nn.Linear(hidden, out))


def min_max(x: torch.Tensor) -> torch.Tensor:
    """Rescales each sample's hidden state to [0, 1] (MuZero), so h and g outputs share one range."""
    flat = x.flatten(1)
    lo = flat.min(1, keepdim=True).values
    hi = flat.max(1, keepdim=True).values
    return ((flat - lo) / (hi - lo).clamp_min(1e-5)).view_as(x)


def pose_planes(pose4: torch.Tensor, size: int) -> torch.Tensor:
    """[B, 4k] pose features -> [B, 4k, size, size] constant planes."""
    return pose4[:, :, None, None].expand(-1, -1, size, size)


def position_plane(pose4: torch.Tensor, size: int) -> torch.Tensor:
    """[B, 4] pose features (x / extent, y / extent, ...) -> [B, 1, size, size]: a Gaussian bump (sigma one
    cell) at the robot's cell. Constant planes tell a convolution *that* x = 0.3, not *where* that is; this
    plane puts the robot on the map, so goal-cell features can relate to it (distance, what lies between)."""
    centres = (torch.arange(size, device=pose4.device, dtype=pose4.dtype) + 0.5) / size
    dx = (centres[None, :] - pose4[:, 0:1]) * size  # [B, size] in cells, along columns (x)
    dy = (centres[None, :] - pose4[:, 1:2]) * size  # [B, size] in cells, along rows (y)
    return torch.exp(-0.5 * (dy[:, :, None] ** 2 + dx[:, None, :] ** 2))[:, None]


def scale_gradient(x: torch.Tensor, scale: float) -> torch.Tensor:
    """Identity forward; multiplies the gradient flowing back through it by ``scale``."""
    return x * scale + x.detach() * (1 - scale)
