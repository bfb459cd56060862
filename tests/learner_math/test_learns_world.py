"""The learning core learns on real exploration-world data (goal mode, random goals), in map mode.

Map mode (debugging) feeds h the world's classical occupancy map: these tests study the learning core and
q's decoder, not the mapper (test_learns_slam.py learns on scan-mode data). Fast versions run in the default
suite; ``-m slow`` runs the longer SLAM-decoder study and prints its IoU table.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from learner_math_world import cut_segments, layout_for, play_episode, world_available

from learner.config import LossWeights, load_preset
from learner.loss import map_iou
from learner.targets import make_windows
from learner.trainer import Trainer

pytestmark = pytest.mark.skipif(not world_available(), reason="shared.world is not available")
DECISIONS = 8
MAP_MODE = ["model.observation.mode=map"]  # the classical map as input: a debugging mode, named as such


@pytest.fixture(scope="module")
def tiny_world():
    model_cfg, learner_cfg = load_preset("tiny", MAP_MODE)
    train = [play_episode(model_cfg, seed, DECISIONS, "train") for seed in range(6)]
    held_out = [play_episode(model_cfg, seed, DECISIONS, "val") for seed in range(2)]
    return model_cfg, learner_cfg, train, held_out


def windows(model_cfg, learner_cfg, episodes, k=None):
    k = k or learner_cfg.unroll_steps
    layout = layout_for(model_cfg, length=4, tail=k + learner_cfg.td_steps)
    segs = [s for ep in episodes for s in cut_segments(ep, layout)]
    pairs = [(s, t) for s in segs for t in range(layout.length) if s["valid"][t]]
    return make_windows([p[0] for p in pairs], [p[1] for p in pairs], k, learner_cfg.td_steps, learner_cfg.discount)


def test_overfits_a_fixed_world_batch(tiny_world):
    model_cfg, learner_cfg, train, _ = tiny_world
    batch = windows(model_cfg, learner_cfg, train[:3])
    assert batch.size == 3 * DECISIONS and batch.target_reward[:, 1].max() > 0  # coverage was gained
    torch.manual_seed(0)
    trainer = Trainer(model_cfg, learner_cfg)
    first = trainer.train_step(batch)["loss/total"]
    loss, steps = first, 1
    while loss > 0.1 * first and steps < 300:  # stop as soon as 90 % of the loss is gone
        loss = trainer.train_step(batch)["loss/total"]
        steps += 1
    assert loss <= 0.1 * first, f"total loss {first:.3f} -> {loss:.3f} after {steps} steps"


def slam_study(model_cfg, learner_cfg, train, held_out, steps, batch_size=32, seed=0, eval_every=None):
    """Supervised map/pose training only (no search targets); IoU on held-out houses vs baselines.

    Returns {steps: {"model" | baseline: {"map/iou_obstacle", "map/iou_explored"}}} at every eval point.
    """
    only_slam = LossWeights(value=0.0, reward=0.0, policy=0.0, map=1.0, pose_position=1.0, pose_heading=1.0, l2=0.0)
    cfg = dataclasses.replace(learner_cfg, unroll_steps=1, weights=only_slam, map_obstacle_weight=3.0)
    data = windows(model_cfg, cfg, train, k=1)
    test = windows(model_cfg, cfg, held_out, k=1)
    torch.manual_seed(seed)
    trainer = Trainer(model_cfg, cfg)
    rng = np.random.default_rng(seed)
    target = torch.as_tensor(test.target_map[:, 0]) > 0
    prev = torch.as_tensor(test.obs["prev_map"].astype(np.float32)) > 0.5
    baselines = {
        "all_unexplored": map_iou(torch.zeros_like(target), target),
        "copy_previous_map": map_iou(prev, target),
        "copy_occupancy_map": map_iou(torch.as_tensor(test.obs["occ_map"]) > 0, target),
    }
    results = {}
    for step in range(1, steps + 1):
        idx = rng.choice(data.size, size=min(batch_size, data.size), replace=False)
        trainer.train_step(data.select(idx))
        if step == steps or (eval_every and step % eval_every == 0):
            with torch.no_grad():
                out = trainer.model.initial_inference(test.obs)
            results[step] = {"model": map_iou(out.slam[0] > 0.5, target), **baselines}
    return results


def slam_cfg(model_cfg):
    """The tiny preset with a 32x16x16 hidden state: enough capacity for the decoder to add detail."""
    return dataclasses.replace(model_cfg, hidden_size=16, hidden_channels=32, encoder_channels=32)


def test_slam_decoder_beats_all_unexplored_fast(tiny_world):
    model_cfg, learner_cfg, train, held_out = tiny_world
    res = slam_study(slam_cfg(model_cfg), learner_cfg, train, held_out, steps=120, batch_size=16)[120]
    print(res)
    for ch in ("map/iou_obstacle", "map/iou_explored"):
        assert res["all_unexplored"][ch] == 0.0
        assert res["model"][ch] > 0.5, (ch, res)


@pytest.mark.slow
def test_slam_decoder_beats_copying_the_previous_map():
    """16 training houses, 4 held-out houses (the 'val' split), 600 steps (~2 min unloaded).

    Measured (tiny preset, 32x16x16 hidden): held-out IoU obstacle 0.85 / explored 0.88 against 0.82 / 0.80
    for the true previous map copied, 0 / 0 for all unexplored (0.91 / 0.97 for copying the occupancy map
    that is itself an input in map mode).
    """
    model_cfg, learner_cfg = load_preset("tiny", MAP_MODE)
    train = [play_episode(model_cfg, seed, DECISIONS, "train") for seed in range(16)]
    held_out = [play_episode(model_cfg, seed, DECISIONS, "val") for seed in range(4)]
    res = slam_study(slam_cfg(model_cfg), learner_cfg, train, held_out, steps=600, eval_every=200)
    print({step: {k: {c: round(x, 3) for c, x in v.items()} for k, v in r.items()} for step, r in res.items()})
    final = res[600]
    for ch in ("map/iou_obstacle", "map/iou_explored"):
        assert final["model"][ch] > final["copy_previous_map"][ch] + 0.02, (ch, final)
        assert final["model"][ch] > final["all_unexplored"][ch] + 0.5, (ch, final)
