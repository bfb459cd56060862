"""Layout statistics of one floor plan, measured on its free-space raster alone (no room ids, no generator).

    stats = plan_stats(plan.free, plan.resolution)
    stats["rooms"], stats["room_m2"], stats["door_m"], stats["corridor_frac"], ...

The same measurement runs on real occupancy images and on procedural houses, so the two can be compared
(``benchmarks/houses.py``). Everything is measured on the explorable space: the largest 4-connected free
component (the world scores coverage on the free component of the start).

- Rooms: distance-transform segmentation (Bormann et al. 2016, "Room segmentation: survey, implementation,
  and analysis"): the free space is cut at clearance thresholds from 0.3 to 3 m; the threshold that
  leaves the most separate cores of at least ``MIN_CORE_M2`` gives the room seeds, and every free pixel
  joins the seed it reaches first through free space (4-connected, so diagonal 1-px walls do not leak).
- Openings (door widths): for each pair of touching rooms, the widest disc that fits through their shared
  boundary (2 x the largest clearance on it, minus one pixel).
- Local width: the diameter of the largest disc inside the free space that covers a pixel (local
  thickness); corridors are connected narrow regions (width <= ``CORRIDOR_MAX_M``) at least
  ``CORRIDOR_ASPECT`` times as long as they are wide and ``CORRIDOR_MIN_LEN_M`` long.
- Wall thickness: runs of wall pixels between two free pixels along rows and columns; a wall pixel's
  thickness is its shorter run, interior walls are runs up to 1 m.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

MIN_CORE_M2 = 0.2
THRESHOLDS_M = np.concatenate([np.arange(0.3, 1.0, 0.05), np.arange(1.0, 3.0001, 0.1)])
CORRIDOR_MAX_M = 1.8
CORRIDOR_ASPECT = 3.0
CORRIDOR_MIN_LEN_M = 2.0
WALL_MAX_M = 1.0
ROBOT_RADIUS_M = 0.18
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def explorable(free: np.ndarray) -> np.ndarray:
    """The largest 4-connected free component."""
    n, labels, st, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=4)
    if n <= 1:
        raise ValueError("plan_stats: the plan has no free space")
    return labels == 1 + int(np.argmax(st[1:, cv2.CC_STAT_AREA]))


def clearance_px(free: np.ndarray) -> np.ndarray:
    """Distance (px) from each free pixel centre to the nearest wall pixel centre (outside = wall)."""
    padded = np.pad(free.astype(np.uint8), 1)
    return cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]


def local_width_px(dt: np.ndarray) -> np.ndarray:
    """Per free pixel, 2r - 1 for the largest r (px) whose disc of clearance r covers it (0 on walls).

    A pixel is covered at level r iff it lies within r of a pixel with clearance >= r: one distance
    transform per level, whatever r is.
    """
    width = np.zeros(dt.shape, np.float32)
    r = int(dt.max())
    while r >= 1:
        centres = dt >= r
        reach = cv2.distanceTransform((~centres).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        width[(reach < r) & (width == 0) & (dt > 0)] = 2 * r - 1
        r -= max(1, r // 16)  # every pixel up to 0.8 m radius (at 0.05 m), then within 6 %
    return width


def segment_rooms(free: np.ndarray, dt: np.ndarray, res: float) -> np.ndarray:
    """Room labels 1..n on ``free`` (0 elsewhere); see the module docstring."""
    min_core = MIN_CORE_M2 / res**2
    best_count, best = 0, None
    for t in THRESHOLDS_M / res:
        core = (dt >= t).astype(np.uint8)
        if not core.any():
            break
        n, lab, st, _ = cv2.connectedComponentsWithStats(core, connectivity=4)
        keep = np.nonzero(st[1:, cv2.CC_STAT_AREA] >= min_core)[0] + 1
        if len(keep) > best_count:  # ties keep the lowest threshold: the largest cores
            best_count, best = len(keep), (lab, keep)
    if best is None:  # nothing wider than 0.6 m: one room
        return free.astype(np.int32)
    lab, keep = best
    remap = np.zeros(lab.max() + 1, np.float32)
    remap[keep] = np.arange(1, len(keep) + 1)
    labels = remap[lab]
    # Multi-source breadth-first growth through free space (4-connected).
    while True:
        grown = cv2.dilate(labels, _CROSS)
        new = free & (labels == 0) & (grown > 0)
        if not new.any():
            break
        labels[new] = grown[new]
    return labels.astype(np.int32)


def openings_px(labels: np.ndarray, dt: np.ndarray) -> dict[tuple[int, int], float]:
    """Widest disc (px, 2r - 1) through the shared boundary of each pair of 4-adjacent rooms."""
    out: dict[tuple[int, int], float] = {}
    for a, b, da, db in (
        (labels[:, :-1], labels[:, 1:], dt[:, :-1], dt[:, 1:]),
        (labels[:-1, :], labels[1:, :], dt[:-1, :], dt[1:, :]),
    ):
        m = (a > 0) & (b > 0) & (a != b)
        lo, hi = np.minimum(a[m], b[m]), np.maximum(a[m], b[m])
        r = np.maximum(da[m], db[m])
        for key, val in zip(zip(lo.tolist(), hi.tolist()), r.tolist()):
            out[key] = max(out.get(key, 0.0), val)
    return {k: 2 * v - 1 for k, v in out.items()}


def wall_thickness_px(free: np.ndarray) -> np.ndarray:
    """Per wall pixel, the shorter run of wall through it (rows or columns) between two free pixels."""

    def runs(f: np.ndarray) -> np.ndarray:
        n = f.shape[1]
        idx = np.broadcast_to(np.arange(n), f.shape)
        prev = np.maximum.accumulate(np.where(f, idx, -1), axis=1)
        nxt = np.minimum.accumulate(np.where(f, idx, n)[:, ::-1], axis=1)[:, ::-1]
        bounded = (prev >= 0) & (nxt < n) & ~f
        return np.where(bounded, nxt - prev - 1, np.inf)

    return np.minimum(runs(free), runs(free.T).T)


def plan_stats(free: np.ndarray, res: float, robot_radius_m: float = ROBOT_RADIUS_M) -> dict:
    """Scalar statistics of one plan (``*_m2``, ``*_m``, fractions) and per-item lists (``room_m2``, ...)."""
    free = np.asarray(free, bool)
    main = explorable(free)
    rows, cols = np.nonzero(main)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    main, sub_free = main[r0:r1, c0:c1], free[r0:r1, c0:c1]
    px2 = res * res
    dt = clearance_px(main)
    width = local_width_px(dt)
    labels = segment_rooms(main, dt, res)
    room_px = np.bincount(labels[main].ravel())[1:]
    room_px = room_px[room_px > 0]
    doors = openings_px(labels, dt)

    narrow = (main & (width * res <= CORRIDOR_MAX_M)).astype(np.uint8)
    n, lab, st, _ = cv2.connectedComponentsWithStats(narrow, connectivity=4)
    corridor_px, corridor_w = 0, []
    for k in range(1, n):
        area = st[k, cv2.CC_STAT_AREA] * px2
        w = float(width[lab == k].mean()) * res
        if area >= CORRIDOR_ASPECT * w * w and area / w >= CORRIDOR_MIN_LEN_M:
            corridor_px += st[k, cv2.CC_STAT_AREA]
            corridor_w.append(w)

    walls = wall_thickness_px(sub_free)
    walls = walls[walls * res <= WALL_MAX_M]
    nav = dt * res - res * math.sqrt(0.5) >= robot_radius_m
    reachable = 0.0
    if nav.any():
        _, nlab, nst, _ = cv2.connectedComponentsWithStats(nav.astype(np.uint8), connectivity=4)
        disc = nlab == 1 + int(np.argmax(nst[1:, cv2.CC_STAT_AREA]))
        sweep = cv2.distanceTransform((~disc).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        # A pixel counts when the disc reaches it or the corner it sits in (r * sqrt 2 from the disc's centre).
        reachable = float((main & (sweep * res <= robot_radius_m * math.sqrt(2) + res)).sum()) / main.sum()
    closed = cv2.morphologyEx(main.astype(np.uint8), cv2.MORPH_CLOSE,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * _px(0.2, res) + 1,) * 2))
    contours, _ = cv2.findContours(np.pad(closed, 1), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    perimeter = sum(cv2.arcLength(c, True) for c in contours) * res

    area = float(main.sum()) * px2
    h, w = (r1 - r0) * res, (c1 - c0) * res
    return {
        "free_m2": float(free.sum()) * px2,
        "explorable_m2": area,
        "reachable_frac": reachable,
        "bbox_long_m": max(h, w),
        "bbox_short_m": min(h, w),
        "aspect": max(h, w) / min(h, w),
        "fill": area / (h * w),
        "compactness": perimeter / (4 * math.sqrt(area)),
        "rooms": len(room_px),
        "room_median_m2": float(np.median(room_px)) * px2,
        "rooms_per_100m2": 100 * len(room_px) / area,
        "door_median_m": float(np.median(list(doors.values()))) * res if doors else math.nan,
        "corridor_frac": corridor_px / float(main.sum()),
        "width_median_m": float(np.median(width[main])) * res,
        "wall_median_m": float(np.median(walls)) * res if walls.size else math.nan,
        # per item
        "room_m2": (room_px * px2).tolist(),
        "door_m": [v * res for v in doors.values()],
        "corridor_width_m": corridor_w,
        "wall_m": (np.bincount(walls.astype(int)) if walls.size else np.zeros(0)).tolist(),
    }


def _px(m: float, res: float) -> int:
    return max(1, int(round(m / res)))
