"""The agent's map grid, the agent's own occupancy map, and the plan -> map-grid resampling.

Map frame: ``size`` x ``size`` cells of ``resolution`` m, axis-aligned with the plan frame, translated so
that the robot's start position is the map centre: x = col * res, y = row * res (metres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from shared.world import kernels
from shared.world.raycast import RayTable

FREE, UNKNOWN, OBSTACLE = 0, 1, 2


@dataclass(frozen=True)
class MapGrid:
    size: int
    resolution: float

    def world_to_cell(self, xy) -> tuple:
        """(row, col) of map-frame metres ``xy`` (shape [..., 2]); not clipped to the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        c = np.floor(xy[..., 0] / self.resolution).astype(np.int64)
        r = np.floor(xy[..., 1] / self.resolution).astype(np.int64)
        return (int(r), int(c)) if r.ndim == 0 else (r, c)

    def cell_to_world(self, rc) -> np.ndarray:
        """Map-frame metres (x, y) of the centre of cell ``rc`` (shape [..., 2] as (row, col))."""
        rc = np.asarray(rc, dtype=np.float64)
        return np.stack([(rc[..., 1] + 0.5) * self.resolution, (rc[..., 0] + 0.5) * self.resolution], -1)

    def inside(self, r: int, c: int) -> bool:
        return 0 <= r < self.size and 0 <= c < self.size

    @property
    def centre_m(self) -> float:
        return self.size * self.resolution / 2


