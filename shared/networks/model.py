"""SLAMuZero and MuZero models: h, q, f, g wired together, batched inference for the search.

Calling convention::

    model = build_model(cfg)
    out = model.initial_inference(collate(obs_list, model.spec))   # value [B], reward [B] (zeros), ...
    out = model.recurrent_inference(out.hidden, actions)           # actions LongTensor or numpy [B]
    value, reward, policy_logits, hidden, slam = out   # slam: (map prob [B,2,M,M], pose [B,3]) or None

At the root of SLAMuZero on per-frame sensing (scan/rgb), q's output *is* the mapper's: the registered map
and the corrected pose (shared/networks/mapper.py), which f reads and the planner plans on; the hidden
state is encoded from them. After g steps q decodes map and pose from the hidden state (SlamDecoder), as
in the paper. In map mode (debugging) q decodes at the root too.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from shared.config import ConfigError

from .blocks import min_max
from .config import ModelConfig
from .mapper import FrameEncoder, FrameOutputs, Represented, SlamRepresentation
from .modules import Encoder, HiddenPrediction, MapPrediction, ResDynamics, SlamDecoder
from .observation import ObservationSpec, collate, features_to_pose, pose_features
from .support import Support

GAIN_SCALE_M2 = 10.0
"""model.gain_input's plane is the estimate in m2 over this (a 3.2 m fan's interval senses ~5-20 m2 when new)."""


class NetworkOutput(NamedTuple):
    value: torch.Tensor  # [B] scalar value
    reward: torch.Tensor  # [B] scalar reward of the last transition (zeros for initial_inference)
    policy_logits: torch.Tensor  # [B, A]
    hidden: torch.Tensor  # [B, C, S, S] in [0, 1]
    slam: (
        tuple[torch.Tensor, torch.Tensor] | None
    )  # (map prob [B, 2, M, M], pose (x, y, theta) [B, 3]); MuZero: None


class Heads(NamedTuple):
    """Raw outputs of f (and q) at one unroll step, as the loss needs them.

    ``map_prob`` is the map f read: the registered map at a registering root, sigmoid(map_logits) elsewhere;
    ``map_logits`` are q's decoder logits (None at a registering root unless asked for: the loss's latent term).
    """

    policy_logits: torch.Tensor
    value_logits: torch.Tensor
    map_logits: torch.Tensor | None
    pose4: torch.Tensor | None
    map_prob: torch.Tensor | None = None


class Root(NamedTuple):
    """The root of an unroll: hidden state in [0, 1], its heads, and the mapper's per-frame outputs."""

    hidden: torch.Tensor
    heads: Heads
    frames: FrameOutputs | None


def load_class(path: str, what: str) -> type:
    """'package.module:ClassName' -> the class; errors name the config field and the path."""
    module_name, _, attr = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"{what}: cannot import module {module_name!r} ({exc})") from exc
    try:
        return getattr(module, attr)
    except AttributeError as exc:
        raise ConfigError(f"{what}: module {module_name!r} has no attribute {attr!r}") from exc


