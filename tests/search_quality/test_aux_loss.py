"""learner/aux_losses.py: GoalGainLoss is the reward head's KL against aux/goal_gain for the goals it samples."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from learner.aux_losses import GoalGainLoss, GoalGainLossAll, _kl
from learner.config import load_preset
from learner.loss import to_tensors, unroll_model
from learner.targets import make_windows
from learner.trainer import Trainer
from tests.reanalyse.helpers import segment, tiny_setup


def _batch(seed: int = 0, windows: int = 6):
    model_cfg, lcfg, layout, _ = tiny_setup(tail_obs=False)
    layout = dataclasses.replace(
        layout, core_shapes=(("aux/goal_gain", (model_cfg.num_actions,), "float32"), *layout.core_shapes))
    rng = np.random.default_rng(seed)
    segs = []
    for _ in range(windows):
        seg = segment(layout, rng)
        seg["aux/goal_gain"] = (0.1 * rng.random((layout.length, model_cfg.num_actions))).astype(np.float32)
        segs.append(seg)
    starts = rng.integers(0, layout.length, windows)
    return model_cfg, lcfg, segs, starts, make_windows(segs, starts, lcfg.unroll_steps, lcfg.td_steps, lcfg.discount)


def test_all_goals_term_equals_the_kl_computed_goal_by_goal():
    model_cfg, lcfg, segs, starts, batch = _batch()
    torch.manual_seed(0)
    trainer = Trainer(model_cfg, lcfg)
    model = trainer.model
    tb = to_tensors(batch, model.spec)
    unroll = unroll_model(model, tb, lcfg.dynamics_grad_scale)
    loss = GoalGainLossAll(model_cfg, lcfg)(unroll, tb, model)
    assert loss.shape == (len(segs),)
    with torch.no_grad():
        for b, (seg, t) in enumerate(zip(segs, starts)):
            per_goal = []
            for a in range(model_cfg.num_actions):
                _, logits = model.step(unroll.hidden[0][b : b + 1], torch.tensor([a]))
                target = model.reward_support.scalar_to_probs(torch.tensor([float(seg["aux/goal_gain"][t, a])]))
                per_goal.append(float(_kl(target, logits)[0]))
            assert float(loss[b]) == pytest.approx(np.mean(per_goal), rel=1e-5)


def test_sampled_goals_are_distinct_and_the_loss_falls_when_trained():
    model_cfg, lcfg, _, _, batch = _batch(windows=8)
    lcfg = dataclasses.replace(lcfg, extra_losses={"learner.aux_losses:GoalGainLoss": 1.0}, batch_size=8)
    torch.manual_seed(0)
    trainer = Trainer(model_cfg, lcfg)
    assert isinstance(trainer.extra_terms[0][0], GoalGainLoss) and GoalGainLoss.actions_per_state == 8
    first = trainer.train_step(batch)["loss/goal_gain"]
    for _ in range(40):
        last = trainer.train_step(batch)["loss/goal_gain"]
    assert last < 0.5 * first, (first, last)


def test_the_term_reaches_the_representation():
    model_cfg, lcfg, _, _, batch = _batch()
    torch.manual_seed(0)
    model = Trainer(model_cfg, lcfg).model
    tb = to_tensors(batch, model.spec)
    unroll = unroll_model(model, tb, lcfg.dynamics_grad_scale)
    GoalGainLoss(model_cfg, lcfg)(unroll, tb, model).sum().backward()
    grads = {n: p.grad for n, p in model.named_parameters()}
    assert any(g is not None and g.abs().sum() > 0 for n, g in grads.items() if n.startswith("representation"))
    assert any(g is not None and g.abs().sum() > 0 for n, g in grads.items() if n.startswith("dynamics"))


def test_a_batch_without_the_target_names_the_switch():
    model_cfg, lcfg = load_preset("tiny")
    _, _, layout, _ = tiny_setup(tail_obs=False)
    rng = np.random.default_rng(0)
    batch = make_windows([segment(layout, rng)], [0], lcfg.unroll_steps, lcfg.td_steps, lcfg.discount)
    model = Trainer(model_cfg, lcfg).model
    tb = to_tensors(batch, model.spec)
    with pytest.raises(KeyError, match="goal_gain.enabled"):
        GoalGainLoss(model_cfg, lcfg)(unroll_model(model, tb, 0.5), tb, model)


def test_config_refuses_the_term_without_the_recorded_target():
    from deploy.config import load_train_config
    from shared.config import ConfigError

    term = 'learner.extra_losses={"learner.aux_losses:GoalGainLoss": 1.0}'
    with pytest.raises(ConfigError, match="goal_gain.enabled"):
        load_train_config("configs/smoke.yaml", [term])
    cfg = load_train_config("configs/smoke.yaml", [term, "goal_gain.enabled=true"])
    assert ("aux/goal_gain", (16,), "float32") in cfg.layout().core_shapes
    assert not load_train_config("configs/smoke.yaml").layout().core_shapes
