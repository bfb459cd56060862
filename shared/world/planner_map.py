"""The FMM planner's map: the traversable mask kept up to date incrementally, and map-grid queries on it.

:class:`PlannerMap` is a mixin of :class:`shared.world.planner.FMMPlanner` (which sets its state in
``__init__``). ``set_map`` / ``update_map`` dilate only the area around cells that changed (the same result
as dilating the whole map) and record, for the replan rules, the cells that became blocked since the field
was computed (``_added``) and whether any became free (``_removed``); ``distance_from``, ``reachable`` and
``nearest_reachable`` answer on the map grid with the robot's own cell cleared.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from shared.world.fields import Cell, dilate, disk, geodesic_distance, true_box
from shared.world.planner_config import PlannerConfig, PlannerStats


class PlannerMap:
    """The traversable map of an FMMPlanner (``self.traversable``: bool [S,S], obstacles dilated by the
    robot's radius) and the queries on it."""

    cfg: PlannerConfig
    stats: PlannerStats
    radius_cells: float
    traversable: np.ndarray | None
    _blocked: np.ndarray | None  # the blocked mask the traversable map was dilated from
    _added: np.ndarray | None  # cells that became blocked since the field was computed
    _removed: bool
    _field: np.ndarray | None

    def set_map(self, obstacle: np.ndarray, explored: np.ndarray | None = None) -> None:
        """Sets the occupancy (bool [S,S]; explored only matters when unknown is not free).

        Only the area around cells that changed since the last call is dilated again (the same result as
        dilating the whole map; ``self.traversable`` is updated in place)."""
        blocked = self._blocked_of(obstacle, explored)
        if self._blocked is None or self.traversable is None or self._blocked.shape != blocked.shape:
            self._blocked = blocked.copy()
            self.traversable = ~dilate(blocked, self.radius_cells)
            self._field, self._added, self._removed = None, None, False
            return
        self._update(blocked, 0, 0)

    def update_map(self, r0: int, c0: int, obstacle: np.ndarray, explored: np.ndarray | None = None) -> None:
        """Like :meth:`set_map` for a window: cells [r0 : r0 + h, c0 : c0 + w] are now ``obstacle``
        (``explored``), all others are as at the previous call (the caller knows where its map changed)."""
        if self._blocked is None:
            raise RuntimeError("FMMPlanner: call set_map() before update_map()")
        self._update(self._blocked_of(obstacle, explored), r0, c0)

    def _blocked_of(self, obstacle: np.ndarray, explored: np.ndarray | None) -> np.ndarray:
        blocked = np.asarray(obstacle, dtype=bool)
        if not self.cfg.unknown_free:
            if explored is None:
                raise ValueError("planner: explored mask needed when unknown_free is False")
            blocked = blocked | ~np.asarray(explored, dtype=bool)
        return blocked

    def _update(self, blocked: np.ndarray, y0: int, x0: int) -> None:
        prev, trav = self._blocked, self.traversable
        assert prev is not None and trav is not None
        region = prev[y0 : y0 + blocked.shape[0], x0 : x0 + blocked.shape[1]]
        changed = true_box(blocked != region)
        if changed is None:
            return
        region[...] = blocked  # prev is now the whole new map
        h, w = prev.shape
        k = int(math.ceil(self.radius_cells - 1e-9))  # the dilation kernel's reach
        r0, r1 = max(0, y0 + changed[0] - k), min(h, y0 + changed[1] + k)  # cells whose dilation can change
        c0, c1 = max(0, x0 + changed[2] - k), min(w, x0 + changed[3] + k)
        a0, a1, b0, b1 = max(0, r0 - k), min(h, r1 + k), max(0, c0 - k), min(w, c1 + k)  # what they read
        new = ~dilate(prev[a0:a1, b0:b1], self.radius_cells)[r0 - a0 : r1 - a0, c0 - b0 : c1 - b0]
        old = trav[r0:r1, c0:c1]
        if self._added is not None:
            self._added[r0:r1, c0:c1] |= old & ~new
        self._removed = self._removed or bool((new & ~old).any())
        old[...] = new

    def distance_from(self, source: Cell, max_distance: float | None = None) -> np.ndarray:
        """Full-map geodesic distance from ``source`` (cells; inf unreachable or beyond ``max_distance``),
        with the start area cleared. Always on the map grid (callers pick cells from it)."""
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
