"""PPOTrainer: it can overfit a tiny fixed batch, resumes exactly, follows its schedule; collate checks inputs."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
import torch

from actors.ppo_agent import build_ppo_net
from learner.ppo import PPOBatch, PPOTrainConfig, PPOTrainer, collate_segments, lr_factor
from tests.ppo.fakes import TINY_ENV, TINY_NET, TINY_WORLD
from tests.support.torch_threads import one_torch_thread  # noqa: F401  (autouse fixture)

B, T = 4, 8


def _patterns(labels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """[B, T, 2, 16, 16] maps: unknown with a few random free cells, and an obstacle block placed by the label."""
    maps = np.ones((*labels.shape, 2, 16, 16), np.uint8)
    maps[rng.random(maps.shape) < 0.1] = 0
    for (b, t), k in np.ndenumerate(labels):
        maps[b, t, :, 2:8, 1 + 5 * k : 5 + 5 * k] = 2
    return maps


def _bandit_batch(rng: np.random.Generator) -> tuple[PPOBatch, np.ndarray]:
    """Fixed observations, labels and uniformly random actions; reward 1 when the action matches the label."""
    labels = rng.integers(0, 3, (B, T))
    actions = rng.integers(0, 3, (B, T))
    batch = PPOBatch(
        local_map=_patterns(labels, rng), actions=actions, rewards=(actions == labels).astype(np.float32),
        log_probs=np.zeros((B, T), np.float32), values=np.zeros((B, T + 1), np.float32),
        ends=np.zeros((B, T), bool), valid=np.ones((B, T + 1), bool),
        lstm_h=np.zeros((B, TINY_NET.lstm), np.float32), lstm_c=np.zeros((B, TINY_NET.lstm), np.float32),
        weight_version=np.zeros(B, np.int64),
    )
    return batch, labels


def _act(trainer: PPOTrainer, batch: PPOBatch, labels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Fresh acting on the fixed observations: actions sampled from the current policy, their log-probs and
    values, reward 1 where the action matches the label. Returns the policy's probabilities [B, T, 3]."""
    with torch.no_grad():
        logits, values = trainer.net.unroll(torch.from_numpy(batch.local_map), (torch.from_numpy(batch.lstm_h),
                                            torch.from_numpy(batch.lstm_c)), torch.zeros(B, T, dtype=torch.bool))
    logp = torch.log_softmax(logits.double(), -1).numpy()
    probs = np.exp(logp)
    batch.actions = (np.cumsum(probs, -1) < rng.random((B, T, 1))).sum(-1).clip(0, 2)
    batch.rewards = (batch.actions == labels).astype(np.float32)
    batch.log_probs = np.take_along_axis(logp, batch.actions[..., None], -1)[..., 0].astype(np.float32)
    batch.values[:, :T] = values.numpy()
    return probs


def test_policy_and_value_overfit_a_tiny_fixed_batch():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    batch, labels = _bandit_batch(rng)
    cfg = PPOTrainConfig(gamma=0.0, reward_scale=1.0, lr=3e-3, lr_schedule="constant", epochs=4, minibatches=2,
                         segments_per_batch=4, entropy_coef=0.0, value_clip=0.5)
    trainer = PPOTrainer(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET), cfg)
    first = None
    for _ in range(60):
        _act(trainer, batch, labels, rng)
        m = trainer.train_step(batch)
        first = first or m
    probs = _act(trainer, batch, labels, rng)
    p_label = np.take_along_axis(probs, labels[..., None], -1)[..., 0]
    assert p_label.mean() > 0.9  # from 1/3
    # the value learned the expected reward of the current policy, P(label)
    assert np.abs(batch.values[:, :T] - p_label).mean() < 0.1
    assert m["value_loss"] < 0.5 * first["value_loss"]


