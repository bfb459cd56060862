"""GoalEnv.step(pose_correction=...): planning with a believed pose; info["timing"]; the lazy last_path."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from shared.world.goal import FORWARD, TURN_LEFT, GoalConfig, GoalEnv, PoseCorrection
from shared.world.goal_planning import belief_box, odom_box

from .fakes import FakeWorld


def room(size: int = 100) -> np.ndarray:
    free = np.ones((size, size), bool)
    free[:2] = free[-2:] = free[:, :2] = free[:, -2:] = False
    return free


def play(correction, goals=((50, 60), (80, 80), (20, 70)), hidden=None, **cfg):
    free = room()
    env = GoalEnv(FakeWorld(free, start_rc=(50, 20), hidden=hidden), GoalConfig(**cfg))
    env.reset(seed=3)
    infos = []
    for g in goals:
        *_, info = env.step(g, pose_correction=correction)
        infos.append(info)
    return env, infos


def test_a_zero_correction_equals_none():
    hidden = np.zeros((100, 100), bool)
    hidden[35:65, 45] = True  # collisions, marks and escapes take part too
    a, ia = play(None, hidden=hidden)
    b, ib = play(PoseCorrection(), hidden=hidden)
    c, ic = play((0.0, 0.0, 0.0), hidden=hidden)
    for x, y in zip(ia, ib):
        np.testing.assert_array_equal(x["truth"]["frames"]["true_pose"], y["truth"]["frames"]["true_pose"])
        np.testing.assert_array_equal(x["frames"]["action"], y["frames"]["action"])
        assert x["planner"] == y["planner"] and x["target_cell"] == y["target_cell"]
    assert sum(i["collisions"] for i in ia) >= 1
    np.testing.assert_array_equal(a.collision_map, b.collision_map)
    np.testing.assert_array_equal(a.last_path, c.last_path)
    assert ic[-1]["truth"]["frames"]["true_pose"].tolist() == ia[-1]["truth"]["frames"]["true_pose"].tolist()


def test_a_translation_shifts_robot_rc_and_where_the_goal_is_reached():
    env, _ = play(None, goals=())
    odom_rc = env.robot_rc()
    # belief = odometry + (0.5 m in x, -0.25 m in y): 10 columns right, 5 rows up on the 0.05 m grid
    *_, info = env.step((50, 60), pose_correction=(0.5, -0.25, 0.0))
    shift = PoseCorrection(0.5, -0.25, 0.0)
    r, c = env.robot_rc()
    x, y, _ = env.world.odom_pose
    assert (r, c) == pytest.approx((y / 0.05 - 0.5 - 5, x / 0.05 - 0.5 + 10))
    assert env.believed_pose() == pytest.approx(shift.apply(env.world.odom_pose))
    assert odom_rc == pytest.approx((50, 20))
    # The goal is reached in the belief frame, so the robot itself stops 10 columns short of it.
    for _ in range(3):
        if info["planner"] == "reached":
            break
        *_, info = env.step((50, 60), pose_correction=shift)
    assert info["planner"] == "reached"
    assert math.hypot(r - 50, c - 60) > 0 and abs(x / 0.05 - 0.5 - 50) <= 0.3 / 0.05 + 1
    rr, cc = env.robot_rc()
    assert math.hypot(rr - 50, cc - 60) <= 0.3 / 0.05 + 1e-6
    # Without the correction the believed pose is the odometry again.
    env.step((50, 60))
    assert env.believed_pose() == pytest.approx(env.world.odom_pose)


def test_a_rotation_rotates_position_and_heading():
    env, _ = play(None, goals=())
    x, y, th = env.world.odom_pose
    quarter = PoseCorrection(0.0, 0.0, math.pi / 2)
    bx, by, bth = quarter.apply((x, y, th))
    assert (bx, by) == pytest.approx((-y, x)) and bth == pytest.approx(th + math.pi / 2)
    assert PoseCorrection(0, 0, 3.0).apply((0, 0, 1.0))[2] == pytest.approx(4.0 - 2 * math.pi)  # wrapped
    # Rotating about the robot itself (translation compensating): same cell, heading +90 deg (facing +y, rows
    # down). A goal straight ahead along +x in the odometry frame is then 90 deg to the left: the controller
    # turns (left = decreasing theta) instead of driving forward.
    about_robot = PoseCorrection(x + y, y - x, math.pi / 2)  # p - R p for R = +90 deg
    assert about_robot.apply(env.world.odom_pose)[:2] == pytest.approx([x, y])
    *_, info = env.step((50, 60), pose_correction=about_robot)
    assert info["frames"]["action"][0] == TURN_LEFT
    plain, _ = play(None, goals=())
    *_, info = plain.step((50, 60))
    assert info["frames"]["action"][0] == FORWARD


def test_bad_corrections_are_refused():
    env, _ = play(None, goals=())
    with pytest.raises(ValueError, match="pose_correction"):
        env.step(0, pose_correction=(1.0, 2.0))
    with pytest.raises(ValueError, match="pose_correction.dtheta"):
        env.step(0, pose_correction=(0.0, 0.0, float("nan")))


class SlowWorld(FakeWorld):
    def step(self, action: int):
        time.sleep(0.002)
        return super().step(action)


def test_timing_splits_planning_from_world_steps():
    env = GoalEnv(SlowWorld(room(), start_rc=(50, 20)), GoalConfig(max_low_level_steps=10))
    env.reset(seed=0)
    plan_step = env.planner.step

    def slow_plan(*a, **k):
        time.sleep(0.001)
        return plan_step(*a, **k)

    env.planner.step = slow_plan
    t0 = time.perf_counter()
    *_, info = env.step((50, 90))
    wall = time.perf_counter() - t0
    n = info["low_level_steps"]
    t = info["timing"]
    assert set(t) == {"plan_s", "world_s"} and n == 10
    assert t["world_s"] >= 0.002 * n and t["plan_s"] >= 0.001 * n
    assert t["plan_s"] + t["world_s"] <= wall


def test_last_path_is_drawn_from_where_the_decision_ended():
    env, _ = play(None, goals=(), max_low_level_steps=5)
    env.step((50, 90), stop_when_explored=False)
    path = env.last_path
    assert path.shape[1] == 2 and len(path) > 10
    r, c = env.robot_rc()
    assert tuple(path[0]) == (round(r), round(c))
    assert abs(path[-1][1] - 90) <= 2 and env.last_path is path  # computed once


def test_inverse_undoes_a_correction_and_the_boxes_contain_the_moved_cells():
    c = PoseCorrection(0.31, -0.17, 0.4)
    p = np.array([3.2, 4.7, -2.9])
    back = c.inverse().apply(c.apply(p))
    assert back[:2] == pytest.approx(p[:2]) and math.remainder(back[2] - p[2], 2 * math.pi) == pytest.approx(0)
    assert PoseCorrection().inverse().apply(p) == pytest.approx(p)
    res, size, box = 0.05, 240, (60, 90, 100, 140)
    moved = belief_box(box, c, res, size)
    for r, col in [(60, 100), (89, 139), (75, 120)]:  # cells of the box land inside the moved box
        x, y = c.apply(((col + 0.5) * res, (r + 0.5) * res, 0.0))[:2] / res
        assert moved[0] <= int(y) < moved[1] and moved[2] <= int(x) < moved[3]
    src = odom_box(moved, c, res, size)  # and the box is inside what the moved box shows
    assert src[0] <= box[0] and src[1] >= box[1] and src[2] <= box[2] and src[3] >= box[3]
    assert belief_box((0, 5, 0, 5), PoseCorrection(-2.0, -2.0, 0.0), res, size) is None  # moved off the grid
