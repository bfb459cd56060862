"""The top-down renderer and the video/GIF writer."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from PIL import Image

from shared.world import topdown
from shared.world.topdown import render_topdown, write_video


def scene():
    free = np.ones((40, 50), bool)
    free[:, 0] = free[:, -1] = free[0] = free[-1] = False
    explored = np.zeros_like(free)
    explored[5:20, 5:30] = True
    obstacle = np.zeros_like(free)
    obstacle[5:20, 29] = True
    return free, explored, obstacle


def test_render_colours_and_overlays():
    free, explored, obstacle = scene()
    img = render_topdown(
        obstacle, explored, true_free=free, true_explored=explored, true_pose=(10, 10, 0.0),
        pose=(10, 10, 0.0), goal=(30, 40), path=np.array([[10, 10], [30, 40]]), scale=2, panels=True,
    )
    w = 50 * 2
    assert img.shape == (80, 2 * w + 4, 3) and img.dtype == np.uint8
    truth, agent = img[:, :w], img[:, w + 4 :]
    assert tuple(truth[0, 0]) == topdown.TRUE_WALL
    assert tuple(truth[2 * 30, 2 * 10]) == topdown.TRUE_FREE  # free, unexplored
    assert tuple(truth[2 * 15, 2 * 20]) == topdown.EXPLORED
    assert tuple(agent[2 * 15, 2 * 29 + 1]) == topdown.AGENT_OBSTACLE
    assert tuple(agent[2 * 35, 2 * 5]) == topdown.UNKNOWN
    assert tuple(agent[2 * 30 + 1, 2 * 40 + 1]) == topdown.GOAL
    assert tuple(agent[2 * 10 + 1, 2 * 10 + 1]) == topdown.ROBOT
    # The heading line points along +col for theta = 0 (drawn right of the robot, not below it).
    assert tuple(agent[21, 2 * 10 + 12]) == topdown.ROBOT
    assert tuple(agent[2 * 10 + 12, 21]) != topdown.ROBOT
    # The path is drawn between robot and goal.
    mid = agent[2 * 20 + 1, 2 * 25 - 3 : 2 * 25 + 4]
    assert (mid == topdown.PATH).all(axis=1).any()


def test_single_panel_and_bad_shapes():
    free, explored, obstacle = scene()
    img = render_topdown(obstacle, explored, true_free=free, panels=False)
    assert img.shape == (40, 50, 3)
    with pytest.raises(ValueError, match="true_free has shape"):
        render_topdown(obstacle, explored, true_free=free[:10])


@pytest.mark.parametrize("suffix", [".gif", ".avi", ".mp4"])
def test_write_video(tmp_path, suffix):
    frames = [np.full((32, 48, 3), 20 * i, np.uint8) for i in range(6)]
    out = write_video(frames, tmp_path / f"ep{suffix}", fps=4)
    assert out.stat().st_size > 100
    if suffix == ".gif":
        with Image.open(out) as im:
            assert im.n_frames == 6 and im.size == (48, 32)
    else:
        cap = cv2.VideoCapture(str(out))
        n = 0
        while cap.read()[0]:
            n += 1
        cap.release()
        assert n == 6


def test_write_video_errors(tmp_path):
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "a.gif")
    with pytest.raises(ValueError, match="unsupported extension"):
        write_video([np.zeros((4, 4, 3), np.uint8)], tmp_path / "a.webm")
    with pytest.raises(ValueError, match="frame 1"):
        write_video([np.zeros((4, 4, 3), np.uint8), np.zeros((5, 4, 3), np.uint8)], tmp_path / "a.gif")
