"""What a SLAMuZero agent carries from one decision to the next, and what it hands the planner.

Pure numpy functions over one env's arrays; the agent calls them around each batched root inference::

    carry = None                                                  # episode start
    while True:
        obs = build_observation(info_frames, env_obs, carry, spec)   # shared/networks/observation.py
        rows = root_carry(root_inference(model, [obs, ...]))         # batched over envs
        carry = next_carry(obs, {k: v[b] for k, v in rows.items()}, spec, carry)   # env b's new carry
        kwargs = step_kwargs(carry)    # planning_map (fine, believed frame), pose_correction (belief o odom^-1)
        env_obs, reward, term, trunc, info = env.step(goal, **kwargs)
        info_frames = info["frames"]

The carry (scan/rgb SLAMuZero): ``map`` [2, M, M] the network's registered map (next ``prev_map``), ``pose``
[3] the corrected pose (the belief, next ``prev_pose``), ``odom`` [3] the odometry at the decision (next
``prev_odom``), ``ego`` [2, R, C] the last frame's egocentric prediction (next ``prev_ego``), and
``planning_map`` [2, P, P]: the same predicted patches registered at the same corrected poses into a finer
grid (``mapper.planning_resolution_m``, 0.1 m by default). The network's M x M map is too coarse for the
planner (a 0.75 m cell is wider than a 0.9 m door once obstacles are dilated by the robot's radius), and
re-warping the patches costs ~0.1 ms each with OpenCV, so the agent keeps this fine map beside the network
map rather than asking the network for it. Map mode carries ``map`` alone (and plans on it, as before).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from shared.networks.geometry import np_wrap
from shared.networks.observation import ObservationSpec
from shared.networks.search_adapter import RootOutput


def planning_size(spec: ObservationSpec, resolution_m: float) -> int:
    """Cells per side of the fine planning map over the network map's extent."""
    return int(round(spec.pose_scale_m / resolution_m))


def root_carry(root: RootOutput) -> dict[str, np.ndarray] | None:
    """The batched [N, ...] outputs of a root inference that the carry is made from (None: MuZero, no map).

    ``map`` (the decoded or registered map) and, for a registering model, ``pose`` (the belief), ``frame_ego``
    and ``frame_pose`` (each frame's prediction and corrected pose). An agent slices env ``b``'s rows
    (``{k: v[b]}``) and hands them to :func:`next_carry` with that env's observation and previous carry.
    """
    if root.map_prob is None:
        return None
    out = {"map": root.map_prob}
    if root.frame_ego is not None and root.frame_pose is not None and root.pose is not None:
        out.update(pose=root.pose, frame_ego=root.frame_ego, frame_pose=root.frame_pose)
    return out


def env_rows(root: RootOutput, b: int) -> dict[str, np.ndarray] | None:
    """Env ``b``'s rows of :func:`root_carry` (None for MuZero)."""
    rows = root_carry(root)
    return None if rows is None else {k: v[b] for k, v in rows.items()}


def next_carry(
    obs: Mapping[str, np.ndarray],
    out: Mapping[str, np.ndarray] | None,
    spec: ObservationSpec,
    prev: Mapping[str, np.ndarray] | None,
) -> dict[str, np.ndarray] | None:
    """One env's carry after this decision: ``obs`` its observation, ``out`` its rows of :func:`root_carry`,
    ``prev`` its carry before (None at an episode start). None for a model without a map (MuZero)."""
    if out is None:
        return None
    if not spec.registers:
        return {"map": np.asarray(out["map"], np.float32)}
    missing = [k for k in ("pose", "frame_ego", "frame_pose") if k not in out]
    if missing:
        raise ValueError(f"next_carry: a registering model's root must give {missing} (see root_carry)")
    n = int(np.asarray(obs["frame_mask"]).sum())
    res = spec.planning_resolution_m
    size = planning_size(spec, res)
    fine = np.zeros((2, size, size), np.float32) if prev is None else np.array(prev["planning_map"], np.float32)
    if fine.shape != (2, size, size):
        raise ValueError(f"carry['planning_map']: expected {(2, size, size)}, got {fine.shape}")
    for t in range(n):
        register_fine(fine, out["frame_ego"][t], out["frame_pose"][t], spec, res)
    return {
        "map": np.asarray(out["map"], np.float32),
        "pose": np.asarray(out["pose"], np.float32),
        "odom": np.asarray(obs["frame_odom"][n - 1], np.float32),
        "ego": np.asarray(out["frame_ego"][n - 1], np.float32),
        "planning_map": fine,
    }


