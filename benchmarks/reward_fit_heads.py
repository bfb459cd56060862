"""The predictors benchmarks/reward_fit.py fits and scores: r(s, a) refitted on collected roots (g alone or h and
g), a map-reading reward head, and the per-root rank figures. Plain functions over a MuZeroModel and root dicts
({"obs", "proxy", "valid", "episode"[, "true", "own_map"]})::

    losses = fit(net, support, train_roots, steps=400, batch_roots=8, lr=1e-3, frozen=True, seed=0)
    figures = evaluate(net, support, heldout_roots, "proxy")     # mean rho, regret, spreads over the roots
"""

from __future__ import annotations

from typing import Any

import numpy as np


def rank_figures(pred: np.ndarray, target: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    from actors.value_probe import spearman

    p, g = pred[valid], target[valid]
    return {"rho": spearman(p, g), "regret": float(g.max() - g[int(np.argmax(p))]),
            "pred_std": float(p.std()), "target_std": float(g.std())}


def evaluate(net: Any, support: Any, roots: list[dict], key: str) -> dict[str, float]:
    """Mean per-root figures of r(s, .) against ``key`` ('proxy' or 'true') over ``roots``."""
    import torch

    from shared.networks.observation_tensors import collate

    rows = []
    with torch.no_grad():
        for r in roots:
            hidden = net.represent(collate([r["obs"]], net.spec))
            a = net.cfg.num_actions
            _, logits = net.step(hidden.expand(a, *hidden.shape[1:]), torch.arange(a))
            pred = support.logits_to_scalar(logits).double().numpy()
            rows.append(rank_figures(pred, np.asarray(r[key], float), r["valid"]))
    out = {k: float(np.nanmean([x[k] for x in rows])) for k in rows[0]}
    out["regret_random"] = float(np.mean([np.asarray(r[key])[r["valid"]].max() - np.asarray(r[key])[r["valid"]].mean()
                                          for r in roots]))
    return out


def map_goal_reward(cfg: Any) -> Any:
    """A fresh reward head that reads the root's registered map, the pose planes and the goal's cell (the
    inputs f reads, plus the goal), instead of g's hidden state: does the *map* hold the goal ranking?"""
    import torch
    import torch.nn as nn

    from shared.networks.blocks import conv_block, downsampler, mlp_head, pose_planes, position_plane
    from shared.networks.config import downsample_steps
    from shared.networks.modules import action_planes

    m, h, s = cfg.observation.map_size, cfg.head_channels, cfg.hidden_size

    class MapGoalReward(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.trunk = nn.Sequential(conv_block(2 + 4 + 1 + 1, h), conv_block(h, h),
                                       downsampler(h, h, downsample_steps(m, s)))
            self.head = mlp_head(h * s * s, cfg.fc_hidden, cfg.reward_support.bins)

        def forward(self, map_prob: torch.Tensor, pose4: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
            goal = torch.nn.functional.interpolate(action_planes(action, cfg)[:, -1:], size=(m, m))
            x = torch.cat([map_prob, pose_planes(pose4, m), position_plane(pose4, m), goal], 1)
            return self.head(self.trunk(x))

    return MapGoalReward()


def root_maps(net: Any, roots: list[dict]) -> tuple[Any, Any]:
    """The registered maps [N, 2, M, M] and pose features [N, 4] of ``roots`` (h's outputs, no gradient)."""
    import torch

    from shared.networks.observation_tensors import collate

    with torch.no_grad():
        heads = [net.root(collate([r["obs"]], net.spec)).heads for r in roots]
    return torch.cat([x.map_prob for x in heads]), torch.cat([x.pose4 for x in heads])


def fit_map_head(head: Any, support: Any, maps: Any, poses: Any, targets: Any, steps: int, batch_roots: int,
                 lr: float, seed: int, goals_per_root: int = 16, mse: bool = False) -> list[float]:
    import torch
    import torch.nn.functional as F

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    a = targets.shape[1]
    opt = torch.optim.Adam(head.parameters(), lr=lr)
    losses = []
    for _ in range(steps):  # goals_per_root random goals of each root: the head runs at map resolution
        idx = rng.choice(len(maps), size=min(batch_roots, len(maps)), replace=False)
        goals = torch.as_tensor(np.stack([rng.choice(a, goals_per_root, replace=False) for _ in idx]))
        logits = head(maps[idx].repeat_interleave(goals_per_root, 0), poses[idx].repeat_interleave(goals_per_root, 0),
                      goals.reshape(-1))
        target = targets[idx].gather(1, goals).reshape(-1)
        if mse:  # on the support's expectation, in percent of coverage (so the squared error is ~1, not 1e-4)
            loss = (100 * (support.logits_to_scalar(logits) - target)).pow(2).mean()
        else:
            loss = -(support.scalar_to_probs(target) * F.log_softmax(logits, -1)).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


def evaluate_map_head(head: Any, support: Any, maps: Any, poses: Any, roots: list[dict], key: str) -> dict:
    import torch

    rows = []
    a = len(roots[0]["proxy"])
    with torch.no_grad():
        for i, r in enumerate(roots):
            logits = head(maps[i : i + 1].expand(a, -1, -1, -1), poses[i : i + 1].expand(a, -1), torch.arange(a))
            pred = support.logits_to_scalar(logits).double().numpy()
            rows.append(rank_figures(pred, np.asarray(r[key], float), r["valid"]))
    return {k: float(np.nanmean([x[k] for x in rows])) for k in rows[0]}


def fit(net: Any, support: Any, train: list[dict], steps: int, batch_roots: int, lr: float, frozen: bool,
        seed: int) -> list[float]:
    """Trains g's reward of every goal of ``batch_roots`` random training roots per step; the losses."""
    import torch
    import torch.nn.functional as F

    from shared.networks.observation_tensors import collate

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    a = net.cfg.num_actions
    params = list(net.dynamics.parameters()) if frozen else list(net.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    hidden_all = None
    if frozen:
        with torch.no_grad():
            hidden_all = torch.cat([net.represent(collate([r["obs"]], net.spec)) for r in train])
    targets = torch.as_tensor(np.stack([r["proxy"] for r in train]), dtype=torch.float32)
    losses = []
    net.train()
    for _ in range(steps):
        idx = rng.choice(len(train), size=min(batch_roots, len(train)), replace=False)
        if frozen:
            hidden = hidden_all[idx]
        else:
            hidden = net.represent(collate([train[i]["obs"] for i in idx], net.spec))
        h = hidden.repeat_interleave(a, 0)
        _, logits = net.step(h, torch.arange(a).repeat(len(idx)))
        probs = support.scalar_to_probs(targets[idx].reshape(-1))
        loss = -(probs * F.log_softmax(logits, -1)).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    net.eval()
    return losses
