"""SLAM quality figures: IoU, Active Neural SLAM's map accuracy in m^2, pose error; dead reckoning's too."""

import math

import numpy as np
import pytest

from shared.world.slam_metrics import dead_reckoning_figures, map_accuracy_m2, map_iou, pose_error, slam_figures

from .helpers import goal_env, random_intervals


def maps():
    true = np.zeros((2, 4, 4), np.uint8)
    true[1, :2] = 1  # 8 cells explored
    true[0, 0, :2] = 1  # 2 of them obstacles
    pred = np.zeros((2, 4, 4), np.float32)
    pred[1, :3, :2] = 0.9  # 6 explored, 4 of them right
    pred[0, 0, 0] = 0.8  # one right obstacle
    pred[0, 1, 1] = 0.7  # one wrong
    return pred, true


def test_iou_and_accuracy_on_known_maps():
    pred, true = maps()
    iou = map_iou(pred, true)
    assert iou["iou_obstacle"] == pytest.approx(1 / 3)  # {(0,0)} / {(0,0), (0,1), (1,1)}
    assert iou["iou_explored"] == pytest.approx(4 / 10)
    # explored in both: (0,0) (0,1) (1,0) (1,1); labels agree at (0,0) and (1,0)
    assert map_accuracy_m2(pred, true, cell_m2=0.5) == pytest.approx(2 * 0.5)
    assert map_iou(np.zeros((2, 3, 3)), np.zeros((2, 3, 3), np.uint8)) == {"iou_obstacle": 1.0, "iou_explored": 1.0}
    with pytest.raises(ValueError, match="2, M, M"):
        map_iou(np.zeros((3, 4, 4)), true)


def test_pose_error_wraps_the_heading():
    assert pose_error([1.0, 2.0, math.pi - 0.1], [4.0, 6.0, -math.pi + 0.1]) == pytest.approx((5.0, math.degrees(0.2)))
    pred, true = maps()
    figs = slam_figures(pred, np.array([1.0, 1.0, 0.0]), true, np.array([1.0, 2.0, 0.5]), cell_m2=1.0)
    assert set(figs) == {"iou_obstacle", "iou_explored", "accuracy_m2", "pose_err_m", "pose_err_deg"}
    assert figs["pose_err_m"] == pytest.approx(1.0) and figs["pose_err_deg"] == pytest.approx(math.degrees(0.5))


def test_dead_reckoning_is_perfect_without_noise_and_drifts_with_it():
    exact = goal_env(1, noise=False)
    random_intervals(exact, 1, 6)
    figs = dead_reckoning_figures(exact.world, 32)
    assert figs["pose_err_m"] < 1e-6 and figs["pose_err_deg"] < 1e-6
    assert figs["iou_obstacle"] == 1.0 and figs["iou_explored"] == 1.0 and figs["accuracy_m2"] > 5.0
    noisy = goal_env(1, noise=True)
    random_intervals(noisy, 1, 6)
    drift = dead_reckoning_figures(noisy.world, 32)
    assert drift["pose_err_m"] > 0.01 and drift["iou_obstacle"] < 1.0


def test_episode_figures_score_the_belief_of_the_last_decision_next_to_dead_reckoning():
    from shared.world.slam_metrics import episode_figures

    env = goal_env(2, noise=True)
    random_intervals(env, 2, 4)
    w = env.world
    then, odom = w.true_pose.copy(), w.odom_pose.copy()
    figs = episode_figures(w.true_map(32).astype(np.float32), then, w, then, odom)  # a perfect estimate
    assert figs["slam_iou_obstacle"] == 1.0 and figs["slam_pose_err_m"] == 0.0
    assert figs["dr_pose_err_m"] == pytest.approx(dead_reckoning_figures(w, 32)["pose_err_m"])
    assert set(figs) >= {"slam_iou_explored", "slam_accuracy_m2", "dr_iou_obstacle", "dr_accuracy_m2",
                         "dr_pose_err_deg"}
    assert episode_figures(None, None, w, then, odom) == {}


def test_episode_figures_without_the_decisions_odometry_score_dead_reckoning_at_the_end():
    from shared.world.slam_metrics import episode_figures

    env = goal_env(3, noise=False)
    random_intervals(env, 3, 3)
    figs = episode_figures(np.zeros((2, 32, 32), np.float32), None, env.world)  # map mode: no belief
    assert figs["dr_pose_err_m"] < 1e-9 and "slam_pose_err_m" not in figs
