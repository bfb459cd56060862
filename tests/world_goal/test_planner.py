"""The FMM planner on hand-made grids: detours, thin walls, unreachable goals, caching, cropping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.config import ConfigError, from_dict
from shared.world.planner import FMMPlanner, PlannerConfig, dilate, frontier_mask, geodesic_distance

RES = 0.05
RADIUS = 0.15  # 3 cells


def drive(planner: FMMPlanner, obstacle: np.ndarray, start, goal, max_steps: int = 400, speed: float = 1.0):
    """Moves a point robot straight towards each waypoint, ``speed`` cells per step; returns (status, trail)."""
    pos = np.array(start, float)
    trail = [pos.copy()]
    for _ in range(max_steps):
        planner.set_map(obstacle)
        step = planner.step((pos[0], pos[1]), goal)
        if step.status != "ok":
            return step, np.array(trail)
        delta = np.array(step.waypoint) - pos
        n = np.linalg.norm(delta)
        pos = pos + delta * min(1.0, speed / max(n, 1e-9))
        trail.append(pos.copy())
    return step, np.array(trail)


def min_clearance(trail: np.ndarray, obstacle: np.ndarray) -> float:
    rr, cc = np.nonzero(obstacle)
    pts = np.stack([rr, cc], 1).astype(float)
    return float(min(np.min(np.linalg.norm(pts - p, axis=1)) for p in trail))


def wall_map() -> np.ndarray:
    obs = np.zeros((100, 100), bool)
    obs[0:80, 50] = True  # a one-cell wall with a passage at the bottom
    return obs


def make(**kw) -> FMMPlanner:
    kw.setdefault("clearance_margin_m", 0.0)  # exact geometry on hand-made grids
    return FMMPlanner(PlannerConfig(**kw), resolution=RES, robot_radius_m=RADIUS, goal_tolerance_m=0.1)


@pytest.mark.parametrize("replan", ["every_step", "on_change", "on_path"])
@pytest.mark.parametrize("crop", [0.0, 0.5])
def test_reaches_goal_around_a_wall(replan, crop):
    obs = wall_map()
    planner = make(replan=replan, crop_margin_m=crop)
    step, trail = drive(planner, obs, (20.0, 20.0), (20, 80))
    assert step.status == "reached" and not step.retargeted
    # It went round the end of the wall (row >= 80) and never came closer to it than the robot's radius.
    assert trail[:, 0].max() >= 80
    assert min_clearance(trail, obs) >= RADIUS / RES - 0.5
    # The path is a detour: at least start -> wall end -> goal.
    length = np.sum(np.linalg.norm(np.diff(trail, axis=0), axis=1))
    assert length >= 2 * math.dist((20, 20), (83, 50)) - 2
    if crop:  # a 10-cell window cannot hold the detour: the planner fell back to the full map
        assert planner.stats.full_fallbacks >= 1


def test_never_passes_a_gap_narrower_than_the_robot():
    obs = np.zeros((100, 100), bool)
    obs[:, 50] = True
    obs[40:44, 50] = False  # a 4-cell gap; the robot is 6 cells wide
    planner = make(unreachable="fail")
    step, trail = drive(planner, obs, (20.0, 20.0), (20, 80))
    assert step.status == "unreachable" and math.isinf(step.distance)
    assert trail[:, 1].max() < 50
    # With a gap wider than the robot it goes through.
    obs[38:48, 50] = False  # 10 cells
    step, trail = drive(make(unreachable="fail"), obs, (20.0, 20.0), (20, 80))
    assert step.status == "reached" and trail[:, 1].max() > 50


def test_one_pixel_diagonal_wall_blocks_with_zero_radius():
    # An 8-connected diagonal wall of one-pixel width: no leak between its pixels even for a point robot.
    obs = np.zeros((60, 60), bool)
    idx = np.arange(60)
    obs[idx, 59 - idx] = True
    d = geodesic_distance(~dilate(obs, 0.0), (5, 5))
    assert np.isfinite(d[5, 5]) and np.isinf(d[54, 54])


def test_unreachable_goal_is_reported_or_retargeted():
    obs = np.zeros((80, 80), bool)
    obs[30:50, 30:50] = True  # a solid block; goal in its middle
    step, _ = drive(make(unreachable="fail"), obs, (10.0, 10.0), (40, 40))
    assert step.status == "unreachable"
    planner = make(unreachable="nearest")
    step, trail = drive(planner, obs, (10.0, 10.0), (40, 40))
    assert step.status == "reached" and step.retargeted
    assert planner.stats.retargets == 1
    # The retargeted cell is the reachable cell nearest the goal: just outside the dilated block.
    assert math.dist(step.target, (40, 40)) == pytest.approx(10 + RADIUS / RES + 1, abs=1.5)
    # A start enclosed on all sides cannot reach anything else.
    box = np.zeros((80, 80), bool)
    box[0:30, 28] = box[28, 0:30] = True
    step, _ = drive(make(unreachable="nearest"), box, (10.0, 10.0), (60, 60))
    assert step.status == "reached" and step.retargeted and max(step.target) < 28


@pytest.mark.parametrize("field_res", [0.0, 0.1])
def test_on_change_matches_every_step_and_saves_fmm_calls(field_res):
    obs = wall_map()
    a = make(replan="every_step", field_resolution_m=field_res)
    b = make(replan="on_change", field_resolution_m=field_res)
    sa, ta = drive(a, obs, (20.0, 20.0), (20, 80))
    sb, tb = drive(b, obs, (20.0, 20.0), (20, 80))
    assert sa.status == sb.status == "reached"
    if field_res == 0:
        np.testing.assert_allclose(ta, tb)
    else:  # the coarse field near the robot depends on the start area cleared at each computation
        assert len(ta) == len(tb) and np.abs(ta - tb).max() < 1.0
    assert b.stats.fmm_calls * 5 < a.stats.fmm_calls


@pytest.mark.parametrize("replan", ["on_change", "on_path"])
def test_new_obstacle_on_the_path_triggers_replanning(replan):
    obs = np.zeros((60, 60), bool)
    planner = make(replan=replan, crop_margin_m=0.0)
    planner.set_map(obs)
    planner.step((30.0, 20.0), (30, 55))
    calls = planner.stats.fmm_calls
    far = obs.copy()
    far[0:3, 0:3] = True  # behind the robot, farther from the goal: no replanning
    planner.set_map(far)
    planner.step((30.0, 21.0), (30, 55))
    assert planner.stats.fmm_calls == calls
    block = far.copy()
    block[20:40, 30] = True  # across the straight path
    planner.set_map(block)
    step = planner.step((30.0, 22.0), (30, 55))
    assert planner.stats.fmm_calls == calls + 1
    assert step.distance > 33 + 5


def test_on_path_ignores_obstacles_beside_the_path_that_on_change_replans_for():
    obs = np.zeros((60, 60), bool)
    side = obs.copy()
    side[45:50, 35:45] = True  # ahead of the robot (nearer the goal) but 15 cells beside the straight path
    calls = {}
    for replan in ("on_change", "on_path"):
        planner = make(replan=replan, crop_margin_m=0.0)
        planner.set_map(obs)
        planner.step((30.0, 20.0), (30, 55))
        planner.set_map(side)
        step = planner.step((30.0, 21.0), (30, 55))
        calls[replan] = planner.stats.fmm_calls
        assert step.status == "ok" and step.waypoint[0] == pytest.approx(30, abs=1)
    assert calls == {"on_change": 2, "on_path": 1}


def test_on_path_replans_once_the_robot_leaves_the_corridor():
    planner = make(replan="on_path", crop_margin_m=0.0)
    planner.set_map(np.zeros((60, 60), bool))
    planner.step((30.0, 20.0), (30, 55))
    planner.step((31.0, 21.0), (30, 55))  # still beside the path: the field is reused
    assert planner.stats.fmm_calls == 1
    planner.step((45.0, 21.0), (30, 55))  # pushed 15 cells off it
    assert planner.stats.fmm_calls == 2


def test_frontier_mask():
    explored = np.zeros((10, 10), bool)
    explored[2:6, 2:6] = True
    obstacle = np.zeros((10, 10), bool)
    obstacle[2:6, 2] = True  # the left edge is a wall
    f = frontier_mask(obstacle, explored)
    expected = np.zeros((10, 10), bool)
    expected[2, 3:6] = expected[5, 3:6] = expected[2:6, 5] = True
    np.testing.assert_array_equal(f, expected)


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="planner.lookahead_m"):
        PlannerConfig(lookahead_m=0)
    with pytest.raises(ConfigError, match="replan"):
        from_dict(PlannerConfig, {"replan": "sometimes"})
