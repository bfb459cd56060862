"""Seeded procedural multi-room houses: BSP rooms, corridors, doors on a spanning tree, optional clutter.

    plan = generate_house(seed=7)                    # same seed -> same house
    plan = generate_house(seed=7, cfg=HouseConfig(min_extent_m=40, max_extent_m=40))
    plan = generate_house(seed=7, cfg=HOUSE_STYLES["real"])    # statistics fitted to real plans

Every room is reachable: doors are cut along a random spanning tree of the room adjacency graph (plus a
few extra loops), and clutter that would cut off any navigable space is removed again.

Styles (``HOUSE_STYLES``, ``procedural:train?style=NAME`` in a plan source): ``classic`` is the original
generator (``HouseConfig()``; its houses are unchanged). ``real`` draws house sizes from a log-normal,
fewer and larger rooms, open walls between some rooms, several cut-out outline rooms, rarer and varied
corridors, 2-3 px walls and no clutter, fitted to the layout statistics of 30 real HouseExpo plans
(``python -m benchmarks.houses``; docs/world.md has the tables). Every option that ``real`` uses is a
plain ``HouseConfig`` field whose default keeps the classic behaviour (and its random draws).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.config import ConfigError, field_doc
from shared.world.floorplan import FloorPlan
from shared.world.geometry import free_components, navigable


@dataclass(frozen=True)
class HouseConfig:
    min_extent_m: float = field_doc(8.0, "Smallest house side (m).")
    max_extent_m: float = field_doc(20.0, "Largest house side (m).")
    min_room_m: float = field_doc(2.6, "Smallest room side (m); BSP never splits below it.")
    max_room_m: float = field_doc(6.0, "Rooms longer than this are always split.")
    corridor_prob: float = field_doc(0.35, "Chance that a split inserts a corridor strip.")
    corridor_m: float = field_doc(1.3, "Corridor width (m).")
    wall_m: float = field_doc(0.1, "Interior and exterior wall thickness (m).")
    door_min_m: float = field_doc(0.8, "Narrowest door (m).")
    door_max_m: float = field_doc(1.1, "Widest door (m).")
    extra_door_prob: float = field_doc(0.25, "Chance of a door on an adjacency outside the spanning tree.")
    clutter_max: int = field_doc(3, "Most clutter boxes per room (0 = no clutter).")
    cut_corner_prob: float = field_doc(0.4, "Chance to drop a corner room, giving an L-shaped outline.")
    robot_radius_m: float = field_doc(0.18, "Clutter may not cut the space navigable at this radius.")
    area_median_m2: float = field_doc(
        0.0, "Median outer area (m2) of a log-normal house size; 0 = each side uniform in the extent range. "
        "Either way sides are clipped to [min_extent_m, max_extent_m].")
    area_sigma: float = field_doc(0.7, "Log-std of the house area (with area_median_m2 > 0).")
    aspect_sigma: float = field_doc(0.5, "Log-std of the long/short side ratio (with area_median_m2 > 0).")
    leaf_prob: float = field_doc(0.3, "Chance that a BSP cell no longer than max_room_m stays one room.")
    corridor_max_m: float = field_doc(
        0.0, "Widest corridor (m): each corridor's width uniform in [corridor_m, this]; 0 = all corridor_m.")
    wall_max_m: float = field_doc(
        0.0, "Thickest wall (m): one thickness per house, whole pixels in [wall_m, this]; 0 = all wall_m.")
    open_prob: float = field_doc(
        0.0, "Chance that a connection between two rooms is an open wall (open_min_frac-1 of the shared "
        "wall removed) instead of a door.")
    open_min_frac: float = field_doc(0.5, "Smallest share of the shared wall an open wall removes.")
    cut_rooms_max: int = field_doc(
        1, "Most cuts out of the outline, each with chance cut_corner_prob: a corner room, then corner "
        "blocks of rooms (the rest stays connected and covers half the outer rectangle).")
    cut_min_rooms: int = field_doc(4, "Houses of fewer BSP rooms keep their rectangular outline.")

    def __post_init__(self) -> None:
        if not 0 < self.min_extent_m <= self.max_extent_m:
            raise ConfigError(
                f"min_extent_m/max_extent_m: need 0 < {self.min_extent_m} <= {self.max_extent_m}"
            )
        if self.clutter_max < 0:
            raise ConfigError(f"clutter_max: must be >= 0, got {self.clutter_max}")
        if not 0 < self.door_min_m <= self.door_max_m:
            raise ConfigError(f"door_min_m/door_max_m: need 0 < {self.door_min_m} <= {self.door_max_m}")
        if self.area_median_m2 < 0 or self.area_sigma < 0 or self.aspect_sigma < 0:
            raise ConfigError("area_median_m2/area_sigma/aspect_sigma: must be >= 0")
        for name in ("leaf_prob", "corridor_prob", "extra_door_prob", "cut_corner_prob", "open_prob",
                     "open_min_frac"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"{name}: must be in [0, 1], got {getattr(self, name)}")
        if self.corridor_max_m and self.corridor_max_m < self.corridor_m:
            raise ConfigError(f"corridor_max_m: {self.corridor_max_m} < corridor_m {self.corridor_m}")
        if self.wall_max_m and self.wall_max_m < self.wall_m:
            raise ConfigError(f"wall_max_m: {self.wall_max_m} < wall_m {self.wall_m}")
        if self.min_room_m < self.door_max_m + 2 * max(self.wall_m, self.wall_max_m) + 0.4:
            raise ConfigError(f"min_room_m: {self.min_room_m} is too small for doors of {self.door_max_m} m "
                              f"in walls of {max(self.wall_m, self.wall_max_m)} m")
        if self.cut_rooms_max < 0:
            raise ConfigError(f"cut_rooms_max: must be >= 0, got {self.cut_rooms_max}")
        if self.cut_min_rooms < 2:
            raise ConfigError(f"cut_min_rooms: must be >= 2 (a house keeps a room), got {self.cut_min_rooms}")


# Named generator settings (``procedural:<split>?style=NAME``). ``real`` was fitted, on procedural:train
# houses only, to summary statistics of the 30 real plans in ../shared/data/floorplans (room areas and
# count, door and corridor widths, corridor share, free area, outline fill, aspect, wall thickness); see
# docs/world.md "House styles" for the fit and the distances before and after.
HOUSE_STYLES: dict[str, HouseConfig] = {
    "classic": HouseConfig(),
    "real": HouseConfig(
        min_extent_m=3.5, max_extent_m=24.0, area_median_m2=130.0, area_sigma=0.7, aspect_sigma=0.4,
        min_room_m=2.0, max_room_m=8.0, leaf_prob=0.4,
        corridor_prob=0.12, corridor_m=1.2, corridor_max_m=1.65,
        wall_m=0.1, wall_max_m=0.15, door_min_m=0.75, door_max_m=1.1, extra_door_prob=0.15,
        clutter_max=0, cut_corner_prob=0.9, cut_rooms_max=5, cut_min_rooms=3, open_prob=0.5, open_min_frac=0.5,
    ),
}


def _split(rect, rng, cfg, out, res):
    """Recursive BSP over pixel-edge rectangles (x0, y0, x1, y1); appends (rect, is_corridor) leaves."""
    x0, y0, x1, y1 = rect
    w, h = (x1 - x0) * res, (y1 - y0) * res
    # Feasibility in whole pixels, as the cuts below are drawn: rounding min_room_m and corridor_m to
    # pixels can make them longer than in metres (1/16 m: 2.6 m -> 42 px = 2.625 m), and a side long
    # enough in metres would then leave no valid cut (rng.integers: low >= high).
    mr = int(round(cfg.min_room_m / res))
    cw = int(round(cfg.corridor_m / res))
    if cfg.corridor_max_m > cfg.corridor_m:  # drawn only then, so classic houses keep their draws
        cw = int(rng.integers(cw, int(round(cfg.corridor_max_m / res)) + 1))
    can = [a for a, n in ((0, x1 - x0), (1, y1 - y0)) if n >= 2 * mr]
    if not can:
        out.append((rect, False))
        return
    axis = max(can, key=lambda a: (w, h)[a] + rng.uniform(0, 1.5))
    length = (w, h)[axis]
    if length <= cfg.max_room_m and rng.random() < cfg.leaf_prob:
        out.append((rect, False))
        return
    lo, hi = (x0, x1) if axis == 0 else (y0, y1)
    if hi - lo >= 2 * mr + cw and rng.random() < cfg.corridor_prob:
        a = int(rng.integers(lo + mr, hi - mr - cw + 1))
        parts = [(lo, a), (a, a + cw), (a + cw, hi)]
    else:
        a = int(rng.integers(lo + mr, hi - mr + 1))
        parts = [(lo, a), (a, hi)]
    for k, (p0, p1) in enumerate(parts):
        sub = (p0, y0, p1, y1) if axis == 0 else (x0, p0, x1, p1)
        if len(parts) == 3 and k == 1:
            out.append((sub, True))
        else:
            _split(sub, rng, cfg, out, res)


def _adjacencies(leaves, wt, min_overlap):
    """(i, j, axis, edge, lo, hi) for rooms sharing a wall segment long enough for a door."""
    edges = []
    for i, ((a0, b0, a1, b1), _) in enumerate(leaves):
        for j, ((c0, d0, c1, d1), _) in enumerate(leaves):
            if j <= i:
                continue
            if a1 == c0 or c1 == a0:  # vertical shared wall at x = edge
                edge, lo, hi = (a1 if a1 == c0 else a0), max(b0, d0) + wt, min(b1, d1)
                if hi - lo >= min_overlap:
                    edges.append((i, j, 0, edge, lo, hi))
            elif b1 == d0 or d1 == b0:
                edge, lo, hi = (b1 if b1 == d0 else b0), max(a0, c0) + wt, min(a1, c1)
                if hi - lo >= min_overlap:
                    edges.append((i, j, 1, edge, lo, hi))
    return edges


def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def generate_house(seed: int, cfg: HouseConfig | None = None, resolution: float = 0.05,
                   name: str | None = None) -> FloorPlan:
    """One house for ``seed``; deterministic given (seed, cfg, resolution). ``name`` defaults to procedural:<seed>."""
    cfg = cfg or HouseConfig()
    rng = np.random.default_rng([seed, 0x5EED])
    res = resolution
    wt = max(1, int(round(cfg.wall_m / res)))
    width, height = _outer_size(rng, cfg, res)
    if cfg.wall_max_m > cfg.wall_m:
        wt = int(rng.integers(wt, max(wt, int(round(cfg.wall_max_m / res))) + 1))
    leaves: list = []
    _split((0, 0, width, height), rng, cfg, leaves, res)
    dmin, dmax = int(round(cfg.door_min_m / res)), int(round(cfg.door_max_m / res))
    _cut_corners(leaves, rng, cfg, width, height, wt, dmax + 2 * wt)
    margin = 2
    free = np.zeros((height + wt + 2 * margin, width + wt + 2 * margin), bool)
    rooms = np.full(free.shape, -1, np.int16)
    off = margin + wt
    for k, ((x0, y0, x1, y1), _) in enumerate(leaves):
        free[off + y0 : margin + y1, off + x0 : margin + x1] = True
        rooms[off + y0 : margin + y1, off + x0 : margin + x1] = k

    edges = _adjacencies(leaves, wt, dmax + 2 * wt)
    order = rng.permutation(len(edges))
    parent = list(range(len(leaves)))
    doors = []
    for e in order:
        i, j, axis, edge, lo, hi = edges[e]
        ri, rj = _find(parent, i), _find(parent, j)
        if ri != rj or rng.random() < cfg.extra_door_prob:
            parent[ri] = rj
            dw = int(rng.integers(dmin, dmax + 1))
            if cfg.open_prob > 0 and rng.random() < cfg.open_prob:
                # An open wall: a share of the shared wall goes, up to the rooms' corners.
                dw = max(dmin, int(round(rng.uniform(cfg.open_min_frac, 1.0) * (hi - lo))))
                d0 = int(rng.integers(lo, hi - dw + 1))
                # No slot narrower than a door between the opening and a corner: open it up to there.
                d1 = d0 + dw
                d0, d1 = (lo if d0 - lo < dmin else d0), (hi if hi - d1 < dmin else d1)
                dw = d1 - d0
            else:
                d0 = int(rng.integers(lo + wt, max(lo + wt, hi - dw - wt) + 1))
            if axis == 0:
                sl = (slice(off + d0 - wt, off + d0 - wt + dw), slice(margin + edge, off + edge))
            else:
                sl = (slice(margin + edge, off + edge), slice(off + d0 - wt, off + d0 - wt + dw))
            free[sl] = True
            rooms[sl] = i
            doors.append(((sl[0].start + sl[0].stop) / 2, (sl[1].start + sl[1].stop) / 2))

    # Rooms that no door reaches (rare thin slivers) are walled off rather than left unreachable.
    n, labels = free_components(free)
    if n > 1:
        sizes = np.bincount(labels.ravel())[1:]
        keep = 1 + int(np.argmax(sizes))
        rooms[labels != keep] = -1
        free &= labels == keep

    if cfg.clutter_max > 0:
        _add_clutter(free, rooms, leaves, doors, rng, cfg, res, off, margin)
    return FloorPlan(free=free, resolution=res, name=name or f"procedural:{seed}", rooms=rooms)


def _outer_size(rng, cfg, res) -> tuple[int, int]:
    """House sides in pixels: uniform per side (classic) or a log-normal area with a log-normal aspect."""
    if cfg.area_median_m2 <= 0:
        width = int(round(rng.uniform(cfg.min_extent_m, cfg.max_extent_m) / res))
        height = int(round(rng.uniform(cfg.min_extent_m, cfg.max_extent_m) / res))
        return width, height
    area = cfg.area_median_m2 * math.exp(rng.normal(0.0, cfg.area_sigma))
    aspect = math.exp(abs(rng.normal(0.0, cfg.aspect_sigma)))
    sides = [math.sqrt(area * aspect), math.sqrt(area / aspect)]
    if rng.random() < 0.5:
        sides.reverse()
    w, h = (int(round(min(max(v, cfg.min_extent_m), cfg.max_extent_m) / res)) for v in sides)
    return w, h


def _cut_corners(leaves, rng, cfg, width, height, wt, min_overlap) -> None:
    """Cuts up to cut_rooms_max pieces out of the outline (L, T, U and stepped outlines): first one corner
    room, then the rooms whose centres lie in a random corner block of 20-60 % of each side. A cut that
    would disconnect the rest or leave less than half the outer rectangle is skipped."""
    cuts = 0
    while cuts < cfg.cut_rooms_max and len(leaves) >= cfg.cut_min_rooms and rng.random() < cfg.cut_corner_prob:
        cuts += 1
        if cuts == 1:  # the classic generator's single cut, as it was
            corners = [k for k, ((x0, y0, x1, y1), corridor) in enumerate(leaves)
                       if not corridor and (x0 == 0 or x1 == width) and (y0 == 0 or y1 == height)]
            if not corners:
                break
            leaves.pop(corners[int(rng.integers(len(corners)))])
            continue
        fx, fy = rng.uniform(0.2, 0.6, 2)
        right, bottom = rng.integers(2, size=2)
        bx = (width * (1 - fx), width) if right else (0, width * fx)
        by = (height * (1 - fy), height) if bottom else (0, height * fy)
        rest = [leaf for leaf in leaves
                if not (bx[0] <= (leaf[0][0] + leaf[0][2]) / 2 <= bx[1]
                        and by[0] <= (leaf[0][1] + leaf[0][3]) / 2 <= by[1])]
        if (0 < len(leaves) - len(rest) < len(leaves) and _connected(rest, wt, min_overlap)
                and sum(_area(rect) for rect, _ in rest) >= 0.5 * width * height):
            leaves[:] = rest


def _area(rect) -> int:
    x0, y0, x1, y1 = rect
    return (x1 - x0) * (y1 - y0)


def _connected(leaves, wt, min_overlap) -> bool:
    parent = list(range(len(leaves)))
    for i, j, *_ in _adjacencies(leaves, wt, min_overlap):
        parent[_find(parent, i)] = _find(parent, j)
    return len({_find(parent, i) for i in range(len(leaves))}) == 1


def _add_clutter(free, rooms, leaves, doors, rng, cfg, res, off, margin):
    """Boxes against room walls, away from doors; undone if they disconnect the navigable space."""
    before = free.copy(), rooms.copy()
    doors_a = np.array(doors, float).reshape(-1, 2)
    keep_out = (1.2 / res) ** 2
    for (x0, y0, x1, y1), corridor in leaves:
        if corridor:
            continue
        r0, r1, c0, c1 = off + y0, margin + y1, off + x0, margin + x1
        for _ in range(int(rng.integers(0, cfg.clutter_max + 1))):
            bw = int(rng.uniform(0.3, 0.9) / res)
            bh = int(rng.uniform(0.3, 0.7) / res)
            side = int(rng.integers(4))
            if side < 2:  # against top / bottom wall
                if c1 - c0 <= bw:
                    continue
                c = int(rng.integers(c0, c1 - bw))
                r = r0 if side == 0 else r1 - bh
                box = (r, r + bh, c, c + bw)
            else:
                if r1 - r0 <= bw:
                    continue
                r = int(rng.integers(r0, r1 - bw))
                c = c0 if side == 2 else c1 - bh
                box = (r, r + bw, c, c + bh)
            cy, cx = (box[0] + box[1]) / 2, (box[2] + box[3]) / 2
            if len(doors_a) and (((doors_a - (cy, cx)) ** 2).sum(1) < keep_out).any():
                continue
            free[box[0] : box[1], box[2] : box[3]] = False
            rooms[box[0] : box[1], box[2] : box[3]] = -1
    nav = navigable(free, res, cfg.robot_radius_m)
    nav_before = navigable(before[0], res, cfg.robot_radius_m)
    if free_components(nav)[0] != free_components(nav_before)[0] or free_components(free)[0] != 1:
        free[...] = before[0]
        rooms[...] = before[1]
