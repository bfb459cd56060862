"""Gymnasium wrapper: ``gymnasium.make("slamuzero/Explore-v0", config=..., plans=...)``.

    env = ExploreEnv(WorldConfig(), "procedural:train")
    obs, info = env.reset(seed=3)                    # same seed -> same plan, start and noise
    obs, info = env.reset(options={"plan": plan})    # a given FloorPlan
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Observation: a Dict with one entry per enabled sensor (see ExploreWorld). The wrapped world is
``env.unwrapped.world`` for ground truth (true_map, true_pose) and metrics.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from shared.config import from_dict
from shared.world.config import WorldConfig
from shared.world.sources import PlanSource, open_plans
from shared.world.world import ExploreWorld

ENV_ID = "slamuzero/Explore-v0"


def observation_space(cfg: WorldConfig) -> spaces.Dict:
    d: dict[str, spaces.Space] = {}
    if cfg.sensor.enabled:
        d["scan"] = spaces.Box(0.0, cfg.sensor.range_m, (cfg.sensor.beams,), np.float32)
    if cfg.odometry_obs:
        lim = np.array([1e4, 1e4, np.pi], np.float32)  # metres, metres, radians (wrapped)
        d["odometry"] = spaces.Box(-lim, lim, (3,), np.float32)
    if cfg.local_map.enabled:
        n = cfg.local_map.size
        d["local_map"] = spaces.Box(0, 2, (cfg.local_map.stack, n, n), np.uint8)
    if cfg.scan_patch.enabled:
        d["scan_patch"] = spaces.Box(0, 2, (cfg.scan_patch.rows, cfg.scan_patch.cols), np.uint8)
    cam = cfg.camera
    if cam.rgb:
        d["rgb"] = spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8)
    if cam.depth:
        d["depth"] = spaces.Box(0.0, cam.max_depth_m, (cam.height, cam.width), np.float32)
    return spaces.Dict(d)


class ExploreEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, config: WorldConfig | dict | None = None, plans: PlanSource | str = "procedural:train",
                 plan_resolution: float = 0.05):
        cfg = config if isinstance(config, WorldConfig) else from_dict(WorldConfig, config or {}, "world")
        if isinstance(plans, str):
            plans = open_plans(plans, plan_resolution)
        self.world = ExploreWorld(cfg, plans, seed=0)
        self.action_space = spaces.Discrete(3)
        self.observation_space = observation_space(cfg)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        # The world's generator is re-seeded from gym's at every reset: reset(seed=s) fixes the episode and
        # all the unseeded resets after it.
        plan = (options or {}).get("plan")
        obs = self.world.reset(seed=int(self.np_random.integers(2**62)), plan=plan)
        w = self.world
        return obs, {"coverage": w.coverage, "covered_m2": w.covered_m2, "steps": 0, "plan": w.plan.name}

    def step(self, action):
        return self.world.step(int(action))


def register_env() -> None:
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="shared.world.env:ExploreEnv")
