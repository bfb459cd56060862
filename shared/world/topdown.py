"""Top-down pictures of an episode and video/GIF writing.

Two panels side by side, both on the agent's map grid: *truth* (the true floor plan, the area really
explored so far, the true trajectory and pose) and *agent* (the agent's own map, its odometry pose, the goal
and the planned path)::

    frames = []
    obs = env.reset(seed=0)
    for _ in range(n):
        obs, r, term, trunc, info = env.step(agent.act(obs, env))
        frames.append(render_env(env))
    write_video(frames, "episode.gif", fps=5)      # .gif (Pillow), .mp4 / .avi (OpenCV)

Arrays are (row, col) images; poses are (row, col, theta) in cells with theta measured from +col towards +row
(the world's convention: x = col, y = row).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

UNKNOWN = (110, 110, 110)
TRUE_FREE = (200, 200, 200)
TRUE_WALL = (35, 35, 35)
EXPLORED = (150, 215, 150)
AGENT_FREE = (235, 235, 235)
AGENT_OBSTACLE = (200, 45, 45)
TRAJECTORY = (40, 90, 230)
PATH = (255, 160, 0)
GOAL = (220, 0, 220)
ROBOT = (250, 210, 0)


def _rgb(shape: tuple[int, int], colour: tuple[int, int, int]) -> np.ndarray:
    img = np.empty((*shape, 3), np.uint8)
    img[:] = colour
    return img


def _check(name: str, a: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    if a is None:
        return None
    a = np.asarray(a)
    if a.shape != shape:
        raise ValueError(f"render_topdown: {name} has shape {a.shape}, expected {shape}")
    return a.astype(bool)


def _draw_overlays(img, scale, pose, goal, path, trajectory, traj_colour=TRAJECTORY) -> None:
    def pt(rc) -> tuple[int, int]:  # (row, col) in cells -> (x, y) pixel centre
        return int(round((rc[1] + 0.5) * scale)), int(round((rc[0] + 0.5) * scale))

    thick = max(1, int(round(scale)))
    if trajectory is not None and len(trajectory) > 1:
        pts = np.array([pt(p) for p in np.asarray(trajectory)[:, :2]], np.int32)
        cv2.polylines(img, [pts], False, traj_colour, thick, cv2.LINE_AA)
    if path is not None and len(path) > 1:
        pts = np.array([pt(p) for p in np.asarray(path)[:, :2]], np.int32)
        cv2.polylines(img, [pts], False, PATH, thick, cv2.LINE_AA)
    if goal is not None:
        cv2.circle(img, pt(goal), max(3, 3 * thick), GOAL, -1, cv2.LINE_AA)
    if pose is not None:
        r, c, th = float(pose[0]), float(pose[1]), float(pose[2])
        centre = pt((r, c))
        rad = max(3, 3 * thick)
        cv2.circle(img, centre, rad, ROBOT, -1, cv2.LINE_AA)
        tip = pt((r + 2.5 * rad / scale * math.sin(th), c + 2.5 * rad / scale * math.cos(th)))
        cv2.line(img, centre, tip, ROBOT, thick, cv2.LINE_AA)


def render_topdown(
    agent_obstacle: np.ndarray,
    agent_explored: np.ndarray,
    *,
    true_free: np.ndarray | None = None,
    true_explored: np.ndarray | None = None,
    true_pose: Sequence[float] | None = None,
    pose: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    path: np.ndarray | None = None,
    trajectory: np.ndarray | None = None,
    scale: float = 1.0,
    panels: bool = True,
) -> np.ndarray:
    """Renders uint8 RGB [H, W(x2), 3]; see the module docstring for the panels and conventions."""
    obstacle = np.asarray(agent_obstacle).astype(bool)
    if obstacle.ndim != 2:
        raise ValueError(f"render_topdown: agent_obstacle must be 2-D, got shape {obstacle.shape}")
    shape = obstacle.shape
    explored = _check("agent_explored", agent_explored, shape)
    true_free = _check("true_free", true_free, shape)
    true_explored = _check("true_explored", true_explored, shape)
    if scale <= 0:
        raise ValueError(f"render_topdown: scale must be > 0, got {scale}")
    size = (int(round(shape[1] * scale)), int(round(shape[0] * scale)))

    agent = _rgb(shape, UNKNOWN)
    agent[explored] = AGENT_FREE
    agent[obstacle] = AGENT_OBSTACLE
    agent = cv2.resize(agent, size, interpolation=cv2.INTER_NEAREST)

    truth = _rgb(shape, UNKNOWN)
    if true_free is not None:
        truth[true_free] = TRUE_FREE
        truth[~true_free] = TRUE_WALL
        if true_explored is not None:
            truth[true_free & true_explored] = EXPLORED
    elif true_explored is not None:
        truth[true_explored] = EXPLORED
    truth = cv2.resize(truth, size, interpolation=cv2.INTER_NEAREST)

    if not panels:
        # One panel: the agent's map over the truth where the agent has not mapped.
        mask = cv2.resize(explored.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
        truth[mask] = agent[mask]
        _draw_overlays(truth, scale, pose, goal, path, trajectory)
        return truth
    _draw_overlays(truth, scale, true_pose, None, None, trajectory)
    _draw_overlays(agent, scale, pose, goal, path, None)
    sep = np.full((size[1], max(2, int(scale * 2)), 3), 255, np.uint8)
    return np.concatenate([truth, sep, agent], axis=1)


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float = 5.0) -> Path:
    """Writes RGB frames to ``.gif`` (Pillow), ``.mp4`` (OpenCV mp4v) or ``.avi`` (OpenCV MJPG)."""
    path = Path(path)
    if not frames:
        raise ValueError(f"write_video: no frames to write to {path}")
    if fps <= 0:
        raise ValueError(f"write_video: fps must be > 0, got {fps}")
    h, w = frames[0].shape[:2]
    for i, f in enumerate(frames):
        if f.shape != (h, w, 3) or f.dtype != np.uint8:
            raise ValueError(f"write_video: frame {i} is {f.shape} {f.dtype}, expected ({h}, {w}, 3) uint8")
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image  # matplotlib depends on Pillow, so it is always there

        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    elif suffix in (".mp4", ".avi"):
        fourcc = cv2.VideoWriter_fourcc(*("mp4v" if suffix == ".mp4" else "MJPG"))
        writer = cv2.VideoWriter(str(path), fourcc, float(fps), (w, h))
        if not writer.isOpened():
            raise OSError(f"write_video: OpenCV cannot open a {suffix} writer for {path}")
        try:
            for f in frames:
                writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
    else:
        raise ValueError(f"write_video: {path}: unsupported extension {suffix!r} (use .gif, .mp4 or .avi)")
    if not path.exists() or path.stat().st_size == 0:
        raise OSError(f"write_video: {path} was not written")
    return path


def true_free_on_map(world) -> np.ndarray:
    """The true floor plan's free space resampled onto the world's map grid (bool [size, size])."""
    from shared.world.maps import plan_to_map_affine, resample_to_map

    plan, grid = world.plan, world.grid
    affine = plan_to_map_affine(plan.resolution, grid.resolution, np.asarray(world.map_origin_m, float))
    return resample_to_map(plan.free.view(np.uint8), affine, grid.size).astype(bool)


def _pose_rc(pose, res: float) -> tuple[float, float, float]:
    return float(pose[1]) / res - 0.5, float(pose[0]) / res - 0.5, float(pose[2])


def render_env(env, trajectory: np.ndarray | None = None, scale: float = 1.0, crop: bool = True) -> np.ndarray:
    """Both panels for a :class:`~shared.world.goal.GoalEnv` (or anything with ``.world``, ``.target`` and
    ``.last_path``): true map and true explored area and pose | agent map, odometry pose, goal, planned path.
    ``trajectory``: true poses [n, 3] (map frame, metres) to draw; ``crop`` trims the map to the house."""
    world = env.world
    res = world.grid.resolution
    free = true_free_on_map(world)
    true_map = world.true_map()
    agent = world.agent_map
    traj = None
    if trajectory is not None and len(trajectory):
        traj = np.array([_pose_rc(p, res)[:2] for p in trajectory])
    obstacle, explored, tm = agent.obstacle, agent.explored, true_map[1].astype(bool)
    pose, tpose = _pose_rc(world.odom_pose, res), _pose_rc(world.true_pose, res)
    goal = getattr(env, "target", None)
    path = getattr(env, "last_path", None)
    if crop:
        rows, cols = np.nonzero(free)  # fixed per episode, so every frame of a video has one size
        if rows.size:
            m = 4
            r0, r1 = max(0, rows.min() - m), min(free.shape[0], rows.max() + m + 1)
            c0, c1 = max(0, cols.min() - m), min(free.shape[1], cols.max() + m + 1)
            free, obstacle, explored, tm = (a[r0:r1, c0:c1] for a in (free, obstacle, explored, tm))
            shift = np.array([r0, c0], float)
            pose = (pose[0] - r0, pose[1] - c0, pose[2])
            tpose = (tpose[0] - r0, tpose[1] - c0, tpose[2])
            goal = None if goal is None else (goal[0] - r0, goal[1] - c0)
            path = None if path is None or not len(path) else np.asarray(path, float) - shift
            traj = None if traj is None else traj - shift
    return render_topdown(obstacle, explored, true_free=free, true_explored=tm, true_pose=tpose, pose=pose,
                          goal=goal, path=path, trajectory=traj, scale=scale)
