"""The wall compass: the dominant direction of the walls in one range scan, in the robot's frame.

Indoor walls mostly meet at right angles (the "Manhattan world" of indoor SLAM), so the direction of the walls
a scan sees, taken modulo 90 degrees, says where the robot's heading stands against the building's axes.
The robot reads it from its own scan alone: consecutive beam endpoints on the same surface (closer than
``max_gap_m``) give short wall segments; their directions psi are averaged on the 4-fold circle (exp(4 i psi),
weighted by length), which folds walls at right angles onto one direction. The observation is the mean
resultant ``R (cos 4 phi, sin 4 phi)``: phi the walls' direction in the robot frame (forward = 0, towards the
right positive, as the beams' offsets), R in [0, 1] how consistently the segments agree (1: every segment
parallel or perpendicular). No pose, no map, no ground truth: the agent's mapper decides what to do with it
(shared/networks/manhattan.py).

Measured on noisy goal-mode episodes with random goals (64 of the fan's beams, 2026-12-23): at the true
heading the residual wrap_45(phi + theta_true) has a median of 0.43 deg (p90 1.1 deg), the ray table's
direction bins; the drift it reports against the odometry's heading correlates 0.995 with the true drift on
procedural:val and 0.997 on the real plans (R >= 0.5: 98 % of frames).
"""

from __future__ import annotations

import numpy as np


def wall_compass(ranges: np.ndarray, hit: np.ndarray, offsets: np.ndarray, max_gap_m: float = 0.3,
                 min_segments: int = 4) -> np.ndarray:
    """float32 [2] = R (cos 4 phi, sin 4 phi) of one scan (ranges [n] m, hit [n] bool, offsets [n] rad from the
    heading, increasing to the right); zeros when fewer than ``min_segments`` wall segments are seen."""
    r = np.asarray(ranges, np.float64)
    px, py = r * np.cos(offsets), r * np.sin(offsets)
    dx, dy = np.diff(px), np.diff(py)
    length = np.hypot(dx, dy)
    ok = hit[1:] & hit[:-1] & (length < max_gap_m) & (length > 1e-9)
    if int(ok.sum()) < min_segments:
        return np.zeros(2, np.float32)
    w = length[ok]
    four = 4.0 * np.arctan2(dy[ok], dx[ok])
    total = w.sum()
    return np.array([(w * np.cos(four)).sum() / total, (w * np.sin(four)).sum() / total], np.float32)
