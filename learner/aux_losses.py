"""Auxiliary loss terms (plug-ins for ``learner.extra_losses``; see learner.loss.LossTerm).

GoalGainLoss supervises the reward head for many goals at each window's root, not only the goal that was
taken: the rollout workers record ``aux/goal_gain`` [A] (shared/world/goal_gain.py, ``goal_gain.enabled``), a
proxy of every goal's coverage gain in the reward's own unit, and the term steps the dynamics from the root
hidden state with sampled goals and trains r(s, a) towards it (the same categorical KL as the reward term)::

    learner:
      extra_losses: {"learner.aux_losses:GoalGainLoss": 0.5}       # 8 sampled goals per window
      # or "learner.aux_losses:GoalGainLossAll": every goal (A dynamics steps per window: dearer)
    goal_gain: {enabled: true}

The hidden state's gradient is scaled by ``dynamics_grad_scale`` as between unroll steps. The proxy is
optimistic in places (it ignores collisions and the controller's turns; benchmarks/goal_gain.py), so it
shapes the ranking of goals while the taken goal's real reward keeps its own, exact term.

BranchValueLoss trains v(s') across goals, where the value term reaches only the taken one: at the decisions
whose counterfactual branches the workers stepped (actors/branch_value.py, ``branch_value.goals``), it steps
the dynamics with each branch's goal and trains the centred values ``discount * (v_j - mean_j v)`` towards the
centred futures ``f_j - mean_j f`` (f: the discounted gains after the goal, ``aux/branch_future``), a squared
error in units of ``scale`` (0.01, a typical spread) on the values' expectations. So the branches' values spread
as their futures do, and their level stays the value term's. BranchValueKLLoss is the first version: the value
term's KL towards ``mean_j v + (f_j - mean_j f) / discount`` (mean held fixed); a value difference of 0.01 moves
a two-hot target by ~0.14 of a bin there, and in training it left v's spread as it was (docs/reanalyse.md)::

    learner:
      extra_losses: {"learner.aux_losses:GoalGainLoss": 1.0, "learner.aux_losses:BranchValueLoss": 1.0}
    branch_value: {goals: 4, every: 6, horizon: 2}
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from shared.networks.blocks import scale_gradient
from shared.networks.config import ModelConfig

from .config import LearnerConfig


def _kl(target: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """KL(target || softmax(logits)) per row, 0 * log 0 = 0 (as learner/loss.py's terms)."""
    log_p = F.log_softmax(logits, dim=-1)
    ent = torch.where(target > 0, target * torch.log(target.clamp_min(1e-12)), torch.zeros_like(target))
    return (ent - target * log_p).sum(-1)


class GoalGainLoss:
    """r(s, a) against ``aux/goal_gain`` for ``actions_per_state`` distinct random goals per window (0 = all)."""

    name = "goal_gain"
    needs_model = True  # called as term(unroll, batch, model): it steps the dynamics itself
    actions_per_state = 8

    def __init__(self, model_cfg: ModelConfig, learner_cfg: LearnerConfig) -> None:
        self.num_actions = model_cfg.num_actions
        self.grad_scale = learner_cfg.dynamics_grad_scale

    def __call__(self, unroll, batch, model) -> torch.Tensor:  # noqa: ANN001 - learner.loss types
        if "goal_gain" not in batch.aux:
            raise KeyError(
                "batch: 'aux/goal_gain' is missing: the workers record it only with goal_gain.enabled: true"
            )
        target = batch.aux["goal_gain"].float()  # [B, A]
        b, a = target.shape
        if a != self.num_actions:
            raise ValueError(f"aux/goal_gain: {a} goals per step, the model has {self.num_actions} actions")
        m = a if not self.actions_per_state or self.actions_per_state >= a else self.actions_per_state
        if m == a:
            actions = torch.arange(a, device=target.device).expand(b, a)
        else:  # distinct goals per window: the first m of a random permutation
            actions = torch.rand(b, a, device=target.device).argsort(1)[:, :m]
        hidden = scale_gradient(unroll.hidden[0], self.grad_scale).repeat_interleave(m, 0)
        _, logits = model.step(hidden, actions.reshape(-1))
        probs = model.reward_support.scalar_to_probs(target.gather(1, actions).reshape(-1))
        return _kl(probs, logits).reshape(b, m).mean(1)


class GoalGainLossAll(GoalGainLoss):
    """GoalGainLoss over every goal of every window (A dynamics steps per window)."""

    actions_per_state = 0


class BranchValueKLLoss:
    """v(g(s, a_j)) over each sampled decision's branches, by the value KL, towards their futures' spread."""

    name = "branch_value"
    needs_model = True

    def __init__(self, model_cfg: ModelConfig, learner_cfg: LearnerConfig) -> None:
        self.num_actions = model_cfg.num_actions
        self.grad_scale = learner_cfg.dynamics_grad_scale
        self.discount = learner_cfg.discount

    def branch_values(self, unroll, batch, model):  # noqa: ANN001, ANN201 - learner.loss types
        """(rows with branches [n], value logits [n * m, bins], values [n, m], futures [n, m]), or None."""
        missing = [k for k in ("branch_goal", "branch_future") if k not in batch.aux]
        if missing:
            raise KeyError(f"batch: 'aux/{missing[0]}' is missing: the workers record it only with "
                           "branch_value.goals >= 2")
        goals = batch.aux["branch_goal"].long()  # [B, m], -1 at decisions that were not sampled
        if int(goals.max()) >= self.num_actions:
            raise ValueError(f"aux/branch_goal: goal {int(goals.max())} is outside the model's {self.num_actions}")
        m = goals.shape[1]
        rows = (goals >= 0).all(1).nonzero().squeeze(1)
        if rows.numel() == 0:
            return None
        hidden = scale_gradient(unroll.hidden[0][rows], self.grad_scale).repeat_interleave(m, 0)
        nxt, _ = model.step(hidden, goals[rows].reshape(-1))
        logits = model.heads(nxt).value_logits  # [n * m, bins]
        v = model.value_support.logits_to_scalar(logits).reshape(-1, m)
        return rows, logits, v, batch.aux["branch_future"].float()[rows]

    def per_row(self, logits, v, f, model) -> torch.Tensor:  # noqa: ANN001
        target = v.detach().mean(1, keepdim=True) + (f - f.mean(1, keepdim=True)) / self.discount
        m = v.shape[1]
        return _kl(model.value_support.scalar_to_probs(target.reshape(-1)), logits).reshape(-1, m).mean(1)

    def __call__(self, unroll, batch, model) -> torch.Tensor:  # noqa: ANN001 - learner.loss types
        out = torch.zeros(batch.weights.shape[0], device=batch.weights.device)
        found = self.branch_values(unroll, batch, model)
        if found is None:
            return out
        rows, logits, v, f = found
        return out.index_put((rows,), self.per_row(logits, v, f, model))


class BranchValueLoss(BranchValueKLLoss):
    """The centred branch values' squared error against the centred futures, in units of ``scale``."""

    scale = 0.01

    def per_row(self, logits, v, f, model) -> torch.Tensor:  # noqa: ANN001
        dv = self.discount * (v - v.mean(1, keepdim=True))
        df = f - f.mean(1, keepdim=True)
        return (((dv - df) / self.scale) ** 2).mean(1)
