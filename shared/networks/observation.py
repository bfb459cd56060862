"""The per-decision observation: from GoalEnv outputs (and the agent's carry) to the arrays stored in
segments and fed to h. Nothing here reads ground truth; the true poses of the frames are *targets*
(:func:`frame_targets`, stored as ``aux/*``, never fed to the network).

Modes (``model.observation.mode``):

- ``scan`` (default): each low-level frame's egocentric range-scan patch (the current scan alone, robot
  frame: shared/world/scanpatch.py) with that frame's odometry pose. SLAMuZero's mapper registers them.
- ``rgb``: each frame's first-person RGB image with its odometry pose (F frames sampled from the interval).
- ``map`` (debugging only, off by default): the world's *classical* occupancy map (range readings placed at
  the odometry pose) and the odometry pose. Results of this mode must say that h was fed the classical map.

Fields per step (``SegmentLayout.obs_shapes = ObservationSpec.obs_shapes()``); F = frames, M = map size,
R x C = patch size:

===========  ==================  =======  ===========================================================
name         shape               dtype    meaning
===========  ==================  =======  ===========================================================
patch        [F, R, C]           uint8    scan: each frame's patch (0 free, 1 unknown, 2 obstacle)
rgb          [F, 3, H, H]        uint8    rgb: each frame's image
frame_odom   [F, 3]              float32  scan/rgb: odometry pose (x, y, theta) of each frame
frame_mask   [F]                 uint8    scan/rgb: 1 for real frames (a prefix), 0 for padding
frame_moves  [F, 3]              uint8    scan/rgb: forward / left / right moves commanded since the
                                          previously observed frame (the robot's own commands)
frame_bumps  [F]                 uint8    scan/rgb: of those, the forward moves its bump sensor stopped
prev_map     [2, M, M]           float16  SLAMuZero: the network's own map of the previous decision
prev_pose    [3]                 float32  scan/rgb SLAMuZero: its corrected pose there (the belief)
prev_odom    [3]                 float32  scan/rgb SLAMuZero: the odometry pose there
prev_ego     [2, R, C]           float16  scan/rgb SLAMuZero: its egocentric prediction of the last frame
frame_walls  [F, 2]              float32  mapper.manhattan: each frame's wall compass R (cos 4 phi, sin 4 phi)
goal_gains   [A]                 float32  model.gain_input: the env's own-map gain estimate of each goal (m2)
occ_map      [2, M, M]           uint8    map mode only: the world's classical map
pose         [3]                 float32  map mode only: the odometry pose at the decision
===========  ==================  =======  ===========================================================

The agent's loop (``carry`` is what it keeps from the previous decision; see actors/slam_carry.py)::

    spec = ObservationSpec.from_config(model_cfg)
    env_obs, frames, carry = env.reset(), None, None
    while True:
        o = build_observation(frames, env_obs, carry, spec)       # numpy, stored in the segment
        root = root_inference(model, [o])                          # map, pose, per-frame patches
        carry = next_carry(o, env_rows(root, 0), spec, carry)       # decoded map, belief, odometry, ...
        env_obs, r, term, trunc, info = env.step(goal, ...)
        frames = info["frames"]                                    # what the agent sensed, never info["truth"]
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from shared.world.maps import UNKNOWN

from .config import ModelConfig
from .interval import (  # noqa: F401
    bumps_between,
    counts_between,
    interval_rows,
    moves_between,
    pad_rows,
    sample_frame_indices,
    wall_readings,
)
from .observation_tensors import collate, features_to_pose, patch_planes, pose_features  # noqa: F401 (re-exported)

Shapes = tuple[tuple[str, tuple[int, ...], str], ...]


@dataclass(frozen=True)
class ObservationSpec:
    """Which fields the observation has, and their shapes, for one model config."""

    mode: str
    map_size: int
    frames: int
    rgb_size: int
    patch_rows: int
    patch_cols: int
    patch_resolution_m: float
    pose_scale_m: float
    has_slam: bool = True
    planning_resolution_m: float = 0.1  # the agent's fine planning map (actors/slam_carry.py)
    walls: bool = False  # the frames' wall compass (mapper.manhattan; shared/world/walls.py)
    gain_input: bool = False  # the env's own-map gain estimate per goal (model.gain_input)
    num_goals: int = 64

    @classmethod
    def from_config(cls, cfg: ModelConfig) -> ObservationSpec:
        o = cfg.observation
        return cls(o.mode, o.map_size, o.frames, o.rgb_size, o.patch_rows, o.patch_cols, o.patch_resolution_m,
                   o.pose_scale_m, cfg.has_slam, cfg.mapper.planning_resolution_m, cfg.mapper.manhattan,
                   cfg.gain_input, cfg.num_actions)

    @property
    def frame_mode(self) -> bool:
        return self.mode != "map"

    @property
    def registers(self) -> bool:
        """SLAMuZero on per-frame sensing: the mapper's carry (prev_pose, prev_odom, prev_ego) is observed."""
        return self.frame_mode and self.has_slam

    def obs_shapes(self) -> Shapes:
        """(name, per-step shape, numpy dtype) for SegmentLayout.obs_shapes."""
        gains = (("goal_gains", (self.num_goals,), "float32"),) if self.gain_input else ()
        m, f, r, c = self.map_size, self.frames, self.patch_rows, self.patch_cols
        if not self.frame_mode:
            return (("occ_map", (2, m, m), "uint8"), ("prev_map", (2, m, m), "float16"), ("pose", (3,), "float32"),
                    *gains)
        shapes: list[tuple[str, tuple[int, ...], str]] = []
        if self.mode == "scan":
            shapes.append(("patch", (f, r, c), "uint8"))
        else:
            shapes.append(("rgb", (f, 3, self.rgb_size, self.rgb_size), "uint8"))
        shapes += [("frame_odom", (f, 3), "float32"), ("frame_mask", (f,), "uint8"), ("frame_moves", (f, 3), "uint8"),
                   ("frame_bumps", (f,), "uint8")]
        if self.registers:
            shapes += [
                ("prev_map", (2, m, m), "float16"),
                ("prev_pose", (3,), "float32"),
                ("prev_odom", (3,), "float32"),
                ("prev_ego", (2, r, c), "float16"),
            ]
            if self.walls:
                shapes.append(("frame_walls", (f, 2), "float32"))
        return tuple(shapes) + gains

    def core_shapes(self) -> Shapes:
        """Core-only training targets (``SegmentLayout.core_shapes``, never fed to the network).

        ``aux/frame_true_pose`` [F + 1, 3]: the true pose at the previous decision, then of each frame (padding
        repeats the last); rgb mode adds ``aux/frame_patch`` [F, R, C], each frame's range-scan patch as the
        target of the learned RGB -> patch projection."""
        if not self.registers:
            return ()
        shapes: list[tuple[str, tuple[int, ...], str]] = [("aux/frame_true_pose", (self.frames + 1, 3), "float32")]
        if self.mode == "rgb":
            shapes.append(("aux/frame_patch", (self.frames, self.patch_rows, self.patch_cols), "uint8"))
        return tuple(shapes)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _, _ in self.obs_shapes())


