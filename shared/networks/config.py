"""Model configuration: which networks, their sizes, the observation and the value/reward supports.

Everything a network needs is here, so a model is rebuilt from its config alone (actors rebuild the
learner's model from the run YAML and then load weights)::

    cfg = from_dict(ModelConfig, {"kind": "slamuzero", "observation": {"mode": "map"}})
    model = build_model(cfg)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from shared.config import ConfigError, field_doc, require_at_least


@dataclass(frozen=True)
class ObservationConfig:
    """What h reads at one decision (see shared/networks/observation.py)."""

    mode: Literal["map", "rgb"] = field_doc(
        "map", "'map': occupancy map + prev map + pose; 'rgb': frames + poses + prev map."
    )
    map_size: int = field_doc(64, "Network map resolution M (true_map, prev_map and occ_map are [2, M, M]).")
    frames: int = field_doc(
        4, "RGB mode: frames F sampled evenly from the decision's interval, last included."
    )
    rgb_size: int = field_doc(64, "RGB mode: frames are resized to rgb_size x rgb_size.")
    use_occ_map: bool = field_doc(
        False, "RGB mode: also feed the world's own occupancy map (map mode always does)."
    )
    pose_scale_m: float = field_doc(
        24.0, "Metres dividing pose x, y for network inputs and outputs (map extent: 480 cells x 0.05 m)."
    )

    def __post_init__(self) -> None:
        require_at_least(self, "observation.", 1, "map_size", "frames", "rgb_size")
        if self.pose_scale_m <= 0:
            raise ConfigError(f"observation.pose_scale_m: must be > 0, got {self.pose_scale_m}")


@dataclass(frozen=True)
class SupportConfig:
    """A categorical support over MuZero's transformed scalar h(x) = sign(x)(sqrt(|x|+1)-1) + eps*x."""

    max_value: float = field_doc(1.0, "Largest |scalar| representable; larger values are clipped.")
    bins: int = field_doc(31, "Number of bins, linearly spaced over [-h(max_value), h(max_value)].")
    eps: float = field_doc(0.001, "The transform's linear term eps.")

    def __post_init__(self) -> None:
        if self.max_value <= 0:
            raise ConfigError(f"support.max_value: must be > 0, got {self.max_value}")
        if self.bins < 3 or self.bins % 2 == 0:
            raise ConfigError(f"support.bins: must be an odd number >= 3 (0 on a bin), got {self.bins}")
        if not 0 <= self.eps < 1:
            raise ConfigError(f"support.eps: must be in [0, 1), got {self.eps}")


@dataclass(frozen=True)
class PluginConfig:
    """Dotted paths ('pkg.module:Class') replacing a default network; None keeps the built-in one.

    Each class is constructed as ``Class(model_cfg)`` and must follow its Protocol in
    shared/networks/protocols.py.
    """

    representation: str | None = field_doc(None, "h: observation dict -> hidden [B, C, S, S].")
    slam: str | None = field_doc(None, "q: hidden -> (map logits [B, 2, M, M], pose [B, 4]).")
    prediction: str | None = field_doc(None, "f: (hidden, map prob, pose) -> (policy logits, value logits).")
    dynamics: str | None = field_doc(None, "g: (hidden, action) -> (next hidden, reward logits).")

    def __post_init__(self) -> None:
        for name in ("representation", "slam", "prediction", "dynamics"):
            value = getattr(self, name)
            if value is not None and (":" not in value or value.startswith(":") or value.endswith(":")):
                raise ConfigError(f"plugins.{name}: expected 'package.module:ClassName', got {value!r}")


@dataclass(frozen=True)
class ModelConfig:
    """SLAMuZero (f reads the decoded map and pose) or MuZero (f reads the hidden state, no SLAM heads)."""

    kind: Literal["slamuzero", "muzero"] = field_doc("slamuzero", "Which network family.")
    num_actions: int = field_doc(64, "Goal actions G*G (must match the goal env's grid).")
    action_encoding: Literal["scalar", "spatial", "both"] = field_doc(
        "both", "Action planes for g: 'scalar' a/(A-1) plane (paper), 'spatial' one-hot goal cell, or both."
    )
    observation: ObservationConfig = field_doc(ObservationConfig(), "The observation h reads.")
    pose_position_plane: bool = field_doc(
        False, "Also give h and f the robot's position as a Gaussian-bump plane (not only constant pose planes)."
    )
    hidden_channels: int = field_doc(32, "Channels C of the hidden state.")
    hidden_size: int = field_doc(8, "Spatial size S of the hidden state (input sizes must be S * 2^k).")
    encoder_channels: int = field_doc(32, "Channels of h's stride-2 convolutions.")
    repr_blocks: int = field_doc(1, "Residual blocks at the end of h.")
    dynamics_blocks: int = field_doc(2, "Residual blocks in g (paper: 8).")
    head_channels: int = field_doc(16, "Channels of the 1x1/3x3 convs before the FC heads.")
    fc_hidden: int = field_doc(64, "Width of the FC layers in the heads.")
    value_support: SupportConfig = field_doc(SupportConfig(), "Categorical support of the value.")
    reward_support: SupportConfig = field_doc(SupportConfig(), "Categorical support of the reward.")
    plugins: PluginConfig = field_doc(PluginConfig(), "User modules replacing h, q, f or g.")

    def __post_init__(self) -> None:
        require_at_least(
            self, "model.", 1,
            "num_actions", "hidden_channels", "hidden_size", "encoder_channels", "head_channels", "fc_hidden",
        )
        for name in ("repr_blocks", "dynamics_blocks"):
            if getattr(self, name) < 0:
                raise ConfigError(f"model.{name}: must be >= 0, got {getattr(self, name)}")
        if self.action_encoding != "scalar" and math.isqrt(self.num_actions) ** 2 != self.num_actions:
            raise ConfigError(
                f"model.action_encoding: '{self.action_encoding}' needs A = G*G, got {self.num_actions}"
            )
        obs = self.observation
        _check_pow2_multiple("observation.map_size", obs.map_size, self.hidden_size)
        if obs.mode == "rgb":
            _check_pow2_multiple("observation.rgb_size", obs.rgb_size, self.hidden_size)

    @property
    def action_grid(self) -> int:
        """G: the goal grid's side (num_actions = G*G)."""
        return math.isqrt(self.num_actions)

    @property
    def has_slam(self) -> bool:
        return self.kind == "slamuzero"


def _check_pow2_multiple(name: str, size: int, hidden: int) -> None:
    ratio = size // hidden
    if size % hidden or ratio & (ratio - 1):
        raise ConfigError(f"model.{name}: {size} must be hidden_size ({hidden}) times a power of two")


def downsample_steps(size: int, hidden: int) -> int:
    """Stride-2 layers from ``size`` to ``hidden`` (validated by ModelConfig)."""
    return int(round(math.log2(size // hidden)))
