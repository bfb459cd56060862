import dataclasses

import numpy as np
import pytest
import torch

from learner.config import LearnerConfig
from learner.trainer import Trainer, lr_factor


def test_state_dict_round_trip_is_exact(tiny, tiny_batch, tmp_path):
    model_cfg, learner_cfg = tiny
    cfg = dataclasses.replace(learner_cfg, warmup_steps=2, lr_schedule="cosine", total_steps=10)
    torch.manual_seed(0)
    a = Trainer(model_cfg, cfg)
    for _ in range(3):
        a.train_step(tiny_batch)
    path = tmp_path / "trainer.pt"
    torch.save(a.state_dict(), path)
    torch.manual_seed(123)  # a differently initialised fresh trainer
    b = Trainer(model_cfg, cfg)
    b.load_state_dict(torch.load(path, weights_only=True))
    assert b.step == 3
    ma, mb = a.train_step(tiny_batch), b.train_step(tiny_batch)
    for key, value in ma.items():
        if key == "priorities":
            assert np.array_equal(value, mb[key])
        else:
            assert value == mb[key], key
    wa, wb = a.get_weights(), b.get_weights()
    assert all(np.array_equal(wa[k], wb[k]) for k in wa)


def test_weights_round_trip_and_errors(tiny, tiny_batch):
    model_cfg, learner_cfg = tiny
    a, b = Trainer(model_cfg, learner_cfg), Trainer(model_cfg, learner_cfg)
    a.train_step(tiny_batch)
    w = a.get_weights()
    assert all(isinstance(v, np.ndarray) for v in w.values())
    b.set_weights(w)
    assert all(torch.equal(p, q) for p, q in zip(a.model.state_dict().values(), b.model.state_dict().values()))
    key = "representation.encoder.fuse.0.weight"  # the tiny preset's h is the mapper plus its map encoder
    w[key] = np.zeros((1, 1))
    with pytest.raises(ValueError, match=key):
        b.set_weights(w)
    del w[key]
    with pytest.raises(KeyError, match="missing"):
        b.set_weights(w)


def test_train_step_returns_priorities_and_lr(tiny, tiny_batch):
    model_cfg, learner_cfg = tiny
    t = Trainer(model_cfg, learner_cfg)
    m = t.train_step(tiny_batch)
    assert m["priorities"].shape == (tiny_batch.size,) and m["priorities"].dtype == np.float32
    assert (m["priorities"] >= 0).all() and m["lr"] == pytest.approx(learner_cfg.lr) and m["step"] == 1
    bad = dataclasses.replace(tiny_batch, actions=tiny_batch.actions[:, :1])
    with pytest.raises(ValueError, match="unroll_steps"):
        t.train_step(bad)


def test_lr_schedules():
    warm = LearnerConfig(warmup_steps=4, lr_schedule="cosine", total_steps=10, min_lr_ratio=0.1)
    assert [lr_factor(warm, s) for s in range(4)] == [0.25, 0.5, 0.75, 1.0]
    assert lr_factor(warm, 4) == pytest.approx(1.0)
    assert lr_factor(warm, 9) == pytest.approx(0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * 0.5)))
    assert lr_factor(warm, 100) == pytest.approx(0.1)
    exp = LearnerConfig(lr_schedule="exponential", decay_rate=0.5, decay_steps=10)
    assert lr_factor(exp, 20) == pytest.approx(0.25)
    assert lr_factor(LearnerConfig(), 12345) == 1.0


def test_sgd_and_adamw_build(tiny, tiny_batch):
    model_cfg, learner_cfg = tiny
    for opt in ("sgd", "adamw"):
        t = Trainer(model_cfg, dataclasses.replace(learner_cfg, optimizer=opt, weight_decay=1e-4))
        assert np.isfinite(t.train_step(tiny_batch)["loss/total"])


def test_learner_config_errors_name_the_field():
    from shared.config import ConfigError, from_dict

    with pytest.raises(ConfigError, match="learner.discount"):
        LearnerConfig(discount=1.5)
    with pytest.raises(ConfigError, match="learner.weights.map"):
        from_dict(LearnerConfig, {"weights": {"map": -1.0}}, "learner")
    with pytest.raises(ConfigError, match="learner.unrol_steps"):
        from_dict(LearnerConfig, {"unrol_steps": 3}, "learner")
