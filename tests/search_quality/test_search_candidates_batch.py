"""benchmarks/search_candidates.py: its synthetic batch trains the local preset's model with every candidate loss.

Regression: its layout replaced the run's core fields with aux/goal_gain only, so the registering model's loss
raised KeyError (aux/frame_true_pose) and the benchmark crashed at its learner step.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from actors.branch_value import BranchValueConfig
from benchmarks.search_candidates import _segment, synthetic_layout
from deploy.config import load_train_config
from learner.reanalyse_config import ReanalyseConfig
from learner.targets import make_windows
from learner.trainer import Trainer


def test_the_synthetic_batch_trains_with_the_goal_gain_and_branch_losses():
    base = load_train_config("configs/local.yaml")
    layout = synthetic_layout(base, ReanalyseConfig(fraction=0.25), BranchValueConfig(goals=4, every=1, horizon=2))
    names = [name for name, _, _ in layout.core_shapes]
    assert {"aux/goal_gain", "aux/branch_goal", "aux/frame_true_pose"} <= set(names)
    rng = np.random.default_rng(0)
    segs = [_segment(layout, rng) for _ in range(2)]
    c = dataclasses.replace(base.learner, batch_size=4, extra_losses={
        "learner.aux_losses:GoalGainLoss": 1.0, "learner.aux_losses:BranchValueLoss": 1.0})
    batch = make_windows([segs[i % 2] for i in range(4)], rng.integers(0, layout.length, 4), c.unroll_steps,
                         c.td_steps, c.discount)
    torch.manual_seed(0)
    metrics = Trainer(base.model, c).train_step(batch)
    assert np.isfinite(metrics["loss/total"]) and metrics["loss/branch_value"] > 0
