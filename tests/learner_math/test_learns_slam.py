"""The mapper learns on real noisy scan-mode data (the network in the loop builds its own carry).

Supervised on the SLAM terms only (map, pose, latent map, per-frame correction): a few hundred steps must lower
each of them on the training windows, and the held-out map must stay at least as good as the untrained
registration (which is already the classical map at the believed poses).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from learner_math_slam import play_scan_episode
from learner_math_world import cut_segments, layout_for

from learner.config import LossWeights, load_preset
from learner.targets import make_windows
from learner.trainer import Trainer
from shared.networks import build_model

DECISIONS = 8
SLAM_ONLY = LossWeights(value=0.0, reward=0.0, policy=0.0, map=1.0, pose_position=1.0, pose_heading=1.0,
                        map_latent=0.5, pose_correction=1.0, l2=0.0)


def windows(model_cfg, learner_cfg, episodes):
    layout = layout_for(model_cfg, length=5, tail=learner_cfg.unroll_steps + learner_cfg.td_steps)
    segs = [s for ep in episodes for s in cut_segments(ep, layout)]
    pairs = [(s, t) for s in segs for t in range(layout.length) if s["valid"][t]]
    return make_windows([p[0] for p in pairs], [p[1] for p in pairs], learner_cfg.unroll_steps,
                        learner_cfg.td_steps, learner_cfg.discount)


@pytest.fixture(scope="module")
def scan_data():
    model_cfg, learner_cfg = load_preset("tiny")
    learner_cfg = dataclasses.replace(learner_cfg, unroll_steps=2, td_steps=3, weights=SLAM_ONLY, lr=3e-3)
    torch.manual_seed(0)
    actor = build_model(model_cfg)
    train = [play_scan_episode(actor, seed, DECISIONS) for seed in range(3)]
    held_out = [play_scan_episode(actor, seed, DECISIONS, "val") for seed in range(2)]
    return model_cfg, learner_cfg, windows(model_cfg, learner_cfg, train), windows(model_cfg, learner_cfg, held_out)


def test_the_slam_terms_fall_on_real_noisy_data(scan_data):
    """Measured (80 steps on 24 windows; 34 s of CPU): map 0.46 -> 0.12, latent map 0.51 -> 0.07, pose position
    0.11 -> 0.0001, heading 0.61 -> 0.002, correction 1.19 -> 1.00 (0.66 after 150 steps), on the training
    windows; held-out IoU obstacle 0.475 -> 0.486, explored 0.827 -> 0.827."""
    model_cfg, learner_cfg, batch, held_out = scan_data
    assert batch.size >= 20 and batch.obs["frame_mask"].sum(1).mean() > 5
    assert not (batch.aux["frame_true_pose"] == 0).all(-1).any()
    torch.manual_seed(0)
    trainer = Trainer(model_cfg, learner_cfg)
    terms = ("loss/map", "loss/map_latent", "loss/pose_position", "loss/pose_heading", "loss/pose_correction")
    history = [trainer.train_step(batch) for _ in range(80)]
    first = {k: np.mean([m[k] for m in history[:5]]) for k in terms}
    last = {k: np.mean([m[k] for m in history[-5:]]) for k in terms}
    print({k: (round(first[k], 4), round(last[k], 4)) for k in terms})
    for k in ("loss/map", "loss/map_latent", "loss/pose_position", "loss/pose_heading"):
        assert last[k] < 0.8 * first[k], (k, first[k], last[k])
    assert last["loss/pose_correction"] < first["loss/pose_correction"], (first, last)
    # the held-out registered map: no worse than the untrained mapper's (the classical map at the belief)
    with torch.no_grad():
        fresh = Trainer(model_cfg, learner_cfg).model
        fresh.load_state_dict({k: v for k, v in build_model(model_cfg).state_dict().items()})
        before = _iou(fresh, held_out)
        after = _iou(trainer.model, held_out)
    print("held-out IoU before / after", before, after)
    assert after["map/iou_explored"] >= before["map/iou_explored"] - 0.02, (before, after)


def _iou(model, batch):
    from learner.loss import map_iou

    model.eval()
    out = model.initial_inference(batch.obs)
    return map_iou(out.slam[0] > 0.5, torch.as_tensor(batch.target_map[:, 0]) > 0)


def test_the_learner_fits_the_motion_prior_and_it_corrects_held_out_odometry(scan_data):
    """The trainer feeds each batch's real frames to the pose head's least-squares motion prior; fitted on the
    training windows alone, it lowers the held-out frames' position error below trusting the odometry."""
    from learner.slam_targets import correction_targets

    model_cfg, learner_cfg, batch, held_out = scan_data
    torch.manual_seed(0)
    weights = dataclasses.replace(learner_cfg.weights, pose_correction=0.0)  # the prior alone: no SGD on the head
    trainer = Trainer(model_cfg, dataclasses.replace(learner_cfg, weights=weights))
    prior = trainer.model.representation.pose_head.prior
    assert float(prior.frames) == 0 and not prior.weight.any()
    for _ in range(4):
        trainer.train_step(batch)
    assert float(prior.frames) >= 4 * 2 * batch.obs["frame_mask"].sum() * 0.99  # every real frame, mirrored too
    assert prior.weight.abs().sum() > 0
    model = trainer.model.eval()
    with torch.no_grad():
        from shared.networks.observation import collate

        obs = collate(held_out.obs, model.spec)
        frames = model.representation(obs).frames
        target = correction_targets(torch.as_tensor(held_out.aux["frame_true_pose"]), obs["prev_odom"],
                                    obs["frame_odom"], frames.mask)
    nmse = ((frames.correction - target) ** 2).sum(0) / (target ** 2).sum(0)
    print("held-out normalised MSE x, y, theta", nmse.tolist())
    assert float(nmse[:2].mean()) < 0.95, nmse


def test_the_prior_update_takes_the_loss_s_correction_target_and_equals_recomputing_it(scan_data):
    """compute_loss hands its per-frame correction target on (Unroll.correction_target), the trainer's
    motion-prior update uses it instead of deriving it again, and both ways feed the prior the same numbers."""
    import copy

    from learner.loss import compute_loss, to_tensors, unroll_model
    from learner.slam_targets import correction_targets, observe_motion_prior

    model_cfg, learner_cfg, batch, _ = scan_data
    torch.manual_seed(0)
    model = Trainer(model_cfg, learner_cfg).model
    tb = to_tensors(batch, model.spec, "cpu")
    unroll = unroll_model(model, tb, learner_cfg.dynamics_grad_scale, decode_root=True)
    compute_loss(model, unroll, tb, learner_cfg)
    expected = correction_targets(tb.aux["frame_true_pose"], tb.obs["prev_odom"], tb.obs["frame_odom"],
                                  unroll.frames.mask)
    assert unroll.correction_target is not None and unroll.correction_target.shape == expected.shape
    torch.testing.assert_close(unroll.correction_target, expected)
    valid = tb.mask_state[:, 0] > 0
    models = [copy.deepcopy(model) for _ in range(2)]
    assert observe_motion_prior(models[0], tb.aux, tb.obs, unroll.frames, valid, unroll.correction_target)
    assert observe_motion_prior(models[1], tb.aux, tb.obs, unroll.frames, valid)
    a, b = (m.representation.pose_head.prior for m in models)
    assert float(a.frames) > 0
    for name in ("xtx", "xty", "frames"):
        torch.testing.assert_close(getattr(a, name), getattr(b, name))
