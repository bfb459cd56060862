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

    mode: Literal["scan", "rgb", "map"] = field_doc(
        "scan",
        "'scan': each frame's egocentric range-scan patch + odometry (the network maps itself); 'rgb': "
        "first-person RGB frames + odometry; 'map' (debugging only): the world's classical occupancy map.",
    )
    map_size: int = field_doc(64, "Network map resolution M (true_map and the network's map are [2, M, M]).")
    frames: int = field_doc(
        25, "scan/rgb: frames per decision at most: all of a shorter interval, else F sampled evenly, last included."
    )
    rgb_size: int = field_doc(64, "RGB mode: frames are resized to rgb_size x rgb_size (8 * 2^k).")
    patch_rows: int = field_doc(18, "Egocentric patch rows along the heading (must equal world.scan_patch.rows).")
    patch_cols: int = field_doc(24, "Egocentric patch columns (must equal world.scan_patch.cols).")
    patch_resolution_m: float = field_doc(
        0.1875, "Egocentric patch cell size in metres (must equal world.scan_patch.resolution_m)."
    )
    pose_scale_m: float = field_doc(
        24.0, "Map extent in metres (world.map.size x resolution): the network map spans it; poses are divided by it."
    )

    def __post_init__(self) -> None:
        require_at_least(self, "observation.", 1, "map_size", "frames", "rgb_size", "patch_rows", "patch_cols")
        if self.pose_scale_m <= 0:
            raise ConfigError(f"observation.pose_scale_m: must be > 0, got {self.pose_scale_m}")
        if self.patch_resolution_m <= 0:
            raise ConfigError(f"observation.patch_resolution_m: must be > 0, got {self.patch_resolution_m}")
        if self.mode == "rgb" and (self.patch_rows % 2 or self.patch_cols % 2):
            raise ConfigError("observation.patch_rows/patch_cols: rgb mode needs even sizes (a 2x deconvolution)")

    @property
    def frame_mode(self) -> bool:
        """Per-frame sensing (scan or rgb), as opposed to the classical map."""
        return self.mode != "map"


