"""Distance fields on occupancy grids for the planner: dilation, FMM travel distance, coarse block grids.

``geodesic_distance`` is the Fast Marching travel distance over traversable cells (shared/world/fmm.py). A coarse
field is computed on k x k blocks (``all_blocks``: a block is traversable only if all its cells are) and brought
back to the cells with ``upsample`` (bilinear over the finite blocks); ``descend`` follows a field downhill.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from shared.world import kernels
from shared.world.fmm import march

Cell = tuple[int, int]


@lru_cache(maxsize=64)
def disk(radius_cells: float) -> np.ndarray:
    """A uint8 disk kernel of the given radius (in cells), at least 1x1 (cached: read-only)."""
    r = max(0, int(math.ceil(radius_cells - 1e-9)))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    out = ((yy**2 + xx**2) <= radius_cells**2 + 1e-9).astype(np.uint8)
    out.setflags(write=False)
    return out


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Grows a boolean mask by a disk of ``radius_cells``: the cells a robot centre of that radius cannot occupy."""
    if radius_cells <= 0:
        return mask.astype(bool, copy=True)
    return cv2.dilate(mask.astype(np.uint8), disk(radius_cells)).astype(bool)


def frontier_mask(obstacle: np.ndarray, explored: np.ndarray) -> np.ndarray:
    """Yamauchi frontier cells: explored free cells with an unknown 4-neighbour."""
    unknown = ~explored
    near_unknown = cv2.dilate(unknown.astype(np.uint8), np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8))
    return explored & ~obstacle & near_unknown.astype(bool)


def geodesic_distance(traversable: np.ndarray, source: Cell, max_distance: float | None = None) -> np.ndarray:
    """Travel distance in cells from ``source`` over ``traversable`` (float64, inf where unreachable or,
    with ``max_distance``, farther than that: a narrow band, whose cost grows with the band's area).
    scikit-fmm's second-order march, compiled and resumable (shared/world/fmm.py)."""
    return march(traversable, source, max_distance)


def upsample(d: np.ndarray, k: int) -> np.ndarray:
    """A field on blocks [H, W] (in block units) as a field on cells [H k, W k] (in cell units): at each cell
    the bilinear mean of the finite blocks around it, inf where none is finite.

    Value and weight go through one float32 resize (2 channels); float32 is ample for distances of a few
    thousand cells."""
    H, W = d.shape
    finite = np.isfinite(d)
    two = np.empty((H, W, 2), np.float32)
    two[..., 0] = np.where(finite, d * k, 0.0)
    two[..., 1] = finite
    up = cv2.resize(two, (W * k, H * k), interpolation=cv2.INTER_LINEAR)
    wgt = up[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (up[..., 0] / wgt).astype(np.float64)
    out[wgt < 1e-6] = np.inf
    return out


def descend(f: np.ndarray, start: Cell, max_len: int, stop: Cell | None = None) -> np.ndarray:
    """Cells [n, 2] of the steepest descent on ``f`` (8-neighbours, ties in raster order) from ``start`` until
    no neighbour is lower, ``stop`` is reached or ``max_len`` cells are listed (compiled where the world's
    kernels are: shared/world/kernels.py)."""
    k = kernels.active()
    if k is not None:
        out = np.empty((max(1, min(max_len, f.size)), 2), np.int64)
        stop_r, stop_c = stop if stop is not None else (-1, -1)
        n = k.field_descent(f, int(start[0]), int(start[1]), out.shape[0], stop_r, stop_c, out)
        return out[:n]
    h, w = f.shape
    flat = f.ravel()
    offsets = np.array([-w - 1, -w, -w + 1, -1, 0, 1, w - 1, w, w + 1])
    r, c = start
    out = [(r, c)]
    while len(out) < max_len and (r, c) != stop:
        if 0 < r < h - 1 and 0 < c < w - 1:  # interior: one gather of the 3 x 3 neighbourhood
            nb = flat.take(offsets + (r * w + c))
            i = int(nb.argmin())
            if not nb[i] < flat[r * w + c]:  # the target (or a plateau) is reached
                break
            r, c = r + i // 3 - 1, c + i % 3 - 1
        else:
            a0, b0 = max(0, r - 1), max(0, c - 1)
            nb = f[a0 : r + 2, b0 : c + 2]
            i = int(nb.argmin())
            if not nb.flat[i] < f[r, c]:
                break
            r, c = a0 + i // nb.shape[1], b0 + i % nb.shape[1]
        out.append((r, c))
    return np.asarray(out, np.int64).reshape(-1, 2)


def true_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """The bounding box (r0, r1, c0, c1) of the True cells of a 2D mask, None when there are none."""
    rows = np.flatnonzero(mask.any(1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask[rows[0] : rows[-1] + 1].any(0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def all_blocks(mask: np.ndarray, k: int) -> np.ndarray:
    """[H/k, W/k]: True where all of a k x k block is True (strided ANDs beat a 4D reduction ~5x)."""
    return _reduce_blocks(mask, k, np.logical_and)


def any_blocks(mask: np.ndarray, k: int) -> np.ndarray:
    """[H/k, W/k]: True where any cell of a k x k block is True."""
    return _reduce_blocks(mask, k, np.logical_or)


def _reduce_blocks(mask: np.ndarray, k: int, op: np.ufunc) -> np.ndarray:
    rows = mask[0::k].copy()
    for i in range(1, k):
        op(rows, mask[i::k], out=rows)
    out = rows[:, 0::k].copy()
    for j in range(1, k):
        op(out, rows[:, j::k], out=out)
    return out


def nearest_true(mask: np.ndarray, r: float, c: float, reach: int) -> Cell | None:
    """The True cell of ``mask`` within ``reach`` cells of the (fractional) point (r, c) nearest to it."""
    h, w = mask.shape
    ir, ic = min(max(int(round(r)), 0), h - 1), min(max(int(round(c)), 0), w - 1)
    if mask[ir, ic]:
        return ir, ic
    a0, a1, b0, b1 = max(0, ir - reach), min(h, ir + reach + 1), max(0, ic - reach), min(w, ic + reach + 1)
    rr, cc = np.nonzero(mask[a0:a1, b0:b1])
    if rr.size == 0:
        return None
    j = int(np.argmin((rr + a0 - r) ** 2 + (cc + b0 - c) ** 2))
    return int(rr[j] + a0), int(cc[j] + b0)
