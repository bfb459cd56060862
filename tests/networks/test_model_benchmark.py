"""benchmarks/model.py: every preset's learner step runs on its random segments (a scan preset's loss needs each
frame's true pose, which the benchmark's segments once lacked: KeyError 'aux/frame_true_pose')."""

from __future__ import annotations

import numpy as np

from benchmarks.model import bench_preset, random_segments
from learner.config import load_preset


def test_random_segments_carry_the_core_only_targets_a_registering_model_needs():
    cfg, _ = load_preset("tiny")
    seg = random_segments(cfg, 5, 10, 1, np.random.default_rng(0))[0]
    assert seg["aux/frame_true_pose"].shape == (16, cfg.observation.frames + 1, 3)


def test_the_model_benchmark_steps_the_learner_of_a_scan_preset():
    res = bench_preset("tiny", reps=1, learner_batch=2, learner_steps=1)
    assert res["parameters"] > 0 and res["learner"]["steps_per_s"] > 0
    assert set(res["recurrent_ms"]) == {"1", "16", "64"}
