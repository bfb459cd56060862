"""The Manhattan heading fix of h: the walls a decision's frames saw, against the headings the mapper believes.

Each frame's wall compass (shared/world/walls.py, the robot's own scan) gives R (cos 4 phi, sin 4 phi), phi the
walls' direction in the robot frame. Under the believed heading theta_b the walls' direction in the map is
phi + theta_b, which should be a multiple of 90 degrees: its residual wrap_45(phi + theta_b) is the belief's
heading error modulo 90 degrees. The residuals of the interval's frames (those with R >= ``min_confidence``) are
averaged on the 4-fold circle; a mean residual e within ``max_deg`` (beyond it the walls are likely not at
right angles to the others, e.g. a diagonal wall) turns the start of the interval's pose chain by
``-gain * e``. The heading that drifts by ~0.5 deg a step under dead reckoning is then held to the building's
axes, and the positions composed from it drift far less.

Why at the chain's start (the previous decision's belief), not per frame: the fix is a deterministic function
of the inputs, computed without gradients from a first, unfixed accumulation. Re-accumulating from the turned
start moves every frame's pose, registration and the decision's belief consistently, and the loss's belief-
frame targets take the turned start as the believed previous pose (``FrameOutputs.start``), so the targets
and the network agree on the frame they are in.
"""

from __future__ import annotations

import math

import torch


def heading_fix(walls: torch.Tensor, headings: torch.Tensor, mask: torch.Tensor, gain: float, max_deg: float,
                min_confidence: float) -> torch.Tensor:
    """walls [B, F, 2], believed headings [B, F] (rad), mask [B, F] bool -> the start's heading offset [B] (rad):
    -gain * (mean residual) where the interval saw walls it trusts, 0 elsewhere."""
    c, s = walls[..., 0], walls[..., 1]
    conf = torch.hypot(c, s)
    use = mask & (conf >= min_confidence)
    four = 4.0 * headings
    # exp(4 i (phi + theta_b)) for unit compass vectors: rotate (cos 4 phi, sin 4 phi) by 4 theta_b
    unit_c = torch.where(use, c / conf.clamp_min(1e-9), torch.zeros_like(c))
    unit_s = torch.where(use, s / conf.clamp_min(1e-9), torch.zeros_like(s))
    zc = (unit_c * torch.cos(four) - unit_s * torch.sin(four)).sum(1)
    zs = (unit_c * torch.sin(four) + unit_s * torch.cos(four)).sum(1)
    residual = torch.atan2(zs, zc) / 4.0  # in (-45, 45] deg
    ok = use.any(1) & (residual.abs() <= math.radians(max_deg))
    return torch.where(ok, -gain * residual, torch.zeros_like(residual))
