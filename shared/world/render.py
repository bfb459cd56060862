"""First-person RGB and depth of the 2D world by column ray casting (Wolfenstein-style).

One ray per image column (perspective-spaced angles) walks the plan with a fine :class:`RayTable`; the
first wall gives the column's planar depth. Pixels whose floor/ceiling plane depth exceeds it show the
wall, coloured by the room of the last free cell before it, shaded by side and distance and striped per
room, so views of different rooms differ. Depth is min(plane depth, wall depth) per pixel.

    cam = Camera(CameraConfig(rgb=True, width=128, height=128))
    rgb, depth = cam.render(plan_cache, xy_plan_m, theta, plan_resolution)
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from shared.world.config import CameraConfig
from shared.world.raycast import RayTable, ray_table

NEAR = 96  # cells walked for every column before the far remainder (about 3.4 m at 0.05 m)
RENDER_BINS = 7200  # 0.05 degree per direction bin: finer than a column at 256 px over 90 degrees
FLOOR = np.array([112, 100, 88], np.float32)
CEILING = np.array([200, 200, 196], np.float32)


def _palette(n: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Fixed per-room wall colours and stripe periods (m); the last entry is for 'no room'."""
    rng = np.random.default_rng(1234)
    hsv = np.stack([rng.uniform(0, 1, n), rng.uniform(0.35, 0.8, n), rng.uniform(0.6, 0.95, n)], 1)
    h6 = hsv[:, 0] * 6
    k = np.floor(h6).astype(int) % 6
    f = h6 - np.floor(h6)
    v, s = hsv[:, 2], hsv[:, 1]
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    table = np.stack([np.stack(x, 1) for x in
                      ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q))])
    rgb = table[k, np.arange(n)] * 255
    rgb = np.vstack([rgb, [[150, 150, 150]]]).astype(np.float32)
    period = np.append(rng.uniform(0.15, 0.6, n), 1e9).astype(np.float32)
    return rgb, period


class Camera:
    def __init__(self, cfg: CameraConfig):
        self.cfg = cfg
        w, h = cfg.width, cfg.height
        self.focal = (w / 2) / math.tan(math.radians(cfg.hfov_deg) / 2)
        self.col_off = np.arctan((np.arange(w) + 0.5 - w / 2) / self.focal)  # left (negative) to right
        self.cos_off = np.cos(self.col_off).astype(np.float32)
        v = np.arange(h) + 0.5 - h / 2
        with np.errstate(divide="ignore"):
            plane = np.where(v > 0, self.focal * cfg.camera_height_m / v,
                             self.focal * (cfg.wall_height_m - cfg.camera_height_m) / -v)
        self.plane_depth = np.minimum(plane, np.inf).astype(np.float32)  # [H]
        # Floor/ceiling darken towards the horizon, a cheap depth cue.
        fade = np.clip(1.2 - 0.08 * np.minimum(self.plane_depth, cfg.max_depth_m), 0.3, 1.0)[:, None]
        bg = np.where((v > 0)[:, None], FLOOR, CEILING) * fade
        self.background = np.ascontiguousarray(np.broadcast_to(bg[:, None, :], (h, w, 3)).astype(np.uint8))
        self.palette, self.period = _palette()

    def table(self, resolution: float) -> RayTable:
        return ray_table(resolution, self.cfg.max_depth_m, RENDER_BINS)

    def render(self, pc, xy: np.ndarray, theta: float, res: float) -> tuple[np.ndarray, np.ndarray]:
        """(rgb uint8 [H, W, 3], depth float32 [H, W] metres) from plan-frame position ``xy``."""
        t = self.table(res)
        x, y = float(xy[0]), float(xy[1])
        c, r = int(x / res), int(y / res)
        base = (r + pc.pad) * pc.width + c + pc.pad
        bins = t.bins(theta + self.col_off)
        flat, grid = t.flat(pc.width, np.int32), pc.wall_padded.reshape(-1)
        # Most walls are near: walk the first NEAR cells of every column, the rest only where nothing was hit.
        near = min(NEAR, t.length)
        idx = base + flat[bins, :near]
        occ = grid[idx]
        first = occ.argmax(1)
        cols = np.arange(len(bins))
        hit = occ[cols, first]
        last_free = idx[cols, np.maximum(first - 1, 0)]
        far = np.flatnonzero(~hit)
        if far.size and near < t.length:
            idx_far = base + flat[bins[far], near - 1 :]
            occ_far = grid[idx_far]
            k = occ_far.argmax(1)
            hit[far] = occ_far[np.arange(far.size), k]
            first[far] = near - 1 + k
            last_free[far] = idx_far[np.arange(far.size), np.maximum(k - 1, 0)]
        dcos, dsin = t.cos[bins], t.sin[bins]
        ox, oy = x - (c + 0.5) * res, y - (r + 0.5) * res
        along = t.dist[bins, first] - (ox * dcos + oy * dsin)  # from the true position
        dist = np.where(hit, np.maximum(along, 1e-3), np.inf).astype(np.float32)
        perp = dist * self.cos_off
        cfg = self.cfg
        depth = np.minimum(self.plane_depth[:, None], perp[None, :])
        wall = self.plane_depth[:, None] > perp[None, :]
        room = pc.rooms_flat[last_free].astype(np.int64)
        room = np.where(room < 0, len(self.palette) - 1, room % (len(self.palette) - 1))
        side = t.side[bins, first]
        shade = np.where(side == 1, 0.78, 1.0) / (1.0 + 0.07 * np.minimum(dist, cfg.max_depth_m))
        if cfg.textures:
            seen = np.where(hit, dist, 0.0)  # columns without a wall draw no wall pixels
            hx, hy = x + seen * dcos, y + seen * dsin
            u = np.where(side == 0, hy, hx)
            shade = shade * (0.82 + 0.18 * (np.floor(u / self.period[room]) % 2))
        colour = np.clip(self.palette[room] * shade[:, None], 0, 255).astype(np.uint8)  # [W, 3]
        # cv2.copyTo is ~40x faster than np.where on a broadcast uint8 image.
        rgb = self.background.copy()
        cv2.copyTo(np.broadcast_to(colour[None], rgb.shape).copy(), wall.view(np.uint8), rgb)
        return rgb, np.minimum(depth, cfg.max_depth_m).astype(np.float32)
