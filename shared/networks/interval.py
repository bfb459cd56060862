"""The frames a decision observes, and what the robot knows of the moves between them (no ground truth).

A decision's interval holds one frame per low-level step; the observation keeps F of them
(:func:`sample_frame_indices`), pads shorter intervals (:func:`pad_rows`), and per kept frame counts the commanded
moves (:func:`moves_between`) and the bumps (:func:`bumps_between`) since the previous kept frame, and reads its
wall compass (:func:`wall_readings`). Used by shared/networks/observation.build_observation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np


def sample_frame_indices(n: int, f: int) -> np.ndarray:
    """The frames a decision observes: all ``n`` when n <= F, else F spread evenly, the last one included."""
    if n < 1:
        raise ValueError("frames: the interval has no frames")
    if n <= f:
        return np.arange(n)
    return np.ceil(np.arange(1, f + 1) * n / f).astype(np.int64) - 1


def pad_rows(rows: np.ndarray, f: int, fill: Any) -> np.ndarray:
    out = np.empty((f, *rows.shape[1:]), rows.dtype)
    out[: len(rows)] = rows
    out[len(rows) :] = fill if not isinstance(fill, str) else rows[-1]
    return out


def interval_rows(info_frames: Mapping[str, np.ndarray] | None, env_obs: Mapping[str, np.ndarray], key: str,
              spec: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sensor rows, odometry rows, the indices taken): the interval's frames, or the reset frame."""
    if info_frames is not None and len(info_frames.get("odometry", ())):
        if key not in info_frames:
            raise KeyError(f"info_frames: {key!r} is missing (enable it in the world: see the {spec.mode} mode)")
        idx = sample_frame_indices(len(info_frames["odometry"]), spec.frames)
        return np.asarray(info_frames[key])[idx], np.asarray(info_frames["odometry"], np.float32)[idx], idx
    if key not in env_obs:
        raise KeyError(f"env_obs: {key!r} is missing (enable it in the world: see the {spec.mode} mode)")
    if "pose" not in env_obs:
        raise KeyError("env_obs: 'pose' is missing")
    return np.asarray(env_obs[key])[None], np.asarray(env_obs["pose"], np.float32).reshape(1, 3), np.zeros(1, int)


def moves_between(info_frames: Mapping[str, np.ndarray] | None, idx: np.ndarray, f: int) -> np.ndarray:
    """[F, 3] counts of forward / left / right low-level actions between consecutive observed frames."""
    out = np.zeros((f, 3), np.uint8)
    if info_frames is None or not len(info_frames.get("odometry", ())):
        return out  # the reset frame: no move led to it
    if "action" not in info_frames:
        raise KeyError("info_frames: 'action' is missing (GoalEnv records each low-level action)")
    actions = np.asarray(info_frames["action"]).astype(np.int64)
    onehot = np.zeros((len(actions), 3), np.int64)
    onehot[np.arange(len(actions)), np.clip(actions, 0, 2)] = 1
    out[: len(idx)] = counts_between(onehot, idx)
    return out


def bumps_between(info_frames: Mapping[str, np.ndarray] | None, idx: np.ndarray, f: int) -> np.ndarray:
    """[F] forward moves the bump sensor stopped between consecutive observed frames."""
    out = np.zeros(f, np.uint8)
    if info_frames is None or not len(info_frames.get("odometry", ())):
        return out
    if "collision" not in info_frames:
        raise KeyError("info_frames: 'collision' is missing (GoalEnv records each low-level step's bump)")
    out[: len(idx)] = counts_between(np.asarray(info_frames["collision"]).astype(np.int64)[:, None], idx)[:, 0]
    return out


def wall_readings(info_frames: Mapping[str, np.ndarray] | None, env_obs: Mapping[str, np.ndarray],
           idx: np.ndarray) -> np.ndarray:
    """[n, 2] float32: the observed frames' wall compass (or the reset frame's)."""
    if info_frames is not None and len(info_frames.get("odometry", ())):
        source, rows = info_frames, lambda x: np.asarray(x, np.float32)[idx]
    else:
        source, rows = env_obs, lambda x: np.asarray(x, np.float32).reshape(1, 2)
    if "scan_walls" not in source:
        raise KeyError("'scan_walls' is missing: mapper.manhattan needs the world's wall compass "
                       "(world.wall_compass: true)")
    return rows(source["scan_walls"])


def counts_between(per_step: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Sums of per-step rows [n, k] after the previous observed frame up to and including each of idx."""
    cum = np.concatenate([np.zeros((1, per_step.shape[1]), np.int64), np.cumsum(per_step, 0)])
    prev = np.concatenate([[-1], idx[:-1]])
    return np.minimum(cum[idx + 1] - cum[prev + 1], 255).astype(np.uint8)
