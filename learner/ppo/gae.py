"""Generalised advantage estimation over a batch of segments (numpy; computed once per update, before the epochs).

For core step t of a segment (T core steps, values over T + 1 steps: the last one is the tail's stored value)::

    nonterminal_t = not episode_end[t] and valid[t + 1]
    delta_t = r_t + gamma * (V_{t+1} * nonterminal_t + B_t) - V_t    (B_t: the value after a time-limit end)
    A_t     = delta_t + gamma * lambda * nonterminal_t * A_{t+1}        (A_T = 0)
    R_t     = A_t + V_t                                                  (the value target)

Steps with ``valid = False`` (past the episode's end) get A = R = 0. An episode that the clock ended (T reached,
not terminated) is not terminal for the robot, only for the episode: the agent stores the value of the
observation after that step (``bootstrap_value``, B_t; 0 at every other step) and delta bootstraps from it
(partial-episode bootstrapping, Pardo et al. 2018), while the advantage chain still stops there.
"""

from __future__ import annotations

import numpy as np


def gae(rewards: np.ndarray, values: np.ndarray, ends: np.ndarray, valid: np.ndarray, gamma: float,
        lam: float, bootstraps: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """rewards, ends, bootstraps [B, T]; values, valid [B, T + 1] -> (advantages, returns) float32 [B, T]."""
    rewards = np.asarray(rewards, np.float64)
    boot = np.zeros_like(rewards) if bootstraps is None else np.asarray(bootstraps, np.float64)
    if boot.shape != rewards.shape:
        raise ValueError(f"gae: bootstraps must be [B, T] like the rewards, got {boot.shape}")
    values = np.asarray(values, np.float64)
    b, t = rewards.shape
    if values.shape != (b, t + 1) or np.shape(valid) != (b, t + 1) or np.shape(ends) != (b, t):
        raise ValueError(
            f"gae: rewards/ends [B, T], values/valid [B, T + 1]; got {rewards.shape}, {np.shape(ends)}, "
            f"{values.shape}, {np.shape(valid)}"
        )
    valid = np.asarray(valid, bool)
    nonterminal = (~np.asarray(ends, bool)) & valid[:, 1:]
    adv = np.zeros((b, t), np.float64)
    last = np.zeros(b, np.float64)
    for i in range(t - 1, -1, -1):
        delta = rewards[:, i] + gamma * (values[:, i + 1] * nonterminal[:, i] + boot[:, i]) - values[:, i]
        last = (delta + gamma * lam * nonterminal[:, i] * last) * valid[:, i]
        adv[:, i] = last
    returns = (adv + values[:, :t]) * valid[:, :t]
    return adv.astype(np.float32), returns.astype(np.float32)
