"""The training step's math: model, optimizer, LR schedule. No Ray, no replay, no I/O.

The learner worker's loop (learner/worker.py)::

    trainer = Trainer(model_cfg, learner_cfg)
    while True:
        batch = make_windows(segments, starts, K, n, discount, weights=is_weights)
        metrics = trainer.train_step(batch)          # floats + "priorities" [B]
        replay.update_priorities(keys, metrics["priorities"])
        if due: publish(trainer.get_weights())
        torch.save(trainer.state_dict(), path)   # resume: load_state_dict(torch.load(.., weights_only=True))
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from shared.networks.config import ModelConfig
from shared.networks.model import build_model

from .config import LearnerConfig
from .loss import compute_loss, load_loss_terms, to_tensors, unroll_model
from .slam_targets import observe_motion_prior
from .targets import Batch


def lr_factor(cfg: LearnerConfig, step: int) -> float:
    """The schedule's multiplier of cfg.lr at optimizer step ``step`` (0-based)."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    t = step - cfg.warmup_steps
    if cfg.lr_schedule == "cosine":
        frac = min(t / cfg.total_steps, 1.0)
        return cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * frac))
    if cfg.lr_schedule == "exponential":
        return cfg.decay_rate ** (t / cfg.decay_steps)
    return 1.0


class Trainer:
    """Owns the model and optimizer; ``train_step`` is one gradient step on one Batch."""

    def __init__(
        self, model_cfg: ModelConfig, learner_cfg: LearnerConfig, device: str | torch.device = "cpu"
    ) -> None:
        self.model_cfg, self.cfg = model_cfg, learner_cfg
        self.device = torch.device(device)
        self.model = build_model(model_cfg).to(self.device)
        self.extra_terms = load_loss_terms(model_cfg, learner_cfg)
        params = self.model.parameters()
        c = learner_cfg
        if c.optimizer == "sgd":
            self.optimizer: torch.optim.Optimizer = torch.optim.SGD(
                params, lr=c.lr, momentum=c.momentum, weight_decay=c.weight_decay
            )
        elif c.optimizer == "adamw":
            self.optimizer = torch.optim.AdamW(params, lr=c.lr, eps=c.adam_eps, weight_decay=c.weight_decay)
        else:
            self.optimizer = torch.optim.Adam(params, lr=c.lr, eps=c.adam_eps, weight_decay=c.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, lambda s: lr_factor(c, s))
        self.step = 0

    def train_step(self, batch: Batch) -> dict[str, Any]:
        """One step; returns float metrics, "lr", "grad_norm", "step" and "priorities" (np.float32 [B])."""
        if batch.unroll_steps != self.cfg.unroll_steps:
            raise ValueError(
                f"batch: unroll of {batch.unroll_steps}, learner.unroll_steps is {self.cfg.unroll_steps}"
            )
        self.model.train()
        tb = to_tensors(batch, self.model.spec, self.device)
        decode_root = self.cfg.weights.map_latent > 0  # q's latent map term at a registering root
        unroll = unroll_model(self.model, tb, self.cfg.dynamics_grad_scale, decode_root=decode_root)
        total, metrics, priorities = compute_loss(self.model, unroll, tb, self.cfg, self.extra_terms)
        # the pose head's least-squares motion prior learns from the same frames (after the loss used it)
        observe_motion_prior(self.model, tb.aux, tb.obs, unroll.frames, tb.mask_state[:, 0] > 0,
                             unroll.correction_target)
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        clip = self.cfg.grad_clip_norm if self.cfg.grad_clip_norm > 0 else float("inf")
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), clip)
        metrics["lr"] = float(self.optimizer.param_groups[0]["lr"])
        self.optimizer.step()
        self.scheduler.step()
        self.step += 1
        metrics["grad_norm"] = float(grad_norm)
        metrics["step"] = self.step
        metrics["priorities"] = priorities.cpu().numpy().astype(np.float32)
        return metrics

    def state_dict(self) -> dict[str, Any]:
        """Model, optimizer, schedule and step: all that an exact resume needs (torch.save-able)."""
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "step": self.step,
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        missing = {"model", "optimizer", "scheduler", "step"} - set(d)
        if missing:
            raise KeyError(f"trainer state: missing {sorted(missing)}")
        self.model.load_state_dict(d["model"])
        self.optimizer.load_state_dict(d["optimizer"])
        self.scheduler.load_state_dict(d["scheduler"])
        self.step = int(d["step"])

    def get_weights(self) -> dict[str, np.ndarray]:
        """The model's state dict as numpy arrays (copies), for broadcasting to actors."""
        return {k: v.detach().cpu().numpy().copy() for k, v in self.model.state_dict().items()}

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        set_model_weights(self.model, weights)


def set_model_weights(model: torch.nn.Module, weights: dict[str, np.ndarray]) -> None:
    """Loads a numpy state dict (from Trainer.get_weights) into a model; errors name the key."""
    own = model.state_dict()
    missing, unknown = sorted(set(own) - set(weights)), sorted(set(weights) - set(own))
    if missing or unknown:
        raise KeyError(f"weights: missing keys {missing[:3]}, unknown keys {unknown[:3]}")
    for k, v in weights.items():
        if tuple(own[k].shape) != tuple(np.shape(v)):
            raise ValueError(f"weights[{k!r}]: shape {np.shape(v)}, model expects {tuple(own[k].shape)}")
    model.load_state_dict({k: torch.as_tensor(np.asarray(v)) for k, v in weights.items()})
