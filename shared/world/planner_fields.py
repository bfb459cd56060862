"""The FMM planner's distance-field and path math on the traversable map (functions; no planner state).

``coarse_field`` marches on ``k`` x ``k`` blocks of a window and interpolates back onto its map cells;
``coarse_connected`` tells whether a full-map coarse field would reach the start at all (a cheap labelling
before an expensive march); ``component_box`` bounds the map-grid component that holds start and goal;
``path_corridor`` grows the current path into the areas the ``on_path`` replan rule watches;
:class:`PlanSnapshot` keeps a field to draw its path later. shared/world/planner.py calls them and counts
their cost in its PlannerStats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from shared.world.fields import Cell, all_blocks, any_blocks, descend, disk, geodesic_distance, nearest_true, upsample


def coarse_field(trav: np.ndarray, win: tuple, target: Cell, k: int,
                 loose: bool = False) -> tuple[np.ndarray, tuple, int]:
    """The field on ``k`` x ``k`` blocks of the window (aligned to the map grid), interpolated back onto its
    cells: bilinear over the finite block values only, inf where no block is finite (and on blocked cells).

    A block is free when all its cells are (conservative: paths keep off the walls), or with ``loose`` when
    any is. Loose blocks keep every gap the map grid has (each step of a 4-connected map path stays in its
    block or moves to a 4-neighbour block), but may also join cells it separates: where a closed door's
    dilated jambs meet in a neck one or two cells thick (the planner checks a loose field's path on the map
    grid).

    Returns (field, the aligned window, coarse cells of the march: counted even when no block is free)."""
    h, w = trav.shape
    r0, r1, c0, c1 = win
    r0, c0 = r0 - r0 % k, c0 - c0 % k
    r1, c1 = min(h, r1 + (-r1) % k), min(w, c1 + (-c1) % k)
    sub = trav[r0:r1, c0:c1]
    hh, ww = sub.shape
    H, W = -(-hh // k), -(-ww // k)
    if (H * k, W * k) != sub.shape:  # a map side that is not a multiple of k: pad with blocked cells
        sub = np.pad(sub, ((0, H * k - hh), (0, W * k - ww)), constant_values=False)
    coarse = any_blocks(sub, k) if loose else all_blocks(sub, k)
    # The goal's block may be partly blocked (goals next to walls): march from the free block whose
    # centre is nearest the goal within one block.
    src = nearest_true(coarse, (target[0] - r0 + 0.5) / k - 0.5, (target[1] - c0 + 0.5) / k - 0.5, 1)
    if src is None:
        return np.full((hh, ww), np.inf), (r0, r1, c0, c1), coarse.size
    out = upsample(geodesic_distance(coarse, src), k)[:hh, :ww]
    out[~trav[r0:r1, c0:c1]] = np.inf
    return out, (r0, r1, c0, c1), coarse.size


def coarse_connected(trav: np.ndarray, s: Cell, target: Cell, k: int) -> bool:
    """Whether the full-map coarse field would reach ``s``: the goal's source block and a block the
    interpolation at ``s`` reads are 4-connected (the FMM stencil) on the coarse grid."""
    h, w = trav.shape
    H, W = -(-h // k), -(-w // k)
    sub = trav if (H * k, W * k) == trav.shape else np.pad(trav, ((0, H * k - h), (0, W * k - w)))
    coarse = all_blocks(sub, k)
    src = nearest_true(coarse, (target[0] + 0.5) / k - 0.5, (target[1] + 0.5) / k - 0.5, 1)
    if src is None:
        return False
    _, labels = cv2.connectedComponents(coarse.astype(np.uint8), connectivity=4)
    u, v = (s[0] + 0.5) / k - 0.5, (s[1] + 0.5) / k - 0.5
    rows = {min(max(int(math.floor(u)), 0), H - 1), min(max(int(math.ceil(u)), 0), H - 1)}
    cols = {min(max(int(math.floor(v)), 0), W - 1), min(max(int(math.ceil(v)), 0), W - 1)}
    return any(coarse[r, c] and labels[r, c] == labels[src] for r in rows for c in cols)


def component_box(trav: np.ndarray, s: Cell, target: Cell) -> tuple[int, int, int, int] | None:
    """The bounding box (r0, r1, c0, c1) of the 4-connected component holding ``s`` and ``target``, or
    None when they are not connected."""
    if not (trav[s] and trav[target]):
        return None
    _, labels, stats, _ = cv2.connectedComponentsWithStats(trav.astype(np.uint8), connectivity=4)
    if labels[s] != labels[target]:
        return None
    x, y, w, h = (int(v) for v in stats[labels[s], :4])
    return y, y + h, x, x + w


def path_corridor(
    f: np.ndarray, window: tuple[int, int, int, int], s: Cell, lookahead_cells: float
) -> tuple[np.ndarray, np.ndarray]:
    """The steepest-descent path from ``s`` on the field ``f`` of ``window``, grown by the lookahead (+2 cells:
    the corridor) and by 2 cells (the band); both on the window."""
    r0, r1, c0, c1 = window
    cells = descend(f, (s[0] - r0, s[1] - c0), f.size)
    # Dilate only around the path's bounding box (the same result as dilating the whole window).
    k = int(math.ceil(lookahead_cells + 2 - 1e-9))
    h, w = f.shape
    a0, b0 = max(0, int(cells[:, 0].min()) - k), max(0, int(cells[:, 1].min()) - k)
    a1, b1 = min(h, int(cells[:, 0].max()) + k + 1), min(w, int(cells[:, 1].max()) + k + 1)
    on_path = np.zeros((a1 - a0, b1 - b0), np.uint8)
    on_path[cells[:, 0] - a0, cells[:, 1] - b0] = 1
    corridor, band = np.zeros(f.shape, bool), np.zeros(f.shape, bool)
    corridor[a0:a1, b0:b1] = cv2.dilate(on_path, disk(lookahead_cells + 2)).view(bool)
    band[a0:a1, b0:b1] = cv2.dilate(on_path, disk(2)).view(bool)
    return corridor, band


@dataclass(frozen=True)
class PlanSnapshot:
    """A planner's field at one moment (arrays are never modified in place, so holding them is cheap)."""

    field: np.ndarray | None
    window: tuple[int, int, int, int]
    target: Cell | None
    shape: tuple[int, ...]

    def path(self, start: tuple[float, float], max_len: int = 2000) -> np.ndarray:
        """Cells [n, 2] from ``start`` down the field to the target (greedy descent)."""
        if self.field is None or self.target is None:
            return np.zeros((0, 2), np.int32)
        r0, r1, c0, c1 = self.window
        cur = grid_cell(start, self.shape)
        if not (r0 <= cur[0] < r1 and c0 <= cur[1] < c1):
            return np.asarray([cur], np.int32)
        local = descend(self.field, (cur[0] - r0, cur[1] - c0), max_len + 1,
                        stop=(self.target[0] - r0, self.target[1] - c0))
        return (local + np.array([r0, c0])).astype(np.int32)


def grid_cell(rc: tuple[float, float], shape: tuple[int, ...]) -> Cell:
    """The map cell holding a fractional (row, col), clamped to the grid."""
    r = min(max(int(math.floor(rc[0] + 0.5)), 0), shape[0] - 1)
    c = min(max(int(math.floor(rc[1] + 0.5)), 0), shape[1] - 1)
    return r, c
