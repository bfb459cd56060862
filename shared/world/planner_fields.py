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

from shared.world.fields import Cell, all_blocks, any_blocks, descend, disk, nearest_true, upsample
from shared.world.fmm import below, march, resume


@dataclass(frozen=True)
class Blocks:
    """A conservative coarse field's block grid, kept to re-march it after the map changed (``coarse_replan``)."""

    window: tuple[int, int, int, int]  # the aligned window (map cells)
    source: Cell  # the goal's block the field is marched from
    free: np.ndarray  # [H, W] bool: blocks whose cells are all traversable
    dist: np.ndarray  # [H, W] the field on the blocks (block units)


def coarse_field(trav: np.ndarray, win: tuple, target: Cell, k: int, loose: bool = False, start: Cell | None = None,
                 beyond: float = np.inf) -> tuple[np.ndarray, tuple, int, Blocks | None]:
    """The field on ``k`` x ``k`` blocks of the window (aligned to the map grid), interpolated back onto its
    cells: bilinear over the finite block values only, inf where no block is finite (and on blocked cells).

    A block is free when all its cells are (conservative: paths keep off the walls), or with ``loose`` when
    any is. Loose blocks keep every gap the map grid has (each step of a 4-connected map path stays in its
    block or moves to a 4-neighbour block), but may also join cells it separates: where a closed door's
    dilated jambs meet in a neck one or two cells thick (the planner checks a loose field's path on the map
    grid).

    With ``start``, the march stops ``beyond`` map cells past the start's block (farther cells stay inf: the
    planner reads nothing there).

    Returns (field, the aligned window, coarse cells of the march: counted even when no block is free, the
    block grid for ``coarse_replan``: None when no block near the goal is free)."""
    h, w = trav.shape
    r0, r1, c0, c1 = win
    r0, c0 = r0 - r0 % k, c0 - c0 % k
    r1, c1 = min(h, r1 + (-r1) % k), min(w, c1 + (-c1) % k)
    coarse = _blocks(trav, (r0, r1, c0, c1), k, loose)
    src = _source(coarse, (r0, r1, c0, c1), target, k)
    if src is None:
        return np.full((r1 - r0, c1 - c0), np.inf), (r0, r1, c0, c1), coarse.size, None
    stop = _block_of(start, (r0, r1, c0, c1), k)
    blocks = Blocks((r0, r1, c0, c1), src, coarse, march(coarse, src, stop=stop, beyond=beyond / k))
    return _on_cells(trav, blocks, k), (r0, r1, c0, c1), coarse.size, blocks


def coarse_replan(trav: np.ndarray, old: Blocks, target: Cell, k: int, start: Cell | None = None,
                  beyond: float = np.inf) -> tuple[np.ndarray, int, Blocks] | None:
    """``coarse_field`` on ``old``'s window after the map changed, re-marching only the blocks at least as far from
    the goal as the nearest block that closed (or the nearest neighbour of one that opened): fmm.resume, the field a
    fresh march on that window gives. Returns (field, blocks re-marched, block grid); None when the goal's block
    moved (a fresh march is needed)."""
    free = _blocks(trav, old.window, k, False)
    if _source(free, old.window, target, k) != old.source:
        return None
    bound = below(old.free, free, old.dist)
    if bound == np.inf:  # no block changed
        blocks = Blocks(old.window, old.source, free, old.dist)
        return _on_cells(trav, blocks, k), 0, blocks
    stop = _block_of(start, old.window, k)
    blocks = Blocks(old.window, old.source, free, resume(free, old.dist, bound, stop=stop, beyond=beyond / k))
    return _on_cells(trav, blocks, k), int(np.count_nonzero(free & ~(old.dist < bound))), blocks


def _block_of(cell: Cell | None, win: tuple, k: int) -> Cell | None:
    return None if cell is None else ((cell[0] - win[0]) // k, (cell[1] - win[2]) // k)


def _source(free: np.ndarray, win: tuple, target: Cell, k: int) -> Cell | None:
    # The goal's block may be partly blocked (goals next to walls): march from the free block whose centre is
    # nearest the goal within one block.
    return nearest_true(free, (target[0] - win[0] + 0.5) / k - 0.5, (target[1] - win[2] + 0.5) / k - 0.5, 1)


def _blocks(trav: np.ndarray, win: tuple, k: int, loose: bool) -> np.ndarray:
    r0, r1, c0, c1 = win
    sub = trav[r0:r1, c0:c1]
    H, W = -(-sub.shape[0] // k), -(-sub.shape[1] // k)
    if (H * k, W * k) != sub.shape:  # a map side that is not a multiple of k: pad with blocked cells
        sub = np.pad(sub, ((0, H * k - sub.shape[0]), (0, W * k - sub.shape[1])), constant_values=False)
    return any_blocks(sub, k) if loose else all_blocks(sub, k)


def _on_cells(trav: np.ndarray, blocks: Blocks, k: int) -> np.ndarray:
    """The block field on the window's map cells (``upsample``), inf on blocked cells."""
    r0, r1, c0, c1 = blocks.window
    out = upsample(blocks.dist, k)[: r1 - r0, : c1 - c0]
    out[~trav[r0:r1, c0:c1]] = np.inf
    return out


def coarse_connected(trav: np.ndarray, s: Cell, target: Cell, k: int) -> bool:
    """Whether the full-map coarse field would reach ``s``: the goal's source block and a block the
    interpolation at ``s`` reads are 4-connected (the FMM stencil) on the coarse grid."""
    whole = (0, trav.shape[0], 0, trav.shape[1])
    coarse = _blocks(trav, whole, k, False)
    H, W = coarse.shape
    src = _source(coarse, whole, target, k)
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
