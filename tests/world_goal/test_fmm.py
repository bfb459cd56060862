"""The compiled Fast Marching (shared/world/fmm.py) against scikit-fmm, its resumed march against a fresh one,
and the planner's resumed replans against fresh fields on the same window."""

from __future__ import annotations

import numpy as np
import numpy.ma as ma
import pytest
import skfmm

from shared.world.fields import all_blocks, dilate
from shared.world.fmm import below, march, resume
from shared.world.planner import FMMPlanner, PlannerConfig, coarse_field
from shared.world.sources import open_plans

RES, RADIUS, TOL = 0.05, 0.18, 0.3


def house_grids(n: int = 3) -> list[np.ndarray]:
    """Traversable grids as the planner marches them: house maps dilated by the robot, and their 2 x 2 blocks."""
    plans = open_plans("procedural:val", min_extent_m=6.0, max_extent_m=9.0)
    out = []
    for h in range(n):
        trav = ~dilate(~plans.get(h).free, (RADIUS + 0.05) / RES)
        trav = trav[: trav.shape[0] // 2 * 2, : trav.shape[1] // 2 * 2]
        out += [trav, all_blocks(trav, 2)]
    return out


def skfmm_field(trav: np.ndarray, src: tuple[int, int]) -> np.ndarray:
    phi = np.ones(trav.shape)
    phi[src] = 0.0
    d = np.asarray(ma.filled(skfmm.distance(ma.MaskedArray(phi, ~trav), dx=1.0), np.inf))
    d[~trav] = np.inf
    return d


def sources(trav: np.ndarray, rng: np.random.Generator, k: int) -> list[tuple[int, int]]:
    free = np.argwhere(trav)
    return [tuple(int(v) for v in free[rng.integers(len(free))]) for _ in range(k)]


def test_march_is_scikit_fmms_second_order_distance():
    rng = np.random.default_rng(0)
    worst, exact, n = 0.0, 0, 0
    for trav in house_grids():
        for src in sources(trav, rng, 4):
            want, got = skfmm_field(trav, src), march(trav, src)
            np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
            fin = np.isfinite(want)
            err = float(np.max(np.abs(got[fin] - want[fin])))
            worst, exact, n = max(worst, err), exact + (err == 0.0), n + 1
    # bit for bit on most fields; where not, a heap tie broken the other way (measured: <= 6e-4 cells)
    assert worst <= 1e-3 and exact >= 0.8 * n, (worst, exact, n)


def test_narrow_band_and_degenerate_sources():
    trav = np.ones((40, 50), bool)
    full = march(trav, (20, 25))
    band = march(trav, (20, 25), max_distance=10.0)
    inside = full <= 10.0
    np.testing.assert_array_equal(band[inside], full[inside])
    assert np.isinf(band[full > 10.0 + 1.5]).all()
    assert np.isinf(march(trav, (40, 0))).all()  # outside the grid
    blocked = trav.copy()
    blocked[5, 5] = False
    assert np.isinf(march(blocked, (5, 5))).all()  # on a blocked cell
    island = np.zeros((9, 9), bool)
    island[4, 4] = True
    d = march(island, (4, 4))
    assert d[4, 4] == 0.0 and np.isinf(d[island == 0]).all()


def test_resume_equals_a_fresh_march_after_cells_close_and_open():
    rng = np.random.default_rng(1)
    kept = []
    for trav in house_grids():
        for src in sources(trav, rng, 3):
            old = march(trav, src)
            for closing, opening in ((0.01, 0.0), (0.003, 0.003), (0.0, 0.01)):
                new = (trav & ~(rng.random(trav.shape) < closing)) | (rng.random(trav.shape) < opening)
                new[src] = True
                bound = below(trav, new, old)
                np.testing.assert_array_equal(resume(new, old, bound), march(new, src))
                kept.append(np.count_nonzero(new & (old < bound)) / max(np.count_nonzero(np.isfinite(old)), 1))
    assert 0.05 < np.mean(kept) < 0.95  # the resumed marches did keep part of the field
    with pytest.raises(ValueError, match="differ"):
        resume(np.ones((3, 3), bool), np.zeros((4, 4)), 1.0)


def test_a_replan_after_a_new_wall_resumes_on_its_window_and_equals_a_fresh_field():
    obs = np.zeros((160, 200), bool)
    p = FMMPlanner(PlannerConfig(unreachable="fail"), RES, RADIUS, TOL)
    p.set_map(obs)
    start, goal = (80.0, 20.0), (80, 180)
    p.step(start, goal)
    assert p.stats.fmm_calls == 1 and p._blocks is not None
    wall = obs.copy()
    wall[60:100, 120] = True  # across the straight path, far ahead
    p.set_map(wall)
    step = p.step((80.0, 24.0), goal)
    assert step.status == "ok" and step.recomputed and p.stats.resumed == 1
    s = (80, 24)
    fresh, win, _, _ = coarse_field(p._cleared(p.traversable, s), p._window, goal, p.factor, start=s, beyond=p._beyond)
    assert win == p._window
    np.testing.assert_array_equal(p._field, fresh)
    # with replan_resume off the replan marches a fresh window around the robot and the goal
    q = FMMPlanner(PlannerConfig(unreachable="fail", replan_resume=False), RES, RADIUS, TOL)
    q.set_map(obs)
    q.step(start, goal)
    q.set_map(wall)
    q.step((80.0, 24.0), goal)
    assert q.stats.resumed == 0 and q.stats.fmm_calls == 2


def test_a_march_cut_short_past_a_cell_keeps_every_value_up_to_there():
    rng = np.random.default_rng(2)
    for trav in house_grids(2):
        src, stop = sources(trav, rng, 2)
        full = march(trav, src)
        if not np.isfinite(full[stop]):
            continue
        cut = march(trav, src, stop=stop, beyond=10.0)
        limit = full[stop] + 10.0
        np.testing.assert_array_equal(cut[full <= limit], full[full <= limit])
        assert np.isinf(cut[full > limit]).all()
        new = trav & ~(rng.random(trav.shape) < 0.005)
        new[src] = True
        again = resume(new, cut, below(trav, new, cut), stop=stop, beyond=10.0)
        np.testing.assert_array_equal(again, march(new, src, stop=stop, beyond=10.0))
