import numpy as np
import pytest
from learner_math_data import layout_for, synthetic_segment

from learner.config import load_preset
from learner.targets import make_windows
from tests.support.torch_threads import one_torch_thread  # noqa: F401  (autouse fixture)


@pytest.fixture
def tiny():
    """(model_cfg, learner_cfg) of the tiny preset."""
    return load_preset("tiny")


@pytest.fixture
def tiny_batch(tiny):
    model_cfg, learner_cfg = tiny
    rng = np.random.default_rng(0)
    layout = layout_for(model_cfg)
    segs = [synthetic_segment(layout, rng, end_at=9 if i % 3 == 0 else None) for i in range(8)]
    starts = rng.integers(0, layout.length, 8)
    return make_windows(segs, starts, learner_cfg.unroll_steps, learner_cfg.td_steps, learner_cfg.discount)
