"""Adapters between a model and the batched search (shared/search): numpy in, numpy out.

Calling loop::

    root = root_inference(model, obs_batch)                        # at each decision
    recurrent_fn = make_recurrent_fn(model, discount=0.99)
    reward, disc, prior_logits, value, emb = recurrent_fn(root.embedding, actions)   # per simulation
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch

from .model import MuZeroModel

RecurrentFn = Callable[
    [torch.Tensor, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, torch.Tensor]
]


class RootOutput(NamedTuple):
    prior_logits: np.ndarray  # [B, A] float32
    value: np.ndarray  # [B] float32
    embedding: torch.Tensor  # [B, C, S, S]
    map_prob: np.ndarray | None  # [B, 2, M, M] float32, the decoded map (the agent carries it as prev_map)
    pose: np.ndarray | None  # [B, 3] float32, the decoded pose (scan/rgb: the corrected pose, the belief)
    frame_ego: np.ndarray | None = None  # [B, F, 2, R, C] float32 each frame's egocentric prediction (0 = padding)
    frame_pose: np.ndarray | None = None  # [B, F, 3] float32 each frame's corrected pose (padding repeats)


def root_inference(model: MuZeroModel, obs: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> RootOutput:
    """One batched root inference (no gradients), numpy out; scan/rgb SLAMuZero also returns what the agent's
    carry needs (actors/slam_carry.py): each frame's egocentric prediction and corrected pose."""
    with torch.no_grad():
        out, root = model.initial_root(obs)
    slam, frames = out.slam, root.frames
    ego = pose = None
    if frames is not None and slam is not None:
        b, f = frames.mask.shape
        full = torch.zeros(b, f, *frames.ego.shape[1:], dtype=frames.ego.dtype, device=frames.ego.device)
        ego = full.index_put((frames.mask,), frames.ego).float().cpu().numpy()
        pose = frames.pose.float().cpu().numpy()
    return RootOutput(
        out.policy_logits.float().cpu().numpy(),
        out.value.float().cpu().numpy(),
        out.hidden,
        None if slam is None else slam[0].float().cpu().numpy(),
        None if slam is None else slam[1].float().cpu().numpy(),
        ego,
        pose,
    )


def make_recurrent_fn(model: MuZeroModel, discount: float) -> RecurrentFn:
    """The search's ``recurrent_fn(embedding, action[B]) -> (reward, discount, logits, value, emb)``."""

    def recurrent_fn(embedding: torch.Tensor, action: np.ndarray) -> tuple[Any, ...]:
        with torch.no_grad():
            out = model.recurrent_inference(embedding, np.asarray(action, dtype=np.int64))
        b = out.value.shape[0]
        return (
            out.reward.float().cpu().numpy(),
            np.full(b, discount, np.float32),
            out.policy_logits.float().cpu().numpy(),
            out.value.float().cpu().numpy(),
            out.hidden,
        )

    return recurrent_fn
