"""A tiny stand-in for ExploreWorld (the world contract's subset that GoalEnv uses), on a hand-made grid.

The map frame equals the plan frame; the range sensor sees 360 degrees within ``range_m`` by ray marching;
``hidden`` cells block the robot but are never sensed (to provoke repeated collisions)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np


class FakeAgentMap:
    def __init__(self, size: int):
        self.obstacle = np.zeros((size, size), bool)
        self.explored = np.zeros((size, size), bool)

    def as_array(self) -> np.ndarray:
        return np.stack([self.obstacle, self.explored]).astype(np.uint8)


class FakeWorld:
    def __init__(self, free: np.ndarray, start_rc=(10, 10), res: float = 0.05, range_m: float = 1.5,
                 radius_m: float = 0.15, max_steps: int = 1000, hidden: np.ndarray | None = None):
        self.free = free.astype(bool)
        self.hidden = np.zeros_like(self.free) if hidden is None else hidden
        self.start_rc, self.range_m = start_rc, range_m
        size = free.shape[0]
        self.cfg = SimpleNamespace(robot=SimpleNamespace(radius_m=radius_m, forward_m=0.25, turn_deg=10.0),
                                   max_steps=max_steps, reward="coverage")
        self.grid = SimpleNamespace(size=size, resolution=res)
        self.plan = SimpleNamespace(name="fake")
        rr, cc = np.mgrid[:size, :size]
        self._rr, self._cc = rr, cc

    def reseed_noise(self, seed) -> None:
        """The world contract's noise stream: this fake has no noise."""

    def reset(self, seed=None, plan=None):
        r, c = self.start_rc
        res = self.grid.resolution
        self.true_pose = np.array([(c + 0.5) * res, (r + 0.5) * res, 0.0])
        self.agent_map = FakeAgentMap(self.grid.size)
        self.explored = np.zeros_like(self.free)
        self.steps = self.collisions = 0
        self.last_gain = 0.0
        self.path_length = 0.0
        self._sense()
        return self._obs()

    @property
    def odom_pose(self):
        return self.true_pose

    @property
    def coverage(self) -> float:
        return float((self.explored & self.free).sum() / self.free.sum())

    @property
    def covered_m2(self) -> float:
        return float((self.explored & self.free).sum()) * self.grid.resolution**2

    def _blocked(self, x: float, y: float) -> bool:
        res, rad = self.grid.resolution, self.cfg.robot.radius_m / self.grid.resolution
        r, c = y / res - 0.5, x / res - 0.5
        near = (self._rr - r) ** 2 + (self._cc - c) ** 2 <= rad**2
        return bool((near & (~self.free | self.hidden)).any())

    def step(self, action: int):
        cov0 = self.coverage
        x, y, th = self.true_pose
        collision = False
        if action == 0:
            nx, ny = x + 0.25 * math.cos(th), y + 0.25 * math.sin(th)
            if self._blocked(nx, ny):
                collision = True
                self.collisions += 1
            else:
                self.true_pose = np.array([nx, ny, th])
                self.path_length += 0.25
        else:
            d = math.radians(10.0) * (-1 if action == 1 else 1)  # right adds to theta, as in robot.py
            self.true_pose = np.array([x, y, (th + d + math.pi) % (2 * math.pi) - math.pi])
        self.steps += 1
        self._sense()
        self.last_gain = self.coverage - cov0
        info = {"collision": collision, "coverage": self.coverage, "covered_m2": self.covered_m2, "steps": self.steps}
        return self._obs(), self.coverage - cov0, False, self.steps >= self.cfg.max_steps, info

    def _sense(self) -> None:
        res = self.grid.resolution
        r0, c0 = self.true_pose[1] / res - 0.5, self.true_pose[0] / res - 0.5
        n = int(self.range_m / res)
        size = self.grid.size
        a = np.linspace(0, 2 * math.pi, 180, endpoint=False)[:, None]
        k = np.arange(n + 1)[None, :]
        rr = np.clip(np.round(r0 + k * np.sin(a)).astype(int), 0, size - 1)
        cc = np.clip(np.round(c0 + k * np.cos(a)).astype(int), 0, size - 1)
        wall = ~self.free[rr, cc]
        first = np.where(wall.any(1), wall.argmax(1), n)  # index of the first wall cell along each ray
        seen = k <= first[:, None]
        self.explored[rr[seen], cc[seen]] = True
        self.agent_map.explored[rr[seen], cc[seen]] = True
        hit = wall.any(1)
        self.agent_map.obstacle[rr[hit, first[hit]], cc[hit, first[hit]]] = True

    def _obs(self):
        return {"odometry": self.true_pose.astype(np.float32)}


def small_noisy_goal_env(seed: int = 3, first_goal: int = 5):
    """A real ExploreWorld GoalEnv on a small procedural:val house (6-8 m, 240 cells, 4 x 4 goals, actuation and
    odometry noise), reset and stepped once: a root to probe with env copies."""
    from shared.world.config import MapConfig, NoiseConfig, WorldConfig
    from shared.world.goal import GoalConfig, GoalEnv
    from shared.world.sources import open_plans
    from shared.world.world import ExploreWorld

    plans = open_plans("procedural:val", min_extent_m=6.0, max_extent_m=8.0)
    wcfg = WorldConfig(map=MapConfig(size=240), noise=NoiseConfig(odometry=True, actuation=True))
    env = GoalEnv(ExploreWorld(wcfg, plans), GoalConfig(grid=4))
    env.reset(seed=seed, plan=plans.get(0))
    env.step(first_goal)
    return env
