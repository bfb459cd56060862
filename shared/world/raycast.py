"""Precomputed grid ray traversals: a scan is one fancy-index gather plus an argmax.

For each of ``n_bins`` absolute directions, a :class:`RayTable` holds the cells an Amanatides-Woo walk
from a cell centre visits, in order, up to ``max_range``. Consecutive cells share an edge, so a walk is a
4-connected path and cannot cross any 8-connected wall, such as a one-pixel diagonal one. Rays start from
the centre of the robot's cell; :func:`cast` corrects ranges for the robot's offset inside that cell.

    table = ray_table(resolution=0.05, max_range=3.2)
    hits = cast(table, grid, width, base_index, off_x, off_y, bins)     # grid: padded bool occupancy
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

DEFAULT_BINS = 1440  # 0.25 degree: at 3.2 m a bin is 1.4 cm wide, well under a 5 cm cell


@dataclass(eq=False)
class RayTable:
    resolution: float
    max_range: float
    n_bins: int
    dr: np.ndarray  # int16 [n_bins, L] row offsets; padding = 0 (the origin cell, always free)
    dc: np.ndarray  # int16 [n_bins, L]
    dist: np.ndarray  # float32 [n_bins, L] metres from the origin cell centre to the cell entry; padding inf
    exit: np.ndarray  # float32 [n_bins, L] metres to where the ray leaves the cell; padding inf
    side: np.ndarray  # int8 [n_bins, L]: 0 entered across a vertical edge (x = const), 1 horizontal
    pad: int  # cells a walk can reach from its origin in any direction
    cos: np.ndarray = field(init=False)
    sin: np.ndarray = field(init=False)
    _flat: dict = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        a = np.arange(self.n_bins) * (2 * np.pi / self.n_bins)
        self.cos, self.sin = np.cos(a), np.sin(a)
        self.cs = np.stack([self.cos, self.sin], 1)
        self._starts: dict[int, np.ndarray] = {}

    def row_start(self, n: int) -> np.ndarray:
        """Flat offset of each row of an [n, L] array (cached)."""
        out = self._starts.get(n)
        if out is None:
            out = self._starts[n] = np.arange(n) * self.length
        return out

    @property
    def length(self) -> int:
        return self.dr.shape[1]

    def bins(self, angles: np.ndarray) -> np.ndarray:
        """Direction bins of ``angles`` (radians, any range)."""
        return np.rint(np.asarray(angles) * (self.n_bins / (2 * np.pi))).astype(np.int64) % self.n_bins

    def fan(self, heading: float, offset_bins: np.ndarray) -> np.ndarray:
        """Bins of a fan of beams: the heading's bin plus fixed per-beam offsets (error <= one bin)."""
        h = int(round(heading * (self.n_bins / (2 * np.pi))))
        return (offset_bins + h) % self.n_bins

    def flat(self, width: int, dtype: type = np.intp) -> np.ndarray:
        """[n_bins, L] flat offsets into a row-major array of ``width`` columns (cached per width).

        intp indexes fastest (numpy converts other index types first); big render tables use int32.
        """
        key = (width, np.dtype(dtype).str)
        out = self._flat.get(key)
        if out is None:
            if len(self._flat) >= 4:
                self._flat.pop(next(iter(self._flat)))
            out = self._flat[key] = (self.dr.astype(np.int64) * width + self.dc).astype(dtype)
        return out


