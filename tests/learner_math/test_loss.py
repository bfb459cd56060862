import dataclasses

import pytest
import torch

from learner.config import LearnerConfig, LossWeights
from learner.loss import TERMS, _kl, compute_loss, load_loss_terms, to_tensors, unroll_model
from learner.trainer import Trainer
from shared.networks import build_model


def only(**weights):
    base = {f.name: 0.0 for f in dataclasses.fields(LossWeights)}
    base.update(weights)
    return LossWeights(**base)


def setup(tiny, batch, **learner_kw):
    model_cfg, learner_cfg = tiny
    torch.manual_seed(0)
    model = build_model(model_cfg)
    return model, dataclasses.replace(learner_cfg, **learner_kw), to_tensors(batch, model.spec)


def test_kl_is_zero_at_a_perfect_fit_and_positive_otherwise():
    target = torch.tensor([[0.25, 0.75, 0.0]])
    assert float(_kl(target, torch.log(torch.tensor([[0.25, 0.75, 1e-30]])))) == pytest.approx(0.0, abs=1e-6)
    assert float(_kl(target, torch.zeros(1, 3))) > 0.1


def test_dynamics_gradient_is_scaled(tiny, tiny_batch):
    """Only the step-1 reward loss: its value is scaled by 1/K, and the gradient that reaches h's hidden
    state through g is halved by the scale between steps (checked with a hook on that hidden state)."""
    model, cfg, tb = setup(tiny, tiny_batch, weights=only(reward=1.0))
    tb.mask_reward[:, 2:] = 0  # keep only the transition 0 -> 1
    k = tb.actions.shape[1]
    assert k == 3
    grads = {}
    for scale in (0.5, 1.0):
        model.zero_grad()
        unroll = unroll_model(model, tb, grad_scale=scale)
        unroll.hidden[0].register_hook(lambda g, s=scale: grads.__setitem__(s, g.clone()))
        total, metrics, _ = compute_loss(model, unroll, tb, cfg)
        # the same loss written out by hand, without the 1/K factor
        r_target = model.reward_support.scalar_to_probs(tb.target_reward[:, 1])
        manual = (tb.mask_reward[:, 1] * _kl(r_target, unroll.reward_logits[1])).mean()
        assert float(total.detach()) == pytest.approx(float(manual.detach()) / k, rel=1e-5)
        total.backward()
    assert grads[0.5].abs().sum() > 0
    assert torch.allclose(grads[0.5], 0.5 * grads[1.0], rtol=1e-4, atol=1e-8)
    # and the gradient on g's own parameters carries the 1/K factor
    model.zero_grad()
    unroll = unroll_model(model, tb, grad_scale=0.5)
    r_target = model.reward_support.scalar_to_probs(tb.target_reward[:, 1])
    (tb.mask_reward[:, 1] * _kl(r_target, unroll.reward_logits[1])).mean().backward()
    full = [p.grad.clone() for p in model.dynamics.parameters()]
    model.zero_grad()
    compute_loss(model, unroll_model(model, tb, grad_scale=0.5), tb, cfg)[0].backward()
    for g_full, p in zip(full, model.dynamics.parameters()):
        assert torch.allclose(p.grad, g_full / k, rtol=1e-3, atol=1e-7)
        assert p.grad.abs().sum() > 0


def test_masked_targets_do_not_matter(tiny, tiny_batch):
    model, cfg, tb = setup(tiny, tiny_batch)
    with torch.no_grad():
        base, _, _ = compute_loss(model, unroll_model(model, tb, 0.5), tb, cfg)
        tb.mask_policy[0, 1] = tb.mask_state[0, 1] = tb.mask_value[0, 1] = tb.mask_reward[0, 1] = 0
        masked, _, _ = compute_loss(model, unroll_model(model, tb, 0.5), tb, cfg)
        tb.target_policy[0, 1] = torch.roll(tb.target_policy[0, 1], 3)
        tb.target_map[0, 1] = 1 - tb.target_map[0, 1]
        tb.target_pose[0, 1] += 5.0
        tb.target_value[0, 1] += 0.5
        tb.target_reward[0, 1] += 0.5
        changed, _, _ = compute_loss(model, unroll_model(model, tb, 0.5), tb, cfg)
    assert float(masked) != float(base)
    assert float(changed) == pytest.approx(float(masked), rel=1e-6)