def resize_map(grid: np.ndarray, size: int) -> np.ndarray:
    """uint8/bool [2, S, S] (obstacle, explored) -> uint8 [2, size, size].

    A cell is an obstacle if any fine cell in it is (thin walls must survive downscaling) and explored
    if at least half of it is.
    """
    grid = np.asarray(grid)
    if grid.ndim != 3 or grid.shape[0] != 2:
        raise ValueError(f"map: expected [2, S, S], got shape {grid.shape}")
    if grid.shape[1:] == (size, size):
        return (grid > 0).astype(np.uint8)
    frac = np.stack(
        [cv2.resize((c > 0).astype(np.float32), (size, size), interpolation=cv2.INTER_AREA) for c in grid]
    )
    return np.stack([frac[0] > 1e-6, frac[1] >= 0.5 - 1e-6]).astype(np.uint8)


def build_observation(
    info_frames: Mapping[str, np.ndarray] | None,
    env_obs: Mapping[str, np.ndarray],
    carry: Mapping[str, np.ndarray] | None,
    spec: ObservationSpec,
) -> dict[str, np.ndarray]:
    """GoalEnv outputs -> one decision's observation (numpy, dtypes as in obs_shapes).

    info_frames: ``info["frames"]`` of the previous GoalEnv.step (None right after reset: the reset frame
    alone); env_obs: the GoalEnv observation ("pose" = odometry, and "scan_patch" / "rgb" / "agent_map" as
    the mode needs); carry: the agent's state from the previous decision's root inference (``map`` [2, M, M];
    scan/rgb SLAMuZero also ``pose``, ``odom`` [3] and ``ego`` [2, R, C]), None at an episode start.
    """
    m = spec.map_size
    out: dict[str, np.ndarray] = {}
    if not spec.frame_mode:
        if "agent_map" not in env_obs:
            raise KeyError("env_obs: 'agent_map' is missing (the classical-map observation needs it)")
        if "pose" not in env_obs:
            raise KeyError("env_obs: 'pose' is missing")
        out["occ_map"] = resize_map(env_obs["agent_map"], m)
        out["prev_map"] = _prev_map(carry, m)
        out["pose"] = np.asarray(env_obs["pose"], np.float32).reshape(3)
        return _with_gains(out, env_obs, spec)
    f, r, c = spec.frames, spec.patch_rows, spec.patch_cols
    if spec.mode == "scan":
        rows, odom, idx = interval_rows(info_frames, env_obs, "scan_patch", spec)
        if rows.shape[1:] != (r, c):
            raise ValueError(f"scan_patch: expected [{r}, {c}] (model.observation.patch_*), got {rows.shape[1:]}")
        out["patch"] = pad_rows(rows.astype(np.uint8), f, UNKNOWN)
    else:
        rows, odom, idx = interval_rows(info_frames, env_obs, "rgb", spec)
        s = spec.rgb_size
        picked = [x if x.shape[:2] == (s, s) else cv2.resize(x, (s, s), interpolation=cv2.INTER_AREA) for x in rows]
        out["rgb"] = pad_rows(np.ascontiguousarray(np.stack(picked).transpose(0, 3, 1, 2)).astype(np.uint8), f, 0)
    n = len(odom)
    out["frame_odom"] = pad_rows(odom, f, "last")  # padding repeats the last pose: zero motion
    out["frame_mask"] = (np.arange(f) < n).astype(np.uint8)
    out["frame_moves"] = moves_between(info_frames, idx, f)
    out["frame_bumps"] = bumps_between(info_frames, idx, f)
    if spec.registers and spec.walls:
        out["frame_walls"] = pad_rows(wall_readings(info_frames, env_obs, idx), f, 0.0)
    if spec.registers:
        out["prev_map"] = _prev_map(carry, m)
        if carry is None:  # episode start: the belief starts at the odometry, which starts at the truth
            out["prev_pose"] = odom[0].copy()
            out["prev_odom"] = odom[0].copy()
            out["prev_ego"] = np.zeros((2, r, c), np.float16)
        else:
            out["prev_pose"] = _vec3(carry, "pose")
            out["prev_odom"] = _vec3(carry, "odom")
            ego = np.asarray(carry["ego"], np.float32)
            if ego.shape != (2, r, c):
                raise ValueError(f"carry['ego']: expected shape {(2, r, c)}, got {ego.shape}")
            out["prev_ego"] = ego.astype(np.float16)
    return _with_gains(out, env_obs, spec)