@dataclass(frozen=True)
class MapperConfig:
    """The SLAM mapper inside h (scan/rgb modes): egocentric prediction, pose correction, registration."""

    ego_channels: int = field_doc(4, "Channels of the per-frame egocentric prediction net (scan mode).")
    pose_channels: int = field_doc(8, "Channels of the pose-correction convolutions.")
    supersample: int = field_doc(
        2, "Registration samples per map-cell side (obstacle: max of them, explored: mean); 2 measured best."
    )
    correction_scale_m: float = field_doc(0.02, "Unit of the predicted position correction (m), ~2 odometry std.")
    correction_scale_deg: float = field_doc(1.0, "Unit of the predicted heading correction (deg), ~2 odometry std.")
    planning_resolution_m: float = field_doc(
        0.1, "Agent side: cell size of the fine planning map the same patches are registered into."
    )
    train_frames: int = field_doc(
        4, "Learner: frames per window whose per-frame nets get gradients (the rest run without; 0 = all)."
    )
    motion_prior: bool = field_doc(
        True, "The pose head adds the least-squares fusion of commanded moves and odometry (motion_prior.py)."
    )
    prior_decay: float = field_doc(
        0.999, "Motion prior: per learner step, the factor on its running statistics (1 = keep everything)."
    )
    prior_ridge: float = field_doc(1e-4, "Motion prior: ridge term, relative to the features' mean square.")
    prior_min_frames: int = field_doc(
        2000, "Motion prior: observed frame pairs (mirrored included) before its correction is used (0 until then)."
    )
    manhattan: bool = field_doc(
        False, "Hold the belief's heading to the walls' right angles (manhattan.py; needs world.wall_compass)."
    )
    manhattan_gain: float = field_doc(0.9, "Manhattan fix: fraction of the interval's mean wall residual removed.")
    manhattan_max_deg: float = field_doc(
        8.0, "Manhattan fix: larger mean residuals are not trusted (walls at other angles); no fix then."
    )
    manhattan_min_confidence: float = field_doc(
        0.5, "Manhattan fix: frames whose wall compass agrees less (R below this) are left out."
    )

    def __post_init__(self) -> None:
        require_at_least(self, "mapper.", 1, "ego_channels", "pose_channels", "supersample")
        if not 0.0 <= self.manhattan_gain <= 1.0:
            raise ConfigError(f"mapper.manhattan_gain: must be in [0, 1], got {self.manhattan_gain}")
        if not 0.0 < self.manhattan_max_deg <= 45.0:
            raise ConfigError(f"mapper.manhattan_max_deg: must be in (0, 45], got {self.manhattan_max_deg}")
        if not 0.0 <= self.manhattan_min_confidence <= 1.0:
            raise ConfigError(
                f"mapper.manhattan_min_confidence: must be in [0, 1], got {self.manhattan_min_confidence}"
            )
        if self.train_frames < 0:
            raise ConfigError(f"mapper.train_frames: must be >= 0, got {self.train_frames}")
        if not 0.0 < self.prior_decay <= 1.0:
            raise ConfigError(f"mapper.prior_decay: must be in (0, 1], got {self.prior_decay}")
        if self.prior_ridge < 0 or self.prior_min_frames < 0:
            raise ConfigError(
                f"mapper.prior_ridge and mapper.prior_min_frames: must be >= 0, got {self.prior_ridge}, "
                f"{self.prior_min_frames}"
            )
        for name in ("correction_scale_m", "correction_scale_deg", "planning_resolution_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"mapper.{name}: must be > 0, got {getattr(self, name)}")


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

    kind: Literal["slamuzero", "muzero"] = field_doc(
        "slamuzero", "Which network family (muzero: the ablation, same sensing, no mapper, no q)."
    )
    num_actions: int = field_doc(64, "Goal actions G*G (must match the goal env's grid).")
    action_encoding: Literal["scalar", "spatial", "both"] = field_doc(
        "both", "Action planes for g: 'scalar' a/(A-1) plane (paper), 'spatial' one-hot goal cell, or both."
    )
    observation: ObservationConfig = field_doc(ObservationConfig(), "The observation h reads.")
    mapper: MapperConfig = field_doc(MapperConfig(), "The SLAM mapper of scan/rgb modes (SLAMuZero only).")
    pose_position_plane: bool = field_doc(
        False, "Also give h and f the robot's position as a Gaussian-bump plane (not only constant pose planes)."
    )
    gain_input: bool = field_doc(
        False, "Give h the agent's own estimate of each goal's gain (the env's obs['goal_gains'], computed on the "
        "map it plans on at its believed pose: shared/world/goal_gain.py gain_estimate) as one plane on the "
        "G x G goal grid, added to the hidden state, so that g's reward can read it at the goal's cell.",
    )
    gain_channel: bool = field_doc(
        False, "With gain_input: the plane is not mixed into the hidden state but is its last channel (after the "
        "[0, 1] rescaling; m2 / 10, clipped to [0, 1]), an exact copy that g reads at the action's cell. The "
        "mixed plane (off) left r(s, a) unable to rank goals by it (docs/reanalyse.md).",
    )
    gain_read: bool = field_doc(
        False, "With gain_channel: g's reward logits also get a learned linear function (zero at the start) of the "
        "hidden state's last channel at the action's goal cell, a direct read-out of the estimate at the root "
        "(deeper in an unroll that channel is whatever g made of it).",
    )
    gain_read_slope: float = field_doc(
        0.0, "With gain_read: its weights start at slope * (bin's point / the support's limit) instead of zero, "
        "so r(s, a) rises with the estimate from the first step (an exponential tilt of the MLP's bins; 3.0: "
        "~+0.01 of coverage for a 3 m2 better goal, ~+0.06 for 10 m2) and learning corrects it; 0 = zero start. "
        "The tilt moves the mean only through the bins' tails: on a trained, sharp reward it moves r ~18x less "
        "than that (docs/reanalyse.md), which gain_read_shift avoids.",
    )
    gain_read_shift: float = field_doc(
        0.0, "With gain_read: r(s, a)'s distribution is also translated along its support by w * (the channel at "
        "the action's goal cell, m2 / 10), w = this * exp(u), u learned from 0, in the support's transformed "
        "units (near 0 one unit is ~2 of reward: 0.01 is ~+0.002 of coverage per m2 better, whatever the "
        "MLP's sharpness; the truth rises ~0.0012 per m2 of estimate on procedural:val); 0 = off.",
    )
    gain_prior: float = field_doc(
        0.0, "With gain_input: the root's policy logits also get w * (estimate in m2 / 10), w a learned scalar "
        "starting here (3.0: a 10 m2 better goal is e^3 likelier), so that the prior starts as the estimate's "
        "softmax and f learns what to change; 0 = off. Only the root sees the estimate (unrolled states do not).",
    )
    hidden_channels: int = field_doc(32, "Channels C of the hidden state.")
    hidden_size: int = field_doc(8, "Spatial size S of the hidden state (input sizes must be S * 2^k).")
    encoder_channels: int = field_doc(32, "Channels of h's stride-2 convolutions.")
    decoder_channels: int = field_doc(
        0, "Channels of q's map deconvolutions (0: encoder_channels). q runs at every unroll step and search "
        "simulation of SLAMuZero, and its last deconvolution is most of a learner step on a CPU."
    )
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
        if self.decoder_channels < 0:
            raise ConfigError(
                f"model.decoder_channels: must be >= 0 (0: encoder_channels), got {self.decoder_channels}"
            )
        if self.gain_input and math.isqrt(self.num_actions) ** 2 != self.num_actions:
            raise ConfigError(f"model.gain_input: the gain plane needs A = G*G goals, got {self.num_actions}")
        if not self.gain_prior >= 0.0:
            raise ConfigError(f"model.gain_prior: must be >= 0, got {self.gain_prior}")
        if self.gain_channel and not self.gain_input:
            raise ConfigError("model.gain_channel: needs model.gain_input: true (the estimate it holds)")
        if self.gain_read and not self.gain_channel:
            raise ConfigError("model.gain_read: needs model.gain_channel: true (the channel it reads)")
        if self.gain_read_slope != 0.0 and not self.gain_read:
            raise ConfigError("model.gain_read_slope: needs model.gain_read: true (the read-out it starts)")
        if not self.gain_read_slope >= 0.0:
            raise ConfigError(f"model.gain_read_slope: must be >= 0, got {self.gain_read_slope}")
        if self.gain_read_shift != 0.0 and not self.gain_read:
            raise ConfigError("model.gain_read_shift: needs model.gain_read: true (the read-out it shifts by)")
        if not self.gain_read_shift >= 0.0:
            raise ConfigError(f"model.gain_read_shift: must be >= 0, got {self.gain_read_shift}")
        if self.gain_prior > 0.0 and not self.gain_input:
            raise ConfigError("model.gain_prior: needs model.gain_input: true (the estimate it weighs)")
        if self.action_encoding != "scalar" and math.isqrt(self.num_actions) ** 2 != self.num_actions:
            raise ConfigError(
                f"model.action_encoding: '{self.action_encoding}' needs A = G*G, got {self.num_actions}"
            )
        obs = self.observation
        _check_pow2_multiple("observation.map_size", obs.map_size, self.hidden_size)
        ratio = obs.rgb_size // 8
        if obs.mode == "rgb" and (obs.rgb_size % 8 or ratio & (ratio - 1)):
            raise ConfigError(f"model.observation.rgb_size: {obs.rgb_size} must be 8 times a power of two")

    @property
    def action_grid(self) -> int:
        """G: the goal grid's side (num_actions = G*G)."""
        return math.isqrt(self.num_actions)

    @property
    def has_slam(self) -> bool:
        return self.kind == "slamuzero"

    @property
    def registers(self) -> bool:
        """h runs the mapper (SLAMuZero on per-frame sensing): the root's map and pose are registered."""
        return self.has_slam and self.observation.frame_mode


def _check_pow2_multiple(name: str, size: int, hidden: int) -> None:
    ratio = size // hidden
    if size % hidden or ratio & (ratio - 1):
        raise ConfigError(f"model.{name}: {size} must be hidden_size ({hidden}) times a power of two")


def downsample_steps(size: int, hidden: int) -> int:
    """Stride-2 layers from ``size`` to ``hidden`` (validated by ModelConfig)."""
    return int(round(math.log2(size // hidden)))
