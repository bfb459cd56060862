"""A user plugs in their own h (and f) by dotted path: the model must use it, train it and save it."""

import numpy as np
import pytest
import torch
from torch import nn

from learner.config import LearnerConfig
from learner.targets import make_windows
from learner.trainer import Trainer
from shared.config import ConfigError
from shared.networks import (
    ModelConfig,
    ObservationConfig,
    ObservationSpec,
    PluginConfig,
    build_model,
    collate,
)
from shared.networks.protocols import Prediction, Representation
from shared.types import SegmentLayout

CALLS = {"repr": 0}


class PoolRepr(nn.Module):
    """A deliberately different h: average-pool the maps to S x S, then one 1x1 conv."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.size = cfg.hidden_size
        self.proj = nn.Conv2d(4 + 4, cfg.hidden_channels, 1)

    def forward(self, obs):
        CALLS["repr"] += 1
        maps = torch.cat([obs["prev_map"], obs["occ_map"]], 1)
        pooled = nn.functional.adaptive_avg_pool2d(maps, self.size)
        pose = obs["pose4"][:, :, None, None].expand(-1, -1, self.size, self.size)
        return self.proj(torch.cat([pooled, pose], 1))


class ConstantPolicy(nn.Module):
    """f that ignores everything but a learned bias (value and policy)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.policy = nn.Parameter(torch.zeros(cfg.num_actions))
        self.value = nn.Parameter(torch.zeros(cfg.value_support.bins))

    def forward(self, hidden, map_prob, pose4):
        b = hidden.shape[0]
        return self.policy.expand(b, -1), self.value.expand(b, -1)


def random_segment(cfg: ModelConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:
    layout = SegmentLayout(
        length=4,
        tail=4,
        num_actions=cfg.num_actions,
        map_size=16,
        obs_shapes=ObservationSpec.from_config(cfg).obs_shapes(),
    )
    seg = {name: rng.integers(0, 2, shape).astype(dtype) for name, (shape, dtype) in layout.array_specs().items()}
    seg["valid"][:] = True
    seg["episode_end"][:] = False
    seg["action"] = rng.integers(0, cfg.num_actions, layout.total).astype(np.int32)
    p = rng.random((layout.total, cfg.num_actions)) ** 4
    seg["policy"] = (p / p.sum(1, keepdims=True)).astype(np.float32)
    return seg


def cfg_with(**plugins):
    return ModelConfig(
        num_actions=16,
        observation=ObservationConfig(mode="map", map_size=16),  # the plugin h reads the classical map
        hidden_channels=8,
        hidden_size=4,
        encoder_channels=8,
        head_channels=4,
        fc_hidden=16,
        dynamics_blocks=1,
        plugins=PluginConfig(**plugins),
    )


def test_custom_representation_and_prediction_are_used_and_trained():
    cfg = cfg_with(representation=f"{__name__}:PoolRepr", prediction=f"{__name__}:ConstantPolicy")
    model = build_model(cfg)
    assert isinstance(model.representation, PoolRepr) and isinstance(model.prediction, ConstantPolicy)
    assert isinstance(model.representation, Representation) and isinstance(model.prediction, Prediction)
    assert "representation.proj.weight" in model.state_dict() and "prediction.policy" in model.state_dict()

    rng = np.random.default_rng(0)
    segs = [random_segment(cfg, rng) for _ in range(4)]
    batch = make_windows(segs, [0, 1, 2, 3], K=2, n=3, discount=0.9)
    trainer = Trainer(cfg, LearnerConfig(batch_size=4, unroll_steps=2, td_steps=3, lr=0.05))
    before = trainer.model.prediction.policy.detach().clone()
    calls = CALLS["repr"]
    first = trainer.train_step(batch)["loss/policy"]
    for _ in range(8):
        last = trainer.train_step(batch)["loss/policy"]
    assert CALLS["repr"] > calls
    assert not torch.equal(before, trainer.model.prediction.policy)
    assert last < first
    out = trainer.model.initial_inference(collate(batch.obs, trainer.model.spec))
    assert torch.allclose(out.policy_logits[0], out.policy_logits[1])  # the constant head really is in use


def test_bad_plugin_paths_name_the_field():
    with pytest.raises(ConfigError, match="plugins.dynamics"):
        build_model(cfg_with(dynamics="no_such_module_xyz:G"))
    with pytest.raises(ConfigError, match="plugins.slam"):
        build_model(cfg_with(slam=f"{__name__}:Missing"))
    with pytest.raises(ConfigError, match="plugins.representation"):
        PluginConfig(representation="just_a_module")
