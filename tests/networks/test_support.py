import numpy as np
import pytest
import torch

from shared.config import ConfigError
from shared.networks import Support, SupportConfig
from shared.networks.support import inverse_transform, transform


@pytest.mark.parametrize("cfg", [SupportConfig(), SupportConfig(max_value=300.0, bins=601), SupportConfig(bins=3)])
def test_scalar_probs_scalar_round_trip(cfg):
    sup = Support(cfg)
    x = torch.linspace(-cfg.max_value, cfg.max_value, 2001, dtype=torch.float64)
    probs = sup.scalar_to_probs(x)
    assert probs.shape == (2001, cfg.bins)
    assert torch.allclose(probs.sum(-1), torch.ones(2001, dtype=torch.float64))
    assert (probs >= 0).all() and ((probs > 0).sum(-1) <= 2).all()  # two-hot
    back = sup.probs_to_scalar(probs)
    assert (back - x).abs().max() < 1e-4


def test_float32_round_trip_and_clipping():
    sup = Support(SupportConfig(max_value=1.0, bins=31))
    x = torch.tensor([0.0, 0.013, 0.5, -0.77, 1.0], dtype=torch.float32)
    assert (sup.probs_to_scalar(sup.scalar_to_probs(x)) - x).abs().max() < 1e-4
    clipped = sup.probs_to_scalar(sup.scalar_to_probs(torch.tensor([5.0, -5.0])))
    assert torch.allclose(clipped, torch.tensor([1.0, -1.0]), atol=1e-4)


def test_transform_inverse_and_known_value():
    x = torch.tensor(np.linspace(-1000, 1000, 1001))
    for eps in (0.0, 0.001):
        assert torch.allclose(inverse_transform(transform(x, eps), eps), x, atol=1e-6)
    assert float(transform(torch.tensor(3.0, dtype=torch.float64), 0.001)) == pytest.approx(1.003)


def test_logits_to_scalar_of_confident_bin():
    sup = Support(SupportConfig(max_value=1.0, bins=5))
    logits = torch.full((1, 5), -50.0)
    logits[0, 4] = 50.0
    assert float(sup.logits_to_scalar(logits)) == pytest.approx(1.0, abs=1e-5)


def test_bad_support_config_names_field():
    with pytest.raises(ConfigError, match="support.bins"):
        SupportConfig(bins=4)
    with pytest.raises(ConfigError, match="support.max_value"):
        SupportConfig(max_value=0.0)
