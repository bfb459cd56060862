"""Eq. 1: unroll K steps and sum the reward, value, policy, map, pose and L2 terms.

    tb = to_tensors(batch, model.spec, device)
    unroll = unroll_model(model, tb, cfg.dynamics_grad_scale, decode_root=cfg.weights.map_latent > 0)
    total, metrics, priorities = compute_loss(model, unroll, tb, cfg, extra_terms)

The categorical terms are computed as KL(target || prediction) = cross-entropy - H(target): the same
gradient as the cross-entropy, but 0 at a perfect fit, so the reported loss shows how much is left
to learn (two-hot value targets have up to ln 2 of irreducible entropy).
Per-sample step losses are scaled by 1 at k = 0 and 1/K at k >= 1, and the hidden state's gradient
is scaled by ``dynamics_grad_scale`` (0.5) between steps, as in MuZero; the batch mean is weighted by
the importance-sampling weights.

SLAMuZero on per-frame sensing (the mapper registers; learner/slam_targets.py explains the targets): the
map term at k = 0 is the registered map against the true map in the belief frame, at k >= 1 q's decoded
map; ``map_latent`` trains q's decoder on the root hidden state too; ``pose_correction`` supervises each
frame's predicted correction of its odometry motion; ``ego`` (rgb mode) the RGB -> patch projection
against each frame's range-scan patch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import torch
import torch.nn.functional as F

from shared.networks.blocks import scale_gradient
from shared.networks.config import ModelConfig
from shared.networks.geometry import wrap
from shared.networks.mapper import FrameOutputs
from shared.networks.model import Heads, MuZeroModel, load_class
from shared.networks.observation import ObservationSpec, collate, patch_planes, pose_features

from .config import LearnerConfig
from .slam_targets import belief_maps, belief_poses, correction_targets, per_sample_mean
from .targets import Batch


@dataclass
class TensorBatch:
    """A Batch as tensors on the training device (same field meanings as targets.Batch)."""

    obs: dict[str, torch.Tensor]
    actions: torch.Tensor
    target_value: torch.Tensor
    target_reward: torch.Tensor
    target_policy: torch.Tensor
    target_map: torch.Tensor  # float {0, 1}
    target_pose: torch.Tensor
    mask_value: torch.Tensor
    mask_reward: torch.Tensor
    mask_policy: torch.Tensor
    mask_state: torch.Tensor
    weights: torch.Tensor
    aux: dict[str, torch.Tensor] = dataclasses.field(default_factory=dict)  # core-only targets, at step 0


def to_tensors(batch: Batch, spec: ObservationSpec, device: torch.device | str = "cpu") -> TensorBatch:
    def t(x: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(x, device=device).to(dtype)

    return TensorBatch(
        obs=collate(batch.obs, spec, device),
        actions=t(batch.actions, torch.long),
        target_value=t(batch.target_value),
        target_reward=t(batch.target_reward),
        target_policy=t(batch.target_policy),
        target_map=t(batch.target_map),
        target_pose=t(batch.target_pose),
        mask_value=t(batch.mask_value),
        mask_reward=t(batch.mask_reward),
        mask_policy=t(batch.mask_policy),
        mask_state=t(batch.mask_state),
        weights=t(batch.weights),
        aux={k: torch.as_tensor(v, device=device) for k, v in batch.aux.items()},
    )


@dataclass
class Unroll:
    """Model outputs along the window: K+1 hidden states and heads; reward_logits[0] is None."""

    hidden: list[torch.Tensor]
    heads: list[Heads]
    reward_logits: list[torch.Tensor | None]
    frames: FrameOutputs | None = None  # the mapper's per-frame outputs at the root (scan/rgb SLAMuZero)
    # the true corrections of the real frames [N, 3] that compute_loss derived for the pose head, for later consumers
    # of the same batch (the trainer's motion-prior update), so it is computed once
    correction_target: torch.Tensor | None = None


def unroll_model(model: MuZeroModel, tb: TensorBatch, grad_scale: float, decode_root: bool = False) -> Unroll:
    """K+1 steps from the window's first observation; ``decode_root`` also decodes q at a registering root."""
    root = model.root(tb.obs, decode=decode_root)
    hidden = root.hidden
    out = Unroll([hidden], [root.heads], [None], root.frames)
    for k in range(tb.actions.shape[1]):
        hidden, reward_logits = model.step(scale_gradient(hidden, grad_scale), tb.actions[:, k])
        out.hidden.append(hidden)
        out.heads.append(model.heads(hidden))
        out.reward_logits.append(reward_logits)
    return out


@runtime_checkable
class LossTerm(Protocol):
    """A plug-in loss term, named in ``learner.extra_losses`` as {'pkg.mod:Class': weight}.

    Built once as ``Class(model_cfg, learner_cfg)``; called every step and returns a per-sample loss
    [B] (already summed over the unroll as the term sees fit). The trainer multiplies it by its
    weight, adds it to each sample's loss and reports it as ``loss/<name>``. A term with
    ``needs_model = True`` is called as ``term(unroll, batch, model)`` (e.g. to step the dynamics with
    other actions: learner/aux_losses.py).
    """

    name: str

    def __init__(self, model_cfg: ModelConfig, learner_cfg: LearnerConfig) -> None: ...

    def __call__(self, unroll: Unroll, batch: TensorBatch) -> torch.Tensor: ...