def test_importance_weights_scale_each_sample(tiny, tiny_batch):
    model, cfg, tb = setup(tiny, tiny_batch, weights=dataclasses.replace(tiny[1].weights, l2=0.0))
    with torch.no_grad():
        full, _, _ = compute_loss(model, unroll_model(model, tb, 0.5), tb, cfg)
        tb.weights[:] = 0
        tb.weights[0] = float(tb.weights.shape[0])
        first_only, _, _ = compute_loss(model, unroll_model(model, tb, 0.5), tb, cfg)
        tb.target_value[1:] += 0.3  # other samples no longer count
        same, _, _ = compute_loss(model, unroll_model(model, tb, 0.5), tb, cfg)
    assert float(first_only) != pytest.approx(float(full))
    assert float(same) == pytest.approx(float(first_only), rel=1e-6)


def test_priorities_and_metrics(tiny, tiny_batch):
    model, cfg, tb = setup(tiny, tiny_batch)
    with torch.no_grad():
        unroll = unroll_model(model, tb, 0.5)
        total, metrics, prio = compute_loss(model, unroll, tb, cfg)
    v0 = model.value_support.logits_to_scalar(unroll.heads[0].value_logits)
    assert torch.allclose(prio, (v0 - tb.target_value[:, 0]).abs())
    expected = sum(getattr(cfg.weights, n) * metrics[f"loss/{n}"] for n in TERMS) + cfg.weights.l2 * metrics["loss/l2"]
    assert metrics["loss/total"] == pytest.approx(expected, rel=1e-5)
    assert 0.0 <= metrics["map/iou_obstacle"] <= 1.0 and 0.0 <= metrics["map/iou_explored"] <= 1.0


def test_muzero_has_no_map_terms(tiny, tiny_batch):
    model_cfg, learner_cfg = tiny
    model = build_model(dataclasses.replace(model_cfg, kind="muzero"))
    tb = to_tensors(tiny_batch, model.spec)
    with torch.no_grad():
        _, metrics, _ = compute_loss(model, unroll_model(model, tb, 0.5), tb, learner_cfg)
    assert metrics["loss/map"] == 0.0 and metrics["loss/pose_position"] == 0.0 and "map/iou_obstacle" not in metrics


class HiddenSparsity:
    """A custom loss term: mean hidden activation over the unroll (pushes hidden states towards 0)."""

    name = "hidden_l1"

    def __init__(self, model_cfg, learner_cfg):
        self.k = learner_cfg.unroll_steps

    def __call__(self, unroll, batch):
        return sum(h.mean((1, 2, 3)) for h in unroll.hidden) / (self.k + 1)


def test_custom_loss_term_is_added_and_optimised(tiny, tiny_batch):
    model_cfg, learner_cfg = tiny
    path = f"{__name__}:HiddenSparsity"
    cfg = dataclasses.replace(learner_cfg, extra_losses={path: 2.0}, weights=only())
    terms = load_loss_terms(model_cfg, cfg)
    assert [t.name for t, _ in terms] == ["hidden_l1"] and terms[0][1] == 2.0
    torch.manual_seed(0)
    trainer = Trainer(model_cfg, cfg)
    first = trainer.train_step(tiny_batch)
    assert first["loss/total"] == pytest.approx(2.0 * first["loss/hidden_l1"], rel=1e-5)
    for _ in range(15):
        last = trainer.train_step(tiny_batch)
    assert last["loss/hidden_l1"] < 0.8 * first["loss/hidden_l1"]


def test_bad_extra_loss_is_named(tiny):
    model_cfg, learner_cfg = tiny
    cfg = dataclasses.replace(learner_cfg, extra_losses={f"{__name__}:Nope": 1.0})
    with pytest.raises(Exception, match="extra_losses"):
        load_loss_terms(model_cfg, cfg)
    with pytest.raises(Exception, match="learner.extra_losses"):
        LearnerConfig(extra_losses={"nocolon": 1.0})
