"""Hand-made plans for the world-core tests."""

from __future__ import annotations

import numpy as np

from shared.world import FloorPlan


def box_plan(h: int = 60, w: int = 80, res: float = 0.05, name: str = "box") -> FloorPlan:
    """A rectangular room with one-pixel outer walls."""
    free = np.zeros((h, w), bool)
    free[1:-1, 1:-1] = True
    return FloorPlan(free=free, resolution=res, name=name)
