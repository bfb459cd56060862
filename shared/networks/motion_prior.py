"""The pose head's motion prior: the commanded moves fused with the odometry's reading, fitted by least squares.

Why: at LoCoBot-like noise the robot's commands are more precise than its wheel odometry (a forward move's
actuation noise is 0.5 cm, the odometry's 1 cm per step), so "what I ordered" and "what the wheels said"
together estimate the motion better than the odometry alone (a Kalman update with the command as the
prediction). That fusion is close to linear in the right features but needs small, precise gains, which SGD
on the shared loss learned poorly (the 2026-12-16 run: normalised MSE 0.97 / 0.84 / 0.99 against 0.67 /
0.74 / 0.74 for the least-squares fit on the same kind of frames, docs/model.md). So this part of the head
is a linear map whose weights are the ridge solution of running statistics of (features, correction target)
pairs that the learner feeds it (:meth:`MotionPrior.observe`, called by learner.trainer); the statistics and
the solution are buffers, so they travel with the weights to the actors and with checkpoints.

Features of a frame (``features``), from the agent's own signals only: the commanded forward / left / right
moves since the previous observed frame, the forward moves its bump sensor stopped, and the odometry's
motion (metres, radians) in the previous frame's robot frame. Every observed pair is also added mirrored
(left <-> right, lateral and heading negated), which makes the fitted map exactly mirror-equivariant: a
policy that turns left more often than right cannot teach it a heading bias, and a bias is what
accumulates over 1,000 steps.

    prior = MotionPrior()
    correction = prior(motion, moves, bumps)          # [N, 3]; zeros until min_frames pairs were observed
    prior.observe(motion, moves, bumps, target)       # learner side, no gradients
"""

from __future__ import annotations

import math

import torch
from torch import nn

# Only scale the features to O(1) (0.25 m forward, 10 degree turns); nothing is assumed about the noise.
_MOTION_UNIT = (0.25, 0.25, math.radians(10.0))
NUM_FEATURES = 20


def features(motion: torch.Tensor, moves: torch.Tensor, bumps: torch.Tensor) -> torch.Tensor:
    """motion [N, 3], moves [N, 3] (forward, left, right counts), bumps [N] -> [N, NUM_FEATURES] float64."""
    motion, moves, bumps = motion.double(), moves.double(), bumps.double()
    nf, nl, nr = moves.unbind(-1)
    n = (nf + nl + nr).clamp_min(1.0)
    ff, ft = nf / n, (nl + nr) / n  # the frame's share of forward moves and of turns
    col = (bumps > 0).double()
    z = motion / motion.new_tensor(_MOTION_UNIT)
    gates = (ff, ft, col, ff * col)
    cols = [torch.ones_like(nf), nf, nl + nr, nl - nr, col, nf * col]
    cols += [z[:, j] * g for j in range(3) for g in gates]
    cols += [z[:, 0] ** 2 * ff, z[:, 0] * nf * ff]
    return torch.stack(cols, -1)


def mirror(motion: torch.Tensor, moves: torch.Tensor, target: torch.Tensor | None = None):
    """The same frames seen in a mirror: left and right swapped, lateral and heading components negated."""
    flip = motion.new_tensor([1.0, -1.0, -1.0])
    out = (motion * flip, moves[:, [0, 2, 1]])
    return out + ((target * flip,) if target is not None else ())


class MotionPrior(nn.Module):
    """Linear correction of the odometry's motion from :func:`features`, solved from running statistics.
    ``decay``, ``ridge`` and ``min_frames`` are ``mapper.prior_decay/prior_ridge/prior_min_frames``, which
    MapperConfig validates (the one check, naming the field)."""

    def __init__(self, decay: float = 0.999, ridge: float = 1e-4, min_frames: int = 2000) -> None:
        super().__init__()
        self.decay, self.ridge, self.min_frames = decay, ridge, min_frames
        d = NUM_FEATURES
        self.register_buffer("xtx", torch.zeros(d, d, dtype=torch.float64))
        self.register_buffer("xty", torch.zeros(d, 3, dtype=torch.float64))
        self.register_buffer("frames", torch.zeros((), dtype=torch.float64))  # (decayed) pairs observed
        self.register_buffer("weight", torch.zeros(d, 3, dtype=torch.float64))

    def forward(self, motion: torch.Tensor, moves: torch.Tensor, bumps: torch.Tensor) -> torch.Tensor:
        """The prior's correction [N, 3] (metres, radians), in motion's dtype; no gradients flow into it."""
        with torch.no_grad():
            return (features(motion, moves, bumps) @ self.weight).to(motion.dtype)

    @torch.no_grad()
    def observe(self, motion: torch.Tensor, moves: torch.Tensor, bumps: torch.Tensor, target: torch.Tensor) -> None:
        """Adds (frames, their true corrections [N, 3]) and their mirror images; re-solves the weights."""
        if motion.shape[0] == 0:
            return
        m_motion, m_moves, m_target = mirror(motion, moves, target)
        x = torch.cat([features(motion, moves, bumps), features(m_motion, m_moves, bumps)])
        y = torch.cat([target, m_target]).double()
        self.xtx.mul_(self.decay).add_(x.T @ x)
        self.xty.mul_(self.decay).add_(x.T @ y)
        self.frames.mul_(self.decay).add_(x.shape[0])
        if float(self.frames) < self.min_frames:
            return
        d = self.xtx.shape[0]
        scale = torch.diagonal(self.xtx).mean().clamp_min(1e-12)
        a = self.xtx + self.ridge * scale * torch.eye(d, dtype=torch.float64, device=self.xtx.device)
        self.weight.copy_(torch.linalg.solve(a, self.xty))
