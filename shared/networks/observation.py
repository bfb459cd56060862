"""The per-decision observation: from GoalEnv outputs to the arrays stored in segments and fed to h.

Fields (per step; SegmentLayout.obs_shapes = ObservationSpec.obs_shapes()):

=========  ===============  ========  ==========================================================
name       shape            dtype     meaning
=========  ===============  ========  ==========================================================
occ_map    [2, M, M]        uint8     world's own map from range readings (obstacle, explored);
                                      map mode, or rgb mode with use_occ_map
prev_map   [2, M, M]        float16   the SLAM decoder's map at the previous decision (zeros at
                                      the first decision: nothing explored)
pose       [3]              float32   odometry pose (x, y, theta) at the decision, map frame
rgb        [F, 3, H, H]     uint8     rgb mode: F frames sampled evenly from the interval, last one
                                      included (at reset: the reset frame repeated)
rgb_pose   [F, 3]           float32   rgb mode: the odometry pose of each frame
=========  ===============  ========  ==========================================================

The actor's loop::

    spec = ObservationSpec.from_config(model_cfg)
    obs, prev_map, frames = env.reset(), None, None
    while True:
        o = build_observation(frames, obs, prev_map, spec)       # numpy, stored in the segment
        out = model.initial_inference(collate([o], spec))         # torch
        prev_map = out.slam[0][0].numpy()                         # decoded map for the next decision
        obs, r, term, trunc, info = env.step(goal)
        frames = info["frames"]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from .config import ModelConfig


@dataclass(frozen=True)
class ObservationSpec:
    """Which fields the observation has, and their shapes, for one model config."""

    mode: str
    map_size: int
    frames: int
    rgb_size: int
    use_occ_map: bool
    pose_scale_m: float

    @classmethod
    def from_config(cls, cfg: ModelConfig) -> ObservationSpec:
        o = cfg.observation
        return cls(o.mode, o.map_size, o.frames, o.rgb_size, o.mode == "map" or o.use_occ_map, o.pose_scale_m)

    def obs_shapes(self) -> tuple[tuple[str, tuple[int, ...], str], ...]:
        """(name, per-step shape, numpy dtype) for SegmentLayout.obs_shapes."""
        m = self.map_size
        shapes: list[tuple[str, tuple[int, ...], str]] = []
        if self.use_occ_map:
            shapes.append(("occ_map", (2, m, m), "uint8"))
        shapes += [("prev_map", (2, m, m), "float16"), ("pose", (3,), "float32")]
        if self.mode == "rgb":
            shapes += [
                ("rgb", (self.frames, 3, self.rgb_size, self.rgb_size), "uint8"),
                ("rgb_pose", (self.frames, 3), "float32"),
            ]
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


def sample_frame_indices(n: int, f: int) -> np.ndarray:
    """F indices spread evenly over n frames, the last one always included (repeats when n < F)."""
    if n < 1:
        raise ValueError("frames: the interval has no frames")
    return np.ceil(np.arange(1, f + 1) * n / f).astype(np.int64) - 1


def build_observation(
    info_frames: Mapping[str, np.ndarray] | None,
    env_obs: Mapping[str, np.ndarray],
    prev_map: np.ndarray | None,
    spec: ObservationSpec,
) -> dict[str, np.ndarray]:
    """GoalEnv outputs -> one decision's observation (numpy, dtypes as in obs_shapes).

    info_frames: ``info["frames"]`` of the previous GoalEnv.step (None right after reset);
    env_obs: the GoalEnv observation ("agent_map" [2, size, size], "pose" [3], "rgb" [H, W, 3] if enabled);
    prev_map: [2, M, M] decoded map of the previous decision, or None at the episode start.
    """
    m = spec.map_size
    out: dict[str, np.ndarray] = {}
    if spec.use_occ_map:
        if "agent_map" not in env_obs:
            raise KeyError("env_obs: 'agent_map' is missing (the occupancy-map observation needs it)")
        out["occ_map"] = resize_map(env_obs["agent_map"], m)
    if prev_map is None:
        out["prev_map"] = np.zeros((2, m, m), np.float16)
    else:
        prev = np.asarray(prev_map, dtype=np.float32)
        if prev.shape != (2, m, m):
            raise ValueError(f"prev_map: expected shape {(2, m, m)}, got {prev.shape}")
        out["prev_map"] = prev.astype(np.float16)
    if "pose" not in env_obs:
        raise KeyError("env_obs: 'pose' is missing")
    pose = np.asarray(env_obs["pose"], np.float32).reshape(3)
    out["pose"] = pose
    if spec.mode == "rgb":
        if info_frames is not None and "rgb" in info_frames and len(info_frames["rgb"]):
            frames = np.asarray(info_frames["rgb"])
            poses = np.asarray(info_frames["odometry"], np.float32)
        elif "rgb" in env_obs:
            frames, poses = np.asarray(env_obs["rgb"])[None], pose[None]
        else:
            raise KeyError(
                "rgb mode: neither info_frames['rgb'] nor env_obs['rgb'] is present (enable the camera)"
            )
        idx = sample_frame_indices(len(frames), spec.frames)
        s = spec.rgb_size
        picked = [
            f if f.shape[:2] == (s, s) else cv2.resize(f, (s, s), interpolation=cv2.INTER_AREA)
            for f in frames[idx]
        ]
        out["rgb"] = np.ascontiguousarray(np.stack(picked).transpose(0, 3, 1, 2)).astype(np.uint8)
        out["rgb_pose"] = poses[idx].astype(np.float32)
    return out


def pose_features(pose: torch.Tensor, scale: float) -> torch.Tensor:
    """[..., 3] (x, y, theta) -> [..., 4] (x / scale, y / scale, sin theta, cos theta)."""
    return torch.stack(
        [pose[..., 0] / scale, pose[..., 1] / scale, torch.sin(pose[..., 2]), torch.cos(pose[..., 2])], -1
    )


def features_to_pose(pose4: torch.Tensor, scale: float) -> torch.Tensor:
    """Inverse of pose_features: [..., 4] -> [..., 3]."""
    theta = torch.atan2(pose4[..., 2], pose4[..., 3])
    return torch.stack([pose4[..., 0] * scale, pose4[..., 1] * scale, theta], -1)


def collate(
    obs: Sequence[Mapping[str, np.ndarray]] | Mapping[str, np.ndarray],
    spec: ObservationSpec,
    device: torch.device | str = "cpu",
) -> dict[str, torch.Tensor]:
    """Observations (a list of per-step dicts, or one dict of [B, ...] arrays) -> float tensors for h.

    Output keys: occ_map, prev_map [B, 2, M, M] in [0, 1]; pose4 [B, 4]; rgb [B, F, 3, H, H] in [0, 1];
    rgb_pose4 [B, F, 4].
    """
    if isinstance(obs, Mapping):
        batch = {k: np.asarray(v) for k, v in obs.items()}
    else:
        if not obs:
            raise ValueError("collate: empty observation list")
        batch = {k: np.stack([np.asarray(o[k]) for o in obs]) for k in obs[0]}
    missing = [n for n in spec.names if n not in batch]
    if missing:
        raise KeyError(f"collate: observation lacks field(s) {missing} required by the {spec.mode!r} spec")

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, device=device)

    out: dict[str, torch.Tensor] = {"prev_map": t(batch["prev_map"]).float()}
    out["pose4"] = pose_features(t(batch["pose"]).float(), spec.pose_scale_m)
    if spec.use_occ_map:
        out["occ_map"] = t(batch["occ_map"]).float()
    if spec.mode == "rgb":
        out["rgb"] = t(batch["rgb"]).float() / 255.0
        out["rgb_pose4"] = pose_features(t(batch["rgb_pose"]).float(), spec.pose_scale_m)
    return out
