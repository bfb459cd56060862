"""SLAM targets in the agent's belief frame, and the per-frame targets of the pose correction.

What the mapper can learn from consecutive views is the error of each *relative* motion: frame t seen next
to frame t-1 shows how far the robot really moved, so the correction's target is
``relative(true_{t-1}, true_t) - relative(odom_{t-1}, odom_t)``. It cannot see the drift inherited from
earlier decisions: the previous belief ``prev_pose`` is an input, and nothing in the current views says
where it is wrong. Supervising the absolute pose (or the map in the true frame) would ask the network to
undo an error it cannot observe, which only adds noise to its gradients and blurs its map. So the decision's
pose and map targets are expressed in the belief frame: the true motion since the previous decision,
applied at the believed previous pose. With D = prev_pose o true_prev^-1 (true frame -> belief frame):

    pose target_k = D o true_pose_k        map target_k = true_map_k warped by D

At an episode start prev_pose is the true start pose (the odometry starts there), D is the identity and the
targets are the ground truth itself. Scoring (slam_metrics, the learner's ``slam/*`` metrics) is always
against the plain ground truth, drift included.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from shared.networks.geometry import compose, relative, wrap


def belief_poses(prev_pose: torch.Tensor, true_prev: torch.Tensor, true_pose: torch.Tensor) -> torch.Tensor:
    """D o true_pose: prev_pose, true_prev [B, 3]; true_pose [B, K, 3] -> [B, K, 3]."""
    k = true_pose.shape[1]
    rel = relative(true_prev[:, None].expand(-1, k, -1), true_pose)
    return compose(prev_pose[:, None].expand(-1, k, -1), rel)


def belief_maps(
    true_map: torch.Tensor, prev_pose: torch.Tensor, true_prev: torch.Tensor, extent_m: float
) -> torch.Tensor:
    """The true maps [B, K, 2, M, M] seen in the belief frame (bilinear, soft at cell edges) -> float."""
    b, k = true_map.shape[:2]
    m = true_map.shape[-1]
    maps = true_map.float()
    phi = wrap(true_prev[:, 2] - prev_pose[:, 2])
    if not bool((phi.abs() > 1e-6).any() or ((true_prev[:, :2] - prev_pose[:, :2]).abs() > 1e-6).any()):
        return maps  # no drift anywhere in the batch (e.g. noise-free worlds): the truth is the target
    c, s = torch.cos(phi), torch.sin(phi)
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], 1)  # [B, 2, 2]
    # belief point x_b -> true point R(phi) (x_b - p_belief) + p_true, in normalised map coordinates
    offset = (rot @ (1 - 2 * prev_pose[:, :2, None] / extent_m))[..., 0] + 2 * true_prev[:, :2] / extent_m - 1
    theta = torch.cat([rot, offset[..., None]], 2)  # [B, 2, 3]
    theta = theta[:, None].expand(-1, k, -1, -1).reshape(b * k, 2, 3)
    grid = F.affine_grid(theta, [b * k, 2, m, m], align_corners=False)
    out = F.grid_sample(maps.view(b * k, 2, m, m), grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out.view(b, k, 2, m, m)


def correction_targets(frame_true_pose: torch.Tensor, prev_odom: torch.Tensor, frame_odom: torch.Tensor,
                       mask: torch.Tensor) -> torch.Tensor:
    """The true correction of each real frame's odometry motion: [N, 3] (metres, radians).

    frame_true_pose [B, F + 1, 3] (the previous decision's true pose first), prev_odom [B, 3], frame_odom
    [B, F, 3], mask [B, F]; the rows follow ``mask`` in row-major order, as the mapper's outputs do.
    """
    true_motion = relative(frame_true_pose[:, :-1], frame_true_pose[:, 1:])
    odom_motion = relative(torch.cat([prev_odom[:, None], frame_odom[:, :-1]], 1), frame_odom)
    diff = true_motion - odom_motion
    diff = torch.cat([diff[..., :2], wrap(diff[..., 2:])], -1)
    return diff[mask]


def per_sample_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Rows [N] of the real frames (row-major over ``mask`` [B, F]) -> their mean per sample [B]."""
    b = mask.shape[0]
    index = torch.arange(b, device=mask.device)[:, None].expand_as(mask)[mask]
    total = torch.zeros(b, dtype=values.dtype, device=values.device).index_add(0, index, values)
    return total / mask.sum(1).clamp_min(1).to(values.dtype)


def observe_motion_prior(model: torch.nn.Module, aux: dict[str, torch.Tensor], obs: dict[str, torch.Tensor],
                         frames, valid: torch.Tensor, target: torch.Tensor | None = None) -> bool:
    """Feeds the pose head's motion prior (shared/networks/motion_prior.py) this batch's real frames of the
    valid samples (``valid`` [B] bool) with their true corrections (``target`` [N, 3] when the loss already
    derived them, else computed here). False when the model has no prior."""
    pose_head = getattr(getattr(model, "representation", None), "pose_head", None)
    prior = getattr(pose_head, "prior", None)
    if prior is None or frames is None:
        return False
    with torch.no_grad():
        if target is None:
            target = correction_targets(aux["frame_true_pose"], obs["prev_odom"], obs["frame_odom"], frames.mask)
        keep = valid[:, None].expand_as(frames.mask)[frames.mask]
        prior.observe(frames.odometry_motion[keep], frames.moves[keep], frames.bumps[keep], target[keep])
    return True
