"""Goal mode: one action = a goal cell on the agent's map; the FMM planner drives the robot there.

::

    env = GoalEnv(ExploreWorld(world_cfg, plans), GoalConfig(grid=8))
    obs = env.reset(seed=0)
    while True:
        goal = policy(obs)                                   # int in [0, G*G) or an explicit (row, col) cell
        obs, reward, terminated, truncated, info = env.step(goal, planning_map=None)
        if terminated or truncated: break

One step is up to ``max_low_level_steps`` low-level steps. The planner plans on the agent's own map (built by
the world from range readings at the odometry pose) or on a map a learner supplies; the robot's position is
its odometry pose; ground truth is never used. Outcome of an interval (``info["planner"]``):

- ``reached``: within ``goal_tolerance_m`` of the goal (or of its retargeted stand-in, ``info["retargeted"]``);
- ``unreachable``: no path (goal in an obstacle or disconnected) and ``planner.unreachable = "fail"``, or no
  reachable cell at all. With the default ``"nearest"`` the goal is replaced by the reachable cell nearest to it
  and the replacement is counted (``info["retargeted"]``), not hidden;
- ``max_steps``: the step budget ran out; ``episode_end``: the world's episode ended inside the interval;
- ``explored``: with ``stop_when_explored``, no unknown cell is left near the goal (nothing more to see there).

With ``gain_estimate`` the observation also holds ``goal_gains`` [G*G] (m², shared/world/goal_gain.py
gain_estimate): each goal's gain estimated on the map the latest interval was planned on, at the believed pose.

``info["timing"]`` = ``{"plan_s": ..., "world_s": ...}``: seconds of the interval spent planning (the planner's
masks, map update, field and waypoint) and inside ``world.step``, so that a profile can report them apart.

**Planning with a believed pose.** ``step(goal, pose_correction=c)`` plans with the agent's own pose belief
(for example a SLAM module's) instead of the raw odometry: ``c`` is a rigid 2D transform ``(dx, dy, dtheta)``
(a :class:`PoseCorrection` or a 3-sequence) from the odometry frame to the belief frame, applied at every
low-level step to the current odometry pose: believed = rotate (x, y) by dtheta about the map origin, then
translate by (dx, dy); heading + dtheta. Everything that stands for "where the robot is" then uses the
believed pose: ``robot_rc()`` (planner start, goal tolerance), the heading the controller turns towards
waypoints, collision marks and the drawn path. Observations are unchanged (``obs["pose"]`` stays the
odometry). The correction holds for that call and for ``robot_rc()`` / ``believed_pose()`` until the next
``step``; None (the default) is exactly the odometry.

A decision always takes at least one low-level step (a turn in place when the goal is already reached or has
no path), so a policy repeating such a goal still advances the episode. Forward moves that collide mark the
cell ahead as an obstacle for the planner (the robot's own bump sensing); ``stuck_collisions`` collisions in a
row start an escape (turn by ``escape_turns`` steps, then forward), counted in ``info["stuck_escapes"]``.

Here: :class:`GoalEnv`'s decision loop. Its settings, action ids, PoseCorrection and resample_map are in
shared/world/goal_config.py; the planner's masks, collision marks and incremental sync in
shared/world/goal_planning.py (the names are importable from here too).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from shared.world.fields import disk
from shared.world.goal_config import (  # noqa: F401  (the action ids, GoalConfig, ...: also imported from here)
    FORWARD,
    TURN_INCREASING_THETA,
    TURN_LEFT,
    TURN_RIGHT,
    GoalConfig,
    PoseCorrection,
    resample_map,
    robot_radius_m,
)
from shared.world.goal_planning import GoalPlanningMap
from shared.world.planner import FMMPlanner
from shared.world.planner_fields import PlanSnapshot


class GoalEnv(GoalPlanningMap):
    """Goal mode over an ExploreWorld. One step = one goal decision = up to 25 low-level steps (the planner's
    map: GoalPlanningMap)."""

    def __init__(self, world: Any, cfg: GoalConfig | None = None):
        self.world = world
        self.cfg = cfg or GoalConfig()
        self.num_actions = self.cfg.grid * self.cfg.grid
        self.planner: FMMPlanner | None = None
        self.collision_map: np.ndarray | None = None  # bool: the marks the planner uses now
        self._collision_stamp: np.ndarray | None = None  # decision index at which each cell was marked
        self._obstacle_since: np.ndarray | None = None
        self._decision = 0
        self.episode_seed: int | None = None
        self.last_info: dict[str, Any] = {}
        self.target: tuple[int, int] | None = None
        self.pose_correction: PoseCorrection | None = None  # of the latest step (see the module docstring)
        self._supplied: np.ndarray | None = None  # the planning map of the latest step (the gain estimate's)
        self._path_from: tuple[PlanSnapshot, tuple[float, float]] | None = None
        self._path: np.ndarray | None = np.zeros((0, 2), np.int32)
        self._rng = np.random.default_rng(0)
        self._stuck = 0
        self._marks_box: tuple[int, int, int, int] | None = None  # collision marks since the planner's update
        self.incremental_map = True  # update the planner only where the agent's map changed (same result)

    # -- API -------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, plan: Any = None) -> dict[str, np.ndarray]:
        obs = self.world.reset(seed=seed, plan=plan)
        grid = self.world.grid
        self.planner = FMMPlanner(self.cfg.planner, grid.resolution, robot_radius_m(self.world),
                                  self.cfg.goal_tolerance_m)
        self.collision_map = np.zeros((grid.size, grid.size), bool)
        self._collision_stamp = np.full((grid.size, grid.size), -(10**9), np.int64)
        # decision at which each own obstacle cell was first seen (-1: not an obstacle): union_memory ages the
        # walls by it, and the union's per-step sync redoes only the box of the cells it newly stamps
        union = self.cfg.union_own_obstacles
        self._obstacle_since = np.full((grid.size, grid.size), -1, np.int32) if union else None
        self._decision = 0
        self.episode_seed = seed
        self._rng = np.random.default_rng(None if seed is None else [int(seed), 7])
        self._stuck = 0
        self._marks_box = None
        self.last_info, self.target, self.pose_correction = {}, None, None
        self._supplied = None
        self._path_from, self._path = None, np.zeros((0, 2), np.int32)
        self._stamp_obstacles(None)  # the first scan's walls: decision 0
        return self._obs(obs)

    def reseed_noise(self, seed: int | list[int]) -> None:
        """New random streams for the world's noise and the escape turns (value probe: another noise draw)."""
        base = np.atleast_1d(seed).tolist()
        self.world.reseed_noise([*base, 1])
        self._rng = np.random.default_rng([*base, 7])

    @property
    def last_path(self) -> np.ndarray:
        """Cells [n, 2] of the plan from where the latest decision ended (computed when first read)."""
        if self._path is None:
            snap, rc = self._path_from
            self._path = snap.path(rc)
        return self._path

    def goal_cell(self, goal: int) -> tuple[int, int]:
        """Map-grid cell at the centre of grid cell ``goal`` (row-major over the G x G grid)."""
        if isinstance(goal, bool) or not isinstance(goal, (int, np.integer)) or not 0 <= goal < self.num_actions:
            raise ValueError(f"GoalEnv: goal must be an int in [0, {self.num_actions}), got {goal!r}")
        size, g = self.world.grid.size, self.cfg.grid
        i, j = divmod(int(goal), g)
        return int((i + 0.5) * size / g), int((j + 0.5) * size / g)

    def believed_pose(self) -> np.ndarray:
        """(x, y, theta) the agent plans with: the odometry pose, or the latest step's correction of it."""
        pose = self.world.odom_pose
        return np.array(pose, np.float64) if self.pose_correction is None else self.pose_correction.apply(pose)

    def robot_rc(self) -> tuple[float, float]:
        """The robot's (row, col) on the map grid from its believed pose (the odometry pose unless a pose
        correction is given; fractional; cell centres integer, as MapGrid puts the centre of cell c at
        (c + 0.5) * res)."""
        pose, corr = self.world.odom_pose, self.pose_correction
        if corr is not None:
            pose = corr.apply(pose)
        x, y = float(pose[0]), float(pose[1])
        res = self.world.grid.resolution
        return y / res - 0.5, x / res - 0.5

    def step(self, goal: int | tuple[int, int], planning_map: np.ndarray | None = None,
             stop_when_explored: bool | None = None,
             pose_correction: PoseCorrection | Sequence[float] | None = None):
        """One decision; ``stop_when_explored`` overrides the config for this call (see GoalConfig);
        ``pose_correction`` plans with a believed pose (see the module docstring)."""
        if self.planner is None:
            raise RuntimeError("GoalEnv: call reset() before step()")
        correction = PoseCorrection.of(pose_correction)
        size = self.world.grid.size
        if isinstance(goal, (tuple, list, np.ndarray)) and np.ndim(goal) == 1 and len(goal) == 2:
            cell = (int(goal[0]), int(goal[1]))
            if not (0 <= cell[0] < size and 0 <= cell[1] < size):
                raise ValueError(f"GoalEnv: goal cell {goal} is outside the {size}x{size} map")
        else:
            cell = self.goal_cell(goal)
        supplied = None if planning_map is None else resample_map(planning_map, size)
        if stop_when_explored is None:
            stop_when_explored = self.cfg.stop_when_explored
        area = self._goal_area(cell) if stop_when_explored else None
        self.pose_correction, self._supplied = correction, supplied
        self._decision += 1
        if self.collision_map.any():
            self.collision_map = self._collision_stamp > self._decision - self.cfg.collision_memory
        world, planner = self.world, self.planner
        cov0, col0 = float(world.coverage), int(world.collisions)
        gain = 0.0  # the interval's reward: its steps' gains (world.reward), no collision penalty
        known0 = self._known_cells()
        planner.reset_goal()
        frames: dict[str, list] = {}
        truth: dict[str, list] = {}
        status, retargeted, escapes = "max_steps", False, 0
        escape: list[int] = []
        terminated = truncated = False
        obs: dict[str, np.ndarray] = {}
        n = 0
        need_explored = not self.cfg.planner.unknown_free
        plan_s = world_s = 0.0
        clock = time.perf_counter
        while n < self.cfg.max_low_level_steps:
            if escape:
                action = escape.pop(0)
            else:
                t0 = clock()
                self._sync_planner(supplied, need_explored, full=n == 0)
                plan = planner.step(self.robot_rc(), cell)
                retargeted = retargeted or plan.retargeted
                self.target = plan.target
                if plan.status != "ok":
                    status = plan.status
                    if n > 0:
                        plan_s += clock() - t0
                        break
                    action = TURN_INCREASING_THETA  # at least one step: scan in place
                else:
                    action = self._action_towards(plan.waypoint)
                plan_s += clock() - t0
            t0 = clock()
            obs, _, terminated, truncated, winfo = world.step(action)
            world_s += clock() - t0
            gain += world.last_gain
            n += 1
            self._record(frames, truth, obs, action, bool(winfo.get("collision", False)))
            if winfo.get("collision", False) and action == FORWARD:
                self._on_collision()
                if self._stuck >= self.cfg.stuck_collisions and not escape:
                    escape = self._escape()
                    escapes += 1
            elif action == FORWARD:
                self._stuck = 0
            if terminated or truncated:
                status = "episode_end"
                break
            if area is not None and world.agent_map.explored[area].all():
                status = "explored"
                break
            if status in ("reached", "unreachable"):
                break  # the single in-place step of an already-finished goal
        if self.target is not None:
            self._path_from, self._path = (planner.snapshot(), self.robot_rc()), None
        if world.cfg.reward == "coverage":
            gain = float(world.coverage) - cov0  # the same sum, without its rounding
        info = {
            "frames": {k: np.stack(v) for k, v in frames.items()},
            # ground truth of each low-level step: scoring and training targets only, never an agent input
            "truth": {"frames": {k: np.stack(v) for k, v in truth.items()}},
            "low_level_steps": n,
            "reward": gain,
            "planner": status,
            "collisions": int(world.collisions) - col0,
            "coverage": float(world.coverage),
            "covered_m2": float(world.covered_m2),
            "goal_cell": cell,
            "target_cell": self.target,
            "retargeted": bool(retargeted),
            "stuck_escapes": escapes,
            # cells the agent's own map learned in this interval (agent-side progress; no ground truth)
            "map_gain_cells": self._known_cells() - known0,
            "timing": {"plan_s": plan_s, "world_s": world_s},
        }
        self.last_info = info
        return self._obs(obs), gain, bool(terminated), bool(truncated), info

    # -- internals -------------------------------------------------------------------------------------
    def _known_cells(self) -> int:
        """Explored (free or obstacle) cells of the agent's own map."""
        return int(np.count_nonzero(self.world.agent_map.explored))

    def _goal_area(self, cell: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Index arrays of the cells within goal tolerance of ``cell``."""
        r = self.cfg.goal_tolerance_m / self.world.grid.resolution
        k = disk(r).astype(bool)
        h = k.shape[0] // 2
        rr, cc = np.nonzero(k)
        rr, cc = rr - h + cell[0], cc - h + cell[1]
        size = self.world.grid.size
        ok = (rr >= 0) & (rr < size) & (cc >= 0) & (cc < size)
        return rr[ok], cc[ok]

    def gain_estimate(self) -> np.ndarray:
        """float32 [G*G]: every goal's own-map gain estimate (m², shared/world/goal_gain.py) on the map that
        ``goal.gain_estimate_map`` names, at the agent's believed pose. Agent-side only: no ground truth."""
        from shared.world.goal_gain import gain_estimate  # goal_gain imports this module's planner users

        fade = self.cfg.gain_estimate_fade_m
        if self.cfg.gain_estimate_map == "classical":
            # the classical map lives in the odometry frame: estimate without the latest pose correction
            corr, self.pose_correction = self.pose_correction, None
            try:
                return gain_estimate(self, None, fade)
            finally:
                self.pose_correction = corr
        return gain_estimate(self, self._supplied, fade)

    def _obs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = dict(obs)
        out["agent_map"] = self.world.agent_map.as_array()
        out["pose"] = np.asarray(self.world.odom_pose, np.float32).copy()
        if self.cfg.gain_estimate:
            out["goal_gains"] = self.gain_estimate()
        return out

    def _action_towards(self, waypoint: tuple[float, float]) -> int:
        r, c = self.robot_rc()
        if abs(waypoint[0] - r) < 1e-9 and abs(waypoint[1] - c) < 1e-9:
            return FORWARD
        err = math.atan2(waypoint[0] - r, waypoint[1] - c) - float(self.believed_pose()[2])
        err = (err + math.pi) % (2 * math.pi) - math.pi
        if abs(err) <= math.radians(self.cfg.heading_tolerance_deg):
            return FORWARD
        increase = TURN_INCREASING_THETA
        return increase if err > 0 else (TURN_RIGHT if increase == TURN_LEFT else TURN_LEFT)

    def _escape(self) -> list[int]:
        self._stuck = 0
        turn = TURN_LEFT if self._rng.random() < 0.5 else TURN_RIGHT
        return [turn] * self.cfg.escape_turns + [FORWARD]

    def _record(self, frames: dict[str, list], truth: dict[str, list], obs: dict[str, np.ndarray], action: int,
                collision: bool) -> None:
        """One low-level step: what the agent senses (``frames``) apart from what only scoring and training
        targets may read (``truth``: the true pose and the coverage, from ground truth)."""
        w = self.world
        row = {
            "odometry": np.asarray(w.odom_pose, np.float32).copy(),
            "action": np.int8(action),
            "collision": np.bool_(collision),
        }
        if self.cfg.record_frames:
            for k, v in obs.items():
                if k not in row:
                    row[k] = np.array(v, copy=True)
        for k, v in row.items():
            frames.setdefault(k, []).append(v)
        for k, v in (
            ("true_pose", np.asarray(w.true_pose, np.float32).copy()),
            ("coverage", np.float32(w.coverage)),
            ("covered_m2", np.float32(w.covered_m2)),
        ):
            truth.setdefault(k, []).append(v)
