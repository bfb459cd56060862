"""Exploration baselines without learning: random goals, nearest frontier (Yamauchi, 1997) and the greedy pick of
the agent's own-map goal-gain estimate.

All three are :class:`shared.world.evaluate.GoalAgent` s and act only on the agent's own map::

    agent = FrontierAgent()
    agent.reset(env)
    obs = env.reset(seed=0)
    while not done:
        obs, r, term, trunc, info = env.step(agent.act(obs, env))

Frontier: an explored free cell with an unknown 4-neighbour; frontier cells are grouped into 8-connected
components and components smaller than ``min_frontier_cells`` are skipped (sensor speckle). The agent picks
the frontier cell nearest by FMM geodesic distance from the robot over the planner's traversable map, and sends
the reachable cell nearest to it (frontier cells hug walls, inside the robot-radius dilation). Targets whose
interval gained no coverage are blacklisted for the episode so the agent cannot stall on an unclearable
frontier; with no frontier left it falls back to a random goal.

Gain-greedy: the goal whose own-map gain estimate (``shared.world.goal_gain.gain_estimate``: FMM paths to every goal,
sensor rays along one interval's reach, unknown cells counted; the agent's map and believed pose only) is largest;
ties broken at random, goals whose interval gained nothing blacklisted for the episode as frontier's targets are.
It is what ``model.gain_input`` hands the network, acted on without learning: the reference the learned agent
with that input has to beat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from shared.config import ConfigError, field_doc
from shared.world.goal import GoalEnv
from shared.world.planner import frontier_mask


class RandomGoalAgent:
    """A uniformly random goal cell of the G x G grid at each decision (seeded by the episode's seed)."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self, env: GoalEnv) -> None:
        episode = env.episode_seed if env.episode_seed is not None else 0
        self.rng = np.random.default_rng([self.seed, int(episode)])

    def act(self, obs: dict, env: GoalEnv) -> int:
        return int(self.rng.integers(env.num_actions))


@dataclass(frozen=True)
class FrontierConfig:
    """Settings of the nearest-frontier agent."""

    min_frontier_cells: int = field_doc(12, "Frontier components smaller than this many cells are ignored.")
    min_gain: float = field_doc(1e-4, "An interval gaining less coverage blacklists its target.")
    blacklist_radius_m: float = field_doc(0.5, "Frontier cells this close to a blacklisted target are skipped.")
    min_distance_m: float = field_doc(1.0, "Frontier cells within goal tolerance + this of the robot are skipped.")
    stop_when_explored: bool = field_doc(
        True, "End each interval once the target's surroundings are mapped (the frontier is cleared)."
    )
    turn_weight: float = field_doc(
        0.5, "Add this x the turn needed to face a frontier (as forward-step equivalents); 0 = pure geodesic."
    )
    search_bands_m: tuple[float, ...] = field_doc(
        (2.0, 6.0), "Geodesic radii searched in turn for the nearest frontier before the whole map (speed only)."
    )

    def __post_init__(self) -> None:
        if self.min_frontier_cells < 1:
            raise ConfigError(f"frontier.min_frontier_cells: must be >= 1, got {self.min_frontier_cells}")
        if self.blacklist_radius_m < 0:
            raise ConfigError(f"frontier.blacklist_radius_m: must be >= 0, got {self.blacklist_radius_m}")


class FrontierAgent:
    """Nearest frontier by geodesic distance on the agent's own map (see the module docstring)."""

    name = "frontier"

    def __init__(self, cfg: FrontierConfig | None = None, seed: int = 0):
        self.cfg = cfg or FrontierConfig()
        self.fallback = RandomGoalAgent(seed)
        self.blacklist: list[tuple[int, int]] = []
        self.frontier: np.ndarray | None = None  # last frontier mask, for pictures
        self._last_target: tuple[int, int] | None = None
        self.fallbacks = 0
        self.step_options = {"stop_when_explored": self.cfg.stop_when_explored}

    def reset(self, env: GoalEnv) -> None:
        self.fallback.reset(env)
        self.blacklist, self._last_target, self.fallbacks = [], None, 0

    def act(self, obs: dict, env: GoalEnv) -> int | tuple[int, int]:
        info = env.last_info
        if self._last_target is not None and info:
            no_gain = info["reward"] < self.cfg.min_gain
            if info["planner"] == "unreachable" or (info["planner"] == "reached" and no_gain):
                self.blacklist.append(self._last_target)
        target = self.choose(env)
        self._last_target = target
        if target is None:
            self.fallbacks += 1
            return self.fallback.act(obs, env)
        return target

    def choose(self, env: GoalEnv) -> tuple[int, int] | None:
        """The cell to send the robot to, or None when no usable frontier is left."""
        obstacle, explored = env.planning_masks()
        planner = env.planner
        assert planner is not None
        planner.set_map(obstacle, explored)
        frontier = frontier_mask(obstacle, explored)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(frontier.astype(np.uint8), connectivity=8)
        small = np.nonzero(stats[1:, cv2.CC_STAT_AREA] < self.cfg.min_frontier_cells)[0] + 1
        if small.size:
            frontier &= ~np.isin(labels, small)
        res = env.world.grid.resolution
        if self.blacklist and frontier.any():
            ban = np.zeros(frontier.shape, np.uint8)
            radius = max(1, int(round(self.cfg.blacklist_radius_m / res)))
            for r, c in self.blacklist:
                cv2.circle(ban, (c, r), radius, 1, -1)
            frontier &= ~ban.astype(bool)
        r, c = env.robot_rc()
        # Frontier cells the robot already stands on would count as reached at once and only turn it in
        # place; leave them until it has moved away.
        near = max(1, int(math.ceil((env.cfg.goal_tolerance_m + self.cfg.min_distance_m) / res)))
        if frontier.any():
            own = np.zeros(frontier.shape, np.uint8)
            cv2.circle(own, (int(round(c)), int(round(r))), near, 1, -1)
            frontier &= ~own.astype(bool)
        self.frontier = frontier
        if not frontier.any():
            return None
        h, w = frontier.shape
        start = (min(max(int(round(r)), 0), h - 1), min(max(int(round(c)), 0), w - 1))
        fr_r, fr_c = np.nonzero(frontier)
        # Frontier cells lie next to walls, often inside the dilation: reach them from within a few cells.
        reach = int(math.ceil(planner.radius_cells)) + 2
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1))
        big = np.float32(1e9)
        extra = self._turn_cost(env, (r, c), fr_r, fr_c) if self.cfg.turn_weight > 0 else 0.0
        # The nearest frontier is usually close: march a narrow band first, widen only if it holds none.
        for band in (*(m / res for m in self.cfg.search_bands_m), None):
            dist = planner.distance_from(start, band)
            finite = np.where(np.isfinite(dist), dist, big).astype(np.float32)
            near_d = cv2.erode(finite, kernel)[fr_r, fr_c]
            cost = np.where(near_d < big, near_d + extra, big)
            i = int(np.argmin(cost))
            if cost[i] < big:
                break
        else:
            return None
        fr, fc = int(fr_r[i]), int(fr_c[i])
        # The reachable cell nearest to that frontier cell.
        r0, r1 = max(0, fr - reach), min(h, fr + reach + 1)
        c0, c1 = max(0, fc - reach), min(w, fc + reach + 1)
        rr, cc = np.nonzero(np.isfinite(dist[r0:r1, c0:c1]))
        j = int(np.argmin((rr + r0 - fr) ** 2 + (cc + c0 - fc) ** 2))
        return int(rr[j] + r0), int(cc[j] + c0)

    def _turn_cost(self, env: GoalEnv, rc: tuple[float, float], rr: np.ndarray, cc: np.ndarray) -> np.ndarray:
        # Turning to face a frontier costs steps too: |bearing error| / turn step, in forward-step cells.
        robot = env.world.cfg.robot
        err = np.arctan2(rr - rc[0], cc - rc[1]) - float(env.believed_pose()[2])
        err = np.abs((err + np.pi) % (2 * np.pi) - np.pi)
        step_cells = robot.forward_m / env.world.grid.resolution
        return (self.cfg.turn_weight * step_cells * err / math.radians(robot.turn_deg)).astype(np.float32)


