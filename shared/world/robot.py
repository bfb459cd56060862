"""Robot motion: commanded actions, LoCoBot-like Gaussian actuation and odometry noise, disc collisions.

Heading convention: theta = 0 faces +x; positive theta turns from +x towards +y. The plan's y axis points
down the image, so positive turns are clockwise on screen: "turn right" adds to theta, "turn left" subtracts.
"""

from __future__ import annotations

import math

import numpy as np

from shared.world.config import NoiseConfig, RobotConfig

FORWARD, LEFT, RIGHT = 0, 1, 2


def commanded_motion(action: int, robot: RobotConfig, noise: NoiseConfig | None,
                     rng: np.random.Generator) -> tuple[float, float, float]:
    """(forward m, rightward m, dtheta rad) in the robot frame for one action; noisy if ``noise`` is given."""
    if action == FORWARD:
        if noise is None:
            return robot.forward_m, 0.0, 0.0
        return (
            robot.forward_m * noise.forward_gain + rng.normal(0.0, noise.forward_std_m),
            rng.normal(0.0, noise.forward_lateral_std_m),
            math.radians(rng.normal(0.0, noise.forward_turn_std_deg)),
        )
    if action in (LEFT, RIGHT):
        sign = -1.0 if action == LEFT else 1.0
        if noise is None:
            return 0.0, 0.0, sign * math.radians(robot.turn_deg)
        turn = robot.turn_deg * noise.turn_gain + rng.normal(0.0, noise.turn_std_deg)
        return (
            rng.normal(0.0, noise.turn_drift_std_m),
            rng.normal(0.0, noise.turn_drift_std_m),
            sign * math.radians(turn),
        )
    raise ValueError(f"action must be 0 (forward), 1 (left) or 2 (right), got {action!r}")


def to_world(theta: float, fwd: float, right: float) -> tuple[float, float]:
    """Robot-frame displacement -> plan/map-frame displacement. Right of heading theta is theta + 90°."""
    c, s = math.cos(theta), math.sin(theta)
    return fwd * c - right * s, fwd * s + right * c


def to_robot(theta: float, dx: float, dy: float) -> tuple[float, float]:
    c, s = math.cos(theta), math.sin(theta)
    return dx * c + dy * s, -dx * s + dy * c


def wrap(theta: float) -> float:
    return (theta + math.pi) % (2 * math.pi) - math.pi


class Body:
    """Disc collisions against a plan's clearance map (see geometry.clearance_m)."""

    def __init__(self, clearance: np.ndarray, resolution: float, radius: float):
        self.clearance = clearance
        self.res = resolution
        self.radius = radius
        self.h, self.w = clearance.shape

    def valid(self, xy: np.ndarray) -> np.ndarray:
        """bool [...]: the disc centred at plan-frame metres ``xy`` [..., 2] touches no wall cell."""
        xy = np.asarray(xy, dtype=np.float64)
        c = np.floor(xy[..., 0] / self.res).astype(np.int64)
        r = np.floor(xy[..., 1] / self.res).astype(np.int64)
        inside = (r >= 0) & (r < self.h) & (c >= 0) & (c < self.w)
        rc, cc = np.clip(r, 0, self.h - 1), np.clip(c, 0, self.w - 1)
        off = np.hypot(xy[..., 0] - (cc + 0.5) * self.res, xy[..., 1] - (rc + 0.5) * self.res)
        return inside & (self.clearance[rc, cc] - off >= self.radius)

    def margin(self, x: float, y: float) -> float:
        """Clearance of the disc at (x, y) (m): < 0 means it overlaps a wall or leaves the plan."""
        c, r = math.floor(x / self.res), math.floor(y / self.res)
        if not (0 <= r < self.h and 0 <= c < self.w):
            return -1.0
        off = math.hypot(x - (c + 0.5) * self.res, y - (r + 0.5) * self.res)
        return float(self.clearance[r, c]) - off - self.radius

    def sweep(self, x: float, y: float, dx: float, dy: float) -> tuple[float, float, bool]:
        """Moves from (x, y) by (dx, dy); stops at the last safe point before a collision (then True).

        Sphere tracing: a disc with margin m can move m metres in any direction without touching a wall,
        so open space takes one or two checks; near walls the walk falls back to checks every half cell.
        """
        length = math.hypot(dx, dy)
        if length == 0.0:
            return x, y, False
        ux, uy = dx / length, dy / length
        ex, ey = x + dx, y + dy
        done, half = 0.0, 0.5 * self.res
        m = self.margin(x, y)
        while True:
            rest = length - done
            if m >= rest:
                return ex, ey, False
            step = min(max(m, half), rest)
            nx, ny = x + ux * step, y + uy * step
            nm = self.margin(nx, ny)
            if nm < 0.0:
                return x, y, True
            x, y, m, done = nx, ny, nm, done + step
            if done >= length:
                return ex, ey, False
