"""Per-plan state that does not change between episodes: padded rasters, clearance, start cells."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shared.world.floorplan import FloorPlan, PlanError
from shared.world.geometry import clearance_m, free_components
from shared.world.robot import Body


@dataclass(eq=False)
class PlanCache:
    """Everything about a plan that does not change between episodes (computed once, then reused)."""

    plan: FloorPlan
    pad: int
    width: int
    wall_padded: np.ndarray  # bool [H+2p, W+2p], outside the raster = wall
    wall_flat: np.ndarray  # the same, flat
    rooms_flat: np.ndarray  # int16 flat, padded
    free_labels: np.ndarray  # int32 [H, W] 4-connected free components (0 = wall)
    body: Body
    start_cells: np.ndarray  # flat (unpadded) indices where the robot may start
    _explorable: dict = field(default_factory=dict)

    def explorable(self, x: float, y: float) -> tuple[np.ndarray, int]:
        """(padded bool mask, cell count) of the free component that holds plan-frame (x, y)."""
        res = self.plan.resolution
        label = int(self.free_labels[int(y / res), int(x / res)])
        if label not in self._explorable:
            mask = self.free_labels == label
            self._explorable[label] = (np.pad(mask, self.pad), int(mask.sum()))
        return self._explorable[label]


def plan_cache(plan: FloorPlan, pad: int, radius: float) -> PlanCache:
    """Rasters padded by ``pad`` wall cells so rays never leave them; starts in the largest navigable part."""
    clear = clearance_m(plan.free, plan.resolution)
    nav = clear >= radius
    n, labels = free_components(nav)
    if n == 0:
        raise PlanError(f"{plan.name}: no free space wide enough for a robot of radius {radius} m")
    biggest = 1 + int(np.argmax(np.bincount(labels.ravel())[1:]))
    start_cells = np.flatnonzero(labels == biggest)
    _, free_lab = free_components(plan.free)
    wall = np.pad(~plan.free, pad, constant_values=True)
    rooms = np.pad(plan.room_ids(), pad, constant_values=-1)
    return PlanCache(plan, pad, wall.shape[1], wall, wall.reshape(-1), rooms.reshape(-1), free_lab,
                     Body(clear, plan.resolution, radius), start_cells)
