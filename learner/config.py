"""Learner math configuration (optimizer, schedule, unroll, targets, loss weights) and model presets.

Usage::

    model_cfg, learner_cfg = load_preset("cpu", ["learner.lr=1e-3"])   # configs/model/cpu.yaml
    trainer = Trainer(model_cfg, learner_cfg)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from shared.config import ConfigError, apply_overrides, field_doc, from_dict, read_yaml, require_at_least
from shared.networks.config import ModelConfig

PRESET_DIR = Path(__file__).resolve().parents[1] / "configs" / "model"


@dataclass(frozen=True)
class LossWeights:
    """Weights of Eq. 1's terms (0 switches a term off)."""

    value: float = field_doc(0.25, "Value cross-entropy (MuZero Reanalyse uses 0.25).")
    reward: float = field_doc(1.0, "Reward cross-entropy.")
    policy: float = field_doc(1.0, "Policy cross-entropy against the search's visit distribution.")
    map: float = field_doc(1.0, "Map BCE, averaged over both channels and all cells (root: the registered map).")
    pose_position: float = field_doc(1.0, "Pose position MSE, in units of observation.pose_scale_m.")
    pose_heading: float = field_doc(1.0, "Pose heading MSE on (sin, cos).")
    map_latent: float = field_doc(
        0.5, "scan/rgb SLAMuZero: q's decoded map of the root hidden state against the map target (0 = off)."
    )
    pose_correction: float = field_doc(
        0.1, "scan/rgb SLAMuZero: MSE of each frame's motion correction, in units of mapper.correction_scale_*."
    )
    ego: float = field_doc(1.0, "rgb SLAMuZero: BCE of each frame's projected patch against its range-scan patch.")
    l2: float = field_doc(1e-4, "L2 penalty c * sum(theta^2) over all weights (Eq. 1's regulariser).")

    def __post_init__(self) -> None:
        for name in ("value", "reward", "policy", "map", "pose_position", "pose_heading", "map_latent",
                     "pose_correction", "ego", "l2"):
            if getattr(self, name) < 0:
                raise ConfigError(f"learner.weights.{name}: must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class LearnerConfig:
    """The training step's math (the learner worker's loop settings live with the worker)."""

    batch_size: int = field_doc(64, "Windows per training step.")
    unroll_steps: int = field_doc(5, "K: dynamics unroll steps per window.")
    td_steps: int = field_doc(10, "n: bootstrap horizon of the value target.")
    discount: float = field_doc(0.99, "Discount per decision.")
    optimizer: Literal["adam", "adamw", "sgd"] = field_doc("adam", "Optimizer.")
    lr: float = field_doc(3e-4, "Peak learning rate.")
    momentum: float = field_doc(0.9, "SGD momentum.")
    adam_eps: float = field_doc(1e-8, "Adam epsilon.")
    weight_decay: float = field_doc(0.0, "Optimizer-side decay (adamw/sgd); Eq. 1's L2 is weights.l2.")
    lr_schedule: Literal["constant", "cosine", "exponential"] = field_doc(
        "constant", "LR decay after warmup."
    )
    warmup_steps: int = field_doc(0, "Linear LR warmup from 0 over this many steps.")
    total_steps: int = field_doc(100_000, "Cosine: steps to decay to min_lr_ratio * lr.")
    decay_rate: float = field_doc(0.1, "Exponential: lr factor per decay_steps.")
    decay_steps: int = field_doc(100_000, "Exponential: steps per decay_rate factor.")
    min_lr_ratio: float = field_doc(0.0, "Cosine: final lr as a fraction of lr.")
    grad_clip_norm: float = field_doc(5.0, "Global gradient-norm clip (0 = off).")
    dynamics_grad_scale: float = field_doc(0.5, "Gradient factor on the hidden state between unroll steps.")
    map_obstacle_weight: float = field_doc(1.0, "Map BCE weight of the obstacle channel (explored is 1).")
    weights: LossWeights = field_doc(LossWeights(), "Loss term weights.")
    extra_losses: dict[str, float] = field_doc(
        {}, "Plug-in loss terms: {'pkg.mod:Class': weight}; see learner.loss.LossTerm."
    )

    def __post_init__(self) -> None:
        require_at_least(self, "learner.", 1, "batch_size", "unroll_steps", "td_steps", "total_steps", "decay_steps")
        if not 0 < self.discount <= 1:
            raise ConfigError(f"learner.discount: must be in (0, 1], got {self.discount}")
        if self.lr <= 0:
            raise ConfigError(f"learner.lr: must be > 0, got {self.lr}")
        if self.warmup_steps < 0:
            raise ConfigError(f"learner.warmup_steps: must be >= 0, got {self.warmup_steps}")
        if not 0 < self.dynamics_grad_scale <= 1:
            raise ConfigError(
                f"learner.dynamics_grad_scale: must be in (0, 1], got {self.dynamics_grad_scale}"
            )
        for name in ("grad_clip_norm", "weight_decay", "min_lr_ratio", "map_obstacle_weight", "adam_eps"):
            if getattr(self, name) < 0:
                raise ConfigError(f"learner.{name}: must be >= 0, got {getattr(self, name)}")
        if not 0 < self.decay_rate <= 1:
            raise ConfigError(f"learner.decay_rate: must be in (0, 1], got {self.decay_rate}")
        for path, w in self.extra_losses.items():
            if ":" not in path:
                raise ConfigError(f"learner.extra_losses: expected 'package.module:Class', got {path!r}")
            if w < 0:
                raise ConfigError(f"learner.extra_losses.{path}: weight must be >= 0, got {w}")


def preset_path(name: str | Path) -> Path:
    """A preset name ('paper', 'cpu', 'tiny') or a YAML path."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        return p
    path = PRESET_DIR / f"{name}.yaml"
    if not path.exists():
        known = sorted(q.stem for q in PRESET_DIR.glob("*.yaml"))
        raise ConfigError(f"model preset {name!r} not found in {PRESET_DIR} (known: {', '.join(known)})")
    return path


def load_preset(
    name: str | Path, overrides: list[str] | tuple[str, ...] = ()
) -> tuple[ModelConfig, LearnerConfig]:
    """Reads a preset YAML with ``model:`` and ``learner:`` sections; overrides like 'model.hidden_size=4'."""
    path = preset_path(name)
    data = apply_overrides(read_yaml(path), overrides)
    unknown = sorted(set(data) - {"model", "learner"})
    if unknown:
        raise ConfigError(f"{path}: unknown top-level key '{unknown[0]}' (known: learner, model)")
    try:
        return from_dict(ModelConfig, data.get("model"), "model"), from_dict(
            LearnerConfig, data.get("learner"), "learner"
        )
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