def register_fine(fine: np.ndarray, ego: np.ndarray, pose: np.ndarray, spec: ObservationSpec, res: float) -> None:
    """Max-fuses one egocentric patch [2, R, C] at ``pose`` into ``fine`` [2, P, P] (cells of ``res`` m), in place.

    The same placement as the network's registration (shared/networks/geometry.register), bilinear, on the
    window of cells the patch can reach.
    """
    rows, cols, rp = spec.patch_rows, spec.patch_cols, spec.patch_resolution_m
    size = fine.shape[-1]
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    reach = int(math.ceil(math.hypot(rows, cols / 2) * rp / res)) + 1
    u0, v0 = int(math.floor(x / res)) - reach, int(math.floor(y / res)) - reach
    lo_u, lo_v = max(u0, 0), max(v0, 0)
    hi_u, hi_v = min(u0 + 2 * reach + 1, size), min(v0 + 2 * reach + 1, size)
    if lo_u >= hi_u or lo_v >= hi_v:
        return  # the belief left the map
    # fine cell (u, v) -> map (x, y) -> robot (f, r) -> patch column j = r / rp + C/2 - 1/2, row i = R - 1/2 - f / rp
    ex, ey = (lo_u + 0.5) * res - x, (lo_v + 0.5) * res - y
    k = res / rp
    m = np.array([
        [-s * k, c * k, (-s * ex + c * ey) / rp + cols / 2 - 0.5],
        [-c * k, -s * k, rows - 0.5 - (c * ex + s * ey) / rp],
    ])
    ego = np.asarray(ego, np.float32)
    for ch in range(ego.shape[0]):  # one channel at a time: OpenCV's 2-channel float bilinear path is ~30x slower
        warped = cv2.warpAffine(ego[ch], m, (hi_u - lo_u, hi_v - lo_v), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        roi = fine[ch, lo_v:hi_v, lo_u:hi_u]
        np.maximum(roi, warped, out=roi)


def pose_correction(carry: Mapping[str, np.ndarray]) -> tuple[float, float, float]:
    """The rigid transform C = (dx, dy, dtheta) with belief = C o odometry at the decision.

    C maps the odometry's frame into the belief's: theta_b = theta_o + dtheta and
    (x_b, y_b) = R(dtheta) (x_o, y_o) + (dx, dy). During the next interval the env applies it to each new
    odometry pose (GoalEnv.step's ``pose_correction``), so the planner moves the robot on the belief's map.
    """
    b, o = np.asarray(carry["pose"], np.float64), np.asarray(carry["odom"], np.float64)
    dth = float(np_wrap(b[2] - o[2]))
    c, s = math.cos(dth), math.sin(dth)
    return float(b[0] - (c * o[0] - s * o[1])), float(b[1] - (s * o[0] + c * o[1])), dth


def apply_correction(correction: tuple[float, float, float], odom: np.ndarray) -> np.ndarray:
    """belief = C o odometry for a pose [3] (the inverse of :func:`pose_correction`'s construction)."""
    dx, dy, dth = correction
    o = np.asarray(odom, np.float64)
    c, s = math.cos(dth), math.sin(dth)
    return np.array([c * o[0] - s * o[1] + dx, s * o[0] + c * o[1] + dy, float(np_wrap(o[2] + dth))])


def step_kwargs(carry: Mapping[str, np.ndarray] | None, use_slam_map: bool = True,
                with_pose_correction: bool = True) -> dict[str, Any]:
    """Keywords for GoalEnv.step: the planning map and, for a registering model, the pose correction
    (``with_pose_correction=False`` for an env whose step does not take one yet)."""
    if carry is None or not use_slam_map:
        return {}
    out: dict[str, Any] = {"planning_map": carry.get("planning_map", carry["map"])}
    if "pose" in carry and with_pose_correction:
        out["pose_correction"] = pose_correction(carry)
    return out


__all__ = ["apply_correction", "env_rows", "next_carry", "planning_size", "pose_correction", "register_fine",
           "root_carry", "step_kwargs"]
