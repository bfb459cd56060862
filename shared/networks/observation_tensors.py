"""The observation as tensors for h: pose features, patch planes and the collation of observations.

    batch = collate([build_observation(...), ...], spec, device)   # float tensors, see collate's docstring
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from shared.world.maps import OBSTACLE, UNKNOWN

if TYPE_CHECKING:
    from .observation import ObservationSpec


def pose_features(pose: torch.Tensor, scale: float) -> torch.Tensor:
    """[..., 3] (x, y, theta) -> [..., 4] (x / scale, y / scale, sin theta, cos theta)."""
    return torch.stack(
        [pose[..., 0] / scale, pose[..., 1] / scale, torch.sin(pose[..., 2]), torch.cos(pose[..., 2])], -1
    )


def features_to_pose(pose4: torch.Tensor, scale: float) -> torch.Tensor:
    """Inverse of pose_features: [..., 4] -> [..., 3]."""
    theta = torch.atan2(pose4[..., 2], pose4[..., 3])
    return torch.stack([pose4[..., 0] * scale, pose4[..., 1] * scale, theta], -1)


def patch_planes(code: torch.Tensor) -> torch.Tensor:
    """uint8 patch codes [..., R, C] -> float [..., 2, R, C] (obstacle, explored) in {0, 1}."""
    return torch.stack([code == OBSTACLE, code != UNKNOWN], -3).float()


def collate(
    obs: Sequence[Mapping[str, np.ndarray]] | Mapping[str, np.ndarray],
    spec: ObservationSpec,
    device: torch.device | str = "cpu",
) -> dict[str, torch.Tensor]:
    """Observations (a list of per-step dicts, or one dict of [B, ...] arrays) -> float tensors for h.

    Map mode: occ_map, prev_map [B, 2, M, M]; pose4 [B, 4]. scan/rgb: patch [B, F, 2, R, C] (obstacle,
    explored) or rgb [B, F, 3, H, H] in [0, 1]; frame_odom [B, F, 3] (metres, radians); frame_mask [B, F]
    bool; frame_moves [B, F, 3], frame_bumps [B, F] float; frame_pose4 [B, F, 4]; SLAMuZero adds prev_map,
    prev_pose, prev_odom [B, 3], prev_ego [B, 2, R, C], and with mapper.manhattan frame_walls [B, F, 2].
    model.gain_input adds goal_gains [B, A] (m2).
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

    out: dict[str, torch.Tensor] = {}
    if spec.gain_input:
        out["goal_gains"] = t(batch["goal_gains"]).float()
    if not spec.frame_mode:
        out["prev_map"] = t(batch["prev_map"]).float()
        out["occ_map"] = t(batch["occ_map"]).float()
        out["pose4"] = pose_features(t(batch["pose"]).float(), spec.pose_scale_m)
        return out
    if spec.mode == "scan":
        out["patch"] = patch_planes(t(batch["patch"]))
    else:
        out["rgb"] = t(batch["rgb"]).float() / 255.0
    out["frame_odom"] = t(batch["frame_odom"]).float()
    out["frame_mask"] = t(batch["frame_mask"]) > 0
    out["frame_moves"] = t(batch["frame_moves"]).float()
    out["frame_bumps"] = t(batch["frame_bumps"]).float()
    out["frame_pose4"] = pose_features(out["frame_odom"], spec.pose_scale_m)
    if spec.registers:
        out["prev_map"] = t(batch["prev_map"]).float()
        for k in ("prev_pose", "prev_odom", "prev_ego"):
            out[k] = t(batch[k]).float()
        if spec.walls:
            out["frame_walls"] = t(batch["frame_walls"]).float()
    return out