class AgentMap:
    """The robot's own occupancy map, built only from range readings placed at its odometry estimate.

    Internally one uint8 code per cell (0 free, 1 unknown, 2 obstacle) on a grid padded by ``pad`` cells so
    that rays never index outside it. Obstacles are sticky: a later free ray does not erase them.
    """

    def __init__(self, grid: MapGrid, pad: int):
        self.grid = grid
        self.pad = pad
        self.width = grid.size + 2 * pad
        self.code_padded = np.full((self.width, self.width), UNKNOWN, np.uint8)
        self.code_flat = self.code_padded.reshape(-1)
        self._dirty: list[int] | None = None  # [r0, r1, c0, c1] (map cells) holding every change since take_dirty
        # [r0, r1, c0, c1] (padded cells; empty while r1 <= r0) holding every new obstacle since take_new_walls
        self._walls = np.array([self.width, 0, self.width, 0], np.int64)

    def take_dirty(self) -> tuple[int, int, int, int] | None:
        """A box (r0, r1, c0, c1) of map cells that holds every cell changed since the last call (None: no
        change), for consumers that update their own copies incrementally (the planner)."""
        box, self._dirty = self._dirty, None
        if box is None:
            return None
        n = self.grid.size
        r0, r1, c0, c1 = max(box[0], 0), min(box[1], n), max(box[2], 0), min(box[3], n)
        return (r0, r1, c0, c1) if r0 < r1 and c0 < c1 else None

    def take_new_walls(self) -> tuple[int, int, int, int] | None:
        """A box (r0, r1, c0, c1) of map cells that holds every cell that became an obstacle since the last call
        (None: none). Obstacles are sticky and nothing else turns a cell into one, so a consumer that reads only
        the obstacles (the planner with unknown cells free) need look nowhere else."""
        w, p, n = self._walls, self.pad, self.grid.size
        r0, r1, c0, c1 = (int(v) for v in w)
        w[:] = (self.width, 0, self.width, 0)
        r0, r1, c0, c1 = max(r0 - p, 0), min(r1 - p, n), max(c0 - p, 0), min(c1 - p, n)
        return (r0, r1, c0, c1) if r0 < r1 and c0 < c1 else None

    def _wall_cells(self, flat: np.ndarray) -> None:
        """Widens the new-obstacle box by the padded flat indices ``flat`` (cells about to become obstacles)."""
        if flat.size:
            r, c = np.divmod(flat, self.width)
            w = self._walls
            w[0], w[1] = min(w[0], int(r.min())), max(w[1], int(r.max()) + 1)
            w[2], w[3] = min(w[2], int(c.min())), max(w[3], int(c.max()) + 1)

    def _touch(self, r0: int, r1: int, c0: int, c1: int) -> None:
        d = self._dirty
        if d is None:
            self._dirty = [r0, r1, c0, c1]
        else:
            d[0], d[1], d[2], d[3] = min(d[0], r0), max(d[1], r1), min(d[2], c0), max(d[3], c1)

    @property
    def code(self) -> np.ndarray:
        """uint8 [size, size] view: 0 free, 1 unknown, 2 obstacle."""
        p = self.pad
        return self.code_padded[p:-p, p:-p]

    @property
    def obstacle(self) -> np.ndarray:
        return self.code == OBSTACLE

    @property
    def explored(self) -> np.ndarray:
        return self.code != UNKNOWN

    def as_array(self) -> np.ndarray:
        """uint8 [2, size, size] {0, 1}: obstacle, explored (the same layout as the true map)."""
        code = self.code
        return np.stack([code == OBSTACLE, code != UNKNOWN]).astype(np.uint8)

    def place_readings(self, table: RayTable, prefix: np.ndarray, pose: np.ndarray, offset_bins: np.ndarray,
                       ranges: np.ndarray, hit: np.ndarray) -> None:
        """Places one scan's readings at map-frame ``pose``: free up to each range, obstacle at each hit.

        The walks start from the centre of the pose's cell; ``ranges`` are corrected for the offset. Free
        cells are those the ray leaves before the reading (a prefix of the walk; the margin absorbs float32
        rounding); the obstacle is the next walked cell. A beam that hit nothing also frees the cell it is
        in at the range (a cell's entry is its predecessor's exit; past a walk's end the extra index lands
        on padding, i.e. the robot's own cell). ``prefix`` is ``raycast.prefix_mask(table.length)``.
        """
        self.place_scans(table, prefix, [pose], offset_bins, ranges, hit)

    def place_scans(self, table: RayTable, prefix: np.ndarray, poses: list, offset_bins: np.ndarray,
                    ranges: np.ndarray, hit: np.ndarray) -> None:
        """:meth:`place_readings` for several scans at once (the scans of one step along its motion): scan
        ``j`` is at ``poses[j]`` with readings ``ranges/hit[j * n : (j + 1) * n]``, n = len(offset_bins).

        One pass gives the same map as placing the scans one after the other: a placement frees unknown
        cells and marks obstacles, obstacles are sticky, so the result does not depend on the order. With the
        compiled kernels (``kernels.active()``) each beam walks its cells once; below is the numpy path."""
        mres, n, w = self.grid.resolution, len(offset_bins), self.width
        bins, corr, base, keep = [], [], [], []
        for j, pose in enumerate(poses):
            ox, oy, oth = pose.tolist() if isinstance(pose, np.ndarray) else (float(v) for v in pose)
            c, r = math.floor(ox / mres), math.floor(oy / mres)
            if not self.grid.inside(r, c):
                continue  # the estimate left the map grid: nothing can be placed
            b = table.fan(oth, offset_bins)
            bins.append(b)
            corr.append(table.cs.take(b, axis=0) @ (ox - (c + 0.5) * mres, oy - (r + 0.5) * mres))
            base.append((r + self.pad) * w + c + self.pad)
            keep.append(j)
            reach = table.pad  # walks stay within this many cells of their origin
            self._touch(r - reach, r + reach + 1, c - reach, c + reach + 1)
        if not keep:
            return
        k = kernels.active()
        if k is not None:  # the same placement, compiled (shared/world/kernels.py)
            if len(keep) < len(poses):
                rows = (np.asarray(keep)[:, None] * n + np.arange(n)).reshape(-1)
                ranges, hit = ranges[rows], hit[rows]
            bins = bins[0] if len(bins) == 1 else np.concatenate(bins)
            thr = ranges + (corr[0] if len(corr) == 1 else np.concatenate(corr)) + 1e-5
            k.place(self.code_flat, table.flat(w, np.int32), table.exit, bins,
                    np.repeat(np.asarray(base, np.int64), n), thr, hit, w, self._walls)
            return
        if len(keep) == 1:
            bins, corr, j = bins[0], corr[0], keep[0]
            ranges, hit = ranges[j * n : (j + 1) * n], hit[j * n : (j + 1) * n]
        else:
            bins, corr = np.concatenate(bins), np.concatenate(corr)
            if len(keep) < len(poses):
                rows = (np.asarray(keep)[:, None] * n + np.arange(n)).reshape(-1)
                ranges, hit = ranges[rows], hit[rows]
        # argmax finds the first cell not left in time (every walk ends in inf-padded columns). The exits are
        # float32: comparing them with the float32 just below each float64 threshold gives the same answer as
        # comparing in float64, without converting the whole [n, L] block.
        thr = ranges + corr + 1e-5
        t32 = thr.astype(np.float32)
        t32 = np.where(t32 > thr, np.nextafter(t32, np.float32(-np.inf)), t32)
        n_free = (table.exit.take(bins, axis=0) > t32[:, None]).argmax(1)
        n_free += ~hit
        # int32 walks: half the bytes of the [n, L] gather; only the few thousand marked cells become indices.
        walks = table.flat(w, np.int32).take(bins, axis=0)
        walks += base[0] if len(base) == 1 else np.repeat(np.asarray(base, np.int32), n)[:, None]
        free = walks[prefix.take(n_free, axis=0)]
        ends = walks.reshape(-1).take((table.row_start(len(bins)) + n_free)[hit])
        self.mark(free, ends)

    def copy_cells(self, new: np.ndarray, wall_flat: np.ndarray, plan_width: int, shift: tuple) -> None:
        """Fast path of :meth:`place_readings` for exact odometry on a grid that coincides with the plan's.

        Placing the readings at an exact pose walks the very cells of the true scan, freeing those before
        each hit and marking the hit, so the map gains exactly the scan's newly seen cells (``new``, flat
        padded-plan indices), free or wall: the same result computed from the cells, not a ground-truth
        shortcut (the tests compare both paths). ``shift`` = (row, col) from padded plan to padded map.
        """
        r, c = np.divmod(new, plan_width)
        r += shift[0]
        c += shift[1]
        ok = (r >= 0) & (r < self.width) & (c >= 0) & (c < self.width)
        code = wall_flat.take(new).view(np.uint8) * np.uint8(OBSTACLE)
        idx = (r * self.width + c)[ok]
        self._wall_cells(idx[code[ok] == OBSTACLE])
        self.code_flat[idx] = code[ok]
        if ok.any():
            rr, cc = r[ok], c[ok]
            p = self.pad
            self._touch(int(rr.min()) - p, int(rr.max()) - p + 1, int(cc.min()) - p, int(cc.max()) - p + 1)

    def mark(self, free_idx: np.ndarray, obstacle_idx: np.ndarray) -> None:
        """Marks flat padded indices: free (unknown -> free; obstacles stay) then obstacles."""
        flat = self.code_flat
        # Item assignment, not ``put``: ~4x faster for intp indices; duplicate indices carry equal values.
        flat[free_idx] = flat.take(free_idx) & OBSTACLE  # 1 & 2 = 0, 0 & 2 = 0, 2 & 2 = 2
        self._wall_cells(obstacle_idx[flat.take(obstacle_idx) != OBSTACLE])
        flat[obstacle_idx] = OBSTACLE


