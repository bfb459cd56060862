"""Fast Marching planner on an occupancy grid (the agent's own map, or a learner's decoded map).

The planner keeps a travel-distance field *from the goal* (Fast Marching, shared/world/fmm.py: scikit-fmm's
second-order march, compiled and resumable; obstacles masked after dilation by the robot's radius, unknown space
traversable by default) and answers, for the robot's current cell, the next waypoint to head for::

    planner = FMMPlanner(cfg, resolution=0.05, robot_radius_m=0.18)
    while not done:
        planner.set_map(agent_obstacle, agent_explored)   # cheap: dilation of the changed area only
        step = planner.step(start_rc, goal_rc)             # replans only when needed
        if step.status != "ok": break                      # "reached" | "unreachable"
        drive towards step.waypoint

Cost (the march is ~150-300 ns per cell on one core, so the field's cell count is what matters):

- The field is computed on a grid coarser than the map (``field_resolution_m``, 0.1 m on the 0.05 m map: a
  quarter of the cells) whose cell is traversable only if all the map cells it covers are (conservative), and
  interpolated back onto the map grid, where the waypoint is picked and checked for clearance as before.
  Reachability is the map grid's: when the coarse grid finds no path (a gap narrower than a coarse cell) but
  the start and goal are connected on the map grid, the field is recomputed on loose blocks (free when any of
  their cells is: a quarter of the cells again), kept when its descent from the start reaches the goal on the
  map grid, and otherwise (a loose block straddling a closed door's thin neck) on the map grid
  (``gap_field``).
- It runs on a window around start and goal (``crop_margin_m``; falls back to the full map when the start is
  not reachable inside it).
- It is reused until a new obstacle touches a corridor around the part of the current path still ahead of
  the robot (``replan="on_path"``, the default: new obstacles only lengthen paths, so an untouched shortest
  path stays shortest), until one appears where it could change any distance the next waypoint reads
  (``"on_change"``, which replans ~1.7x as often while the robot sees new walls ahead), or every call
  (``"every_step"``). A replan of a block field stays on that field's window while the robot is inside it and
  re-marches only the blocks at least as far from the goal as the nearest change (``replan_resume``: the field
  a fresh march on that window gives).
- A block field is marched only ``beyond_start_m`` past the robot's own distance: nothing farther is read.

``benchmarks/goal.py`` and ``benchmarks/world.py`` measure them; ``tests/world_goal/test_planner_match.py``
checks the coarse planner's paths against the map-grid planner's on fixed maps.

Here: :class:`FMMPlanner`'s replan rules, field computation and waypoint choice. Its settings and results are
in shared/world/planner_config.py, its incrementally dilated map and map-grid queries in
shared/world/planner_map.py, the coarse-field and path-corridor math in shared/world/planner_fields.py (all
of their public names are importable from here too).
"""

from __future__ import annotations

import math

import numpy as np

from shared.config import ConfigError
from shared.world.fields import (  # noqa: F401  (dilate, disk, frontier_mask, geodesic_distance: imported from here)
    Cell,
    descend,
    dilate,
    disk,
    frontier_mask,
    geodesic_distance,
)
from shared.world.planner_config import PlannerConfig, PlannerStats, PlanStep  # noqa: F401  (re-exported)
from shared.world.planner_fields import (  # noqa: F401  (PlanSnapshot: re-exported)
    Blocks,
    PlanSnapshot,
    coarse_connected,
    coarse_field,
    coarse_replan,
    component_box,
    grid_cell,
    path_corridor,
)
from shared.world.planner_map import PlannerMap


