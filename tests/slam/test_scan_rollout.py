"""The rollout worker in the scan mode of configs/local.yaml: real world, networks and search, no Ray."""

import numpy as np

from actors.rollout import RolloutWorker
from deploy.algorithms import get_algorithm
from deploy.algorithms.muzero import env_goal_config
from deploy.builder import make_agent
from deploy.config import load_train_config
from shared.world.goal import GoalEnv
from shared.world.sources import open_plans
from tests.system.conftest import REPO
from tests.system.fakes import FakeReplay

from .test_isolation import GarbageTruthWorld

OVERRIDES = ["actors.envs_per_worker=1", "world.max_steps=120", "search.num_simulations=2",
             "actors.segment_length=4", "actors.segment_tail=4", "learner.td_steps=3", "learner.unroll_steps=2"]


class _Weights:
    def __init__(self, cfg):
        import torch

        from learner.trainer import Trainer

        torch.manual_seed(0)
        self.weights = Trainer(cfg.model, cfg.learner).get_weights()

    def get_variables(self):
        return 0, self.weights


def worker(cfg, world_cls=None, seed=0):
    from shared.world.world import ExploreWorld

    plans = open_plans("procedural:train")
    env = GoalEnv((world_cls or ExploreWorld)(cfg.world, plans, seed=seed), env_goal_config(cfg))
    agent = make_agent(cfg, 1, np.random.default_rng(seed))
    truth = get_algorithm(cfg.algorithm).truth(cfg)
    return RolloutWorker([env], plans, agent, truth, FakeReplay(), _Weights(cfg), cfg.actors, cfg.layout(),
                         seed=seed), env


def test_scan_mode_segments_carry_the_belief_and_each_frames_true_pose():
    cfg = load_train_config(REPO / "configs" / "local.yaml", OVERRIDES)
    assert cfg.model.observation.mode == "scan" and cfg.actors.planning_map == "slam"
    assert cfg.world.noise.actuation and cfg.world.noise.odometry
    w, env = worker(cfg)
    seen = []
    real_step = env.step

    def spy(goal, planning_map=None, **kw):
        seen.append(planning_map)
        return real_step(goal, planning_map=planning_map, **kw)

    env.step = spy
    m = w.run(10)
    ep = m["episodes"][0]  # finished episodes carry the SLAM figures next to dead reckoning's
    assert {"slam_iou_obstacle", "slam_pose_err_m", "dr_iou_obstacle", "dr_pose_err_m"} <= set(ep)
    segs = w.replay.segments
    assert segs
    layout = cfg.layout()
    for s in segs:
        for name, (shape, dtype) in layout.array_specs().items():
            assert s[name].shape == shape and s[name].dtype == dtype, name
        v = s["valid"][: layout.length]
        aux = s["aux/frame_true_pose"][v]
        assert not (aux == 0).all(-1).any()  # every frame's true pose stored (the learner refuses zeros)
        # frame -1 of step i is the true pose at step i - 1
        assert np.allclose(aux[1:, 0], s["true_pose"][: layout.length][v][:-1], atol=1e-5)
        mask = s["obs/frame_mask"][v].astype(bool)
        assert mask[:, 0].all() and (np.diff(mask.astype(int), axis=1) <= 0).all()  # real frames are a prefix
    assert all(p is not None and p.shape == (2, 240, 240) for p in seen)  # the fine planning map


def test_the_worker_sees_the_same_whatever_the_ground_truth_says():
    cfg = load_train_config(REPO / "configs" / "local.yaml", OVERRIDES)
    clean, _ = worker(cfg)
    dirty, _ = worker(cfg, GarbageTruthWorld)
    clean.run(6)
    dirty.run(6)
    a, b = clean.replay.segments, dirty.replay.segments
    assert len(a) == len(b) > 0
    for sa, sb in zip(a, b):
        assert np.array_equal(sa["action"], sb["action"]) and np.array_equal(sa["policy"], sb["policy"])
        for k in sa:
            if k.startswith("obs/"):
                assert np.array_equal(sa[k], sb[k]), k
        assert not np.allclose(sa["true_pose"][sa["valid"]], sb["true_pose"][sb["valid"]])  # targets differ


def test_rgb_mode_rolls_out_and_trains_its_projection_on_the_scan_patches():
    from learner.targets import make_windows
    from learner.trainer import Trainer

    cfg = load_train_config(REPO / "configs" / "local.yaml", [
        *OVERRIDES, "model.observation.mode=rgb", "model.mapper.manhattan=false", "model.observation.rgb_size=32",
        "model.observation.frames=4",
        "world.camera.rgb=true", "world.camera.width=32", "world.camera.height=32", "world.max_steps=60"])
    w, _ = worker(cfg)
    w.run(4)
    segs = w.replay.segments
    assert segs and all(s["obs/rgb"].shape[1:] == (4, 3, 32, 32) for s in segs)
    s = segs[0]
    assert (s["aux/frame_patch"][s["valid"][:4]] != 1).any()  # the range sensor's patches, the projection target
    starts = [t for t in range(4) if s["valid"][t]]
    batch = make_windows([s] * len(starts), starts, cfg.learner.unroll_steps, cfg.learner.td_steps,
                         cfg.learner.discount)
    m = Trainer(cfg.model, cfg.learner).train_step(batch)
    assert m["loss/ego"] > 0 and np.isfinite(m["loss/total"])
