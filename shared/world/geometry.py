"""Per-plan precomputations shared by the robot, the sensors and the metrics (computed once per plan)."""

from __future__ import annotations

import math

import cv2
import numpy as np


def clearance_m(free: np.ndarray, resolution: float) -> np.ndarray:
    """Conservative distance (m) from each cell centre to the nearest wall *square* (0 on walls).

    cv2 measures centre-to-centre distances; subtracting half a cell diagonal makes the value a lower
    bound on the distance to any point of a wall cell, so a disc that passes the check never overlaps a wall.
    """
    padded = np.pad(free.astype(np.uint8), 1)  # the outside of the raster is wall
    dt = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    return np.maximum(dt * resolution - resolution * math.sqrt(0.5), 0.0).astype(np.float32) * free


def free_components(free: np.ndarray) -> tuple[int, np.ndarray]:
    """4-connected components of free space (4-connectivity: diagonal gaps in walls do not connect)."""
    n, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
    return n - 1, labels


def navigable(free: np.ndarray, resolution: float, radius: float) -> np.ndarray:
    """Cells where a robot of ``radius`` metres can stand."""
    return clearance_m(free, resolution) >= radius