class FMMPlanner(PlannerMap):
    """Plans on one occupancy grid; see the module docstring for the calling loop (its map: PlannerMap)."""

    def __init__(self, cfg: PlannerConfig, resolution: float, robot_radius_m: float, goal_tolerance_m: float):
        if resolution <= 0:
            raise ConfigError(f"planner: map resolution must be > 0, got {resolution}")
        self.cfg = cfg
        self.resolution = resolution
        radius = (cfg.robot_radius_m if cfg.robot_radius_m is not None else robot_radius_m) + cfg.clearance_margin_m
        self.radius_cells = radius / resolution
        self.tolerance_cells = goal_tolerance_m / resolution
        self.lookahead_cells = max(1.0, cfg.lookahead_m / resolution)
        self.factor = cfg.field_factor(resolution)
        # block fields stop this far (map cells) past the start: the waypoint, corridor and replan rules read
        # nothing farther than its distance plus the waypoint's reach (2 lookaheads + 2 cells)
        self._beyond = max(cfg.beyond_start_m / resolution, 2 * self.lookahead_cells + 2 + 2 * self.factor)
        self.stats = PlannerStats()
        self.traversable: np.ndarray | None = None
        self._blocked: np.ndarray | None = None  # the blocked mask the traversable map was dilated from
        self._added: np.ndarray | None = None  # cells that became blocked since the field was computed
        self._removed = False
        self._field: np.ndarray | None = None  # distance from _field_goal on the window, in map cells
        self._window: tuple[int, int, int, int] = (0, 0, 0, 0)  # r0, r1, c0, c1
        self._field_goal: Cell | None = None
        self._corridor: np.ndarray | None = None  # on_path: the current path grown by the lookahead, on the window
        self._path_band: np.ndarray | None = None  # on_path: the current path grown by 2 cells
        self._target: Cell | None = None  # after retargeting
        self._request: Cell | None = None
        self._fine_for: Cell | None = None  # a target the coarse grid found no path to (planned on the map grid)
        self._blocks: Blocks | None = None  # the current field's block grid (a conservative block field)
        self._ts: list[float] | None = None  # sample positions along a waypoint segment

    # -- goal (set_map, update_map and the map queries: planner_map.PlannerMap) ------------------------
    def reset_goal(self) -> None:
        """Forgets the cached field and retargeting (call when a new goal is chosen)."""
        self._field = None
        self._target = None
        self._request = None
        self._fine_for = None
        self._blocks = None

    # -- planning --------------------------------------------------------------------------------------
    def step(self, start: tuple[float, float], goal: Cell) -> PlanStep:
        """The next waypoint from ``start`` (row, col; fractional) towards ``goal``."""
        trav = self._require_map()
        if goal != self._request:
            self.reset_goal()
            self._request = goal
            self._target = goal
        target = self._target
        assert target is not None
        s = grid_cell(start, trav.shape)
        if math.dist(start, target) <= self.tolerance_cells:
            return PlanStep("reached", None, target, math.dist(start, target), target != goal)
        recomputed = False
        if self._needs_replan(s, target):
            self._compute(s, target)
            recomputed = True
        else:
            self.stats.cache_hits += 1
        d = self._dist_at(s)
        if not math.isfinite(d):
            new = None if self.cfg.unreachable == "fail" else self.nearest_reachable(s, goal)
            if new is None or new == target:
                self.stats.unreachable += 1
                return PlanStep("unreachable", None, target, math.inf, target != goal, recomputed)
            self.stats.retargets += 1
            self._target = target = new
            if math.dist(start, target) <= self.tolerance_cells:
                return PlanStep("reached", None, target, math.dist(start, target), True, recomputed)
            self._compute(s, target)
            d = self._dist_at(s)
        return PlanStep("ok", self._waypoint(start, s, target), target, d, target != goal, recomputed)

    def path(self, start: tuple[float, float], max_len: int = 2000) -> np.ndarray:
        """Cells [n, 2] of the current plan from ``start`` to the target (greedy descent; for drawing)."""
        if self._field is None or self._target is None:
            return np.zeros((0, 2), np.int32)
        return self.snapshot().path(start, max_len)

    def snapshot(self) -> PlanSnapshot:
        """The current field, for drawing its path later without keeping the planner's state."""
        return PlanSnapshot(self._field, self._window, self._target, self._require_map().shape)

    # -- internals -------------------------------------------------------------------------------------
    def _needs_replan(self, s: Cell, target: Cell) -> bool:
        if self._field is None or self._field_goal != target or self.cfg.replan == "every_step":
            return True
        r0, r1, c0, c1 = self._window
        if not (r0 <= s[0] < r1 and c0 <= s[1] < c1):
            return True
        d_start = self._dist_at(s)
        if not math.isfinite(d_start) or self._removed:
            return True
        if self._corridor is not None and not self._corridor[s[0] - r0, s[1] - c0]:
            return True  # off the corridor (an escape manoeuvre, drift)
        if self._added is None:
            return False
        added = self._added[r0:r1, c0:c1]
        reach = 2 * self.lookahead_cells + 2
        if self._corridor is None:  # on_change
            # Cells farther from the goal than the start (plus the waypoint's reach) cannot lie on the start's
            # shortest path nor among the cells the waypoint is picked from.
            return bool((self._field[added] <= d_start + reach).any())
        # on_path: added obstacles only lengthen paths, so if none touches the rest of the current shortest
        # path, it is still shortest. Near the robot the waypoint also reads the cells around the path (the
        # whole corridor); farther ahead only the path itself (and the FMM stencil's 2 cells) matters.
        near = self._field[added & self._corridor]
        if ((near <= d_start + reach) & (near >= d_start - reach)).any():
            return True
        assert self._path_band is not None
        ahead = self._field[added & self._path_band]
        ahead = ahead[ahead < d_start - reach]
        if self.cfg.replan_horizon_m > 0:  # blockages farther along the path wait until the robot is nearer
            ahead = ahead[ahead >= d_start - self.cfg.replan_horizon_m / self.resolution]
        return bool(ahead.size)

    def _compute(self, s: Cell, target: Cell) -> None:
        trav = self._cleared(self._require_map(), s)
        h, w = trav.shape
        m = int(math.ceil(self.cfg.crop_margin_m / self.resolution))
        windows = [(0, h, 0, w)]
        if m > 0:
            crop = (
                max(0, min(s[0], target[0]) - m),
                min(h, max(s[0], target[0]) + m + 1),
                max(0, min(s[1], target[1]) - m),
                min(w, max(s[1], target[1]) + m + 1),
            )
            if crop != windows[0]:
                windows.insert(0, crop)
        if self.factor > 1 and self._fine_for != target:
            found = self._resumed(trav, s, target) or self._march(trav, s, target, windows[:1], self._coarse_field)
            # The full map only if the coarse grid connects start and goal at all (a cheap labelling saves
            # a full-map march that cannot reach the start).
            if not found and len(windows) > 1 and coarse_connected(trav, s, target, self.factor):
                found = self._march(trav, s, target, windows[1:], self._coarse_field, first_is_fallback=True)
            if not found and (box := component_box(trav, s, target)) is not None:
                # A gap the coarse cells close: plan this goal with the gap field (loose blocks or the map grid;
                # its connected component's bounding box holds every path), now and at its later replans.
                self.stats.fine_fallbacks += 1
                self._fine_for = target
                self._march(trav, s, target, [windows[0], box] if windows[0] != box else [box], self._gap_field,
                            count_full=False)
        elif self.factor > 1:  # this goal needed the gap field before: the window, else its component's box
            found = self._march(trav, s, target, windows[:1], self._gap_field, count_full=False)
            if not found and (box := component_box(trav, s, target)) not in (None, windows[0]):
                self._march(trav, s, target, [box], self._gap_field, count_full=False)
        else:
            self._march(trav, s, target, windows, self._fine_field)
        self._field_goal = target
        self._added = np.zeros_like(trav)
        self._removed = False
        self._corridor = self._path_band = None
        if self.cfg.replan == "on_path":
            assert self._field is not None
            self._corridor, self._path_band = path_corridor(self._field, self._window, s, self.lookahead_cells)

    def _march(self, trav: np.ndarray, s: Cell, target: Cell, windows: list, field_fn,
               count_full: bool = True, first_is_fallback: bool = False) -> bool:
        """Computes the field on each window in turn until the start is reached; keeps the last one."""
        for i, win in enumerate(windows):
            f, win, blocks = field_fn(trav, win, target, s)
            r0, _, c0, _ = win
            if (i > 0 or first_is_fallback) and count_full:
                self.stats.full_fallbacks += 1
            self._field, self._window, self._blocks = f, win, blocks
            if math.isfinite(f[s[0] - r0, s[1] - c0]):
                return True
        return False

    def _gap_field(self, trav: np.ndarray, win: tuple, target: Cell, s: Cell) -> tuple[np.ndarray, tuple, None]:
        """A goal behind a gap the conservative blocks close: the field on loose blocks (free when any cell is:
        a quarter of the map grid's cells) when its descent from the start reaches the target on the map grid,
        else on the map grid (``gap_field``; a loose block can straddle a closed door's thin neck, and there
        the descent stops)."""
        if self.cfg.gap_field == "loose_blocks":
            f, w, cells, _ = coarse_field(trav, win, target, self.factor, loose=True)
            self._count_march(cells)
            local = (s[0] - w[0], s[1] - w[2])
            if 0 <= local[0] < f.shape[0] and 0 <= local[1] < f.shape[1] and math.isfinite(f[local]):
                goal = (target[0] - w[0], target[1] - w[2])
                end = descend(f, local, f.size, stop=goal)[-1]
                if math.dist(end, goal) <= self.factor + 1:
                    self.stats.loose_fields += 1
                    return f, w, None
        return self._fine_field(trav, win, target, s)

    def _fine_field(self, trav: np.ndarray, win: tuple, target: Cell, s: Cell) -> tuple[np.ndarray, tuple, None]:
        r0, r1, c0, c1 = win
        sub = trav[r0:r1, c0:c1]
        self._count_march(sub.size)
        return geodesic_distance(sub, (target[0] - r0, target[1] - c0)), win, None

    def _coarse_field(self, trav: np.ndarray, win: tuple, target: Cell,
                      s: Cell) -> tuple[np.ndarray, tuple, Blocks | None]:
        """The field on ``factor`` x ``factor`` blocks of the window (planner_fields.coarse_field), counted."""
        f, win, cells, blocks = coarse_field(trav, win, target, self.factor, start=s, beyond=self._beyond)
        self._count_march(cells)
        return f, win, blocks

    def _resumed(self, trav: np.ndarray, s: Cell, target: Cell) -> bool:
        """``replan_resume``: a replan of this target's conservative block field, on that field's window while the
        start is inside it, re-marching only what the map's change can reach (planner_fields.coarse_replan: the
        field a fresh march on that window gives), when it reaches the start."""
        old = self._blocks
        if old is None or not self.cfg.replan_resume or self._field_goal != target:
            return False
        r0, r1, c0, c1 = old.window
        if not (r0 <= s[0] < r1 and c0 <= s[1] < c1):
            return False
        got = coarse_replan(trav, old, target, self.factor, start=s, beyond=self._beyond)
        if got is None or not math.isfinite(got[0][s[0] - r0, s[1] - c0]):
            return False
        f, cells, blocks = got
        self._count_march(cells)
        self.stats.resumed += 1
        self._field, self._window, self._blocks = f, old.window, blocks
        return True

    def _count_march(self, cells: int) -> None:
        self.stats.fmm_calls += 1
        self.stats.fmm_cells += cells

    def _dist_at(self, cell: Cell) -> float:
        r0, r1, c0, c1 = self._window
        if self._field is None or not (r0 <= cell[0] < r1 and c0 <= cell[1] < c1):
            return math.inf
        return float(self._field[cell[0] - r0, cell[1] - c0])

    def _waypoint(self, start: tuple[float, float], s: Cell, target: Cell) -> tuple[float, float]:
        """The lowest-field cell within the lookahead that the robot can drive to in a straight line."""
        if math.dist(start, target) <= self.lookahead_cells:
            return float(target[0]), float(target[1])
        assert self._field is not None
        r0, r1, c0, c1 = self._window
        L = int(math.ceil(self.lookahead_cells))
        a0, a1 = max(r0, s[0] - L), min(r1, s[0] + L + 1)
        b0, b1 = max(c0, s[1] - L), min(c1, s[1] + L + 1)
        sub = self._field[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0]
        rr, cc = np.arange(a0, a1)[:, None], np.arange(b0, b1)[None, :]
        inside = (rr - start[0]) ** 2 + (cc - start[1]) ** 2 <= self.lookahead_cells**2
        cand = np.where(inside, sub, np.inf).ravel()
        # Candidates in order of field value (stable: ties in raster order), checked for a clear segment
        # until one passes: the first or second almost always does.
        order = np.argsort(cand, kind="stable")[: np.count_nonzero(cand < np.inf)]
        width = b1 - b0
        for i in order.tolist():
            r, c = a0 + i // width, b0 + i % width
            if self._visible(start, r, c):
                return float(r), float(c)
        return float(target[0]), float(target[1])

    def _visible(self, start: tuple[float, float], r: int, c: int) -> bool:
        # The robot drives straight to the waypoint: the segment from the start must stay in traversable
        # space, so that it does not cut the corner of a dilated obstacle. A start inside the dilation (drift,
        # discretisation) may leave it: blocked samples are allowed only before the segment's first free one.
        trav = self._require_map()
        h, w = trav.shape
        if self._ts is None:
            self._ts = np.linspace(0.0, 1.0, int(math.ceil(self.lookahead_cells)) * 2 + 1).tolist()
        sr, sc = start
        seen_free = False
        for t in self._ts:
            ir = min(max(math.floor(sr + t * (r - sr) + 0.5), 0), h - 1)
            ic = min(max(math.floor(sc + t * (c - sc) + 0.5), 0), w - 1)
            if trav[ir, ic]:
                seen_free = True
            elif seen_free:
                return False
        return True
