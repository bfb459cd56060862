"""The system's core interfaces, in the style of Acme's ``core.py``.

Components are plain classes that satisfy these protocols; ``deploy/`` wraps them with
``ray.remote(**resources)(Cls)``. The calling loops::

    # a rollout worker (actors/)
    while not stop:
        actor.run(num_decisions)            # act in N envs, push segments to the replay
        actor.update()                      # maybe pull newer weights from the VariableSource

    # the learner worker (learner/)
    while not stop:
        metrics = learner.step()            # sample, train, update priorities, maybe publish
    version, weights = learner.get_variables()
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

Weights = dict[str, np.ndarray]
"""A versioned model state as a flat numpy dict (broadcasts ~5x faster through Ray than a torch state_dict)."""


@runtime_checkable
class VariableSource(Protocol):
    """Anything that serves the newest weights."""

    def get_variables(self) -> tuple[int, Weights]:
        """Returns ``(version, weights)``; version increases by one per publication, 0 = initial."""
        ...


@runtime_checkable
class Actor(Protocol):
    """Acts in environments and feeds the replay."""

    def run(self, num_decisions: int) -> dict[str, Any]:
        """Runs ``num_decisions`` decisions in every owned env; returns metrics (frames, episodes, coverage)."""
        ...

    def update(self, wait: bool = False) -> int:
        """Pulls newer weights from the variable source if due; returns the weight version in use."""
        ...


@runtime_checkable
class Learner(VariableSource, Protocol):
    """Consumes replay and produces weights."""

    def step(self) -> dict[str, float]:
        """One learner step (sample, train, update priorities, maybe publish/checkpoint); returns metrics."""
        ...

    def save(self) -> str:
        """Writes a checkpoint atomically and returns its path."""
        ...


@dataclass
class ActStep:
    """One batched decision of an :class:`Agent` over its N environments."""

    actions: np.ndarray
    """[N] int: the action of each env (a goal index for MuZero, a low-level move for PPO)."""
    env_kwargs: list[dict[str, Any]]
    """Per env, keywords for ``env.step`` (e.g. ``planning_map``, ``pose_correction``); empty dicts if none."""
    obs: list[dict[str, np.ndarray]]
    """Per env, the observation the action was chosen from, as the segment stores it (``obs/<name>``)."""
    fields: list[dict[str, Any]]
    """Per env, the agent's per-step segment fields (MuZero: action, policy, root_value; PPO: action,
    log_prob, value, start/lstm_*). The worker adds ``reward`` and the ground-truth targets."""
    timings: dict[str, float] = field(default_factory=dict)
    """Seconds this call spent, by part: ``observe_s``, ``inference_s``, ``search_s``."""


@runtime_checkable
class Agent(Protocol):
    """Acts in the N environments of one rollout worker as one batch and owns each env's recurrent state
    (SLAMuZero: the decoded map and pose it carries between decisions, the goal cooldown; PPO: the LSTM
    state). It sees only what the environments return to an agent — observations and an ``info`` from
    which the worker has removed ``info["truth"]`` — never ground truth. The rollout worker's loop::

        agent.set_weights(weights)
        for e, env in enumerate(envs):
            agent.begin_episode(e, env.reset(seed=..., plan=...))
        while running:
            step = agent.act(greedy=False, temperature=1.0)
            for e, env in enumerate(envs):
                obs, reward, terminated, truncated, info = env.step(int(step.actions[e]), **step.env_kwargs[e])
                done = terminated or truncated
                seen = {**without_truth(info), "time_limit": truncated and not terminated}
                extra = agent.observe(e, obs, reward, done, seen) or {}   # e.g. PPO's value at a time limit
                store(step.obs[e], {**step.fields[e], **extra}, reward, truth(env, info))   # one segment step
                if done:
                    summary = agent.episode_summary(e)          # e.g. the SLAM figures of the episode
                    agent.begin_episode(e, env.reset(...))
    """

    num_envs: int
    num_actions: int

    def set_weights(self, weights: Weights) -> None:
        """Loads a published weight dict (numpy)."""
        ...

    def begin_episode(self, e: int, env_obs: dict[str, np.ndarray]) -> None:
        """Env ``e`` was reset and returned ``env_obs``: forget its state and build its first observation."""
        ...

    def act(self, greedy: bool = False, temperature: float = 1.0) -> ActStep:
        """One batched decision from every env's current observation (``greedy`` for evaluation)."""
        ...

    def observe(self, e: int, env_obs: dict[str, np.ndarray], reward: float, done: bool,
                info: dict[str, Any]) -> dict[str, Any] | None:
        """Env ``e`` took ``act``'s action: update its state and build its next observation (unless done).
        ``info["time_limit"]`` is True when the episode ended by the clock (truncated, not terminated). May return
        segment fields of the step just taken that only the outcome gives (PPO: the bootstrap value there)."""
        ...

    def episode_summary(self, e: int) -> dict[str, Any]:
        """Agent-side figures of env ``e``'s episode that just ended (called before the next
        ``begin_episode``); may be empty. Arrays under ``"map_sample"`` are saved as pictures."""
        ...
