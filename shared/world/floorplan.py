"""The floor plan: a boolean free-space raster with a scale, a name and optional room ids.

Plan frame: pixel (row, col); x = col * resolution (metres, rightwards), y = row * resolution
(metres, downwards in the image). Everything outside the raster counts as wall.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class PlanError(ValueError):
    """A floor-plan file or array is malformed; the message names the file and the problem."""


@dataclass(frozen=True, eq=False)
class FloorPlan:
    """One house. ``free`` is True on walkable floor; ``rooms`` holds a room id per pixel (-1 = none)."""

    free: np.ndarray
    resolution: float
    name: str
    rooms: np.ndarray | None = None

    def __post_init__(self) -> None:
        free = np.asarray(self.free)
        if free.ndim != 2 or free.dtype != np.bool_:
            raise PlanError(f"{self.name}: free must be a 2-D bool array, got {free.dtype}{free.shape}")
        if not free.any():
            raise PlanError(f"{self.name}: the plan has no free space")
        if not (self.resolution > 0):
            raise PlanError(f"{self.name}: resolution must be > 0 m/px, got {self.resolution}")
        if self.rooms is not None:
            rooms = np.asarray(self.rooms)
            if rooms.shape != free.shape:
                raise PlanError(f"{self.name}: rooms shape {rooms.shape} != free shape {free.shape}")
            object.__setattr__(self, "rooms", rooms.astype(np.int16, copy=False))
        object.__setattr__(self, "free", np.ascontiguousarray(free))

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    @property
    def extent_m(self) -> tuple[float, float]:
        """(width, height) in metres."""
        h, w = self.free.shape
        return w * self.resolution, h * self.resolution

    @property
    def free_m2(self) -> float:
        return float(self.free.sum()) * self.resolution**2

    def room_ids(self) -> np.ndarray:
        """Room ids, or -1 everywhere when the plan carries none."""
        if self.rooms is None:
            return np.full(self.free.shape, -1, np.int16)
        return self.rooms
