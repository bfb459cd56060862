"""Counterfactual branches: what other goals would have led to, as training targets for v(s') across goals.

The dynamics g(s, a) and the value v(s') are trained only along the goals the agent took, so across the other
goals v(g(s, a)) is whatever the network extrapolates. The value probe measures that spread at 4-10x the
reward's (docs/reanalyse.md), and Q = r + discount * v(s') then ranks goals by v's noise. With
``branch_value.goals: m`` the rollout worker steps, at a sampled fraction of its decisions, m random distinct
goals on copies of the env, each followed by ``horizon`` nearest-frontier decisions, and records with the
segment step (core-only, never an agent input)::

    aux/branch_goal    int32   [m]  the goals (-1 everywhere at a decision that was not sampled)
    aux/branch_gain    float32 [m]  each goal's own coverage gain
    aux/branch_future  float32 [m]  the discounted gains of the frontier decisions after it (k >= 1)

    fields = branch_fields(env, BranchValueConfig(goals=4), discount=0.99, rng=rng)

``learner.aux_losses:BranchValueLoss`` trains the spread of v(g(s, a)) over a decision's branches towards the
spread of ``branch_future`` / discount (its level stays the value term's). The copies step as the env's own
step does (the env's map and pose: the agent's planning map and pose correction are not known to the truth
recorder), and the continuation is the frontier agent's, not the learned one's: a target with a known bias,
read only by the learner.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.config import ConfigError, field_doc

from .value_probe import step_branch


@dataclass(frozen=True)
class BranchValueConfig:
    goals: int = field_doc(
        0, "Random distinct goals stepped on env copies at a sampled decision (aux/branch_*; train them with "
        "learner.aux_losses:BranchValueLoss). 0: off. At least 2: the loss trains differences between branches.")
    every: int = field_doc(
        6, "A decision is sampled with probability 1 / every (each sampled decision costs goals * (1 + horizon) "
        "env decisions of the rollout worker).")
    horizon: int = field_doc(
        2, "Nearest-frontier decisions after each branch's goal; their discounted gains are aux/branch_future.")

    def __post_init__(self) -> None:
        if self.goals < 0 or self.goals == 1:
            raise ConfigError(f"branch_value.goals: must be 0 (off) or >= 2, got {self.goals}")
        if self.every < 1:
            raise ConfigError(f"branch_value.every: must be >= 1, got {self.every}")
        if self.horizon < 1:
            raise ConfigError(f"branch_value.horizon: must be >= 1 (the target is what follows a goal), "
                              f"got {self.horizon}")

    @property
    def enabled(self) -> bool:
        return self.goals > 0

    def core_shapes(self) -> tuple[tuple[str, tuple[int, ...], str], ...]:
        """The segment layout's core-only fields (none when off)."""
        if not self.enabled:
            return ()
        m = (self.goals,)
        return (("aux/branch_goal", m, "int32"), ("aux/branch_gain", m, "float32"),
                ("aux/branch_future", m, "float32"))


def branch_fields(env: Any, cfg: BranchValueConfig, discount: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The aux/branch_* fields of the env's current decision (sampled with probability 1 / cfg.every; never
    once its episode is over: the rollout worker also reads the truth of a finished episode's last state)."""
    m = cfg.goals
    goal = np.full(m, -1, np.int32)
    gain = np.zeros(m, np.float32)
    future = np.zeros(m, np.float32)
    if not env.world.done and rng.random() < 1.0 / cfg.every:
        num_goals = int(env.num_actions)
        if m > num_goals:
            raise ValueError(f"branch_value.goals: {m} is more than the env's {num_goals} goals")
        goal[:] = rng.choice(num_goals, m, replace=False)
        for i, a in enumerate(goal):
            gain[i], future[i], _ = step_branch(copy.deepcopy(env), int(a), {}, cfg.horizon, discount)
    return {"aux/branch_goal": goal, "aux/branch_gain": gain, "aux/branch_future": future}