def _with_gains(out: dict[str, np.ndarray], env_obs: Mapping[str, np.ndarray],
                spec: ObservationSpec) -> dict[str, np.ndarray]:
    """model.gain_input: the env's own-map gain estimate of every goal (GoalEnv obs['goal_gains'])."""
    if spec.gain_input:
        if "goal_gains" not in env_obs:
            raise KeyError("env_obs: 'goal_gains' is missing (model.gain_input needs goal.gain_estimate: true)")
        gains = np.asarray(env_obs["goal_gains"], np.float32).reshape(-1)
        if gains.shape != (spec.num_goals,):
            raise ValueError(
                f"env_obs['goal_gains']: expected [{spec.num_goals}] (model.num_actions), got {gains.shape}"
            )
        out["goal_gains"] = gains
    return out


def frame_targets(
    truth_frames: Mapping[str, np.ndarray] | None,
    prev_true_pose: np.ndarray,
    spec: ObservationSpec,
    info_frames: Mapping[str, np.ndarray] | None = None,
    env_obs: Mapping[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """The ``aux/*`` training targets of one decision (empty unless the spec registers).

    truth_frames: ``info["truth"]["frames"]`` of the previous GoalEnv.step (None right after reset);
    prev_true_pose: the true pose at the previous decision (at reset: the true start pose). Frames are picked
    as build_observation picks them. rgb mode also stores each frame's scan patch (from ``info_frames``, or
    ``env_obs`` at reset; without it the reset frame's target is all unknown, which the loss skips) as the
    target of the RGB projection.
    """
    if not spec.registers:
        return {}
    f = spec.frames
    prev = np.asarray(prev_true_pose, np.float32).reshape(1, 3)
    if truth_frames is not None and len(truth_frames.get("true_pose", ())):
        poses = np.asarray(truth_frames["true_pose"], np.float32)
        idx = sample_frame_indices(len(poses), f)
        poses = poses[idx]
    else:
        idx, poses = np.zeros(1, int), prev.copy()
    out = {"aux/frame_true_pose": pad_rows(np.concatenate([prev, poses]), f + 1, "last")}
    if spec.mode == "rgb":
        if info_frames is not None and len(info_frames.get("odometry", ())):
            if "scan_patch" not in info_frames:
                raise KeyError("info_frames: 'scan_patch' is missing (rgb mode trains its projection on it)")
            rows = np.asarray(info_frames["scan_patch"])[idx]
        elif env_obs is not None and "scan_patch" in env_obs:
            rows = np.asarray(env_obs["scan_patch"])[None]
        else:  # the reset frame without its observation: no target (all unknown; the ego loss skips it)
            rows = np.full((1, spec.patch_rows, spec.patch_cols), UNKNOWN, np.uint8)
        out["aux/frame_patch"] = pad_rows(rows.astype(np.uint8), f, UNKNOWN)
    return out


def _prev_map(carry: Mapping[str, np.ndarray] | None, m: int) -> np.ndarray:
    if carry is None or carry.get("map") is None:
        return np.zeros((2, m, m), np.float16)
    prev = np.asarray(carry["map"], dtype=np.float32)
    if prev.shape != (2, m, m):
        raise ValueError(f"carry['map'] (prev_map): expected shape {(2, m, m)}, got {prev.shape}")
    return prev.astype(np.float16)


def _vec3(carry: Mapping[str, np.ndarray], key: str) -> np.ndarray:
    if key not in carry:
        raise KeyError(f"carry: {key!r} is missing")
    return np.asarray(carry[key], np.float32).reshape(3).copy()