class MuZeroModel(nn.Module):
    """One class for both kinds: ``slam`` is None for MuZero and f then reads the hidden state."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.spec = ObservationSpec.from_config(cfg)
        self.value_support = Support(cfg.value_support)
        self.reward_support = Support(cfg.reward_support)
        p = cfg.plugins
        frame_mode = cfg.observation.frame_mode
        defaults = {
            "representation": (SlamRepresentation if cfg.has_slam else FrameEncoder) if frame_mode else Encoder,
            "slam": SlamDecoder,
            "prediction": MapPrediction if cfg.has_slam else HiddenPrediction,
            "dynamics": ResDynamics,
        }
        built: dict[str, nn.Module | None] = {}
        for name, default in defaults.items():
            if name == "slam" and not cfg.has_slam:
                built[name] = None
                continue
            path = getattr(p, name)
            cls = load_class(path, f"model.plugins.{name}") if path else default
            module = cls(cfg)
            if not isinstance(module, nn.Module):
                raise ConfigError(f"model.plugins.{name}: {path} must build a torch.nn.Module")
            built[name] = module
        self.representation = built["representation"]
        # model.gain_input: the goal-gain plane joins the hidden state through a residual 1x1 conv, or
        # (model.gain_channel) is copied into its last channel after the rescaling
        c = cfg.hidden_channels
        self.gain_fuse = nn.Conv2d(c + 1, c, 1) if cfg.gain_input and not cfg.gain_channel else None
        # model.gain_prior: a learned weight of the estimate in the root's policy logits (the prior starts greedy)
        self.gain_prior = nn.Parameter(torch.tensor(float(cfg.gain_prior))) if cfg.gain_prior > 0 else None
        self.slam = built["slam"]
        self.prediction = built["prediction"]
        self.dynamics = built["dynamics"]

    # -- the pieces the loss unrolls --------------------------------------------------------------
    def root(self, obs: Mapping[str, Any] | Sequence[Mapping[str, Any]], decode: bool = False) -> Root:
        """h and the root's heads. A registering h's map and pose are q's root output; ``decode`` also runs
        q's decoder on the root hidden state (the loss's latent map term)."""
        x = self._as_tensors(obs)
        rep = self.representation(x)
        if not isinstance(rep, Represented):
            hidden = self._gain_channel(min_max(self._with_gains(rep, x)), x)
            return Root(hidden, self._gain_prior(self.heads(hidden), x), None)
        hidden = self._gain_channel(min_max(self._with_gains(rep.hidden, x)), x)
        if rep.map_prob is None or rep.pose is None or self.slam is None:
            return Root(hidden, self._gain_prior(self.heads(hidden), x), rep.frames)
        pose4 = pose_features(rep.pose, self.spec.pose_scale_m)
        policy, value = self.prediction(hidden, rep.map_prob, pose4)
        logits = self.slam(hidden)[0] if decode else None
        return Root(hidden, self._gain_prior(Heads(policy, value, logits, pose4, rep.map_prob), x), rep.frames)

    def _gain_prior(self, heads: Heads, x: Mapping[str, torch.Tensor]) -> Heads:
        """model.gain_prior: the root's policy logits + w * estimate (m2 / GAIN_SCALE_M2), goal by goal."""
        if self.gain_prior is None:
            return heads
        plane = x["goal_gains"].to(heads.policy_logits.dtype) / GAIN_SCALE_M2
        return heads._replace(policy_logits=heads.policy_logits + self.gain_prior * plane)

    def _gain_plane(self, x: Mapping[str, torch.Tensor], s: int) -> torch.Tensor:
        """The goal-gain estimate (m2 / GAIN_SCALE_M2) [B, 1, S, S]: the G x G grid resized to S x S, so that
        the plane's cell under a goal is where g's action plane marks it."""
        g = self.cfg.action_grid
        plane = x["goal_gains"].view(-1, 1, g, g) / GAIN_SCALE_M2
        if g != s:
            plane = F.interpolate(plane, size=(s, s)) if s >= g else F.adaptive_avg_pool2d(plane, s)
        return plane

    def _with_gains(self, hidden: torch.Tensor, x: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """model.gain_input (mixed): hidden + conv1x1([hidden, plane])."""
        if self.gain_fuse is None:
            return hidden
        plane = self._gain_plane(x, hidden.shape[-1]).to(hidden.dtype)
        return hidden + self.gain_fuse(torch.cat([hidden, plane], 1))

    def _gain_channel(self, hidden: torch.Tensor, x: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """model.gain_channel: the rescaled hidden state's last channel replaced by the plane, clipped to [0, 1]."""
        if not self.cfg.gain_channel:
            return hidden
        plane = self._gain_plane(x, hidden.shape[-1]).to(hidden.dtype).clamp(0.0, 1.0)
        return torch.cat([hidden[:, :-1], plane], 1)

    def represent(self, obs: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> torch.Tensor:
        return self.root(obs).hidden

    def heads(self, hidden: torch.Tensor) -> Heads:
        if self.slam is None:
            policy, value = self.prediction(hidden, None, None)
            return Heads(policy, value, None, None)
        map_logits, pose4 = self.slam(hidden)
        map_prob = torch.sigmoid(map_logits)
        policy, value = self.prediction(hidden, map_prob, pose4)
        return Heads(policy, value, map_logits, pose4, map_prob)

    def step(self, hidden: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """g with the rescaling: (next hidden in [0, 1], reward logits)."""
        raw, reward_logits = self.dynamics(hidden, action)
        return min_max(raw), reward_logits

    # -- inference for the search and the actors -------------------------------------------------
    def initial_inference(self, obs: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> NetworkOutput:
        return self.initial_root(obs)[0]

    def initial_root(self, obs: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> tuple[NetworkOutput, Root]:
        """initial_inference plus the Root (the mapper's per-frame outputs, for the agent's carry)."""
        root = self.root(obs)
        reward = torch.zeros(root.hidden.shape[0], device=root.hidden.device)
        return self._output(root.heads, reward, root.hidden), root

    def recurrent_inference(self, hidden: torch.Tensor, action: torch.Tensor | np.ndarray) -> NetworkOutput:
        action = torch.as_tensor(np.asarray(action) if not torch.is_tensor(action) else action)
        nxt, reward_logits = self.step(hidden, action.to(hidden.device).long())
        return self._output(self.heads(nxt), self.reward_support.logits_to_scalar(reward_logits), nxt)

    def decode_map(self, hidden: torch.Tensor) -> torch.Tensor:
        """The SLAM decoder's map estimate: probabilities [B, 2, M, M] (obstacle, explored)."""
        if self.slam is None:
            raise ValueError("decode_map: a MuZero model has no SLAM decoder")
        return torch.sigmoid(self.slam(hidden)[0])

    def _output(self, h: Heads, reward: torch.Tensor, hidden: torch.Tensor) -> NetworkOutput:
        value = self.value_support.logits_to_scalar(h.value_logits)
        slam = None
        if h.map_prob is not None and h.pose4 is not None:
            slam = (h.map_prob, features_to_pose(h.pose4, self.spec.pose_scale_m))
        return NetworkOutput(value, reward, h.policy_logits, hidden, slam)

    def _as_tensors(self, obs: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> dict[str, torch.Tensor]:
        """Collated tensors pass through; numpy observations (a dict of [B, ...] or a list) are collated."""
        if isinstance(obs, Mapping) and all(torch.is_tensor(v) for v in obs.values()):
            return dict(obs)
        device = next(self.parameters()).device
        return collate(obs, self.spec, device)


def build_model(cfg: ModelConfig) -> MuZeroModel:
    return MuZeroModel(cfg)


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
