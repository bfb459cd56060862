"""Compiled sensing kernels (numba): the true scan's cast with the explored update, the placement of readings on the
agent's map, the goal-gain proxy's rays, paths and coarse grids (shared/world/goal_gain.py) and the planner's
descent on its field (shared/world/fields.py). They compute what
the numpy code of :mod:`shared.world.raycast`, :meth:`AgentMap.place_scans` and goal_gain computes, bit for bit (the
tests run both), one beam at a time: a walk stops at its first wall or at the range instead of gathering all of its
cells, and each cell is read or written once per walk instead of being copied through [beams, walk length]
temporaries.

    k = kernels.active()      # the compiled module's kernels, or None: use the numpy path
    if k is not None:
        k.place(code_flat, walks, exits, bins, bases, thresholds, hit, width, walls)

Selection is automatic: numba when it imports, otherwise the numpy path, said once in the log.
``SLAMUZERO_WORLD_KERNELS`` = ``auto`` (default) | ``numba`` (fail if unavailable) | ``numpy`` forces it;
tests use :func:`forced`. Kernels compile on first call and are cached on disk (``cache=True``: numba's
``__pycache__`` beside this file, or ``NUMBA_CACHE_DIR``), so a new process (a Ray worker) loads them.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from types import SimpleNamespace

import numpy as np

ENV = "SLAMUZERO_WORLD_KERNELS"
CHOICES = ("auto", "numba", "numpy")
log = logging.getLogger(__name__)

_UNSET = object()
_active: object = _UNSET  # SimpleNamespace of compiled kernels, None (numpy), or unset (not chosen yet)


def cast_explore(wall, walks, dist, bins, bases, corr, max_range, explored, explorable, first, hit, ranges,
                 new):  # pragma: no cover - compiled
    """Casts beam ``i`` along ``walks[bins[i]] + bases[i]`` of the padded wall grid (flat bool) and marks the
    cells it saw in ``explored``: :func:`raycast.cast_rows` then :func:`raycast.visible`.

    Writes ``first`` (index of the first wall, L if none), ``hit`` and ``ranges`` (corrected by ``corr``,
    ``max_range`` where unseen); appends each newly explored cell once to ``new``. Returns (newly explored
    cells, how many of them are ``explorable``)."""
    n_new = 0
    covered = 0
    length = walks.shape[1]
    for i in range(bins.shape[0]):
        b, o = bins[i], bases[i]
        f = length
        for j in range(length):
            if wall[o + walks[b, j]]:
                f = j
                break
        h = False
        r = max_range
        if f < length:
            d = np.float64(dist[b, f]) - corr[i]  # float32 entry distance, promoted as numpy does
            if d <= max_range:
                h = True
                r = d
        first[i], hit[i], ranges[i] = f, h, r
        for j in range(f + 1 if h else f):
            c = o + walks[b, j]
            if not explored[c]:
                explored[c] = True
                new[n_new] = c
                n_new += 1
                covered += explorable[c]
    return n_new, covered


def place(code, walks, exits, bins, bases, thresholds, hit, width, walls):  # pragma: no cover - compiled
    """Places beam ``i``'s reading on the agent's map (flat uint8 codes, rows of ``width``):
    :meth:`AgentMap.place_scans`.

    The free cells are the walk's cells up to the first whose exit is beyond ``thresholds[i]`` (float64, as
    numpy compares float32 exits with it), plus that one when the beam hit nothing; the obstacle is that
    cell when it did. Free turns unknown (1) into free (0) and keeps obstacles (2), which are sticky, so the
    order of the beams does not matter. ``walls`` (int64 [4]: r0, r1, c0, c1 of the padded grid, r1 <= r0
    when empty) is widened to hold every cell that became an obstacle."""
    length = walks.shape[1]
    for i in range(bins.shape[0]):
        b, o, t = bins[i], bases[i], thresholds[i]
        k = 0  # numpy's argmax of an all-False row; never happens (every walk ends in inf exits)
        for j in range(length):
            if np.float64(exits[b, j]) > t:
                k = j
                break
        n_free = k if hit[i] else min(k + 1, length)
        for j in range(n_free):
            c = o + walks[b, j]
            code[c] &= 2  # 1 & 2 = 0, 0 & 2 = 0, 2 & 2 = 2
        if hit[i]:
            c = o + walks[b, k]
            if code[c] != 2:
                code[c] = 2
                r, q = c // width, c % width
                walls[0] = min(walls[0], r)
                walls[1] = max(walls[1], r + 1)
                walls[2] = min(walls[2], q)
                walls[3] = max(walls[3], q + 1)
    return 0


def gain_rays(rows, cols, sin_a, cos_a, use, own, samples, blocks, unknown, size, through, area):  # pragma: no cover
    """The goal-gain proxy's sensor (shared/world/goal_gain.py): for goal ``a``, every used point ``p``
    ([A, P] origins ``rows``/``cols`` on the sensing grid) casts rays ``r`` (``sin_a``/``cos_a`` [A, P, R]),
    sampled at ``samples`` cells; a ray ends at the first sample outside the grid or on a wall (flat bool
    ``blocks``) other than the point's own cell (``own`` [A, P]). A ray's weight starts at 1 and, after each
    sample, is multiplied by ``1 - (1 - through) * unknown`` of the sample's cell (``through`` = 1: unknown is
    transparent). ``area[a]`` = the sum of ``unknown`` (flat float64) times the largest weight with which any of
    goal ``a``'s rays reached the cell, over the cells reached, in ascending cell order (numpy's bincount)."""
    n_a, n_p, n_r = sin_a.shape
    n_s = samples.shape[0]
    seen = np.zeros(size * size, np.float64)
    fade = 1.0 - through
    for a in range(n_a):
        for p in range(n_p):
            if not use[a, p]:
                continue
            o_r, o_c, mine = rows[a, p], cols[a, p], own[a, p]
            for r in range(n_r):
                sr, sc = sin_a[a, p, r], cos_a[a, p, r]
                weight = 1.0
                for j in range(n_s):
                    ri = np.int64(o_r + sr * samples[j] + 0.5)  # truncation towards zero, as numpy's astype
                    ci = np.int64(o_c + sc * samples[j] + 0.5)
                    if ri < 0 or ri >= size or ci < 0 or ci >= size:
                        break
                    f = ri * size + ci
                    if blocks[f] and f != mine:
                        break
                    if weight > seen[f]:
                        seen[f] = weight
                    weight *= 1.0 - fade * unknown[f]
        total = 0.0
        for f in range(size * size):
            if seen[f] > 0.0:
                total += unknown[f] * seen[f]
                seen[f] = 0.0
        area[a] = total
    return 0


def descend(dist, starts, max_len, out):  # pragma: no cover
    """The goal-gain proxy's paths (goal_gain._descend): from each start cell ([A, 2]) follow the steepest downhill
    neighbour of ``dist`` (slope per unit length, neighbours in ``_NEIGHBOURS`` order, the first of equal slopes;
    outside the grid counts as inf) for ``max_len`` cells into ``out`` [A, max_len, 2], staying put at a minimum."""
    h, w = dist.shape
    diag = np.sqrt(2.0)
    for a in range(starts.shape[0]):
        r, c = starts[a, 0], starts[a, 1]
        i = 0
        while i < max_len:
            out[a, i, 0], out[a, i, 1] = r, c
            i += 1
            here, best, br, bc = dist[r, c], 0.0, r, c
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    if dr == 0 and dc == 0:
                        continue
                    rr, cc = r + dr, c + dc
                    there = dist[rr, cc] if 0 <= rr < h and 0 <= cc < w else np.inf
                    slope = (there - here) / (diag if dr != 0 and dc != 0 else 1.0)
                    if slope < best:  # NaN (inf - inf: both unreachable) is never downhill
                        best, br, bc = slope, rr, cc
            if br == r and bc == c:
                break
            r, c = br, bc
        while i < max_len:
            out[a, i, 0], out[a, i, 1] = r, c
            i += 1
    return 0


def field_descent(f, r, c, max_len, stop_r, stop_c, out):  # pragma: no cover
    """The planner's descent (fields.descend): from (r, c) to the lowest of the 3 x 3 cells around it (the first
    in raster order among equals, the cell itself included) while that is lower, until (stop_r, stop_c) or
    ``max_len`` cells; the cells into ``out`` [max_len, 2], their count returned."""
    h, w = f.shape
    out[0, 0], out[0, 1] = r, c
    n = 1
    while n < max_len and not (r == stop_r and c == stop_c):
        best, br, bc = np.inf, r, c
        for rr in range(r - 1, r + 2):
            if 0 <= rr < h:
                for cc in range(c - 1, c + 2):
                    if 0 <= cc < w and f[rr, cc] < best:
                        best, br, bc = f[rr, cc], rr, cc
        if not best < f[r, c]:
            break
        r, c = br, bc
        out[n, 0], out[n, 1] = r, c
        n += 1
    return n


def block_counts(mask, f, out):  # pragma: no cover
    """``out`` [n, n] (int64, zeroed) = the True cells of each f x f block of bool ``mask`` (its first n * f rows and
    columns): goal_gain._coarse's "any" is count > 0, its "mean" count / f² (numpy's mean of 0/1 values, exactly)."""
    n = out.shape[0]
    for r in range(n * f):
        br = r // f
        for c in range(n * f):
            if mask[r, c]:
                out[br, c // f] += 1
    return 0


def _compile() -> SimpleNamespace:
    import numba  # noqa: PLC0415 - optional: only when the kernels are chosen

    jit = numba.njit(cache=True, nogil=True, boundscheck=False)
    return SimpleNamespace(name=f"numba {numba.__version__}", cast_explore=jit(cast_explore), place=jit(place),
                           gain_rays=jit(gain_rays), descend=jit(descend), field_descent=jit(field_descent),
                           block_counts=jit(block_counts))


def _choose(choice: str) -> SimpleNamespace | None:
    if choice not in CHOICES:
        raise ValueError(f"{ENV}={choice!r}: expected one of {', '.join(CHOICES)}")
    if choice == "numpy":
        log.info("world kernels: numpy path (%s=numpy)", ENV)
        return None
    try:
        k = _compile()
    except ImportError as e:
        if choice == "numba":
            raise RuntimeError(f"{ENV}=numba but numba cannot be imported: {e}") from e
        log.warning("world kernels: numpy path (numba unavailable: %s); sensing is ~2x slower", e)
        return None
    log.info("world kernels: %s (compiled sensing kernels, cached on disk)", k.name)
    return k


def active() -> SimpleNamespace | None:
    """The compiled kernels, or None where the numpy path is in use (chosen on first call, then fixed)."""
    global _active
    if _active is _UNSET:
        _active = _choose(os.environ.get(ENV, "auto").strip().lower() or "auto")
    return _active  # type: ignore[return-value]


@contextlib.contextmanager
def forced(choice: str) -> Iterator[SimpleNamespace | None]:
    """Within the block, the world uses ``choice`` ("numba" or "numpy"; "auto" as on start-up)."""
    global _active
    before = _active
    _active = _choose(choice)
    try:
        yield _active
    finally:
        _active = before