def test_resume_is_exact():
    torch.manual_seed(1)
    rng = np.random.default_rng(1)
    cfg = PPOTrainConfig(segments_per_batch=4, minibatches=2, epochs=2)
    b1, _ = _bandit_batch(rng)
    b2, _ = _bandit_batch(rng)
    a = PPOTrainer(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET), cfg)
    a.train_step(b1)
    b = PPOTrainer(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET), cfg)
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)  # as a checkpoint stores it: loadable without unpickling objects
    buf.seek(0)
    b.load_state_dict(torch.load(buf, weights_only=True))
    ma, mb = a.train_step(b2), b.train_step(b2)
    assert ma == mb
    for k, v in a.get_weights().items():
        np.testing.assert_array_equal(v, b.get_weights()[k])


def test_learning_rate_schedule():
    cfg = PPOTrainConfig(lr=1e-3, lr_schedule="linear", lr_final_ratio=0.1, total_updates=10)
    assert [lr_factor(cfg, u) for u in (0, 5, 10, 20)] == pytest.approx([1.0, 0.55, 0.1, 0.1])
    cos = dataclasses.replace(cfg, lr_schedule="cosine")
    assert [lr_factor(cos, u) for u in (0, 5, 10)] == pytest.approx([1.0, 0.55, 0.1])
    assert lr_factor(dataclasses.replace(cfg, lr_schedule="constant"), 7) == 1.0
    trainer = PPOTrainer(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET),
                         dataclasses.replace(cfg, segments_per_batch=4, minibatches=2, epochs=1))
    batch, _ = _bandit_batch(np.random.default_rng(0))
    lrs = [trainer.train_step(batch)["lr"] for _ in range(3)]
    assert lrs == pytest.approx([1e-3, 0.91e-3, 0.82e-3])


def test_metrics_carry_the_ppo_diagnostics_and_the_stale_count():
    batch, _ = _bandit_batch(np.random.default_rng(2))
    batch.stale_dropped = 3
    trainer = PPOTrainer(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET),
                         PPOTrainConfig(segments_per_batch=4, minibatches=2))
    m = trainer.train_step(batch)
    for k in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance", "lr",
              "grad_norm"):
        assert np.isfinite(m[k]), k
    assert m["stale_segments"] == 3 and m["segments"] == 4 and m["core_steps"] == B * T
    assert "priorities" not in m
    with pytest.raises(ValueError, match="minibatches"):
        trainer.train_step(batch.select(np.array([0])))


def test_collate_names_a_missing_field_and_a_short_segment():
    seg = {"obs/local_map": np.zeros((4, 2, 16, 16), np.uint8), "action": np.zeros(5, np.int32),
           "reward": np.zeros(5, np.float32), "log_prob": np.zeros(5, np.float32), "value": np.zeros(5, np.float32),
           "bootstrap_value": np.zeros(5, np.float32),
           "valid": np.ones(5, bool), "episode_end": np.zeros(5, bool), "start/lstm_h": np.zeros(8, np.float32),
           "start/lstm_c": np.zeros(8, np.float32), "weight_version": 7}
    batch = collate_segments([seg, seg])
    assert batch.values.shape == (2, 5) and batch.actions.shape == (2, 4) and batch.weight_version.tolist() == [7, 7]
    with pytest.raises(ValueError, match="'log_prob'"):
        collate_segments([{k: v for k, v in seg.items() if k != "log_prob"}])
    with pytest.raises(ValueError, match="'value' has 4 steps"):
        collate_segments([{**seg, "value": np.zeros(4, np.float32)}])


def test_target_kl_stops_the_remaining_epochs():
    torch.manual_seed(3)
    batch, _ = _bandit_batch(np.random.default_rng(3))
    batch.log_probs[:] = -3.0  # far from the current policy's: the first epoch's KL is large
    cfg = PPOTrainConfig(segments_per_batch=4, minibatches=2, epochs=4, target_kl=0.01)
    m = PPOTrainer(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET), cfg).train_step(batch)
    assert m["epochs_run"] == 1 and m["early_stop"] == 1.0
    m = PPOTrainer(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET), dataclasses.replace(cfg, target_kl=0.0)).train_step(
        batch)
    assert m["epochs_run"] == 4 and m["early_stop"] == 0.0
