"""Worlds and episodes for the SLAM tests: real goal-mode intervals with the scan patch on."""

from __future__ import annotations

import numpy as np

from shared.config import from_dict
from shared.world.config import WorldConfig
from shared.world.goal import GoalConfig, GoalEnv
from shared.world.sources import open_plans
from shared.world.world import ExploreWorld


def world_cfg(noise: bool = False, **extra) -> WorldConfig:
    """The local.yaml world (24 m map, 18 x 24 patch of 0.1875 m), noise on or explicitly off."""
    data = {
        "scan_patch": {"enabled": True, "rows": 18, "cols": 24, "resolution_m": 0.1875},
        "local_map": {"enabled": False},
        "noise": {"actuation": noise, "odometry": noise},
    }
    data.update(extra)
    return from_dict(WorldConfig, data)


def goal_env(seed: int, noise: bool = False, world_cls=ExploreWorld, split: str = "train", **extra) -> GoalEnv:
    world = world_cls(world_cfg(noise, **extra), open_plans(f"procedural:{split}"), seed=seed)
    return GoalEnv(world, GoalConfig(grid=8))


def random_intervals(env: GoalEnv, seed: int, decisions: int) -> list[dict]:
    """Random goals; per decision the env's (obs, info) after it, the reset first (info None)."""
    rng = np.random.default_rng(seed)
    out = [{"obs": env.reset(seed=seed), "info": None}]
    for _ in range(decisions):
        obs, _, term, trunc, info = env.step(int(rng.integers(env.num_actions)))
        out.append({"obs": obs, "info": info})
        if term or trunc:
            break
    return out
