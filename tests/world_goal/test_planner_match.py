"""The coarse-field planner (the default) against the map-grid planner (``field_resolution_m = 0``, the planner
as it was before the coarse field) on fixed maps, plus the pieces that make it cheap.

Tolerances, from 90 start/goal pairs on 6 procedural:val houses (measured when the coarse field was added):
reachability identical in every pair; driven path length ratio coarse / map grid median 1.000, 95th
percentile 1.023, max 1.079; the first waypoint (a cell on the 5-cell lookahead circle) the same in ~80 % of
pairs and otherwise a neighbour on that circle (<= 3.2 cells = 16 cm away; direction median 0, max 37 deg).
The tests below assert, on 40 pairs of 4 houses: identical reachability, every ratio in [0.97, 1.10] with
median within 1 %, >= 70 % identical first waypoints and none more than 3.2 cells apart.
"""

from __future__ import annotations

import numpy as np
import pytest

from shared.config import ConfigError
from shared.world.planner import FMMPlanner, PlannerConfig, coarse_field, dilate, geodesic_distance
from shared.world.sources import open_plans

RES, RADIUS, TOL = 0.05, 0.18, 0.3


def planner(**kw) -> FMMPlanner:
    kw.setdefault("unreachable", "fail")
    return FMMPlanner(PlannerConfig(**kw), RES, RADIUS, TOL)


def drive(p: FMMPlanner, obstacle: np.ndarray, start, goal, max_steps: int = 3000, speed: float = 2.0):
    """A point robot moving ``speed`` cells per step straight at each waypoint on a fixed map."""
    pos = np.array(start, float)
    trail, first = [pos.copy()], None
    p.set_map(obstacle)
    for _ in range(max_steps):
        step = p.step((pos[0], pos[1]), goal)
        if step.status != "ok":
            break
        delta = np.array(step.waypoint) - pos
        first = delta if first is None else first
        pos = pos + delta * min(1.0, speed / max(float(np.linalg.norm(delta)), 1e-9))
        trail.append(pos.copy())
    return step.status, float(np.sum(np.linalg.norm(np.diff(np.array(trail), axis=0), axis=1))), first