class GainGreedyAgent:
    """The goal with the largest own-map gain estimate (module docstring); random when every estimate is zero."""

    name = "gain-greedy"

    def __init__(self, seed: int = 0, min_gain: float = FrontierConfig().min_gain):
        self.fallback = RandomGoalAgent(seed)
        self.min_gain = min_gain
        self.banned: set[int] = set()
        self._last: int | None = None
        self.fallbacks = 0

    def reset(self, env: GoalEnv) -> None:
        self.fallback.reset(env)
        self.banned, self._last, self.fallbacks = set(), None, 0

    def act(self, obs: dict, env: GoalEnv) -> int:
        info = env.last_info
        if self._last is not None and info and info["reward"] < self.min_gain:
            self.banned.add(self._last)  # an interval that sensed nothing new: the estimate misjudged this goal
        gains = obs.get("goal_gains")  # a GoalEnv with goal.gain_estimate has computed it already
        gains = np.array(gains if gains is not None else env.gain_estimate(), np.float64)
        if self.banned:
            gains[list(self.banned)] = -np.inf
        best = float(gains.max())
        if not best > 0.0:
            self.fallbacks += 1
            self._last = self.fallback.act(obs, env)
            return self._last
        ties = np.flatnonzero(gains >= best - 1e-9)
        self._last = int(ties[0] if ties.size == 1 else self.fallback.rng.choice(ties))
        return self._last


AGENTS = {"random": RandomGoalAgent, "frontier": FrontierAgent, "gain-greedy": GainGreedyAgent}


def make_baseline(name: str, seed: int = 0):
    """A fresh baseline agent by name ("random", "frontier" or "gain-greedy")."""
    if name not in AGENTS:
        raise ValueError(f"unknown baseline {name!r}; choose one of {sorted(AGENTS)}")
    return AGENTS[name](seed=seed)
