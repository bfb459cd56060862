"""SLAMuZero and MuZero as an :class:`shared.core.Agent`: one batched search per goal decision.

    agent = MuZeroAgent(SearchAgent(model, search, A, rng), observe, num_envs=4, planning_map="slam")
    agent.begin_episode(e, env.reset(...))
    step = agent.act(greedy=False, temperature=1.0)      # initial inference + search over all envs
    env.step(step.actions[e], **step.env_kwargs[e])        # planning_map: the decoded map (slam planning)
    agent.observe(e, obs, reward, done, info)              # next observation: frames + carried SLAM state

Per env it carries the SLAM module's state from one decision to the next (the decoded map; ``carry``),
which the next observation is built from, and the goal cooldown (goals whose interval taught the agent's
own map nothing stay masked for a while). Everything it reads comes from the env's observation and the
agent-side ``info`` (frames, planner outcome, the agent map's gain), never from ``info["truth"]``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from shared.core import ActStep

from .agent import SearchAgent

Observe = Callable[[dict | None, dict, dict | None], dict[str, np.ndarray]]
"""(interval frames or None at reset, env observation, carried SLAM state or None) -> observation."""


def block_no_progress(
    cooldown: np.ndarray, action: int, info: dict, decisions: int = 10, min_gain_cells: int = 50
) -> None:
    """Masks a goal whose interval produced nothing for the next ``decisions`` decisions.

    ``cooldown`` [A] int counts the decisions each goal stays masked (``cooldown > 0`` is the search's
    invalid-action mask). "Nothing" is judged on agent-side evidence only: a single in-place step at an
    already reached or unreachable goal, or fewer than ``min_gain_cells`` new cells in the agent's own map
    (``info["map_gain_cells"]``). Without it a greedy policy can pick one exhausted goal all episode (seen
    in the 30-minute run: 5 of 20 held-out houses stuck below random). Every mask is lifted rather than
    masking all goals.
    """
    np.subtract(cooldown, 1, out=cooldown, where=cooldown > 0)
    if decisions <= 0:
        return
    spun = int(info.get("low_level_steps", 2)) <= 1 and info.get("planner") in ("reached", "unreachable", "explored")
    learned_nothing = int(info.get("map_gain_cells", min_gain_cells)) < min_gain_cells
    if spun or learned_nothing:
        cooldown[action] = decisions
        if (cooldown > 0).all():
            cooldown[:] = 0


class MuZeroAgent:
    """Batched goal decisions for N envs with the SLAM state and goal cooldown of each."""

    def __init__(
        self,
        search_agent: SearchAgent,
        observe: Observe,
        num_envs: int,
        planning_map: str = "agent",
        goal_cooldown: int = 10,
        min_gain_cells: int = 50,
        carry_fn: Callable[[dict, dict, dict | None], dict | None] | None = None,
        pose_correction: bool = False,
    ) -> None:
        if planning_map not in ("agent", "slam"):
            raise ValueError(f"planning_map: expected agent or slam, got {planning_map!r}")
        self.search_agent, self.observe_fn = search_agent, observe
        self.num_envs, self.num_actions = num_envs, search_agent.num_actions
        self.planning_map = planning_map
        self.goal_cooldown, self.min_gain_cells = goal_cooldown, min_gain_cells
        # (obs, this env's rows of the model's carry, previous carry) -> carry (actors/slam_carry.next_carry);
        # None keeps the model's rows as they are
        self.carry_fn, self.pose_correction = carry_fn, pose_correction
        self._obs: list[dict[str, np.ndarray]] = [{} for _ in range(num_envs)]
        self._carry: list[dict[str, np.ndarray] | None] = [None] * num_envs
        self._cooldown = np.zeros((num_envs, self.num_actions), np.int32)
        self._last_action = np.full(num_envs, -1, np.int64)
        self.last_root_value = np.full(num_envs, np.nan, np.float32)

    @property
    def model(self) -> Any:
        return self.search_agent.model

    def current_observation(self, e: int) -> dict[str, np.ndarray]:
        """The observation env ``e``'s next decision is made from (probes and tests)."""
        return self._obs[e]

    def valid_actions(self, e: int) -> np.ndarray:
        """bool [A]: the goals the cooldown leaves for env ``e``'s next decision."""
        return self._cooldown[e] == 0

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        self.search_agent.model.set_weights(weights)

    def on_weight_version(self, version: int) -> None:
        """The rollout worker names the version of the weights it set: the search follows
        ``search.simulations_schedule`` (actors/model.py ConfiguredSearch.at_version)."""
        at_version = getattr(self.search_agent.search, "at_version", None)
        if at_version is not None:
            at_version(version)

    def begin_episode(self, e: int, env_obs: dict[str, np.ndarray]) -> None:
        self._carry[e] = None
        self._cooldown[e] = 0
        self._last_action[e] = -1
        self._obs[e] = self.observe_fn(None, env_obs, None)

    def act(self, greedy: bool = False, temperature: float = 1.0) -> ActStep:
        d = self.search_agent.act(self._obs, temperature=temperature, greedy=greedy,
                                  invalid_actions=self._cooldown > 0)
        env_kwargs: list[dict[str, Any]] = []
        for e in range(self.num_envs):
            if d.carry is not None:
                rows = {k: v[e] for k, v in d.carry.items()}
                self._carry[e] = self.carry_fn(self._obs[e], rows, self._carry[e]) if self.carry_fn else rows
            carry = self._carry[e]
            kwargs: dict[str, Any] = {}
            if self.planning_map == "slam" and d.carry is not None and carry is not None and "map" in carry:
                kwargs["planning_map"] = carry.get("planning_map", carry["map"])  # the fine map when registered
                if self.pose_correction and "pose" in carry:
                    from .slam_carry import pose_correction

                    kwargs["pose_correction"] = pose_correction(carry)
            env_kwargs.append(kwargs)
        self._last_action[:] = d.actions
        self.last_root_value[:] = d.root_value
        fields = [
            {"action": int(d.actions[e]), "policy": d.policy[e], "root_value": float(d.root_value[e])}
            for e in range(self.num_envs)
        ]
        return ActStep(d.actions, env_kwargs, list(self._obs), fields, dict(d.timings))

    def observe(self, e: int, env_obs: dict[str, np.ndarray], reward: float, done: bool,
                info: dict[str, Any]) -> None:
        if self._last_action[e] >= 0:
            block_no_progress(self._cooldown[e], int(self._last_action[e]), info, self.goal_cooldown,
                              self.min_gain_cells)
        if not done:
            self._obs[e] = self.observe_fn(info.get("frames"), env_obs, self._carry[e])

    def episode_summary(self, e: int) -> dict[str, Any]:
        carry = self._carry[e]
        if carry is None or "map" not in carry:
            return {}
        out = {"map_estimate": np.asarray(carry["map"], np.float16)}
        if "pose" in carry:
            out["pose_estimate"] = np.asarray(carry["pose"], np.float32)  # the belief at the last decision
            out["odom_at_decision"] = np.asarray(carry["odom"], np.float32)  # and the odometry there
        return out