def plan_to_map_affine(plan_res: float, map_res: float, origin_m: np.ndarray) -> np.ndarray:
    """2x3 affine taking map-cell pixel coordinates to plan pixel coordinates (cv2 centre convention).

    ``origin_m`` is the plan-frame position of the map frame's origin (start position - map centre).
    """
    s = map_res / plan_res
    ox, oy = origin_m / plan_res
    # map pixel u (centre at u) -> map metres (u + 0.5) * map_res -> plan pixel (x / plan_res - 0.5)
    return np.array([[s, 0.0, ox + 0.5 * s - 0.5], [0.0, s, oy + 0.5 * s - 0.5]])


def resample_to_map(plan_img: np.ndarray, affine: np.ndarray, size: int) -> np.ndarray:
    """Nearest-neighbour resampling of a plan-frame uint8 image onto the map grid (0 outside the plan)."""
    return cv2.warpAffine(plan_img, affine, (size, size), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def downscale(maps: np.ndarray, size: int) -> np.ndarray:
    """[2, S, S] {0,1} -> [2, size, size]: obstacle if any part is obstacle, explored if >= half is."""
    if maps.shape[-1] == size:
        return maps
    obst = cv2.resize(maps[0].astype(np.float32), (size, size), interpolation=cv2.INTER_AREA) > 0
    expl = cv2.resize(maps[1].astype(np.float32), (size, size), interpolation=cv2.INTER_AREA) >= 0.5
    return np.stack([obst, expl]).astype(np.uint8)
