"""The four learned functions as Protocols: what a plug-in module must implement.

A plug-in is an ``nn.Module`` class named in the config (``model.plugins.representation:
"mypkg.nets:MyRepr"``) and built as ``Class(model_cfg)``. The model calls them like this::

    raw = h(obs)                                  # obs: dict of float tensors from collate()
    hidden = min_max(raw)                         # the model rescales to [0, 1] per sample
    map_logits, pose4 = q(hidden)                 # SLAMuZero only
    policy_logits, value_logits = f(hidden, sigmoid(map_logits), pose4)   # MuZero: maps are None
    raw_next, reward_logits = g(hidden, action)   # action: LongTensor [B]
    hidden = min_max(raw_next)

Shapes: hidden [B, C, S, S] with C = hidden_channels, S = hidden_size; maps [B, 2, M, M] (channel 0
obstacle, 1 explored); pose4 [B, 4] = (x / pose_scale_m, y / pose_scale_m, sin theta, cos theta);
policy logits [B, num_actions]; value/reward logits [B, bins] of their supports.
Extra loss terms (learner.loss.LossTerm) are the fifth plug-in kind.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from .config import ModelConfig


@runtime_checkable
class Representation(Protocol):
    """h: observation -> hidden state (before min-max rescaling)."""

    def __init__(self, cfg: ModelConfig) -> None: ...

    def __call__(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """obs fields as in ObservationSpec (float, rgb in [0, 1]); returns [B, C, S, S]."""
        ...


@runtime_checkable
class Slam(Protocol):
    """q: hidden state -> map logits and pose."""

    def __init__(self, cfg: ModelConfig) -> None: ...

    def __call__(self, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns (map logits [B, 2, M, M], pose4 [B, 4])."""
        ...


@runtime_checkable
class Prediction(Protocol):
    """f: policy and value, from the decoded map and pose (SLAMuZero) or the hidden state (MuZero)."""

    def __init__(self, cfg: ModelConfig) -> None: ...

    def __call__(
        self, hidden: torch.Tensor, map_prob: torch.Tensor | None, pose4: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns (policy logits [B, A], value logits [B, value bins])."""
        ...


@runtime_checkable
class Dynamics(Protocol):
    """g: (hidden, action) -> next hidden (before min-max rescaling), reward logits."""

    def __init__(self, cfg: ModelConfig) -> None: ...

    def __call__(self, hidden: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """action: LongTensor [B] in [0, A); returns (next hidden [B, C, S, S], reward logits [B, bins])."""
        ...
