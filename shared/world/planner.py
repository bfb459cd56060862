"""Fast Marching planner on an occupancy grid (the agent's own map, or a learner's decoded map).

The planner keeps a travel-distance field *from the goal* (``skfmm.distance`` on a masked array, obstacles
masked after dilation by the robot's radius, unknown space traversable by default) and answers, for the
robot's current cell, the next waypoint to head for::

    planner = FMMPlanner(cfg, resolution=0.05, robot_radius_m=0.18)
    while not done:
        planner.set_map(agent_obstacle, agent_explored)   # cheap: dilation + a change check
        step = planner.step(start_rc, goal_rc)             # replans only when needed
        if step.status != "ok": break                      # "reached" | "unreachable"
        drive towards step.waypoint

Cost: a full FMM on a 480x480 map takes tens of ms, so the field is computed on a window around start and
goal (``crop_margin_m``; falls back to the full map when the start is not reachable inside it) and reused
until a new obstacle touches a corridor around the current path (``replan="on_path"``, the default: new
obstacles only lengthen paths, so an untouched shortest path stays shortest), until one appears where it
could change any distance the next waypoint reads (``"on_change"``, which replans ~1.7x as often while the
robot sees new walls ahead), or every call (``"every_step"``). ``benchmarks/goal.py`` measures them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
import numpy.ma as ma
import skfmm

from shared.config import ConfigError, field_doc

Cell = tuple[int, int]


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of the Fast Marching planner."""

    unknown_free: bool = field_doc(True, "Unknown (unexplored) cells count as traversable.")
    obstacle_threshold: float = field_doc(0.5, "A supplied map's obstacle probability >= this is an obstacle.")
    explored_threshold: float = field_doc(0.5, "A supplied map's explored probability >= this is explored.")
    robot_radius_m: float | None = field_doc(
        None, "Obstacle dilation radius in metres; None = the world's robot radius."
    )
    clearance_margin_m: float = field_doc(
        0.05, "Added to the radius when dilating: the world's collision test is conservative by ~half a cell."
    )
    lookahead_m: float = field_doc(0.25, "Distance of the waypoint ahead of the robot along the field.")
    crop_margin_m: float = field_doc(
        3.0, "FMM runs on the start+goal bounding box grown by this margin; 0 = always the full map."
    )
    replan: Literal["every_step", "on_change", "on_path"] = field_doc(
        "on_path",
        "Recompute the field every step; when new obstacles may change any distance the next waypoint "
        "reads (on_change); or only when they touch a corridor around the current path (on_path).",
    )
    unreachable: Literal["nearest", "fail"] = field_doc(
        "nearest",
        "Goal in an obstacle or disconnected: retarget to the nearest reachable cell (counted), or fail.",
    )

    def __post_init__(self) -> None:
        for name in ("obstacle_threshold", "explored_threshold"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ConfigError(f"planner.{name}: must be in (0, 1], got {v}")
        if self.robot_radius_m is not None and self.robot_radius_m < 0:
            raise ConfigError(f"planner.robot_radius_m: must be >= 0, got {self.robot_radius_m}")
        if self.clearance_margin_m < 0:
            raise ConfigError(f"planner.clearance_margin_m: must be >= 0, got {self.clearance_margin_m}")
        if self.lookahead_m <= 0:
            raise ConfigError(f"planner.lookahead_m: must be > 0, got {self.lookahead_m}")
        if self.crop_margin_m < 0:
            raise ConfigError(f"planner.crop_margin_m: must be >= 0, got {self.crop_margin_m}")


def disk(radius_cells: float) -> np.ndarray:
    """A uint8 disk kernel of the given radius (in cells), at least 1x1."""
    r = max(0, int(math.ceil(radius_cells - 1e-9)))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    return ((yy**2 + xx**2) <= radius_cells**2 + 1e-9).astype(np.uint8)


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Grows a boolean mask by a disk of ``radius_cells``: the cells a robot centre of that radius cannot occupy."""
    if radius_cells <= 0:
        return mask.astype(bool, copy=True)
    return cv2.dilate(mask.astype(np.uint8), disk(radius_cells)).astype(bool)


def frontier_mask(obstacle: np.ndarray, explored: np.ndarray) -> np.ndarray:
    """Yamauchi frontier cells: explored free cells with an unknown 4-neighbour."""
    unknown = ~explored
    near_unknown = cv2.dilate(unknown.astype(np.uint8), np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8))
    return explored & ~obstacle & near_unknown.astype(bool)


def geodesic_distance(traversable: np.ndarray, source: Cell, max_distance: float | None = None) -> np.ndarray:
    """Travel distance in cells from ``source`` over ``traversable`` (float64, inf where unreachable or,
    with ``max_distance``, farther than that: skfmm's narrow band, whose cost grows with the band's area)."""
    h, w = traversable.shape
    r, c = source
    if not (0 <= r < h and 0 <= c < w) or not traversable[r, c]:
        return np.full(traversable.shape, np.inf)
    phi = np.ones(traversable.shape)
    phi[r, c] = 0.0
    mask = ~traversable
    if mask.all() ^ mask[r, c]:  # only the source is free: skfmm needs some free cells around it
        out = np.full(traversable.shape, np.inf)
        out[r, c] = 0.0
        return out
    try:
        narrow = {} if max_distance is None else {"narrow": float(max_distance)}
        d = skfmm.distance(ma.MaskedArray(phi, mask), dx=1.0, **narrow)
    except ValueError:  # isolated source cell (no zero contour skfmm can march from)
        out = np.full(traversable.shape, np.inf)
        out[r, c] = 0.0
        return out
    out = np.asarray(ma.filled(d, np.inf), dtype=np.float64)
    out[mask] = np.inf
    return out


@dataclass
class PlanStep:
    """The planner's answer for one low-level step."""

    status: Literal["ok", "reached", "unreachable"]
    waypoint: tuple[float, float] | None  # (row, col) to head for
    target: Cell  # the goal actually planned to (differs from the request after retargeting)
    distance: float  # geodesic distance start -> target in cells (inf if unreachable)
    retargeted: bool = False
    recomputed: bool = False


@dataclass
class PlannerStats:
    """Counters for benchmarks and info dicts."""

    fmm_calls: int = 0
    full_fallbacks: int = 0
    retargets: int = 0
    unreachable: int = 0
    cache_hits: int = 0
    fmm_cells: int = 0
    extra: dict = field(default_factory=dict)


class FMMPlanner:
    """Plans on one occupancy grid; see the module docstring for the calling loop."""

    def __init__(self, cfg: PlannerConfig, resolution: float, robot_radius_m: float, goal_tolerance_m: float):
        if resolution <= 0:
            raise ConfigError(f"planner: map resolution must be > 0, got {resolution}")
        self.cfg = cfg
        self.resolution = resolution
        radius = (cfg.robot_radius_m if cfg.robot_radius_m is not None else robot_radius_m) + cfg.clearance_margin_m
        self.radius_cells = radius / resolution
        self.tolerance_cells = goal_tolerance_m / resolution
        self.lookahead_cells = max(1.0, cfg.lookahead_m / resolution)
        self.stats = PlannerStats()
        self.traversable: np.ndarray | None = None
        self._added: np.ndarray | None = None  # cells that became blocked since the field was computed
        self._removed = False
        self._field: np.ndarray | None = None  # distance from _field_goal on the window
        self._window: tuple[int, int, int, int] = (0, 0, 0, 0)  # r0, r1, c0, c1
        self._field_goal: Cell | None = None
        self._corridor: np.ndarray | None = None  # on_path: the current path grown by the lookahead, on the window
        self._target: Cell | None = None  # after retargeting
        self._request: Cell | None = None

    # -- map -------------------------------------------------------------------------------------------
    def set_map(self, obstacle: np.ndarray, explored: np.ndarray | None = None) -> None:
        """Sets the occupancy (bool [S,S]; explored only matters when unknown is not free)."""
        blocked = np.asarray(obstacle, dtype=bool)
        if not self.cfg.unknown_free:
            if explored is None:
                raise ValueError("planner: explored mask needed when unknown_free is False")
            blocked = blocked | ~np.asarray(explored, dtype=bool)
        trav = ~dilate(blocked, self.radius_cells)
        if self.traversable is not None and self.traversable.shape == trav.shape:
            added = self.traversable & ~trav
            if self._added is None:
                self._added = added
            else:
                self._added |= added
            self._removed = self._removed or bool((trav & ~self.traversable).any())
        else:
            self._field = None
        self.traversable = trav

    def reset_goal(self) -> None:
        """Forgets the cached field and retargeting (call when a new goal is chosen)."""
        self._field = None
        self._target = None
        self._request = None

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
        s = _cell(start, trav.shape)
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

    def distance_from(self, source: Cell, max_distance: float | None = None) -> np.ndarray:
        """Full-map geodesic distance from ``source`` (cells; inf unreachable or beyond ``max_distance``),
        with the start area cleared."""
        trav = self._cleared(self._require_map(), source)
        self.stats.fmm_calls += 1
        self.stats.fmm_cells += trav.size
        return geodesic_distance(trav, source, max_distance)

    def reachable(self, start: Cell) -> np.ndarray:
        """bool mask of the cells connected to ``start`` (4-connected, like the FMM stencil)."""
        trav = self._cleared(self._require_map(), start)
        if not trav[start]:
            return np.zeros_like(trav)
        _, labels = cv2.connectedComponents(trav.astype(np.uint8), connectivity=4)
        return labels == labels[start]

    def nearest_reachable(self, start: Cell, goal: Cell) -> Cell | None:
        """The cell reachable from ``start`` that is nearest (straight line) to ``goal``."""
        rr, cc = np.nonzero(self.reachable(start))
        if rr.size == 0:
            return None
        i = int(np.argmin((rr - goal[0]) ** 2 + (cc - goal[1]) ** 2))
        return int(rr[i]), int(cc[i])

    def path(self, start: tuple[float, float], max_len: int = 2000) -> np.ndarray:
        """Cells [n, 2] of the current plan from ``start`` to the target (greedy descent; for drawing)."""
        if self._field is None or self._target is None:
            return np.zeros((0, 2), np.int32)
        cur = _cell(start, self._require_map().shape)
        out = [cur]
        for _ in range(max_len):
            if cur == self._target:
                break
            best, best_d = cur, self._dist_at(cur)
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    n = (cur[0] + dr, cur[1] + dc)
                    dn = self._dist_at(n)
                    if dn < best_d:
                        best, best_d = n, dn
            if best == cur:
                break
            cur = best
            out.append(cur)
        return np.asarray(out, np.int32)

    # -- internals -------------------------------------------------------------------------------------
    def _require_map(self) -> np.ndarray:
        if self.traversable is None:
            raise RuntimeError("FMMPlanner: call set_map() before planning")
        return self.traversable

    def _cleared(self, trav: np.ndarray, s: Cell) -> np.ndarray:
        # The robot's own cell can fall inside the dilation (discretisation, odometry drift); clear a small
        # disk around it so that it can always leave, as Active Neural SLAM does.
        r = int(math.ceil(self.radius_cells)) + 1
        r0, r1 = max(0, s[0] - r), min(trav.shape[0], s[0] + r + 1)
        c0, c1 = max(0, s[1] - r), min(trav.shape[1], s[1] + r + 1)
        if trav[r0:r1, c0:c1].all():
            return trav
        trav = trav.copy()
        k = disk(r)[r0 - (s[0] - r) : r1 - (s[0] - r), c0 - (s[1] - r) : c1 - (s[1] - r)].astype(bool)
        trav[r0:r1, c0:c1] |= k
        return trav

    def _needs_replan(self, s: Cell, target: Cell) -> bool:
        if self._field is None or self._field_goal != target or self.cfg.replan == "every_step":
            return True
        r0, r1, c0, c1 = self._window
        if not (r0 <= s[0] < r1 and c0 <= s[1] < c1):
            return True
        d_start = self._dist_at(s)
        if not math.isfinite(d_start) or self._removed:
            return True
        if self._added is not None:
            added = self._added[r0:r1, c0:c1]
            if self._corridor is not None:
                # Added obstacles only lengthen paths: if none touches the current shortest path (and the
                # cells the waypoint is picked from), that path is still shortest. Off the corridor
                # (an escape manoeuvre, drift), the field is recomputed.
                if not self._corridor[s[0] - r0, s[1] - c0]:
                    return True
                return bool((added & self._corridor).any())
            if added.any():
                # New obstacles only lengthen paths; ones farther than the start (plus the lookahead)
                # cannot lie on the start's shortest path, so the field stays valid there.
                near = self._field[added] <= d_start + 2 * self.lookahead_cells + 2
                if near.any():
                    return True
        return False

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
        for i, (r0, r1, c0, c1) in enumerate(windows):
            sub = trav[r0:r1, c0:c1]
            self.stats.fmm_calls += 1
            self.stats.fmm_cells += sub.size
            f = geodesic_distance(sub, (target[0] - r0, target[1] - c0))
            if math.isfinite(f[s[0] - r0, s[1] - c0]) or i == len(windows) - 1:
                if i > 0:
                    self.stats.full_fallbacks += 1
                self._field, self._window = f, (r0, r1, c0, c1)
                break
        self._field_goal = target
        self._added = np.zeros_like(trav)
        self._removed = False
        self._corridor = self._path_corridor(s) if self.cfg.replan == "on_path" else None

    def _path_corridor(self, s: Cell) -> np.ndarray:
        """The steepest-descent path from ``s`` on the window's field, grown by the lookahead (+2 cells)."""
        f = self._field
        assert f is not None
        r0, r1, c0, c1 = self._window
        h, w = f.shape
        on_path = np.zeros((h, w), np.uint8)
        r, c = s[0] - r0, s[1] - c0
        for _ in range(h * w):
            on_path[r, c] = 1
            a0, b0 = max(0, r - 1), max(0, c - 1)
            nb = f[a0 : r + 2, b0 : c + 2]
            i = int(np.argmin(nb))
            nr, nc = a0 + i // nb.shape[1], b0 + i % nb.shape[1]
            if not nb.flat[i] < f[r, c]:  # the target (or a plateau) is reached
                break
            r, c = nr, nc
        return cv2.dilate(on_path, disk(self.lookahead_cells + 2)).astype(bool)

    def _dist_at(self, cell: Cell) -> float:
        r0, r1, c0, c1 = self._window
        if self._field is None or not (r0 <= cell[0] < r1 and c0 <= cell[1] < c1):
            return math.inf
        return float(self._field[cell[0] - r0, cell[1] - c0])

    def _waypoint(self, start: tuple[float, float], s: Cell, target: Cell) -> tuple[float, float]:
        if math.dist(start, target) <= self.lookahead_cells:
            return float(target[0]), float(target[1])
        assert self._field is not None
        r0, r1, c0, c1 = self._window
        L = int(math.ceil(self.lookahead_cells))
        a0, a1 = max(r0, s[0] - L), min(r1, s[0] + L + 1)
        b0, b1 = max(c0, s[1] - L), min(c1, s[1] + L + 1)
        sub = self._field[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0]
        rr, cc = np.mgrid[a0:a1, b0:b1]
        inside = (rr - start[0]) ** 2 + (cc - start[1]) ** 2 <= self.lookahead_cells**2
        cand = np.where(inside, sub, np.inf)
        cand[~self._visible(start, rr, cc)] = np.inf
        i = int(np.argmin(cand))
        if not math.isfinite(cand.flat[i]):
            return float(target[0]), float(target[1])
        return float(rr.flat[i]), float(cc.flat[i])

    def _visible(self, start: tuple[float, float], rr: np.ndarray, cc: np.ndarray) -> np.ndarray:
        # The robot drives straight to the waypoint: keep only cells whose segment from the start stays in
        # traversable space, so that it does not cut the corner of a dilated obstacle.
        trav = self._require_map()
        t = np.linspace(0.0, 1.0, int(math.ceil(self.lookahead_cells)) * 2 + 1)[:, None, None]
        pr = start[0] + t * (rr[None] - start[0])
        pc = start[1] + t * (cc[None] - start[1])
        ir = np.clip(np.floor(pr + 0.5).astype(np.int64), 0, trav.shape[0] - 1)
        ic = np.clip(np.floor(pc + 0.5).astype(np.int64), 0, trav.shape[1] - 1)
        ok = trav[ir, ic]
        # A start inside the dilation (drift, discretisation) may leave it: blocked samples are allowed only
        # before the segment's first free one.
        seen_free = np.logical_or.accumulate(ok, axis=0)
        return np.all(ok | ~seen_free, axis=0)


def _cell(rc: tuple[float, float], shape: tuple[int, ...]) -> Cell:
    r = min(max(int(math.floor(rc[0] + 0.5)), 0), shape[0] - 1)
    c = min(max(int(math.floor(rc[1] + 0.5)), 0), shape[1] - 1)
    return r, c
