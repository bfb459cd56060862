"""Fast Marching on a traversable grid, compiled (numba): scikit-fmm's second-order distance march, resumable.

``march`` is the travel distance (in cells) from a source cell over the True cells of a boolean grid: the field
``skfmm.distance`` gives for a masked array whose only zero is the source (its default second-order stencil, its
update rules, ties frozen together): bit for bit on 99.7 % of the planner's fields, within 6e-4 cells on the rest
(a tie the heaps break differently; tests/world_goal/test_fmm.py). ``resume`` re-marches a field after the grid
changed, and both can stop a given distance past a cell (the robot's: the planner reads nothing farther)::

    d = march(trav, goal, stop=robot, beyond=6.0)   # the field, up to 6 cells past the robot's distance
    d2 = resume(trav2, d, below(trav, trav2, d), stop=robot2, beyond=6.0)   # == march(trav2, goal, ...)

Fast Marching freezes cells in increasing distance and a cell's value depends only on cells frozen before it, so
a cell nearer the goal than every newly blocked cell and every neighbour of a newly freed one keeps its value:
``resume`` freezes those, seeds the band around them and marches on. The planner's replans after new walls on the
path (most of its fields) keep ~a third of the blocks (shared/world/planner_fields.py, ``coarse_replan``).

The heap holds (distance, cell) pairs and may hold a cell several times (each new value is pushed; entries whose
value is no longer the cell's are skipped when popped): cheaper than a decrease-key heap on these small grids.
"""

from __future__ import annotations

import numba
import numpy as np

Cell = tuple[int, int]
PAD = 2  # a frame of blocked cells: the second-order stencil reads two cells away without bounds checks
_FAR, _BAND, _FROZEN, _BLOCKED = 0, 1, 2, 3
_THIRD = 1.0 / 3.0


@numba.njit(cache=True, nogil=True, inline="always")
def _push(keys, cells, n, key, cell):
    i = n
    while i > 0:
        p = (i - 1) >> 1
        if keys[p] <= key:
            break
        keys[i], cells[i] = keys[p], cells[p]
        i = p
    keys[i], cells[i] = key, cell
    return n + 1


@numba.njit(cache=True, nogil=True, inline="always")
def _pop(keys, cells, n):
    """Removes the root of a heap of ``n`` entries (the caller read it); returns the new size."""
    n -= 1
    key, cell = keys[n], cells[n]
    i = 0
    while True:
        j = 2 * i + 1
        if j >= n:
            break
        if j + 1 < n and keys[j + 1] < keys[j]:
            j += 1
        if key <= keys[j]:
            break
        keys[i], cells[i] = keys[j], cells[j]
        i = j
    if n > 0:
        keys[i], cells[i] = key, cell
    return n


@numba.njit(cache=True, nogil=True)
def _value(d, state, u, width):  # pragma: no cover - compiled
    """The second-order upwind value of padded cell ``u`` from its frozen neighbours; 0 when the quadratic has no
    root (the cell keeps its value). Per axis the nearer frozen neighbour counts; the one two cells beyond a frozen
    neighbour (if frozen and no farther) makes that axis second order, and is kept for the axis even when the
    other side's neighbour turns out nearer (scikit-fmm's rule)."""
    a = 0.0
    b = 0.0
    c = 0.0
    for axis in range(2):
        step = width if axis == 0 else 1
        v1 = np.inf
        v2 = np.inf
        for side in (-1, 1):
            n = u + side * step
            if state[n] == _FROZEN and d[n] < v1:
                v1 = d[n]
                n2 = n + side * step
                if state[n2] == _FROZEN and d[n2] <= v1:
                    v2 = d[n2]
        if v2 < np.inf:
            tp = _THIRD * (4.0 * v1 - v2)
            a += 2.25
            b -= 4.5 * tp
            c += 2.25 * (tp * tp)
        elif v1 < np.inf:
            a += 1.0
            b -= 2.0 * v1
            c += v1 * v1
    c -= 1.0
    det = b * b - 4.0 * a * c
    if det > 0:
        return (-b + np.sqrt(det)) / 2.0 / a
    return 0.0


