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
    map_prob: np.ndarray | None  # [B, 2, M, M] float32, the decoded map (the actor keeps it as prev_map)
    pose: np.ndarray | None  # [B, 3] float32


def root_inference(model: MuZeroModel, obs: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> RootOutput:
    with torch.no_grad():
        out = model.initial_inference(obs)
    slam = out.slam
    return RootOutput(
        out.policy_logits.float().cpu().numpy(),
        out.value.float().cpu().numpy(),
        out.hidden,
        None if slam is None else slam[0].float().cpu().numpy(),
        None if slam is None else slam[1].float().cpu().numpy(),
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
