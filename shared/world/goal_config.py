"""Goal mode's settings and the inputs of a decision: the low-level action ids, :class:`GoalConfig`,
:class:`PoseCorrection` (planning with a believed pose), ``resample_map`` (a supplied planning map brought to
the agent's grid) and ``robot_radius_m`` (read from the world's config). The environment is
shared/world/goal.py's GoalEnv.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from shared.config import ConfigError, field_doc
from shared.world.planner_config import PlannerConfig

FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2
# The world's convention (shared/world/robot.py): theta grows from +x towards +y (y = row, downwards), so
# "turn right" (clockwise on screen) adds to theta. Checked against the real world by the tests.
TURN_INCREASING_THETA = TURN_RIGHT


@dataclass(frozen=True)
class GoalConfig:
    """Goal-mode settings."""

    grid: int = field_doc(8, "G: the action is a cell of a G x G grid over the agent's map.")
    max_low_level_steps: int = field_doc(25, "Low-level steps per goal decision at most.")
    goal_tolerance_m: float = field_doc(0.3, "The goal counts as reached within this distance.")
    heading_tolerance_deg: float = field_doc(15.0, "Move forward when the waypoint is within this angle.")
    planner: PlannerConfig = field_doc(PlannerConfig(), "The Fast Marching planner.")
    union_own_obstacles: bool = field_doc(
        True, "With a supplied planning_map, also block the obstacles of the agent's own map (never truth)."
    )
    union_memory: int = field_doc(
        0, "With union_own_obstacles: only own obstacle cells first seen within this many decisions join the "
        "supplied map (0: all). Under a pose correction only recent walls sit where the current correction "
        "moves them; older ones keep the drift they were drawn with and can close doors."
    )
    mark_collisions: bool = field_doc(True, "A colliding forward move marks the cell ahead as an obstacle.")
    collision_memory: int = field_doc(
        3, "Decisions a collision mark stays in the planner's map (marks are guesses; old ones can trap)."
    )
    stuck_collisions: int = field_doc(3, "Collisions in a row that start an escape manoeuvre.")
    escape_turns: int = field_doc(9, "Turn steps of an escape (9 x 10 deg = 90 deg), then one forward step.")
    record_frames: bool = field_doc(True, "Stack the interval's sensor observations into info['frames'].")
    stop_when_explored: bool = field_doc(
        False, "End the interval ('explored') once no unknown cell is left within goal tolerance of the goal."
    )
    gain_estimate: bool = field_doc(
        False, "Observe obs['goal_gains'] [G*G]: each goal's gain estimated on the map the agent planned on "
        "(shared/world/goal_gain.py gain_estimate; ~14 ms a decision). The builder turns it on for "
        "model.gain_input; set it here only to read the estimate without a model that uses it.",
    )
    gain_estimate_map: str = field_doc(
        "planned", "Which of the agent's maps the estimate is computed on: 'planned' (the map the latest interval "
        "was planned on, at the believed pose: the network's map under slam planning) or 'classical' (the "
        "agent's classical map of range readings at the odometry pose, what the gain-greedy baseline uses).",
    )
    gain_estimate_fade_m: float = field_doc(
        0.0, "How far (m) the estimate's rays see into the agent's unknown cells: a ray's weight falls by "
        "exp(-d / this) over the d metres of unknown it has crossed, since unknown is often wall or outside "
        "the house (goal_gain.unknown_fade_m). 0: unknown is transparent, every unknown cell in range counts.",
    )

    def __post_init__(self) -> None:
        if not 1 <= self.grid <= 64:
            raise ConfigError(f"goal.grid: must be in [1, 64], got {self.grid}")
        if self.max_low_level_steps < 1:
            raise ConfigError(f"goal.max_low_level_steps: must be >= 1, got {self.max_low_level_steps}")
        if self.goal_tolerance_m <= 0:
            raise ConfigError(f"goal.goal_tolerance_m: must be > 0, got {self.goal_tolerance_m}")
        if not 0 < self.heading_tolerance_deg < 180:
            raise ConfigError(f"goal.heading_tolerance_deg: must be in (0, 180), got {self.heading_tolerance_deg}")
        if self.stuck_collisions < 1:
            raise ConfigError(f"goal.stuck_collisions: must be >= 1, got {self.stuck_collisions}")
        if self.collision_memory < 1:
            raise ConfigError(f"goal.collision_memory: must be >= 1, got {self.collision_memory}")
        if isinstance(self.union_memory, bool) or self.union_memory < 0:
            raise ConfigError(f"goal.union_memory: must be >= 0 (0: all own obstacles), got {self.union_memory}")
        if self.gain_estimate_map not in ("planned", "classical"):
            raise ConfigError(
                f"goal.gain_estimate_map: must be 'planned' or 'classical', got {self.gain_estimate_map!r}"
            )
        if self.escape_turns < 0:
            raise ConfigError(f"goal.escape_turns: must be >= 0, got {self.escape_turns}")
        if not self.gain_estimate_fade_m >= 0:  # also rejects NaN
            raise ConfigError(f"goal.gain_estimate_fade_m: must be >= 0 (0: transparent), got "
                              f"{self.gain_estimate_fade_m}")


@dataclass(frozen=True)
class PoseCorrection:
    """Rigid 2D transform from the odometry frame to the belief frame (map-frame metres and radians).

    ``apply(pose)``: (x, y) rotated by ``dtheta`` about the map origin, then translated by (dx, dy); the
    heading gains ``dtheta``. The zero correction leaves a pose bit for bit unchanged.
    """

    dx: float = 0.0
    dy: float = 0.0
    dtheta: float = 0.0

    def __post_init__(self) -> None:
        for name in ("dx", "dy", "dtheta"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not math.isfinite(v):
                raise ValueError(f"pose_correction.{name}: must be a finite number, got {v!r}")

    @classmethod
    def of(cls, value: PoseCorrection | Sequence[float] | np.ndarray | None) -> PoseCorrection | None:
        """None, a PoseCorrection, or (dx, dy, dtheta)."""
        if value is None or isinstance(value, PoseCorrection):
            return value
        a = np.asarray(value)
        if a.shape != (3,) or not np.issubdtype(a.dtype, np.number):
            raise ValueError(f"pose_correction: expected (dx, dy, dtheta), got {value!r}")
        return cls(*(float(v) for v in a))

    def apply(self, pose: Sequence[float] | np.ndarray) -> np.ndarray:
        """The believed (x, y, theta) of an odometry pose."""
        x, y, th = (float(v) for v in pose)
        c, s = math.cos(self.dtheta), math.sin(self.dtheta)
        th = th + self.dtheta
        if not -math.pi <= th < math.pi:
            th = (th + math.pi) % (2 * math.pi) - math.pi
        return np.array([c * x - s * y + self.dx, s * x + c * y + self.dy, th])

    def inverse(self) -> PoseCorrection:
        """The transform from the belief frame back to the odometry frame: ``inverse().apply(apply(p))`` is
        ``p`` up to rounding."""
        c, s = math.cos(self.dtheta), math.sin(self.dtheta)
        return PoseCorrection(-(c * self.dx + s * self.dy), s * self.dx - c * self.dy, -self.dtheta)


def robot_radius_m(world: Any) -> float:
    """The world's robot radius (metres)."""
    robot = getattr(world.cfg, "robot", None)
    for name in ("radius_m", "radius"):
        if robot is not None and hasattr(robot, name):
            return float(getattr(robot, name))
    raise AttributeError("GoalEnv: cannot find the robot radius in world.cfg.robot (radius_m / radius)")


def resample_map(planning_map: np.ndarray, size: int) -> np.ndarray:
    """A [2, S', S'] probability map resampled (bilinear) to [2, size, size] float32."""
    a = np.asarray(planning_map)
    if a.ndim != 3 or a.shape[0] != 2 or a.shape[1] != a.shape[2] or a.shape[1] < 1:
        raise ValueError(f"planning_map: expected shape [2, S, S], got {a.shape}")
    if not np.issubdtype(a.dtype, np.number) and a.dtype != np.bool_:
        raise ValueError(f"planning_map: expected numbers, got dtype {a.dtype}")
    a = a.astype(np.float32)
    if not np.isfinite(a).all():
        raise ValueError("planning_map: contains NaN or inf")
    if a.shape[1] == size:
        return a
    return np.stack([cv2.resize(ch, (size, size), interpolation=cv2.INTER_LINEAR) for ch in a])
