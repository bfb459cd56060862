"""A dense per-goal training target: how much unknown area each goal's next interval would sense (a proxy of r(s, a)).

The reward head sees one goal's outcome per state; this target scores *every* goal of the G x G grid at each
decision, cheaply, from the agent's own map (what the planner plans on) and the robot's odometry pose::

    gains = goal_gains(env, GoalGainConfig(enabled=True))     # float32 [G*G], coverage-fraction units

Per decision:
1. paths as the planner finds them: one Fast Marching field from the robot on a ``plan_cell_m`` grid (the
   planner's masks, obstacles grown by the robot's radius, unknown cells traversable). The shortest paths to
   *all* goals share it: each goal's path is the steepest descent from its cell (a goal in an obstacle or
   disconnected is replaced by the reachable cell nearest to it, as the planner's "nearest" rule);
2. how far one interval gets along it: points every ``sense_every_m``, each costing its forward steps plus the
   turns beyond the controller's heading tolerance, until ``max_low_level_steps`` are spent;
3. the sensor at those points (and sweeping from the robot's heading to the first leg): ``rays`` rays across the
   field of view, out to the sensor's range, each stopped by the first wall, on a ``cell_m`` grid;
4. the area those rays reach that is still to be explored, as a fraction of the house's explorable area (the
   reward's unit). With ``truth`` (default) the sensor is simulated on the true map (true walls block, explorable
   cells not yet seen count): a training target may read ground truth. Without it only the agent's own map is
   used (known walls block, unknown cells count), which overestimates the gain about 3x; ``unknown_fade_m``
   then fades each ray over the unknown it crosses (unknown is often wall or outside; off by default: it ranked
   goals better on some houses only and did not help gain-greedy, docs/reanalyse.md "Rays that fade").
It ignores collisions, odometry drift and the controller's exact turns. ``python -m benchmarks.goal_gain``
measures it against the true per-goal gains (env copies, as the value probe does): Spearman rho ~0.47, Pearson
~0.53, regret of its pick 0.007 against 0.022 for a random goal, mean 0.014 against a true mean of 0.016; all 64
goals cost about a fifth of one batched 4-env search decision (docs/reanalyse.md). With ``truth`` it is never an
agent input.

:func:`gain_estimate` is the agent-side variant that *is* an input (``model.gain_input``; GoalEnv's
``obs["goal_gains"]``): the same computation without ``truth``, on the map the agent planned its latest interval on
(the network's map in slam planning, else the classical agent map; collision marks included) at its believed pose,
in m² rather than coverage units, because a fraction of the house's explorable area would tell the network the
house's true size.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.config import ConfigError, field_doc
from shared.world import kernels
from shared.world.planner import dilate, geodesic_distance

_NEIGHBOURS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])


@dataclass(frozen=True)
class GoalGainConfig:
    enabled: bool = field_doc(
        False, "Record aux/goal_gain [G*G] with every core step (train it with learner.aux_losses:GoalGainLoss)."
    )
    truth: bool = field_doc(
        True,
        "Simulate the sensor on the true map (true walls block it; explorable cells not yet seen count): a target "
        "may read ground truth. false: the agent's own map only (its known walls block, its unknown cells count).",
    )
    cell_m: float = field_doc(0.25, "Cell size (m) of the grid the sensor is simulated on (coarser than the map).")
    plan_cell_m: float = field_doc(
        0.2, "Cell size (m) of the grid the paths are planned on (obstacles grown by the robot's radius less half "
        "a cell, so that doors stay open).")
    rays: int = field_doc(
        19, "Rays across the sensor's field of view at each sensing point (their spacing at full range should not "
        "exceed cell_m, else cells are missed).")
    sense_every_m: float = field_doc(0.5, "Distance between sensing points along a goal's path (m).")
    unknown_fade_m: float = field_doc(
        0.0, "Without truth: a ray's weight falls by exp(-d / this) over the d metres of the agent's unknown it "
        "has crossed, and a cell counts with the largest weight any ray reached it with (unknown is often wall or "
        "outside the house). 0: unknown is transparent. Ignored with truth (the true walls block there).")

    def __post_init__(self) -> None:
        if self.cell_m <= 0 or self.plan_cell_m <= 0 or self.sense_every_m <= 0:
            raise ConfigError("goal_gain.cell_m, plan_cell_m and sense_every_m: must be > 0")
        if not self.unknown_fade_m >= 0:
            raise ConfigError(f"goal_gain.unknown_fade_m: must be >= 0 (0: transparent), got {self.unknown_fade_m}")
        if self.rays < 1:
            raise ConfigError(f"goal_gain.rays: must be >= 1, got {self.rays}")


def _fill_forward(angle: np.ndarray, first: float) -> np.ndarray:
    """NaN entries [A, P] take the last finite angle before them (``first`` before any)."""
    out = angle.copy()
    last = np.full(angle.shape[0], first)
    for k in range(angle.shape[1]):
        nan = np.isnan(out[:, k])
        out[nan, k] = last[nan]
        last = out[:, k]
    return out


def _coarse(mask: np.ndarray, f: int, how: str) -> np.ndarray:
    """bool [S, S] -> [S // f, S // f]: "any" cell of each block (bool) or the blocks' "mean" (float64)."""
    s = (mask.shape[0] // f) * f
    k = kernels.active()
    if k is not None and f > 1:  # the same values, without numpy's [n, f, n, f] reductions (~3x)
        counts = np.zeros((s // f, s // f), np.int64)
        k.block_counts(np.ascontiguousarray(mask, np.bool_), f, counts)
        return counts > 0 if how == "any" else counts / float(f * f)
    blocks = mask[:s, :s].reshape(s // f, f, s // f, f)
    return blocks.any((1, 3)) if how == "any" else blocks.mean((1, 3))


def _descend(dist: np.ndarray, starts: np.ndarray, max_len: int) -> np.ndarray:
    """Steepest-descent paths [A, L, 2] from each start cell down ``dist`` (a path stays put at its minimum).

    Each cell's steepest downhill neighbour (slope per unit length, so diagonals count sqrt 2, as the field
    does) is found once for the whole grid; the paths then only follow those pointers. The compiled kernel
    (kernels.descend, bit for bit the same) looks only at the cells on the paths."""
    k = kernels.active()
    if k is not None:
        out = np.empty((len(starts), max_len, 2), np.int64)
        k.descend(np.ascontiguousarray(dist, np.float64), np.ascontiguousarray(starts, np.int64), max_len, out)
        return out
    h, w = dist.shape
    padded = np.pad(dist, 1, constant_values=np.inf)
    rr, cc = np.mgrid[:h, :w]
    best_slope = np.zeros((h, w))
    nxt = (rr * w + cc).reshape(-1)
    for dr, dc in _NEIGHBOURS:
        with np.errstate(invalid="ignore"):  # inf - inf where both are unreachable: never downhill
            slope = (padded[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w] - dist) / math.hypot(dr, dc)
        better = slope < best_slope
        best_slope = np.where(better, slope, best_slope)
        nxt = np.where(better.reshape(-1), ((rr + dr) * w + (cc + dc)).reshape(-1), nxt)
    cur = starts[:, 0] * w + starts[:, 1]
    out = np.empty((len(starts), max_len), np.int64)
    for i in range(max_len):
        out[:, i] = cur
        new = nxt[cur]
        if (new == cur).all():
            out[:, i + 1 :] = cur[:, None]
            break
        cur = new
    return np.stack([out // w, out % w], -1)


def _true_masks(world: Any, f: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth on the coarse map grid: (blocks the sensor, fraction still unexplored and explorable)."""
    from shared.world.maps import plan_to_map_affine, resample_to_map

    size, mres = int(world.grid.size), float(world.grid.resolution)
    affine = plan_to_map_affine(float(world.plan.resolution), mres, np.asarray(world.map_origin_m, float))
    explorable = resample_to_map(np.asarray(world.explorable, np.uint8), affine, size).astype(bool)
    explored = resample_to_map(np.asarray(world.explored, np.uint8), affine, size).astype(bool)
    return _coarse(~explorable, f, "any"), _coarse(explorable & ~explored, f, "mean")


ESTIMATE = GoalGainConfig(enabled=True, truth=False)
"""The estimator's settings (the defaults above, never ground truth)."""


def gain_estimate(env: Any, planning_map: np.ndarray | None = None, fade_m: float = 0.0) -> np.ndarray:
    """float32 [G*G]: m² of the agent's own unknown cells that each goal's next interval would sense, from its
    own map (``planning_map``, [2, S, S] probabilities, or the classical agent map when None) and believed pose;
    ``fade_m`` > 0 fades the rays in unknown space (GoalGainConfig.unknown_fade_m)."""
    cfg = ESTIMATE if fade_m == 0 else dataclasses.replace(ESTIMATE, unknown_fade_m=float(fade_m))
    return goal_gains(env, cfg, planning_map=planning_map, unit="m2")


def goal_gains(env: Any, cfg: GoalGainConfig, planning_map: np.ndarray | None = None,
               unit: str = "coverage") -> np.ndarray:
    """The proxy gain of every goal of ``env`` (a GoalEnv after reset) in coverage-fraction units (module doc);
    ``planning_map`` plans (and, without ``truth``, senses) on a supplied map instead of the agent's own;
    ``unit="m2"`` gives square metres (no division by the house's explorable area, which is ground truth)."""
    if unit not in ("coverage", "m2"):
        raise ValueError(f"goal_gains: unit must be 'coverage' or 'm2', got {unit!r}")
    world = env.world
    res = float(world.grid.resolution)
    f = max(1, int(round(cfg.cell_m / res)))  # sensing grid
    fp = max(1, int(round(cfg.plan_cell_m / res)))  # planning grid
    cell_m, plan_m = f * res, fp * res
    obstacle_fine, explored_fine = env.planning_masks(planning_map)
    if cfg.truth:  # the sensor simulated on the true map: true walls block it, new explorable cells count
        blocks, unknown = _true_masks(world, f)
    else:  # the agent's own map only: its known walls block, its unknown cells count
        blocks, unknown = _coarse(obstacle_fine, f, "any"), _coarse(~explored_fine, f, "mean")
    size = blocks.shape[0]
    # paths as the planner finds them: obstacles grown by the robot's radius at full resolution, then coarsened
    # (grown by half a planning cell less: "any" coarsening already closes up to one cell more)
    radius = max(float(getattr(getattr(env, "planner", None), "radius_cells", 0.0)) - fp / 2, 0.0)
    plan_blocked = _coarse(dilate(obstacle_fine, radius), fp, "any")
    psize = plan_blocked.shape[0]
    r, c = env.robot_rc()
    robot = (min(max(int(r // fp), 0), psize - 1), min(max(int(c // fp), 0), psize - 1))
    traversable = ~plan_blocked
    # the robot stands somewhere free and can leave, whatever the coarse cells around it say (near a wall they
    # hold some of it, and the robot's cell alone would be an island)
    traversable[max(robot[0] - 1, 0) : robot[0] + 2, max(robot[1] - 1, 0) : robot[1] + 2] = True
    dist = geodesic_distance(traversable, robot)
    reach = np.isfinite(dist)
    a_count = env.num_actions
    goals = np.clip(np.array([env.goal_cell(a) for a in range(a_count)], np.int64) // fp, 0, psize - 1)
    bad = ~reach[goals[:, 0], goals[:, 1]]
    if bad.any():  # retarget like the planner's "nearest": the reachable cell nearest to the goal
        cells = np.argwhere(reach)
        d2 = ((goals[bad][:, None, :] - cells[None]) ** 2).sum(-1)
        goals[bad] = cells[d2.argmin(1)]
    max_len = int(min(psize * 2, 1.5 * float(dist[goals[:, 0], goals[:, 1]].max()) + 4))
    ppaths = _descend(dist, goals, max(max_len, 2))  # goal -> robot, planning cells
    pd = dist[ppaths[..., 0], ppaths[..., 1]] * plan_m / cell_m  # [A, L] distance from the robot, sensing cells
    paths = (ppaths + 0.5) * (fp / f) - 0.5  # the same paths in sensing-grid coordinates (float)
    robot = (int((robot[0] + 0.5) * fp / f), int((robot[1] + 0.5) * fp / f))

    robot_cfg, sensor = world.cfg.robot, getattr(world.cfg, "sensor", None)
    fov = math.radians(getattr(sensor, "fov_deg", 360.0))
    range_cells = getattr(sensor, "range_m", getattr(world, "range_m", 3.2)) / cell_m
    pose = env.believed_pose() if hasattr(env, "believed_pose") else world.odom_pose  # what the planner uses
    heading = float(pose[2])
    rows = np.arange(a_count)[:, None]
    # points every sense_every_m along each path from the robot, as far as one interval could possibly drive
    budget = env.cfg.max_low_level_steps
    every = cfg.sense_every_m / cell_m
    n_pts = int(budget * robot_cfg.forward_m / cfg.sense_every_m) + 1
    targets = np.minimum(np.arange(n_pts)[None, :] * every, pd[:, :1])  # [A, P] distance along the path
    idx = np.abs(pd[:, None, :] - targets[..., None]).argmin(-1)  # [A, P] path index nearest each distance
    pts = paths[rows, idx]  # [A, P, 2]
    nxt = np.concatenate([pts[:, 1:], paths[:, :1][:, :, :]], 1)  # the leg from each point (the last: to the goal)
    leg = np.arctan2(nxt[..., 0] - pts[..., 0], nxt[..., 1] - pts[..., 1])
    still = np.hypot(nxt[..., 0] - pts[..., 0], nxt[..., 1] - pts[..., 1]) < 1e-6  # at the goal: keep facing
    leg = np.where(still, np.nan, leg)
    leg = _fill_forward(leg, heading)
    # low-level steps to reach each point: forward steps plus turns beyond the controller's heading tolerance
    prev = np.concatenate([np.full((a_count, 1), heading), leg[:, :-1]], 1)
    turn = np.abs((leg - prev + math.pi) % (2 * math.pi) - math.pi)
    tol = math.radians(getattr(env.cfg, "heading_tolerance_deg", 15.0))
    turn_steps = np.maximum(turn - tol, 0.0) / math.radians(robot_cfg.turn_deg)
    moved = np.diff(targets, axis=1, prepend=0.0) * cell_m / robot_cfg.forward_m
    cost = np.cumsum(turn_steps + moved, 1)
    reached = cost <= budget
    reached[:, 0] = True  # the robot senses where it stands (turning towards the first leg)
    last = int(np.flatnonzero(reached.any(0)).max()) + 1  # cost grows along a path: no point after is reached
    pts, leg, reached = pts[:, :last], leg[:, :last], reached[:, :last]
    offsets = np.linspace(-fov / 2, fov / 2, cfg.rays) if cfg.rays > 1 else np.zeros(1)
    # at the start the robot sweeps from its heading to the first leg; at each point it faces the next leg
    sweep = heading + ((leg[:, :1] - heading + math.pi) % (2 * math.pi) - math.pi) * np.linspace(0.0, 1.0, 3)[None]
    angles = np.concatenate([leg, sweep], 1)[..., None] + offsets  # [A, P + 3, R]
    origins = np.concatenate([pts, np.broadcast_to(pts[:, :1], (a_count, 3, 2))], 1)
    use = np.concatenate([reached, np.ones((a_count, 3), bool)], 1)  # [A, P + 3]
    samples = np.arange(0.5, range_cells + 1e-9, 0.75)
    # a fully unknown cell passes this much of a ray per sample (0.75 sensing cells apart); 1: transparent
    fade_m = 0.0 if cfg.truth else cfg.unknown_fade_m
    through = math.exp(-0.75 * cell_m / fade_m) if fade_m > 0 else 1.0
    own = (np.clip(origins[..., 0] + 0.5, 0, size - 1).astype(np.int64) * size
           + np.clip(origins[..., 1] + 0.5, 0, size - 1).astype(np.int64))  # the sensing point's own cell
    k = kernels.active()
    if k is not None:  # the same rays, each walked only to its first wall (bit for bit: tests/search_quality)
        area = np.zeros(a_count)
        k.gain_rays(np.ascontiguousarray(origins[..., 0]), np.ascontiguousarray(origins[..., 1]), np.sin(angles),
                    np.cos(angles), use, own, samples, blocks.reshape(-1), unknown.reshape(-1).astype(np.float64),
                    size, through, area)
    else:
        area = _rays_numpy(origins, angles, use, own, samples, blocks, unknown, a_count, through)
    if unit == "m2":
        return (area * cell_m**2).astype(np.float32)
    return (area * cell_m**2 / max(float(world.explorable_m2), 1e-9)).astype(np.float32)


def _rays_numpy(origins: np.ndarray, angles: np.ndarray, use: np.ndarray, own: np.ndarray, samples: np.ndarray,
                blocks: np.ndarray, unknown: np.ndarray, a_count: int, through: float = 1.0) -> np.ndarray:
    """kernels.gain_rays without numba: every ray's samples at once, cut at the first wall, faded by the unknown
    cells before each sample (``through`` < 1)."""
    size = blocks.shape[0]
    rows = np.arange(a_count)[:, None]
    ri = (origins[..., 0, None, None] + np.sin(angles)[..., None] * samples + 0.5).astype(np.int64)  # [A, P', R, S]
    ci = (origins[..., 1, None, None] + np.cos(angles)[..., None] * samples + 0.5).astype(np.int64)
    inside = (ri >= 0) & (ri < size) & (ci >= 0) & (ci < size)
    flat = np.where(inside, ri * size + ci, 0)
    # a ray ends at the first wall; the point's own cell never blocks it (a coarse cell next to a wall holds some)
    wall = blocks.reshape(-1)[flat] & (flat != own[..., None, None])
    blocked = np.logical_or.accumulate(wall | ~inside, axis=-1) | ~use[..., None, None]
    unknown = unknown.reshape(-1)
    rows_b = np.broadcast_to(rows[..., None, None], flat.shape)
    if through >= 1.0:  # transparent unknown: a cell counts once if any ray reached it
        visible = np.zeros((a_count, size * size), bool)
        visible[rows_b[~blocked], flat[~blocked]] = True
        nz = np.flatnonzero(visible)
        return np.bincount(nz // (size * size), weights=unknown[nz % (size * size)], minlength=a_count)
    # each sample's weight: the product of (1 - (1 - through) * unknown) over the samples before it on its ray
    fade = 1.0 - (1.0 - through) * unknown[flat]
    weight = np.cumprod(np.concatenate([np.ones(fade.shape[:-1] + (1,)), fade[..., :-1]], -1), -1)
    seen = np.zeros((a_count, size * size))
    np.maximum.at(seen, (rows_b[~blocked], flat[~blocked]), weight[~blocked])
    nz = np.flatnonzero(seen)
    return np.bincount(nz // (size * size), weights=unknown[nz % (size * size)] * seen.reshape(-1)[nz],
                       minlength=a_count)