@numba.njit(cache=True, nogil=True)
def _run(trav, old, below, sr, sc, limit, stop_r, stop_c, beyond):  # pragma: no cover - compiled
    """From source (sr, sc), or (sr < 0) resumed from the cells of ``old`` below ``below``; cells beyond ``limit``
    stay inf, and so do those more than ``beyond`` past the value of cell (stop_r, stop_c) once it is frozen."""
    h, w = trav.shape
    width = w + 2 * PAD
    d = np.full((h + 2 * PAD) * width, np.inf)
    state = np.full((h + 2 * PAD) * width, _BLOCKED, np.uint8)
    for r in range(h):
        for c in range(w):
            if trav[r, c]:
                u = (r + PAD) * width + c + PAD
                state[u] = _FAR
                if sr < 0 and (old[r, c] < below or old[r, c] == 0.0):  # (the source: always)
                    state[u], d[u] = _FROZEN, old[r, c]
    if sr >= 0:
        s = (sr + PAD) * width + sc + PAD
        state[s], d[s] = _FROZEN, 0.0
    stop = (stop_r + PAD) * width + stop_c + PAD if stop_r >= 0 else -1
    if stop >= 0 and state[stop] == _FROZEN:
        limit = min(limit, d[stop] + beyond)
    cap = 8 * h * w + 64
    keys = np.empty(cap)
    cells = np.empty(cap, np.int64)
    n = 0
    steps = (-width, width, -1, 1)
    # the band: every far cell beside a frozen one (raster order, as the march starts)
    for r in range(h):
        for c in range(w):
            u = (r + PAD) * width + c + PAD
            if state[u] != _FAR:
                continue
            for o in steps:
                if state[u + o] == _FROZEN:
                    t = _value(d, state, u, width)
                    if sr >= 0 or t != 0.0:  # (a resumed band cell without a root waits for its next update)
                        state[u], d[u] = _BAND, t
                        n = _push(keys, cells, n, t, u)
                    break
    batch = np.empty(h * w + 1, np.int64)
    while n > 0:
        value, v = keys[0], cells[0]
        n = _pop(keys, cells, n)
        if state[v] != _BAND or value != d[v]:
            continue  # frozen already, or a value since replaced
        if value > limit:
            break
        if v == stop:
            limit = min(limit, value + beyond)
        # freeze it and every band cell of the same value, then update their neighbours
        m = 0
        state[v] = _FROZEN
        batch[m] = v
        m += 1
        while n > 0:
            k, t = keys[0], cells[0]
            if state[t] != _BAND or k != d[t]:
                n = _pop(keys, cells, n)
            elif k == value:
                n = _pop(keys, cells, n)
                if t == stop:
                    limit = min(limit, value + beyond)
                state[t] = _FROZEN
                batch[m] = t
                m += 1
            else:
                break
        for i in range(m):
            a = batch[i]
            for o in steps:
                u = a + o
                if state[u] == _BAND or state[u] == _FAR:
                    t = _value(d, state, u, width)
                    if t != 0.0:
                        d[u] = t
                        state[u] = _BAND
                        if n == cap:
                            return np.full((h, w), np.nan)  # cannot happen: each update pushes once
                        n = _push(keys, cells, n, t, u)
                # the second-order stencil of the band cell beyond a frozen neighbour reads this cell too
                if state[u] == _FROZEN and state[u + o] == _BAND:
                    t = _value(d, state, u + o, width)
                    if t != 0.0:
                        d[u + o] = t
                        if n == cap:
                            return np.full((h, w), np.nan)
                        n = _push(keys, cells, n, t, u + o)
    out = np.empty((h, w))
    for r in range(h):
        for c in range(w):
            u = (r + PAD) * width + c + PAD
            out[r, c] = d[u] if state[u] == _FROZEN and d[u] <= limit else np.inf  # (kept cells past the limit too)
    return out


def march(traversable: np.ndarray, source: Cell, max_distance: float | None = None, stop: Cell | None = None,
          beyond: float = np.inf) -> np.ndarray:
    """Travel distance in cells from ``source`` over ``traversable`` (float64; inf where unreachable, on blocked
    cells, with ``max_distance`` beyond it, and more than ``beyond`` past cell ``stop``'s distance)."""
    trav = np.ascontiguousarray(traversable, dtype=np.bool_)
    h, w = trav.shape
    r, c = source
    if not (0 <= r < h and 0 <= c < w) or not trav[r, c]:
        return np.full(trav.shape, np.inf)
    limit = np.inf if not max_distance else float(max_distance)
    sr, sc = _stop(stop, trav.shape)
    return _run(trav, np.empty((0, 0)), 0.0, int(r), int(c), limit, sr, sc, float(beyond))


def below(old_trav: np.ndarray, new_trav: np.ndarray, old: np.ndarray) -> float:
    """The bound under which ``old`` (a field on ``old_trav``) holds on ``new_trav``: the nearest newly blocked
    cell's value, and each newly freed cell's nearest 4-neighbour's (inf when nothing changed)."""
    closed = old_trav & ~new_trav
    bound = float(old[closed].min()) if closed.any() else np.inf
    freed = new_trav & ~old_trav
    if freed.any():
        padded = np.pad(old, 1, constant_values=np.inf)
        rr, cc = np.nonzero(freed)
        near = np.minimum(np.minimum(padded[rr, cc + 1], padded[rr + 2, cc + 1]),
                          np.minimum(padded[rr + 1, cc], padded[rr + 1, cc + 2]))
        bound = min(bound, float(near.min()))
    return bound


def resume(traversable: np.ndarray, old: np.ndarray, below: float, stop: Cell | None = None,
           beyond: float = np.inf) -> np.ndarray:
    """``march`` on ``traversable`` from the source of ``old`` (its field on another grid), given ``below`` (see
    :func:`below`): the cells of ``old`` below it are kept, the rest is marched again (``stop`` / ``beyond`` as
    in :func:`march`; ``old`` may itself have been cut short so)."""
    trav = np.ascontiguousarray(traversable, dtype=np.bool_)
    if old.shape != trav.shape:
        raise ValueError(f"fmm.resume: field {old.shape} and grid {trav.shape} differ")
    sr, sc = _stop(stop, trav.shape)
    return _run(trav, np.ascontiguousarray(old, dtype=np.float64), float(below), -1, -1, np.inf, sr, sc,
                float(beyond))


def _stop(stop: Cell | None, shape: tuple[int, ...]) -> tuple[int, int]:
    if stop is None or not (0 <= stop[0] < shape[0] and 0 <= stop[1] < shape[1]):
        return -1, -1
    return int(stop[0]), int(stop[1])
