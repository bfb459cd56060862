"""The PPO explorer's acting side: a batched LSTM policy over a rollout worker's N low-level envs.

:class:`PPOAgent` implements :class:`shared.core.Agent` (its docstring shows the worker's loop). It carries each
env's LSTM state (h, c), zeroes it when an episode ends or starts, and per decision returns for every env the
segment fields of :func:`ppo_layout`::

    agent = PPOAgent(build_ppo_net(world_cfg, env_cfg, net_cfg), num_envs=4, seed=rng)
    agent.set_weights(weights)
    agent.begin_episode(e, env.reset(...))
    step = agent.act()               # step.fields[e]: action, log_prob, value, start/lstm_h, start/lstm_c
    ...
    agent.observe(e, obs, reward, done, info)

``start/lstm_*`` is the state *before* the step (what produced its action), so the first core step of a segment
carries the state the learner's truncated BPTT restarts from (the segment builder keeps ``start/*`` from a
segment's first step only). ``log_prob`` is the log-probability of the action under the distribution it was
sampled from (``softmax(logits / temperature)``; training acts at temperature 1); ``greedy`` takes the argmax.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from shared.core import ActStep, Weights
from shared.networks.ppo_net import PPONet, PPONetConfig
from shared.types import SegmentLayout
from shared.world.lowlevel import NUM_ACTIONS, LowLevelConfig, observation_shape

PPO_TAIL = 1
"""Segment tail: one step, whose stored ``value`` bootstraps the core's last step."""


def ppo_layout(world_cfg: Any, env_cfg: LowLevelConfig, net_cfg: PPONetConfig, length: int) -> SegmentLayout:
    """The PPO segment: ``length`` core steps + 1 tail step.

    ``obs/local_map`` uint8 [stack, S, S] (core); per step (core + tail): ``action`` int32, ``reward`` float32 (the
    env's reward after the action), ``log_prob`` and ``value`` float32 (behaviour policy at ``obs[i]``),
    ``bootstrap_value`` float32 (the value of the observation after the step where the clock ended the episode,
    0 elsewhere: GAE bootstraps a time-limit end instead of treating it as terminal),
    ``true_pose`` [3] float32 (the true pose at ``obs[i]``, for the record: never a network input); once per
    segment: ``start/lstm_h`` and ``start/lstm_c`` [lstm] float32, the state before core step 0.
    """
    frames, size, _ = observation_shape(world_cfg, env_cfg)
    return SegmentLayout(
        length=length,
        tail=PPO_TAIL,
        num_actions=NUM_ACTIONS,
        map_size=size,
        obs_shapes=(("local_map", (frames, size, size), "uint8"),),
        step_shapes=(
            ("action", (), "int32"),
            ("reward", (), "float32"),
            ("log_prob", (), "float32"),
            ("value", (), "float32"),
            ("bootstrap_value", (), "float32"),
            ("true_pose", (3,), "float32"),
        ),
        start_shapes=(
            ("start/lstm_h", (net_cfg.lstm,), "float32"),
            ("start/lstm_c", (net_cfg.lstm,), "float32"),
        ),
    )


def ppo_truth(env: Any, info: dict | None = None) -> dict[str, np.ndarray]:
    """The ground-truth step fields of the PPO layout at the env's current observation (after a reset or a step,
    for the step that acts on that observation); the ``truth(env, info)`` probe of actors/rollout.py."""
    return {"true_pose": np.asarray(env.world.true_pose, np.float32).copy()}


def build_ppo_net(world_cfg: Any, env_cfg: LowLevelConfig, net_cfg: PPONetConfig, seed: int | None = None) -> PPONet:
    """The network for a world/env config (its input shape is the env's observation shape); ``seed`` makes the
    initialisation reproducible without touching torch's global generator."""
    frames, size, _ = observation_shape(world_cfg, env_cfg)
    if seed is None:
        return PPONet(net_cfg, frames, size, NUM_ACTIONS)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return PPONet(net_cfg, frames, size, NUM_ACTIONS)


def load_trainer_weights(agent: PPOAgent, trainer_state: dict[str, Any]) -> None:
    """Loads a checkpoint's PPO trainer state (``state["trainer"]``, learner/ppo/trainer.py) into an agent."""
    if "model" not in trainer_state:
        raise KeyError(f"PPO trainer state: no 'model' entry (keys: {sorted(trainer_state)[:5]})")
    agent.net.load_state_dict(trainer_state["model"])