def load_loss_terms(model_cfg: ModelConfig, cfg: LearnerConfig) -> list[tuple[LossTerm, float]]:
    terms = []
    for path, weight in cfg.extra_losses.items():
        term = load_class(path, f"learner.extra_losses.{path}")(model_cfg, cfg)
        if not callable(term) or not isinstance(getattr(term, "name", None), str):
            raise TypeError(
                f"learner.extra_losses.{path}: needs a 'name' attribute and __call__(unroll, batch)"
            )
        terms.append((term, weight))
    return terms


def _kl(target: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """KL(target || softmax(logits)) per sample, 0 * log 0 = 0."""
    log_p = F.log_softmax(logits, dim=-1)
    ent = torch.where(target > 0, target * torch.log(target.clamp_min(1e-12)), torch.zeros_like(target))
    return (ent - target * log_p).sum(-1)


TERMS = ("policy", "value", "reward", "map", "pose_position", "pose_heading", "map_latent", "pose_correction", "ego")
"""The built-in terms: each has a weight in LossWeights and is reported as ``loss/<name>``."""


def compute_loss(
    model: MuZeroModel,
    unroll: Unroll,
    tb: TensorBatch,
    cfg: LearnerConfig,
    extra: list[tuple[LossTerm, float]] = (),  # type: ignore[assignment]
) -> tuple[torch.Tensor, dict[str, float], torch.Tensor]:
    """Returns (total loss, metrics, new priorities [B] = |predicted value at step 0 - z_0|)."""
    w = cfg.weights
    steps = tb.actions.shape[1]
    b = tb.actions.shape[0]
    zero = torch.zeros(b, device=tb.weights.device)
    terms = {k: zero.clone() for k in TERMS}
    vs, rs = model.value_support, model.reward_support
    chan_w = torch.tensor([cfg.map_obstacle_weight, 1.0], device=zero.device)[None, :, None, None]
    scale_xy = model.spec.pose_scale_m
    frames = unroll.frames
    registered = frames is not None and unroll.heads[0].map_prob is not None
    if registered:
        _check_frame_truth(tb.aux)
        # the believed previous pose the mapper's chain started from (prev_pose, turned by a Manhattan fix)
        prev_pose, true_prev = frames.start.detach(), tb.aux["frame_true_pose"][:, 0]
        target_pose = belief_poses(prev_pose, true_prev, tb.target_pose)
        target_map = belief_maps(tb.target_map, prev_pose, true_prev, scale_xy)
    else:
        target_pose, target_map = tb.target_pose, tb.target_map
    for k, heads in enumerate(unroll.heads):
        s = 1.0 if k == 0 else 1.0 / steps
        terms["policy"] += s * tb.mask_policy[:, k] * _kl(tb.target_policy[:, k], heads.policy_logits)
        v_target = vs.scalar_to_probs(tb.target_value[:, k])
        terms["value"] += s * tb.mask_value[:, k] * _kl(v_target, heads.value_logits)
        if k > 0:
            r_target = rs.scalar_to_probs(tb.target_reward[:, k])
            terms["reward"] += s * tb.mask_reward[:, k] * _kl(r_target, unroll.reward_logits[k])
        if heads.map_prob is not None and heads.pose4 is not None:
            tm, mask = target_map[:, k], s * tb.mask_state[:, k]
            if k == 0 and registered:
                p = heads.map_prob.clamp(1e-4, 1 - 1e-4)  # the registered map is a probability, not logits
                bce = -(tm * torch.log(p) + (1 - tm) * torch.log1p(-p))
                if heads.map_logits is not None:
                    latent = F.binary_cross_entropy_with_logits(heads.map_logits, tm, reduction="none")
                    terms["map_latent"] += mask * (latent * chan_w).mean((1, 2, 3))
            else:
                bce = F.binary_cross_entropy_with_logits(heads.map_logits, tm, reduction="none")
            terms["map"] += mask * (bce * chan_w).mean((1, 2, 3))
            target4 = pose_features(target_pose[:, k], scale_xy)
            err = (heads.pose4 - target4) ** 2
            terms["pose_position"] += mask * err[:, :2].sum(-1)
            terms["pose_heading"] += mask * err[:, 2:].sum(-1)
    slam_metrics: dict[str, float] = {}
    if registered and frames is not None:
        mp = model.cfg.mapper
        scale = torch.tensor([mp.correction_scale_m, mp.correction_scale_m, np.radians(mp.correction_scale_deg)],
                             device=zero.device)
        target = correction_targets(tb.aux["frame_true_pose"], tb.obs["prev_odom"], tb.obs["frame_odom"], frames.mask)
        unroll.correction_target = target
        err = (((frames.correction - target) / scale) ** 2).sum(-1)
        terms["pose_correction"] += tb.mask_state[:, 0] * per_sample_mean(err, frames.mask)
        if "frame_patch" in tb.aux:  # rgb: the projection against each frame's range-scan patch
            ego_t = patch_planes(tb.aux["frame_patch"])[frames.mask]
            ego_bce = F.binary_cross_entropy(frames.ego.clamp(1e-4, 1 - 1e-4), ego_t, reduction="none").mean((1, 2, 3))
            known = ego_t[:, 1].flatten(1).amax(1)  # a frame without its scan (all unknown) has no target
            terms["ego"] += tb.mask_state[:, 0] * per_sample_mean(ego_bce * known, frames.mask)
        slam_metrics = _slam_metrics(unroll, tb, target, frames)
    per_sample = sum(getattr(w, name) * value for name, value in terms.items())
    extra_values = {}
    for term, weight in extra:
        value = term(unroll, tb, model) if getattr(term, "needs_model", False) else term(unroll, tb)
        value = value.expand(b) if value.dim() == 0 else value
        extra_values[term.name] = value
        per_sample = per_sample + weight * value
    weights = tb.weights
    total = (weights * per_sample).mean()
    l2 = sum((p**2).sum() for p in model.parameters())
    total = total + w.l2 * l2
    with torch.no_grad():
        metrics = {f"loss/{name}": float((weights * value).mean()) for name, value in terms.items()}
        metrics.update(
            {f"loss/{name}": float((weights * value).mean()) for name, value in extra_values.items()}
        )
        metrics["loss/l2"] = float(l2)
        metrics["loss/total"] = float(total)
        v0 = vs.logits_to_scalar(unroll.heads[0].value_logits)
        priorities = (v0 - tb.target_value[:, 0]).abs()
        metrics["value/predicted"] = float(v0.mean())
        metrics["value/target"] = float(tb.target_value[:, 0].mean())
        if unroll.heads[0].map_prob is not None:
            metrics.update(map_iou(unroll.heads[0].map_prob > 0.5, target_map[:, 0] > 0.5, tb.mask_state[:, 0]))
        metrics.update(slam_metrics)
    return total, metrics, priorities


def _check_frame_truth(aux: dict[str, torch.Tensor]) -> None:
    """The registering SLAMuZero needs each frame's true pose; zeros mean a worker never stored it."""
    if "frame_true_pose" not in aux:
        raise KeyError("batch: 'aux/frame_true_pose' is missing (the segment layout needs spec.core_shapes())")
    if bool((aux["frame_true_pose"] == 0).all(-1).any()):
        raise ValueError(
            "batch: 'aux/frame_true_pose' holds all-zero poses: the rollout worker did not store "
            "shared.networks.observation.frame_targets(...) with its steps"
        )


def _slam_metrics(unroll: Unroll, tb: TensorBatch, target: torch.Tensor, frames: FrameOutputs) -> dict[str, float]:
    """Root SLAM quality against the plain ground truth (drift included) and the corrections' errors."""
    with torch.no_grad():
        pose = frames.pose[:, -1]
        true = tb.target_pose[:, 0]
        def rmse_deg(x: torch.Tensor) -> float:
            return float(torch.rad2deg(x.pow(2).mean().sqrt()))

        out = {
            "slam/pose_err_m": float((pose[:, :2] - true[:, :2]).norm(dim=-1).mean()),
            "slam/pose_err_deg": float(torch.rad2deg(wrap(pose[:, 2] - true[:, 2]).abs()).mean()),
            "slam/odometry_err_m": float((tb.obs["frame_odom"][:, -1, :2] - true[:, :2]).norm(dim=-1).mean()),
            "slam/correction_rmse_m": float((frames.correction[:, :2] - target[:, :2]).pow(2).mean().sqrt()),
            "slam/correction_rmse_deg": rmse_deg(frames.correction[:, 2] - target[:, 2]),
            "slam/odometry_motion_rmse_m": float(target[:, :2].pow(2).mean().sqrt()),
            "slam/odometry_motion_rmse_deg": rmse_deg(target[:, 2]),
        }
        raw = map_iou(unroll.heads[0].map_prob > 0.5, tb.target_map[:, 0] > 0.5, tb.mask_state[:, 0])
        out.update({k.replace("map/", "slam/true_"): v for k, v in raw.items()})
    return out


def map_iou(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> dict[str, float]:
    """IoU of obstacles (channel 0) and explored area (channel 1), pooled over the (masked) batch."""
    keep = mask > 0 if mask is not None else torch.ones(pred.shape[0], dtype=torch.bool, device=pred.device)
    out = {}
    for c, name in ((0, "obstacle"), (1, "explored")):
        p, t = pred[keep, c], target[keep, c]
        union = (p | t).sum()
        out[f"map/iou_{name}"] = float((p & t).sum() / union) if union > 0 else 1.0
    return out
