"""What GoalEnv's planner plans on, and keeping it current: the masks, the collision marks, the sync.

:class:`GoalPlanningMap` is a mixin of :class:`shared.world.goal.GoalEnv` (which sets its state in
``reset``). The planner's obstacles are the agent's own map or a supplied planning map (thresholded, with
the agent's own obstacles when ``union_own_obstacles``), plus the cells that colliding forward moves marked
(each kept ``collision_memory`` decisions). A supplied map lives in the frame of the pose the agent plans
with: under a pose correction the own obstacles (odometry frame) are moved into it by the correction first,
and ``union_memory`` keeps only those first seen in the last decisions. ``_sync_planner`` updates the planner
in full at a decision's first step and afterwards only inside the box where the agent's map or the marks changed.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from shared.world.fields import disk, true_box
from shared.world.goal_config import GoalConfig, PoseCorrection, resample_map
from shared.world.maps import OBSTACLE, UNKNOWN
from shared.world.planner import FMMPlanner


class GoalPlanningMap:
    """The planner-map half of GoalEnv: ``planning_masks`` and the private sync and collision marking."""

    world: Any
    cfg: GoalConfig
    planner: FMMPlanner | None
    collision_map: np.ndarray | None
    pose_correction: PoseCorrection | None
    incremental_map: bool
    _collision_stamp: np.ndarray | None
    _obstacle_since: np.ndarray | None
    _decision: int
    _stuck: int
    _marks_box: tuple[int, int, int, int] | None

    if TYPE_CHECKING:  # GoalEnv's

        def robot_rc(self) -> tuple[float, float]: ...

        def believed_pose(self) -> np.ndarray: ...

    def planning_masks(self, planning_map: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(obstacle, explored) bool [size, size] the planner uses: the agent's own map or a supplied map,
        plus the cells marked by collisions."""
        supplied = None if planning_map is None else resample_map(planning_map, self.world.grid.size)
        return self._masks(supplied, True)

    def _masks(self, supplied: np.ndarray | None, need_explored: bool) -> tuple[np.ndarray, np.ndarray | None]:
        size = self.world.grid.size
        obstacle, explored = self._box_masks(supplied, need_explored, (0, size, 0, size))
        if self.collision_map is not None and self.collision_map.any():
            obstacle = obstacle | self.collision_map
        return obstacle, explored

    def _box_masks(self, supplied: np.ndarray | None, need_explored: bool,
                   box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray | None]:
        """(obstacle, explored) of the map cells in ``box`` (r0, r1, c0, c1), before the collision marks."""
        r0, r1, c0, c1 = box
        own = self.world.agent_map
        whole = box == (0, self.world.grid.size, 0, self.world.grid.size)
        explored = None
        if supplied is None:
            obstacle = self._own_obstacles(box)
            if need_explored:
                explored = own.explored if whole else own.code[r0:r1, c0:c1] != UNKNOWN
        else:  # a supplied map (the network's) is not cleaned: its walls are not drift specks
            p = self.cfg.planner
            obstacle = supplied[0, r0:r1, c0:c1] >= p.obstacle_threshold
            if need_explored:
                explored = supplied[1, r0:r1, c0:c1] >= p.explored_threshold
            if self.cfg.union_own_obstacles:
                obstacle = obstacle | self._own_obstacles_believed(box)
        return obstacle, explored

    def _correction(self) -> PoseCorrection | None:
        """The pose correction in effect, None when there is none or it is the identity."""
        c = self.pose_correction
        return None if c is None or (c.dx == 0.0 and c.dy == 0.0 and c.dtheta == 0.0) else c

    def _own_obstacles_believed(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """:meth:`_own_obstacles` in the belief frame: cell ``box`` of the classical obstacles moved by the
        pose correction (nearest cell). The classical map lives in the odometry frame; overlaying it unmoved
        on a belief-frame map put the walls near the robot where the odometry thinks they are (metres off
        after a 20 degree drift). Only the current correction is known, so walls drawn under older drift
        stay where that drift put them; the specks are judged in the odometry frame, before the move."""
        c = self._correction()
        if c is None:
            return self._recent(self._own_obstacles(box), box)
        size = self.world.grid.size
        r0, r1, c0, c1 = box
        src = odom_box(box, c, self.world.grid.resolution, size)
        if src is None:
            return np.zeros((r1 - r0, c1 - c0), bool)
        own = self._recent(self._own_obstacles(src), src).astype(np.uint8)
        m = belief_to_odom_cells(c, self.world.grid.resolution, (r0, c0), (src[0], src[2]))
        moved = cv2.warpAffine(own, m, (c1 - c0, r1 - r0), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return moved.astype(bool)

    def _recent(self, obstacle: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
        """``obstacle`` (cells of ``box``) without the cells first seen more than ``union_memory`` decisions ago."""
        since = self._obstacle_since
        if since is None or self.cfg.union_memory <= 0:
            return obstacle
        r0, r1, c0, c1 = box
        return obstacle & (since[r0:r1, c0:c1] > self._decision - self.cfg.union_memory)

    def _stamp_obstacles(self, box: tuple[int, int, int, int] | None) -> tuple[int, int, int, int] | None:
        """Records the decision at which own obstacle cells (in ``box``, the map's change; None: anywhere) first
        appeared; returns the box of the cells it stamped (None: none). Obstacles are sticky, so a cell is
        stamped once."""
        since = self._obstacle_since
        if since is None:
            return None
        own = self.world.agent_map
        if box is None:
            new = own.obstacle & (since < 0)
            since[new] = self._decision
            return (0, since.shape[0], 0, since.shape[1]) if new.any() else None
        r0, r1, c0, c1 = box
        sub = since[r0:r1, c0:c1]
        new = (own.code[r0:r1, c0:c1] == OBSTACLE) & (sub < 0)
        found = true_box(new)
        if found is None:
            return None
        sub[new] = self._decision
        return r0 + found[0], r0 + found[1], c0 + found[2], c0 + found[3]

    def _own_obstacles(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """The classical map's obstacles in ``box`` without its specks (``planner.speck_cells``). Specks are
        judged on the box grown by ``speck_cells``: a component that small and inside the box lies wholly in the
        grown box, and one touching the grown box's edge is kept (it may be part of a wall outside), so a box
        gives the cells the whole map would."""
        own, size, n = self.world.agent_map, self.world.grid.size, self.cfg.planner.speck_cells
        r0, r1, c0, c1 = box
        if box == (0, size, 0, size):  # any map with an obstacle mask (a test's fake one too)
            return drop_specks(own.obstacle, n) if n > 1 else own.obstacle
        if n <= 1:
            return own.code[r0:r1, c0:c1] == OBSTACLE
        g = grow_box(box, n, size)
        grown = drop_specks(own.code[g[0]:g[1], g[2]:g[3]] == OBSTACLE, n,
                            edges=(g[0] > 0, g[1] < size, g[2] > 0, g[3] < size))
        return grown[r0 - g[0]:r1 - g[0], c0 - g[2]:c1 - g[2]]

    def _sync_planner(self, supplied: np.ndarray | None, need_explored: bool, full: bool) -> None:
        """Brings the planner's map up to date: in full at a decision's first step, later only inside the box
        where the agent's map and the collision marks changed (when the map reports it: ``take_dirty``; with
        unknown cells free the planner reads only the map's obstacles, so the box of its new ones,
        ``take_new_walls``: most steps see no new wall cell, and the speck filter then labels nothing)."""
        planner = self.planner
        assert planner is not None
        own = self.world.agent_map
        take = getattr(own, "take_dirty" if need_explored else "take_new_walls", None) if self.incremental_map else None
        box = take() if take is not None else None
        stamped = None
        if self._obstacle_since is not None:
            # the map reports every change in its dirty box; a map that cannot is compared in full
            if box is not None or take is None:
                stamped = self._stamp_obstacles(box)
        marks, self._marks_box = self._marks_box, None
        if full or take is None:
            planner.set_map(*self._masks(supplied, need_explored))
            return
        if supplied is not None and not self.cfg.union_own_obstacles:
            box = None  # the supplied map is fixed within a decision: only the collision marks can change it
        elif supplied is not None and self._obstacle_since is not None:
            # Within a decision the supplied map and the correction are fixed and the union reads only the own
            # map's obstacles, which are sticky: only the cells stamped just now can change it (the free and
            # explored cells of the map's dirty box cannot), so the rest of that box need not be redone.
            box = stamped
        n, size = self.cfg.planner.speck_cells, self.world.grid.size
        if box is not None and n > 1 and (supplied is None or self.cfg.union_own_obstacles):
            # new cells may join a speck just outside the box into a wall: redo the cells near it too
            box = grow_box(box, n, size)
        corr = self._correction() if supplied is not None and self.cfg.union_own_obstacles else None
        if box is not None and corr is not None:  # the own map's change, moved into the belief frame
            box = belief_box(box, corr, self.world.grid.resolution, size)
        if marks is not None:  # collision marks are drawn in the planner's (belief) frame already
            box = marks if box is None else (min(box[0], marks[0]), max(box[1], marks[1]),
                                             min(box[2], marks[2]), max(box[3], marks[3]))
        if box is None:
            return
        r0, r1, c0, c1 = box
        obstacle, explored = self._box_masks(supplied, need_explored, box)
        if self.collision_map is not None:
            obstacle = obstacle | self.collision_map[r0:r1, c0:c1]
        planner.update_map(r0, c0, obstacle, explored)

    def _on_collision(self) -> None:
        self._stuck += 1
        if not self.cfg.mark_collisions or self.collision_map is None:
            return
        # Mark a small disk just ahead of the robot: it bumped into something there.
        r, c = self.robot_rc()
        th = float(self.believed_pose()[2])
        ahead = self.planner.radius_cells + 1.0 if self.planner else 2.0
        rr, cc = int(round(r + ahead * math.sin(th))), int(round(c + ahead * math.cos(th)))
        k = disk(1.0).astype(bool)
        size = self.collision_map.shape[0]
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if k[dr + 1, dc + 1] and 0 <= rr + dr < size and 0 <= cc + dc < size:
                    self.collision_map[rr + dr, cc + dc] = True
                    self._collision_stamp[rr + dr, cc + dc] = self._decision
        box = (max(rr - 1, 0), min(rr + 2, size), max(cc - 1, 0), min(cc + 2, size))
        if box[0] < box[1] and box[2] < box[3]:
            m = self._marks_box
            self._marks_box = box if m is None else (min(m[0], box[0]), max(m[1], box[1]),
                                                     min(m[2], box[2]), max(m[3], box[3]))


def belief_to_odom_cells(c: PoseCorrection, res: float, dst_origin: tuple[int, int],
                         src_origin: tuple[int, int]) -> np.ndarray:
    """2x3 affine (OpenCV's inverse map) from belief-frame cell (col, row) - ``dst_origin`` (row, col) to the
    odometry-frame cell it shows - ``src_origin``: odometry = C^-1(belief), cell centres at (i + 0.5) * res."""
    inv = c.inverse()
    cs, sn = math.cos(inv.dtheta), math.sin(inv.dtheta)
    x, y = dst_origin[1] + 0.5, dst_origin[0] + 0.5  # the window's origin cell centre, in cells
    return np.array([[cs, -sn, cs * x - sn * y + inv.dx / res - 0.5 - src_origin[1]],
                     [sn, cs, sn * x + cs * y + inv.dy / res - 0.5 - src_origin[0]]])


def _moved_box(box: tuple[int, int, int, int], c: PoseCorrection, res: float,
               size: int) -> tuple[int, int, int, int] | None:
    """The cells (clipped to the grid, None if none) that ``box``'s corners moved by ``c`` span, grown by 2
    cells for the nearest-cell rounding (the half-cell centre offset under a rotation is < 0.71 cell)."""
    r0, r1, c0, c1 = box
    pts = np.array([c.apply((x * res, y * res, 0.0))[:2] / res for x in (c0, c1) for y in (r0, r1)])
    lo, hi = np.floor(pts.min(0)).astype(int) - 2, np.ceil(pts.max(0)).astype(int) + 2
    out = (max(int(lo[1]), 0), min(int(hi[1]), size), max(int(lo[0]), 0), min(int(hi[0]), size))
    return out if out[0] < out[1] and out[2] < out[3] else None


def odom_box(box: tuple[int, int, int, int], c: PoseCorrection, res: float,
             size: int) -> tuple[int, int, int, int] | None:
    """The odometry-frame cells that belief-frame ``box`` (r0, r1, c0, c1) shows under correction ``c``."""
    return _moved_box(box, c.inverse(), res, size)


def belief_box(box: tuple[int, int, int, int], c: PoseCorrection, res: float,
               size: int) -> tuple[int, int, int, int] | None:
    """The belief-frame cells that odometry-frame ``box`` moves to under correction ``c``."""
    return _moved_box(box, c, res, size)


def grow_box(box: tuple[int, int, int, int], n: int, size: int) -> tuple[int, int, int, int]:
    """``box`` (r0, r1, c0, c1) grown by ``n`` cells on every side, clipped to a ``size`` x ``size`` grid."""
    return max(box[0] - n, 0), min(box[1] + n, size), max(box[2] - n, 0), min(box[3] + n, size)


def drop_specks(obstacle: np.ndarray, min_cells: int,
                edges: tuple[bool, bool, bool, bool] = (False, False, False, False)) -> np.ndarray:
    """``obstacle`` without its 8-connected components of fewer than ``min_cells`` cells. A component touching
    an edge flagged in ``edges`` (top, bottom, left, right: the mask is a window of a larger map there) is kept.

    The labelling runs on the obstacles' bounding box only (a robot's map is mostly unknown: on a whole 24 m map
    the box is a few times smaller). No component crosses the box's edge, and one touches the mask's edge only
    where the box does, so the result is the same cell for cell."""
    box = true_box(obstacle)
    if box is None:
        return obstacle
    r0, r1, c0, c1 = box
    h, w = obstacle.shape
    sub = obstacle[r0:r1, c0:c1]
    n, labels, stats, _ = cv2.connectedComponentsWithStats(sub.astype(np.uint8), connectivity=8)
    if n <= 1:
        return obstacle
    left, top = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
    right, bottom = left + stats[1:, cv2.CC_STAT_WIDTH], top + stats[1:, cv2.CC_STAT_HEIGHT]
    sh, sw = sub.shape
    drop = stats[1:, cv2.CC_STAT_AREA] < min_cells
    at_edge = (r0 == 0, r1 == h, c0 == 0, c1 == w)  # the box's sides that are the mask's
    for flagged, edge, touches in zip(edges, at_edge, (top == 0, bottom == sh, left == 0, right == sw)):
        if flagged and edge:
            drop &= ~touches
    if not drop.any():
        return obstacle
    keep = np.ones(n, bool)
    keep[1:] = ~drop
    out = obstacle.copy()
    out[r0:r1, c0:c1] = keep[labels] & sub
    return out
