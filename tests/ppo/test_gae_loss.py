"""GAE and PPO's clipped loss against hand-computed examples."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from learner.ppo import PPOTrainConfig, gae, ppo_loss


def test_gae_matches_a_hand_computed_segment():
    # gamma 0.9, lambda 0.8: deltas 0.86, -0.13, 1.88 (the tail value 0.2 bootstraps the last step)
    adv, ret = gae(np.array([[1.0, 0.0, 2.0]]), np.array([[0.5, 0.4, 0.3, 0.2]]), np.zeros((1, 3), bool),
                   np.ones((1, 4), bool), gamma=0.9, lam=0.8)
    np.testing.assert_allclose(adv[0], [1.740992, 1.2236, 1.88], atol=1e-6)
    np.testing.assert_allclose(ret[0], [2.240992, 1.6236, 2.18], atol=1e-6)


def test_gae_stops_at_an_episode_end_and_ignores_padding():
    # the episode ends after step 1: no bootstrap there, step 2 and the tail are padding (valid False)
    adv, ret = gae(np.array([[1.0, 3.0, 5.0]]), np.array([[0.5, 0.4, 9.0, 9.0]]), np.array([[False, True, False]]),
                   np.array([[True, True, False, False]]), gamma=0.9, lam=0.8)
    np.testing.assert_allclose(adv[0], [0.86 + 0.72 * 2.6, 2.6, 0.0], atol=1e-6)
    np.testing.assert_allclose(ret[0], [0.5 + 0.86 + 0.72 * 2.6, 3.0, 0.0], atol=1e-6)


def test_a_time_limit_end_bootstraps_from_the_stored_value_and_a_terminal_one_does_not():
    # both end after step 1; the clock ended the first (value after it: 2.0), the second terminated (0 stored)
    r, v = np.array([[1.0, 3.0, 5.0]] * 2), np.array([[0.5, 0.4, 9.0, 9.0]] * 2)
    ends, valid = np.array([[False, True, False]] * 2), np.array([[True, True, False, False]] * 2)
    boot = np.array([[0.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    adv, ret = gae(r, v, ends, valid, gamma=0.9, lam=0.8, bootstraps=boot)
    d1 = 3.0 + 0.9 * 2.0 - 0.4
    np.testing.assert_allclose(adv[0], [0.86 + 0.72 * d1, d1, 0.0], atol=1e-6)
    np.testing.assert_allclose(adv[1], [0.86 + 0.72 * 2.6, 2.6, 0.0], atol=1e-6)  # as without bootstraps
    with pytest.raises(ValueError, match="bootstraps"):
        gae(r, v, ends, valid, 0.9, 0.8, bootstraps=np.zeros((2, 4)))


def test_gae_lambda_one_gamma_one_is_the_monte_carlo_return_minus_value():
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(2, 5)), rng.normal(size=(2, 6))
    adv, ret = gae(r, v, np.zeros((2, 5), bool), np.ones((2, 6), bool), gamma=1.0, lam=1.0)
    mc = np.cumsum(r[:, ::-1], axis=1)[:, ::-1] + v[:, -1:]
    np.testing.assert_allclose(ret, mc, atol=1e-5)
    np.testing.assert_allclose(adv, mc - v[:, :5], atol=1e-5)


def test_gae_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="T \\+ 1"):
        gae(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3), bool), np.ones((1, 4), bool), 0.9, 0.9)


def _example(cfg: PPOTrainConfig, mask=(True, True)):
    """Two steps, uniform new policy over 3 actions; ratios 1.5 (A = +1) and 0.5 (A = -2)."""
    logits = torch.zeros(2, 3, requires_grad=True)
    actions = torch.tensor([0, 2])
    old_logp = torch.tensor([-math.log(3) - math.log(1.5), -math.log(3) - math.log(0.5)])
    values = torch.tensor([1.5, -0.1], requires_grad=True)
    old_values = torch.tensor([1.0, 0.0])
    adv = torch.tensor([1.0, -2.0])
    ret = torch.tensor([2.0, 1.0])
    total, m = ppo_loss(logits, values, actions, old_logp, old_values, adv, ret, torch.tensor(mask), cfg)
    return total, m, logits, values


def test_clipped_loss_matches_a_hand_computed_example():
    cfg = PPOTrainConfig(clip_ratio=0.2, value_clip=0.2, value_coef=0.5, entropy_coef=0.01,
                         normalize_advantages=False)
    total, m, _, _ = _example(cfg)
    # surrogate: max(-1 * 1.5, -1 * 1.2) = -1.2 and max(2 * 0.5, 2 * 0.8) = 1.6 -> mean 0.2
    assert m["policy_loss"] == pytest.approx(0.2, abs=1e-6)
    # values: clipped 1.2 -> (1.2 - 2)^2 = 0.64 beats 0.25; -0.1 is inside the clip -> 1.21; 0.5 * mean
    assert m["value_loss"] == pytest.approx(0.4625, abs=1e-6)
    assert m["entropy"] == pytest.approx(math.log(3), abs=1e-6)
    assert m["clip_fraction"] == pytest.approx(1.0)
    kl = ((0.5 - math.log(1.5)) + (-0.5 - math.log(0.5))) / 2
    assert m["approx_kl"] == pytest.approx(kl, abs=1e-6)
    assert float(total.detach()) == pytest.approx(0.2 + 0.5 * 0.4625 - 0.01 * math.log(3), abs=1e-6)


def test_clipped_terms_pass_no_gradient():
    cfg = PPOTrainConfig(value_clip=0.2, entropy_coef=0.0, normalize_advantages=False)
    logits = torch.zeros(2, 3, requires_grad=True)
    values = torch.tensor([1.5, -0.1], requires_grad=True)
    old_logp = torch.tensor([-math.log(3) - math.log(1.5), -math.log(3) - math.log(0.5)])
    total, _ = ppo_loss(logits, values, torch.tensor([0, 2]), old_logp, torch.tensor([1.0, 0.0]),
                        torch.tensor([1.0, 1.0]), torch.tensor([2.0, 1.0]), torch.tensor([True, True]), cfg)
    total.backward()
    # step 0: ratio 1.5 > 1.2 with A > 0: the clipped (constant) branch is the max -> no policy gradient
    assert torch.count_nonzero(logits.grad[0]) == 0
    # step 1: ratio 0.5 with A > 0: -A * 0.5 > -A * 0.8, the unclipped branch -> a gradient
    assert torch.count_nonzero(logits.grad[1]) > 0
    # value 1.5 left the clip range around 1.0, and the clipped loss is the larger: no value gradient
    assert values.grad[0] == 0
    assert values.grad[1] != 0


def test_unclipped_value_loss_and_advantage_normalisation():
    cfg = PPOTrainConfig(value_clip=0.0, entropy_coef=0.0, value_coef=1.0, normalize_advantages=True)
    total, m, _, _ = _example(cfg)
    assert m["value_loss"] == pytest.approx(0.5 * (0.25 + 1.21) / 2, abs=1e-6)
    # advantages (1, -2) normalise to (1, -1): max(-1.5, -1.2) = -1.2 and max(0.5, 0.8) = 0.8
    assert m["policy_loss"] == pytest.approx(-0.2, abs=1e-5)


def test_masked_steps_do_not_count():
    cfg = PPOTrainConfig(value_clip=0.2, entropy_coef=0.0, normalize_advantages=False)
    _, m, _, _ = _example(cfg, mask=(True, False))
    assert m["policy_loss"] == pytest.approx(-1.2, abs=1e-6)
    assert m["value_loss"] == pytest.approx(0.5 * 0.64, abs=1e-6)
