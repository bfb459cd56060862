"""PPOTrainer: one PPO update per ``train_step``, over one batch of whole segments. No Ray, no replay, no I/O.

Follows learner/worker.py's ``TrainerLike``, so the same LearnerWorker loop drives it::

    trainer = PPOTrainer(PPONet(net_cfg, frames, size), train_cfg)
    metrics = trainer.train_step(collate_segments(segments))   # floats; no "priorities"
    weights = trainer.get_weights()                            # numpy dict for the actors
    torch.save(trainer.state_dict(), path)                     # load_state_dict(torch.load(.., weights_only=True))

An update: scale the rewards, GAE(gamma, lambda) from the stored behaviour values (the tail step's value
bootstraps the last core step), then ``epochs`` passes over the segments in ``minibatches`` shuffled minibatches
of whole segments. Each minibatch re-runs the LSTM over its segments from their stored start state
(``start/lstm_h``, ``start/lstm_c``), zeroing it after any episode end inside a segment (truncated BPTT over
the segment), and takes one clipped-gradient Adam step on :func:`learner.ppo.loss.ppo_loss`. The learning rate
follows the schedule by update count. ``target_kl`` can stop the remaining epochs early.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from shared.networks.ppo_net import PPONet

from .batch import PPOBatch
from .config import PPOTrainConfig
from .gae import gae
from .loss import ppo_loss


def lr_factor(cfg: PPOTrainConfig, update: int) -> float:
    """The schedule's multiplier of cfg.lr at update ``update`` (0-based)."""
    frac = min(update / cfg.total_updates, 1.0)
    if cfg.lr_schedule == "linear":
        return 1.0 - (1.0 - cfg.lr_final_ratio) * frac
    if cfg.lr_schedule == "cosine":
        return cfg.lr_final_ratio + (1.0 - cfg.lr_final_ratio) * 0.5 * (1.0 + math.cos(math.pi * frac))
    return 1.0


def explained_variance(pred: np.ndarray, target: np.ndarray) -> float:
    """1 - Var(target - pred) / Var(target); 0 when the target is constant or empty (logs stay finite)."""
    var = float(np.var(target)) if np.size(target) else 0.0
    return 0.0 if var == 0 else 1.0 - float(np.var(target - pred)) / var


class PPOTrainer:
    """Owns the network and the optimizer; ``train_step`` is one PPO update (see the module docstring)."""

    def __init__(self, net: PPONet, cfg: PPOTrainConfig, device: str | torch.device = "cpu") -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        self.net = net.to(self.device)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.step = 0

    # -- one update -----------------------------------------------------------------------------------
    def train_step(self, batch: PPOBatch) -> dict[str, Any]:
        cfg = self.cfg
        b = len(batch)
        if b < cfg.minibatches:
            raise ValueError(f"PPOTrainer: a batch of {b} segments cannot make {cfg.minibatches} minibatches")
        lr = cfg.lr * lr_factor(cfg, self.step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        adv, ret = gae(batch.rewards * cfg.reward_scale, batch.values, batch.ends, batch.valid, cfg.gamma,
                       cfg.gae_lambda, batch.bootstraps)
        t = batch.core_steps
        mask = batch.valid[:, :t]
        dev = self.device
        tensors = {
            "maps": torch.from_numpy(np.ascontiguousarray(batch.local_map)).to(dev),
            "actions": torch.from_numpy(batch.actions).to(dev),
            "old_logp": torch.from_numpy(batch.log_probs).to(dev),
            "old_values": torch.from_numpy(np.ascontiguousarray(batch.values[:, :t])).to(dev),
            "adv": torch.from_numpy(adv).to(dev),
            "ret": torch.from_numpy(ret).to(dev),
            "mask": torch.from_numpy(mask).to(dev),
            "h0": torch.from_numpy(batch.lstm_h).to(dev),
            "c0": torch.from_numpy(batch.lstm_c).to(dev),
        }
        # The state is zeroed before step i when step i - 1 ended an episode (step 0's comes from the segment).
        starts = np.zeros((b, t), bool)
        starts[:, 1:] = batch.ends[:, :-1]
        tensors["starts"] = torch.from_numpy(starts).to(dev)

        self.net.train()
        sums: dict[str, float] = {}
        count = 0
        epochs_run = 0
        stop = False
        for _ in range(cfg.epochs):
            epoch_kl, epoch_n = 0.0, 0
            perm = torch.randperm(b, generator=self.generator).numpy()
            for idx in np.array_split(perm, cfg.minibatches):
                ix = torch.from_numpy(idx).to(dev)
                mb = {k: v.index_select(0, ix) for k, v in tensors.items()}
                logits, values = self.net.unroll(mb["maps"], (mb["h0"], mb["c0"]), mb["starts"])
                total, m = ppo_loss(logits, values, mb["actions"], mb["old_logp"], mb["old_values"], mb["adv"],
                                    mb["ret"], mb["mask"], cfg)
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                clip = cfg.max_grad_norm if cfg.max_grad_norm > 0 else float("inf")
                m["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(self.net.parameters(), clip))
                self.optimizer.step()
                for k, v in m.items():
                    sums[k] = sums.get(k, 0.0) + v
                count += 1
                epoch_kl, epoch_n = epoch_kl + m["approx_kl"], epoch_n + 1
            epochs_run += 1
            if cfg.target_kl > 0 and epoch_kl / epoch_n > 1.5 * cfg.target_kl:  # this epoch moved too far
                stop = True
                break
        self.step += 1
        metrics: dict[str, Any] = {k: v / count for k, v in sums.items()}
        valid_ret = ret[mask]
        metrics.update(
            explained_variance=explained_variance(batch.values[:, :t][mask], valid_ret),
            lr=lr,
            step=self.step,
            epochs_run=epochs_run,
            early_stop=float(stop),
            segments=b,
            core_steps=int(mask.sum()),
            stale_segments=int(batch.stale_dropped),
            mean_return_target=float(valid_ret.mean()) if valid_ret.size else 0.0,
            mean_value=float(batch.values[:, :t][mask].mean()) if valid_ret.size else 0.0,
            mean_reward=float(batch.rewards[mask].mean()) if valid_ret.size else 0.0,
            weight_version_min=int(batch.weight_version.min()),
        )
        return metrics

    # -- TrainerLike ---------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Network, optimizer, update count and minibatch RNG: all an exact resume needs (torch.save-able)."""
        return {
            "model": self.net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "step": self.step,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        missing = {"model", "optimizer", "step", "generator"} - set(d)
        if missing:
            raise KeyError(f"PPO trainer state: missing {sorted(missing)}")
        self.net.load_state_dict(d["model"])
        self.optimizer.load_state_dict(d["optimizer"])
        self.step = int(d["step"])
        self.generator.set_state(d["generator"])

    def get_weights(self) -> dict[str, np.ndarray]:
        """The network's state dict as numpy copies, for broadcasting to the actors (PPOAgent.set_weights)."""
        return self.net.get_weights()

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        self.net.set_weights(weights)