@lru_cache(maxsize=16)
def ray_table(resolution: float, max_range: float, n_bins: int = DEFAULT_BINS) -> RayTable:
    """The table for walks of ``max_range`` metres on a grid of ``resolution`` m/cell (cached)."""
    r_cells = max_range / resolution
    length = int(math.ceil(r_cells * math.sqrt(2))) + 3
    a = np.arange(n_bins) * (2 * np.pi / n_bins)
    dx, dy = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tdx = np.where(np.abs(dx) > 1e-12, 1.0 / np.abs(dx), np.inf)
        tdy = np.where(np.abs(dy) > 1e-12, 1.0 / np.abs(dy), np.inf)
    sx, sy = np.where(dx >= 0, 1, -1), np.where(dy >= 0, 1, -1)
    tmx, tmy = 0.5 * tdx, 0.5 * tdy  # from the cell centre to the first vertical / horizontal edge
    ix = np.zeros(n_bins, np.int64)
    iy = np.zeros(n_bins, np.int64)
    t = np.zeros(n_bins)
    s = np.zeros(n_bins, np.int8)
    dr = np.zeros((n_bins, length), np.int16)
    dc = np.zeros((n_bins, length), np.int16)
    dist = np.full((n_bins, length), np.inf, np.float32)
    exit_ = np.full((n_bins, length), np.inf, np.float32)
    side = np.zeros((n_bins, length), np.int8)
    for k in range(length):
        # A cell belongs to the walk when the ray's midpoint through it is in range, so the seen area of
        # a full turn is the disc of the range (entry-in-range would add half a cell all round).
        t_out = np.minimum(tmx, tmy)
        inside = 0.5 * (t + t_out) <= r_cells
        dr[:, k] = np.where(inside, iy, 0)
        dc[:, k] = np.where(inside, ix, 0)
        dist[:, k] = np.where(inside, t * resolution, np.inf)
        exit_[:, k] = np.where(inside, t_out * resolution, np.inf)
        side[:, k] = s
        step_x = tmx <= tmy  # ties step x first; the next step then takes y: the path stays 4-connected
        t = np.where(step_x, tmx, tmy)
        ix = ix + np.where(step_x, sx, 0)
        iy = iy + np.where(step_x, 0, sy)
        tmx = np.where(step_x, tmx + tdx, tmx)
        tmy = np.where(step_x, tmy, tmy + tdy)
        s = np.where(step_x, 0, 1).astype(np.int8)
    pad = int(max(np.abs(dr).max(), np.abs(dc).max())) + 1
    return RayTable(resolution, max_range, n_bins, dr, dc, dist, exit_, side, pad)


@dataclass
class Cast:
    first: np.ndarray  # int64 [n] index of the first wall cell along each walk (L if none)
    hit: np.ndarray  # bool [n] that wall is within range (so it was seen)
    ranges: np.ndarray  # float64 [n] metres to the wall surface, max_range where nothing was hit
    idx: np.ndarray | None  # intp [n, L] flat indices of the walked cells (None: the compiled kernel walked them)

    def tail(self, n: int) -> Cast:
        """The last ``n`` rays (views)."""
        return Cast(self.first[-n:], self.hit[-n:], self.ranges[-n:], None if self.idx is None else self.idx[-n:])


def cast(table: RayTable, grid_flat: np.ndarray, width: int, base: int, off_x: float, off_y: float,
         bins: np.ndarray) -> Cast:
    """Casts rays ``bins`` from flat cell ``base`` of a padded occupancy grid (``width`` columns).

    (off_x, off_y) is the robot position minus its cell centre (metres), used to correct the ranges.
    (``take`` rather than fancy indexing: about 2-3x faster on these small arrays.)
    """
    return cast_rows(table, grid_flat, width, base, table.cs.take(bins, axis=0) @ (off_x, off_y), bins)


def cast_rows(table: RayTable, grid_flat: np.ndarray, width: int, base: int | np.ndarray, corr: np.ndarray,
              bins: np.ndarray) -> Cast:
    """:func:`cast` for rays of several origins at once: ``base`` is one flat origin cell or one per ray,
    ``corr`` the per-ray range correction (the origin's offset from its cell centre along the ray, metres)."""
    n, length = len(bins), table.length
    idx = table.flat(width).take(bins, axis=0)
    idx += base if np.ndim(base) == 0 else np.asarray(base)[:, None]
    occ = grid_flat.take(idx)
    first = occ.argmax(1)
    wall = occ.reshape(-1).take(table.row_start(n) + first)
    # The robot keeps >= its radius from walls, so corrected ranges stay positive.
    r = table.dist.take(bins * length + first) - corr
    hit = wall & (r <= table.max_range)  # a wall just past the range, seen from the true position, is unseen
    return Cast(np.where(wall, first, length), hit, np.where(hit, r, table.max_range), idx)


def prefix_mask(length: int) -> np.ndarray:
    """bool [length + 2, length]: row k is True on the first k cells (a gather beats a compare)."""
    return np.arange(length + 2)[:, None] > np.arange(length)[None, :]


def visible(c: Cast, prefix: np.ndarray) -> np.ndarray:
    """Flat indices of every cell each ray saw: the free cells before its first wall, and that wall if hit."""
    return c.idx[prefix.take(c.first + c.hit, axis=0)]