def waypoint_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Cells between two first waypoints (offsets from the same start)."""
    return float(np.linalg.norm(a - b))


def test_coarse_paths_match_the_map_grid_planner_on_house_maps():
    plans = open_plans("procedural:val")
    rng = np.random.default_rng(0)
    statuses, ratios, gaps = [], [], []  # gaps: first-waypoint distance (cells)
    for h in range(4):
        obstacle = ~plans.get(h).free
        free = np.argwhere(~dilate(obstacle, (RADIUS + 0.05) / RES))
        walls = np.argwhere(obstacle)
        for k in range(10):
            s = free[rng.integers(len(free))]
            g = walls[rng.integers(len(walls))] if k % 5 == 4 else free[rng.integers(len(free))]  # some unreachable
            start, goal = (float(s[0]), float(s[1])), (int(g[0]), int(g[1]))
            sa, la, fa = drive(planner(field_resolution_m=0.0, crop_margin_m=0.0), obstacle, start, goal)
            sb, lb, fb = drive(planner(), obstacle, start, goal)
            statuses.append((sa, sb))
            if sa == "reached" and la > 20:
                ratios.append(lb / la)
                gaps.append(waypoint_gap(fa, fb))
    assert all(a == b for a, b in statuses), statuses
    assert sum(a == "unreachable" for a, _ in statuses) >= 4 and len(ratios) >= 20
    ratios = np.array(ratios)
    assert 0.97 <= ratios.min() and ratios.max() <= 1.10, ratios
    assert abs(np.median(ratios) - 1.0) <= 0.01
    gaps = np.array(gaps)
    assert np.mean(gaps == 0) >= 0.7 and gaps.max() <= 3.2, gaps  # same waypoint, or a neighbour on the lookahead


def gap_map(gap: int) -> np.ndarray:
    obs = np.zeros((120, 120), bool)
    obs[:, 60] = True
    obs[50 : 50 + gap, 60] = False
    return obs


def test_a_gap_the_coarse_cells_close_is_planned_on_the_map_grid():
    # A gap just wider than the robot: traversable on the map grid, closed on 2x2 blocks (conservative).
    found = False
    for gap in range(9, 16):
        obs = gap_map(gap)
        sa, la, _ = drive(planner(field_resolution_m=0.0), obs, (55.0, 20.0), (55, 100))
        coarse = planner()
        sb, lb, _ = drive(coarse, obs, (55.0, 20.0), (55, 100))
        assert sa == sb, gap  # reachability is the map grid's
        if sa == "reached":
            assert lb <= la * 1.1
        found = found or (coarse.stats.fine_fallbacks > 0 and sb == "reached")
    assert found  # some gap size exercised the fallback


def test_a_gap_the_conservative_blocks_close_is_planned_on_loose_blocks():
    # The gaps above: the fallback's field on loose blocks (a quarter of the map grid's cells) reaches the goal
    # as the map grid does, with a path as short; with gap_field: map_grid the fallback marches the map grid.
    loose = []
    for gap in range(9, 16):
        obs = gap_map(gap)
        sa, la, _ = drive(planner(field_resolution_m=0.0), obs, (55.0, 20.0), (55, 100))
        fast, grid = planner(), planner(gap_field="map_grid")
        sb, lb, _ = drive(fast, obs, (55.0, 20.0), (55, 100))
        sc, lc, _ = drive(grid, obs, (55.0, 20.0), (55, 100))
        assert sa == sb == sc, gap
        assert grid.stats.loose_fields == 0
        if fast.stats.loose_fields:
            assert sb == "reached" and lb <= la * 1.1, (gap, lb, la)
            assert fast.stats.fmm_cells < grid.stats.fmm_cells, gap
            loose.append(gap)
    assert loose, "no gap exercised the loose fallback"
    with pytest.raises(ConfigError, match="gap_field"):
        PlannerConfig(gap_field="bilinear")


def test_a_loose_field_through_a_closed_doors_neck_is_replaced_by_the_map_grid():
    # A door just too narrow for the robot (its dilated jambs meet in a one-cell neck) beside a sliver the robot
    # fits through. Loose blocks straddle the neck: their field leads to the closed door, where the robot would
    # wait for ever; the descent check sees the map-grid path stop there and the fallback marches the map grid.
    obs = np.zeros((120, 120), bool)
    obs[:, 60] = True
    obs[50:57, 60] = False
    obs[100:109, 60] = False
    kw = {"robot_radius_m": 0.1525}  # + 0.05 clearance: 4.05 cells
    p = planner(**kw)
    p.set_map(obs)
    trav = p.traversable
    assert not trav[50:57, 60].any() and trav[53, 57:60].all() and trav[53, 61:64].all()  # the neck
    loose, *_ = coarse_field(trav, (0, 120, 0, 120), (53, 100), p.factor, loose=True)
    grid = geodesic_distance(trav, (53, 100))
    assert loose[53, 20] < grid[53, 20] - 40  # the loose blocks leak through the neck
    sa, la, _ = drive(planner(field_resolution_m=0.0, **kw), obs, (53.0, 20.0), (53, 100))
    fast = planner(**kw)
    sb, lb, _ = drive(fast, obs, (53.0, 20.0), (53, 100))
    assert sa == sb == "reached" and lb <= la * 1.1, (sb, lb, la)
    assert fast.stats.fine_fallbacks >= 1


def test_incremental_dilation_equals_a_full_dilation():
    rng = np.random.default_rng(0)
    p = planner()
    m = np.zeros((120, 100), bool)
    for _ in range(200):
        m = m.copy()
        for _ in range(int(rng.integers(0, 4))):
            r, c = int(rng.integers(0, 120)), int(rng.integers(0, 100))
            m[r : r + int(rng.integers(1, 5)), c : c + int(rng.integers(1, 5))] = rng.random() < 0.7
        p.set_map(m)
        assert np.array_equal(p.traversable, ~dilate(m, p.radius_cells))


def straight_run(**kw) -> FMMPlanner:
    p = planner(crop_margin_m=0.0, **kw)
    p.set_map(np.zeros((60, 200), bool))
    p.step((30.0, 10.0), (30, 190))
    assert p.stats.fmm_calls == 1
    return p


def test_obstacles_beside_the_path_far_ahead_do_not_replan_but_on_it_they_do():
    p = straight_run()
    side = np.zeros((60, 200), bool)
    side[40:45, 150:160] = True  # 10 cells beside the straight path, 140 ahead: only the path matters there
    p.set_map(side)
    p.step((30.0, 11.0), (30, 190))
    assert p.stats.fmm_calls == 1
    on = side.copy()
    on[25:35, 150] = True  # across the path
    p.set_map(on)
    p.step((30.0, 12.0), (30, 190))
    assert p.stats.fmm_calls == 2


def test_replan_horizon_defers_a_blockage_far_ahead_until_the_robot_is_near():
    block = np.zeros((60, 200), bool)
    block[20:40, 150] = True  # across the path, 139 cells (7 m) ahead
    eager, lazy = straight_run(), straight_run(replan_horizon_m=2.0)
    for p in (eager, lazy):
        p.set_map(block)
        p.step((30.0, 11.0), (30, 190))
    assert eager.stats.fmm_calls == 2 and lazy.stats.fmm_calls == 1
    lazy.step((30.0, 100.0), (30, 190))  # 50 cells (2.5 m) before it: still beyond the horizon
    assert lazy.stats.fmm_calls == 1
    step = lazy.step((30.0, 112.0), (30, 190))  # 38 cells (1.9 m): replanned around it
    assert lazy.stats.fmm_calls == 2 and step.distance > 80


def test_field_factor_and_config_errors():
    assert PlannerConfig().field_factor(0.05) == 2
    assert PlannerConfig(field_resolution_m=0.15).field_factor(0.05) == 3
    assert PlannerConfig().field_factor(1 / 16) == 1  # a map already coarser than 0.1 m / 2: the map grid
    assert PlannerConfig(field_resolution_m=0).field_factor(0.05) == 1
    with pytest.raises(ConfigError, match="planner.field_resolution_m"):
        PlannerConfig(field_resolution_m=-0.1)
    with pytest.raises(ConfigError, match="planner.replan_horizon_m"):
        PlannerConfig(replan_horizon_m=-1)
