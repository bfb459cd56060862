"""The rollout worker with the real world, networks and search (no replay, no Ray)."""

import shutil

import numpy as np
import pytest

from deploy.builder import make_rollout_worker
from deploy.config import load_train_config

from .conftest import REPO
from .fakes import FakeReplay

DATA = REPO / ".." / "shared" / "data" / "houseexpo"


class _Weights:
    def __init__(self, cfg):
        from learner.trainer import Trainer

        self.weights = Trainer(cfg.model, cfg.learner).get_weights()

    def get_variables(self):
        return 0, self.weights


@pytest.mark.parametrize("policy", ["muzero", "gumbel"])
def test_real_worker_segments_with_both_policies(policy, smoke_overrides):
    cfg = load_train_config(REPO / "configs" / "smoke.yaml", [
        *smoke_overrides, f"search.policy={policy}", "actors.envs_per_worker=2",
        "search.max_num_considered_actions=4", "world.max_steps=30"])
    replay = FakeReplay()
    w = make_rollout_worker(cfg, 0, replay, _Weights(cfg))
    m = w.run(4)
    assert m["frames"] > 0 and m["decisions"] == 8 and m["episodes"], m
    segs = replay.segments
    assert segs, "episodes of <= 30 steps end within 4 decisions and flush their segments"
    layout = cfg.layout()
    for s in segs:
        for name, (shape, dtype) in layout.array_specs().items():
            assert s[name].shape == shape and s[name].dtype == dtype, name
        v = s["valid"]
        assert np.allclose(s["policy"][v].sum(1), 1.0, atol=1e-5)
        assert ((0 <= s["action"][v]) & (s["action"][v] < cfg.model.num_actions)).all()
        assert s["episode_end"][v].sum() <= 1
        # the first observation of an episode carries no SLAM estimate, later ones do
        if s["episode_start"]:
            assert not s["obs/prev_map"][0].any() and s["obs/prev_map"][1].any()
    ep = m["episodes"][0]
    assert 0 < ep["coverage"] <= 1 and ep["steps"] <= 30


def test_slam_planning_map_reaches_the_planner(smoke_overrides, monkeypatch):
    cfg = load_train_config(REPO / "configs" / "smoke.yaml",
                            [*smoke_overrides, "actors.planning_map=slam", "actors.envs_per_worker=1"])
    w = make_rollout_worker(cfg, 0, FakeReplay(), _Weights(cfg))
    env = w.envs[0]
    seen = []
    real_step = env.step

    def spy(goal, planning_map=None):
        seen.append(planning_map)
        return real_step(goal, planning_map=planning_map)

    monkeypatch.setattr(env, "step", spy)
    w.run(2)
    m = cfg.model.observation.map_size
    assert len(seen) == 2 and all(p is not None and p.shape == (2, m, m) for p in seen)
    assert all(0.0 <= p.min() and p.max() <= 1.0 for p in seen)  # decoder probabilities


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data is absent")
def test_bad_floor_plan_file_is_logged_and_skipped(tmp_path, caplog, smoke_overrides):
    plans = tmp_path / "plans"
    plans.mkdir()
    good = sorted(DATA.glob("*.json"))[0]
    shutil.copy(good, plans / "a_good.json")
    (plans / "b_broken.json").write_text('{"verts": [[0, 0], [1')  # truncated JSON
    cfg = load_train_config(REPO / "configs" / "smoke.yaml",
                            [*smoke_overrides, f"actors.plans={plans}", "actors.envs_per_worker=2",
                             "world.max_steps=25"])
    w = make_rollout_worker(cfg, 0, FakeReplay(), _Weights(cfg))
    for _ in range(20):  # plans are drawn at random: run until the broken one came up
        if w.skipped_plans:
            break
        w.run(1)
    assert any("b_broken.json" in s for s in w.skipped_plans), w.skipped_plans
    assert "b_broken.json" in caplog.text
    w.run(1)  # and the worker keeps acting on the good plan
    assert w.frames > 0


def test_eval_worker_computes_no_training_targets(smoke_overrides, monkeypatch):
    """An eval-mode worker stores nothing, so its truth probe must not pay for goal gains or branches (env copies)."""
    import actors.branch_value as branch_value
    import shared.world.goal_gain as goal_gain

    calls = []
    monkeypatch.setattr(goal_gain, "goal_gains", lambda *a, **k: calls.append("gain") or np.zeros(16, np.float32))
    monkeypatch.setattr(branch_value, "branch_fields", lambda *a, **k: calls.append("branch") or {})
    cfg = load_train_config(REPO / "configs" / "smoke.yaml", [
        *smoke_overrides, "actors.envs_per_worker=1", "world.max_steps=30", "goal_gain.enabled=true",
        "branch_value.goals=2", "branch_value.every=1"])
    ev = make_rollout_worker(cfg, 0, FakeReplay(), _Weights(cfg), eval_mode=True)
    ev.run(3)
    assert calls == [] and ev.frames > 0
    fields = ev.truth(ev.envs[0], None)
    assert set(fields) == {"true_map", "true_pose"}  # what scoring reads
    train = make_rollout_worker(cfg, 0, FakeReplay(), _Weights(cfg))
    assert "gain" in calls and "branch" in calls  # the training worker does record them
    assert "aux/goal_gain" in train.truth(train.envs[0], None)
