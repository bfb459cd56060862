"""Rigid 2D transforms (SE(2)) and the differentiable warps of the mapper, batched, in torch and numpy.

Conventions (the world's, shared/world/robot.py): map frame x = column * res, y = row * res (rows grow
downwards), theta from +x towards +y. A pose p = (x, y, theta) is the transform robot -> map; the robot
frame has *forward* along theta and *right* along theta + 90 deg. ``compose(a, d)`` applies a relative
motion d (forward, right, dtheta) measured in a's robot frame; ``relative(a, b)`` is the d with
``compose(a, d) = b``. ``accumulate`` composes a chain of motions without a Python loop: the headings are a
cumulative sum, the rotated steps another.

Egocentric patches (shared/world/scanpatch.py): [rows, cols], heading up, the robot at the centre of the
bottom edge; with align_corners=False a point (forward f, right r) has normalised coordinates
u = 2 r / (cols * res), v = 1 - 2 f / (rows * res).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F


# -- torch, batched over leading dimensions ------------------------------------------------------------
def wrap(a: torch.Tensor) -> torch.Tensor:
    """Angles to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def compose(a: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    """[..., 3] pose a followed by [..., 3] motion d (in a's robot frame) -> [..., 3]."""
    c, s = torch.cos(a[..., 2]), torch.sin(a[..., 2])
    x = a[..., 0] + c * d[..., 0] - s * d[..., 1]
    y = a[..., 1] + s * d[..., 0] + c * d[..., 1]
    return torch.stack([x, y, wrap(a[..., 2] + d[..., 2])], -1)


def relative(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The motion d (in a's robot frame) with compose(a, d) = b: [..., 3]."""
    c, s = torch.cos(a[..., 2]), torch.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return torch.stack([c * dx + s * dy, -s * dx + c * dy, wrap(b[..., 2] - a[..., 2])], -1)


def accumulate(start: torch.Tensor, motions: torch.Tensor) -> torch.Tensor:
    """Poses after each of F motions from ``start``: start [B, 3], motions [B, F, 3] -> [B, F, 3].

    Equal to composing one motion at a time; zero motions (padding) leave the pose where it is.
    """
    heading = start[:, None, 2] + torch.cumsum(motions[..., 2], 1)  # after each motion
    before = torch.cat([start[:, None, 2], heading[:, :-1]], 1)  # heading each motion is measured in
    c, s = torch.cos(before), torch.sin(before)
    steps = torch.stack([c * motions[..., 0] - s * motions[..., 1], s * motions[..., 0] + c * motions[..., 1]], -1)
    xy = start[:, None, :2] + torch.cumsum(steps, 1)
    return torch.cat([xy, wrap(heading)[..., None]], -1)


def warp_egocentric(patch: torch.Tensor, motion: torch.Tensor, res: float) -> torch.Tensor:
    """The previous frame's patch [N, C, R, W] seen from the current frame, ``motion`` [N, 3] being the
    current pose relative to the previous one (bilinear; outside the previous patch: 0)."""
    n, _, rows, cols = patch.shape
    c, s = torch.cos(motion[:, 2]), torch.sin(motion[:, 2])
    # current (f, r) -> previous (f', r') = R(dtheta) (f, r) + (dx, dy); in normalised coordinates:
    # f = (1 - v) rows res / 2, r = u cols res / 2; u' = 2 r' / (cols res), v' = 1 - 2 f' / (rows res)
    kf, kr = rows * res / 2, cols * res / 2
    # f' = c f - s r + dx ; r' = s f + c r + dy, with f = kf (1 - v), r = kr u
    theta = torch.stack(
        [
            torch.stack([c, -s * kf / kr, (s * kf + motion[:, 1]) / kr], -1),
            torch.stack([s * kr / kf, c, 1 - (c * kf + motion[:, 0]) / kf], -1),
        ],
        1,
    )
    grid = F.affine_grid(theta.to(patch.dtype), [n, patch.shape[1], rows, cols], align_corners=False)
    return F.grid_sample(patch, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def window_cells(rows: int, cols: int, patch_res: float, cell_m: float) -> int:
    """Map cells per side of a registration window: the patch's reach from the robot (bottom-edge centre) both
    ways, plus a cell for the robot's offset inside its own cell and one of margin."""
    reach = math.hypot(rows, cols / 2) * patch_res
    return int(math.ceil(2 * reach / cell_m)) + 2


def register(
    patch: torch.Tensor,
    pose: torch.Tensor,
    batch_index: torch.Tensor,
    batch_size: int,
    map_size: int,
    extent_m: float,
    patch_res: float,
    window: int,
    supersample: int,
) -> torch.Tensor:
    """Warps egocentric patches [N, 2, R, W] (obstacle, explored probabilities) into the allocentric map at
    their poses [N, 3] and max-fuses those of the same batch element: -> [batch_size, 2, M, M].

    Each patch is sampled (``affine_grid`` + ``grid_sample``, differentiable in patch and pose) on a window of
    ``window`` x ``window`` map cells around its robot (:func:`window_cells`), ``supersample`` samples per cell
    side; the samples of a cell are pooled (obstacle: max, explored: mean, the fraction of the cell seen),
    and the windows are max-scattered into the map. A window only needs to hold the patch's reach (about
    4 m), so this costs a small fraction of sampling the whole map per frame.
    """
    n, ch, rows, cols = patch.shape
    m, s = map_size, supersample
    cell = extent_m / m
    size = window * s
    origin = torch.floor(pose[:, :2].detach() / cell).long() - window // 2  # window's first (col, row)
    half = window * cell / 2
    x0 = origin[:, 0].to(pose.dtype) * cell + half - pose[:, 0]
    y0 = origin[:, 1].to(pose.dtype) * cell + half - pose[:, 1]
    c, sn = torch.cos(pose[:, 2]), torch.sin(pose[:, 2])
    kc, kr = 2 / (cols * patch_res), 2 / (rows * patch_res)
    # output (a, b) in [-1, 1]^2 -> map offset (half a + x0, half b + y0) -> robot (f, r) -> patch (u, v)
    theta = torch.stack(
        [
            torch.stack([-kc * half * sn, kc * half * c, kc * (-sn * x0 + c * y0)], -1),
            torch.stack([-kr * half * c, -kr * half * sn, 1 - kr * (c * x0 + sn * y0)], -1),
        ],
        1,
    )
    grid = F.affine_grid(theta.to(patch.dtype), [n, ch, size, size], align_corners=False)
    sampled = F.grid_sample(patch, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    cells = torch.cat([F.max_pool2d(sampled[:, :1], s), F.avg_pool2d(sampled[:, 1:], s)], 1)  # [N, 2, w, w]
    k = torch.arange(window, device=patch.device)
    rr = origin[:, 1, None] + k[None, :]  # [N, w] map rows of the window
    cc = origin[:, 0, None] + k[None, :]
    ok = ((rr >= 0) & (rr < m))[:, :, None] & ((cc >= 0) & (cc < m))[:, None, :]
    stride = m * m + 1  # one scratch cell per batch element for what falls outside the map
    flat = torch.where(ok, rr[:, :, None] * m + cc[:, None, :], m * m) + (batch_index * stride)[:, None, None]
    out = torch.zeros(ch, batch_size * stride, dtype=patch.dtype, device=patch.device)
    src = cells.permute(1, 0, 2, 3).reshape(ch, -1)
    out = out.scatter_reduce(1, flat.reshape(1, -1).expand(ch, -1), src, reduce="amax", include_self=True)
    return out.view(ch, batch_size, stride)[:, :, : m * m].permute(1, 0, 2).reshape(batch_size, ch, m, m)


# -- numpy, for the acting side -----------------------------------------------------------------------
def np_wrap(a: np.ndarray | float) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def np_compose(a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """numpy compose(a, d): [..., 3]."""
    a, d = np.asarray(a, np.float64), np.asarray(d, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack(
        [a[..., 0] + c * d[..., 0] - s * d[..., 1], a[..., 1] + s * d[..., 0] + c * d[..., 1],
         np_wrap(a[..., 2] + d[..., 2])], -1
    )


def np_relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """numpy relative(a, b): [..., 3]."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, np_wrap(b[..., 2] - a[..., 2])], -1)