class PPOAgent:
    """Batched CNN-LSTM policy over ``num_envs`` envs (see the module docstring)."""

    num_actions = NUM_ACTIONS

    def __init__(self, net: PPONet, num_envs: int, seed: int | np.random.Generator = 0,
                 device: str | torch.device = "cpu"):
        if num_envs < 1:
            raise ValueError(f"PPOAgent: num_envs must be >= 1, got {num_envs}")
        self.net = net.to(device).eval()
        self.device = torch.device(device)
        self.num_envs = num_envs
        self.rng = np.random.default_rng(seed)  # a Generator is used as is
        h, c = net.initial_state(num_envs, self.device)
        self.h, self.c = h, c
        self._maps: list[np.ndarray | None] = [None] * num_envs
        self._forward = np.zeros(num_envs, np.int64)
        self._steps = np.zeros(num_envs, np.int64)
        self._entropy = np.zeros(num_envs, np.float64)

    # -- shared.core.Agent ---------------------------------------------------------------------------
    def set_weights(self, weights: Weights) -> None:
        self.net.set_weights(weights)

    def begin_episode(self, e: int, env_obs: dict[str, np.ndarray]) -> None:
        self._maps[e] = self._local_map(env_obs)
        self._reset_state(e)
        self._forward[e] = self._steps[e] = 0
        self._entropy[e] = 0.0

    def act(self, greedy: bool = False, temperature: float = 1.0) -> ActStep:
        if any(m is None for m in self._maps):
            raise RuntimeError("PPOAgent.act: call begin_episode for every env first")
        t0 = time.perf_counter()
        maps = torch.from_numpy(np.stack(self._maps)).to(self.device)
        h0, c0 = self.h, self.c
        with torch.no_grad():
            logits, value, (h1, c1) = self.net.step(maps, (h0, c0))
        t1 = time.perf_counter()
        logits = logits.double().cpu().numpy()
        if not greedy and temperature <= 0:
            raise ValueError(f"PPOAgent.act: temperature must be > 0, got {temperature}")
        scaled = logits if greedy else logits / temperature
        logp = scaled - np.logaddexp.reduce(scaled, axis=1, keepdims=True)
        probs = np.exp(logp)
        if greedy:
            actions = np.argmax(logits, axis=1)
        else:
            u = self.rng.random((self.num_envs, 1))
            actions = np.minimum((np.cumsum(probs, axis=1) < u).sum(axis=1), self.num_actions - 1)
        self._entropy += -(probs * logp).sum(axis=1)
        self._forward += actions == 0
        self._steps += 1
        values = value.cpu().numpy().astype(np.float32)
        h0n, c0n = h0.cpu().numpy(), c0.cpu().numpy()
        fields = [
            {
                "action": np.int32(actions[e]),
                "log_prob": np.float32(logp[e, actions[e]]),
                "value": values[e],
                "bootstrap_value": np.float32(0.0),
                "start/lstm_h": h0n[e].copy(),
                "start/lstm_c": c0n[e].copy(),
            }
            for e in range(self.num_envs)
        ]
        obs = [{"local_map": m} for m in self._maps]
        self.h, self.c = h1, c1
        return ActStep(
            actions=actions.astype(np.int64), env_kwargs=[{} for _ in range(self.num_envs)], obs=obs,
            fields=fields, timings={"inference_s": t1 - t0, "observe_s": 0.0, "search_s": 0.0},
        )

    def observe(self, e: int, env_obs: dict[str, np.ndarray], reward: float, done: bool,
                info: dict[str, Any]) -> dict[str, Any] | None:
        out = None
        if done and info.get("time_limit"):  # the clock ended it: the state after the step still has a value
            maps = torch.from_numpy(self._local_map(env_obs)[None]).to(self.device)
            with torch.no_grad():
                _, value, _ = self.net.step(maps, (self.h[e : e + 1], self.c[e : e + 1]))
            out = {"bootstrap_value": np.float32(value.cpu().numpy().reshape(-1)[0])}
        if done:
            self._reset_state(e)  # the next act (after begin_episode) starts from zeros
        else:
            self._maps[e] = self._local_map(env_obs)
        return out

    def episode_summary(self, e: int) -> dict[str, Any]:
        n = max(int(self._steps[e]), 1)
        return {"forward_fraction": float(self._forward[e]) / n, "policy_entropy": float(self._entropy[e]) / n}

    # -- internals -----------------------------------------------------------------------------------
    def state(self, e: int) -> tuple[np.ndarray, np.ndarray]:
        """Env ``e``'s current LSTM state (h, c), as numpy copies (what its next act starts from)."""
        return self.h[e].cpu().numpy().copy(), self.c[e].cpu().numpy().copy()

    def _reset_state(self, e: int) -> None:
        self.h = self.h.clone()
        self.c = self.c.clone()
        self.h[e] = 0.0
        self.c[e] = 0.0

    def _local_map(self, env_obs: dict[str, np.ndarray]) -> np.ndarray:
        m = np.asarray(env_obs["local_map"], np.uint8)
        expected = (self.net.frames, self.net.size, self.net.size)
        if m.shape != expected:
            raise ValueError(f"PPOAgent: obs['local_map'] has shape {m.shape}, the net expects {expected}")
        return m
