"""The egocentric scan patch: what the current range scan alone shows, in the robot frame.

No pose and no memory are involved: each beam frees the patch cells it crosses before its reading and
marks the cell of its hit as an obstacle; every other cell is unknown. The patch is heading-up with the
robot at the centre of its bottom edge (row ``rows - 1`` is just ahead of the robot, column ``cols / 2``
is straight ahead, columns grow to the robot's right)::

    patcher = scan_patcher(ScanPatchConfig(enabled=True), offsets, max_range_m=3.2)
    code = patcher.patch(ranges, hit)          # uint8 [rows, cols]: 0 free, 1 unknown, 2 obstacle

The beams are fixed in the robot frame, so each beam's ordered patch cells and the distance at which it
leaves each one are computed once (``scan_patcher`` caches them per beam fan); a scan then costs one
comparison per (beam, cell) and two scatters.

Patch cell (i, j) covers forward distances [(rows - 1 - i) r, (rows - i) r] and rightward distances
[(j - cols / 2) r, (j + 1 - cols / 2) r] for the cell size r (``ScanPatchConfig.resolution_m``).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from shared.world.config import ScanPatchConfig
from shared.world.maps import FREE, OBSTACLE, UNKNOWN


class ScanPatcher:
    """Per-beam cell walks through the patch (see the module docstring)."""

    def __init__(self, cfg: ScanPatchConfig, offsets: np.ndarray, max_range_m: float, samples_per_cell: int = 16):
        self.cfg = cfg
        self.offsets = np.asarray(offsets, np.float64)
        rows, cols, res = cfg.rows, cfg.cols, cfg.resolution_m
        self.dump = rows * cols  # index of the scratch cell past the patch
        step = res / samples_per_cell
        d = (np.arange(int(math.ceil((max_range_m + 2 * res) / step))) + 0.5) * step  # sample distances
        fwd = np.cos(self.offsets)[:, None] * d[None, :]
        right = np.sin(self.offsets)[:, None] * d[None, :]  # offsets grow towards +theta: the robot's right
        i = rows - 1 - np.floor(fwd / res).astype(np.int64)
        j = np.floor(right / res + cols / 2).astype(np.int64)
        inside = (i >= 0) & (i < rows) & (j >= 0) & (j < cols) & (fwd >= 0)
        flat = np.where(inside, i * cols + j, -1)
        walks, exits = [], []
        for b in range(len(self.offsets)):
            cells, far = [], []
            for k in range(flat.shape[1]):
                c = int(flat[b, k])
                if c < 0:
                    if cells:  # left the patch: the walk ends (it cannot come back into a convex patch)
                        break
                    continue
                if cells and cells[-1] == c:
                    far[-1] = d[k] + 0.5 * step
                else:
                    cells.append(c)
                    far.append(d[k] + 0.5 * step)
            walks.append(cells)
            exits.append(far)
        length = max(1, max(len(w) for w in walks))
        self.idx = np.full((len(walks), length + 1), self.dump, np.intp)  # +1: the cell after the last
        self.exit = np.full((len(walks), length), np.inf)
        for b, (cells, far) in enumerate(zip(walks, exits)):
            self.idx[b, : len(cells)] = cells
            self.exit[b, : len(far)] = far
        self._cols = np.arange(length + 1)

    def patch(self, ranges: np.ndarray, hit: np.ndarray) -> np.ndarray:
        """uint8 [rows, cols] codes (shared.world.maps FREE / UNKNOWN / OBSTACLE) of one scan."""
        r = np.asarray(ranges, np.float64)
        h = np.asarray(hit, bool)
        if r.shape != (len(self.offsets),) or h.shape != r.shape:
            raise ValueError(f"scan patch: expected {len(self.offsets)} ranges and hits, got {r.shape}, {h.shape}")
        n_free = (self.exit <= r[:, None] + 1e-6).sum(1)  # cells each beam leaves before its reading
        free = self._cols[None, :] < n_free[:, None]
        free |= (self._cols[None, :] == n_free[:, None]) & ~h[:, None]  # a miss also frees its last cell
        code = np.full(self.dump + 1, UNKNOWN, np.uint8)
        code[self.idx[free]] = FREE
        code[self.idx[h, n_free[h]]] = OBSTACLE  # obstacles win over free rays of other beams
        return code[: self.dump].reshape(self.cfg.rows, self.cfg.cols)


@functools.lru_cache(maxsize=16)
def _cached(cfg: ScanPatchConfig, offsets: bytes, max_range_m: float) -> ScanPatcher:
    return ScanPatcher(cfg, np.frombuffer(offsets, np.float64), max_range_m)


def scan_patcher(cfg: ScanPatchConfig, offsets: np.ndarray, max_range_m: float) -> ScanPatcher:
    """The (cached) patcher of one beam fan: ``offsets`` are the beams' angles from the heading (radians)."""
    return _cached(cfg, np.ascontiguousarray(offsets, np.float64).tobytes(), float(max_range_m))


def patch_channels(code: np.ndarray) -> np.ndarray:
    """uint8 codes [..., rows, cols] -> float32 [..., 2, rows, cols] (obstacle, explored) in {0, 1}."""
    code = np.asarray(code)
    return np.stack([code == OBSTACLE, code != UNKNOWN], -3).astype(np.float32)


__all__ = ["FREE", "OBSTACLE", "UNKNOWN", "ScanPatcher", "patch_channels", "scan_patcher"]
