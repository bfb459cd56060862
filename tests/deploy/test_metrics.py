"""deploy.metrics: the catalogue, the in-memory fallback and what reaches Ray's metric objects."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from deploy import metrics as dm
from deploy.metrics import CATALOGUE, Metrics, MetricSpec, register

ROOT = Path(__file__).resolve().parents[2]


def test_catalogue_names_are_prefixed_valid_prometheus_names():
    required = {"frames", "decisions", "episodes", "coverage", "loss", "replay_size", "replay_inserts",
                "replay_samples", "weight_version_lag", "learner_steps"}
    assert required <= set(CATALOGUE)
    for spec in CATALOGUE.values():
        assert spec.full_name.startswith("slamuzero_")
        assert re.fullmatch(r"[a-zA-Z_:][a-zA-Z0-9_:]*", spec.full_name)
        assert spec.tag_keys[:2] == ("role", "actor")
        if spec.kind == "histogram":
            assert list(spec.boundaries) == sorted(spec.boundaries) and spec.boundaries[0] > 0


def test_in_memory_counters_sum_gauges_keep_last_and_tags_are_keyed():
    m = Metrics("rollout_worker", "rollout_worker_1", use_ray=False)
    m.inc("frames", 10)
    m.inc("frames", 5)
    m.inc("episodes")
    m.inc("episodes", 0)  # Ray rejects zero increments; the facade skips them
    m.set("coverage", 0.4)
    m.set("coverage", 0.7)
    m.set("loss", 1.5, term="map")
    m.set("loss", 0.25, term="pose")
    m.observe("episode_coverage", 0.9)
    assert m.snapshot() == {
        "frames": 15.0,
        "episodes": 1.0,
        "coverage": 0.7,
        "loss{term=map}": 1.5,
        "loss{term=pose}": 0.25,
        "episode_coverage": 0.9,
    }
    assert m.actor == "rollout_worker_1" and Metrics("learner").actor == "learner"


def test_misuse_is_rejected_with_the_metric_named():
    m = Metrics("learner", use_ray=False)
    with pytest.raises(KeyError, match="framez"):
        m.inc("framez")
    with pytest.raises(TypeError, match="slamuzero_coverage is a gauge"):
        m.inc("coverage")
    with pytest.raises(ValueError, match="takes tags"):
        m.set("loss", 1.0)  # the loss gauge needs its term
    with pytest.raises(ValueError, match="takes tags"):
        m.inc("frames", 1, worker="3")
    with pytest.raises(ValueError, match="cannot decrease"):
        m.inc("frames", -1)
    with pytest.raises(ValueError, match="role"):
        Metrics("")
    assert m.snapshot() == {}


def test_report_routes_by_kind_and_returns_what_it_skipped():
    m = Metrics("rollout_worker", "rollout_worker_0", use_ray=False)
    skipped = m.report({"frames": 100, "coverage": 0.5, "episode_coverage": 0.6, "loss": 2.0,
                        "not_a_metric": 3.0, "decisions": "many"})
    m.report({"frames": 20})
    assert sorted(skipped) == ["decisions", "loss", "not_a_metric"]
    assert m.snapshot() == {"frames": 120.0, "coverage": 0.5, "episode_coverage": 0.6}


class _FakeRayMetric:
    def __init__(self):
        self.calls = []

    def inc(self, value, tags):
        self.calls.append(("inc", value, tags))

    def set(self, value, tags):
        self.calls.append(("set", value, tags))

    def observe(self, value, tags):
        self.calls.append(("observe", value, tags))


def test_ray_backend_gets_every_record_with_role_and_actor_tags(monkeypatch):
    fakes: dict[str, _FakeRayMetric] = {}
    monkeypatch.setattr(dm, "_ray_metric", lambda spec: fakes.setdefault(spec.full_name, _FakeRayMetric()))
    m = Metrics("replay_shard", "replay_shard_2", use_ray=True)
    m.inc("replay_inserts", 4)
    m.inc("replay_inserts", 0)
    m.set("replay_size", 37)
    m.set("loss", 0.5, term="value")
    m.observe("search_seconds", 0.02)
    m.inc("replay_wait_seconds", 0.5, side="sample")
    base = {"role": "replay_shard", "actor": "replay_shard_2"}
    assert fakes["slamuzero_replay_inserts"].calls == [("inc", 4.0, base)]
    assert fakes["slamuzero_replay_size"].calls == [("set", 37.0, base)]
    assert fakes["slamuzero_loss"].calls == [("set", 0.5, {**base, "term": "value"})]
    assert fakes["slamuzero_search_seconds"].calls == [("observe", 0.02, base)]
    assert fakes["slamuzero_replay_wait_seconds"].calls == [("inc", 0.5, {**base, "side": "sample"})]


def test_without_ray_initialised_nothing_touches_ray(monkeypatch):
    def boom(spec):
        raise AssertionError("Ray metric created without Ray")

    monkeypatch.setattr(dm, "_ray_metric", boom)
    monkeypatch.setattr(dm, "_ray_ready", lambda: False)
    m = Metrics("driver")
    m.inc("frames", 3)
    m.set("weight_version_lag", 2)
    assert m.snapshot() == {"frames": 3.0, "weight_version_lag": 2.0}


def test_register_adds_once_and_refuses_a_conflicting_redefinition(monkeypatch):
    monkeypatch.setattr(dm, "CATALOGUE", dict(CATALOGUE))
    spec = MetricSpec("test_restarts", "counter", "Actor restarts.")
    assert register(spec) is spec and register(spec) is spec
    assert Metrics("driver", use_ray=False).inc("test_restarts") is None
    with pytest.raises(ValueError, match="already registered"):
        register(MetricSpec("test_restarts", "gauge", "Actor restarts."))
    with pytest.raises(ValueError, match="boundaries"):
        register(MetricSpec("test_hist", "histogram", "No bounds."))


# -- deploy/actor_metrics.py: stats dicts of the real components -> each actor's metrics ----------------
def _rollout_stats(**extra):
    out = {
        "worker_id": 3, "frames": 120, "decisions": 8, "frames_per_s": 60.0, "decisions_per_s": 4.0,
        "segments": 2, "weight_version": 5, "skipped_plans": 1, "map_sample": None, "seconds": 2.0,
        "episodes": [
            {"coverage": 0.5, "covered_m2": 20.0, "collisions": 2, "planner_failures": 1},
            {"coverage": 0.7, "covered_m2": 30.0, "collisions": 0, "planner_failures": 0},
        ],
    }
    return {**out, **extra}


def test_record_rollout_counts_episodes_times_and_lag():
    from deploy.actor_metrics import record_rollout

    m = Metrics("rollout_worker", "rollout_worker_3", use_ray=False)
    timings = {"env_s": 0.5, "plan_s": 0.2, "observe_s": 0.1, "inference_s": 0.3, "search_s": 0.4,
               "segment_s": 0.05, "insert_s": 0.05}
    record_rollout(m, _rollout_stats(timings=timings), envs=2, published_version=7)
    record_rollout(m, _rollout_stats(episodes=[], skipped_plans=3), envs=2, published_version=5)
    s = m.snapshot()
    assert s["frames"] == 240 and s["decisions"] == 16 and s["segments"] == 4 and s["episodes"] == 2
    assert s["coverage"] == pytest.approx(0.6) and s["covered_area_m2"] == 25.0
    assert s["collisions"] == 2 and s["planner_failures"] == 1 and s["skipped_plans"] == 3  # a total: +1, +2
    assert s["episode_coverage"] == 0.7 and s["frames_per_second"] == 60.0
    assert s["rollout_seconds{phase=env}"] == 0.5 and s["rollout_seconds{phase=total}"] == 4.0
    assert s["search_seconds"] == pytest.approx(0.1)  # 0.4 s over 8 decisions / 2 envs = 4 searches
    assert s["weight_version"] == 5 and s["weight_version_lag"] == 0  # second round: caught up


def test_record_rollout_of_a_real_rollout_worker_round():
    """The dict a real RolloutWorker.run() returns (tiny config, no Ray) records without leftovers."""
    from deploy.actor_metrics import record_rollout
    from deploy.builder import make_rollout_worker
    from deploy.config import load_train_config

    cfg = load_train_config(ROOT / "configs" / "smoke.yaml", ["world.max_steps=20", "actors.envs_per_worker=1"])
    worker = make_rollout_worker(cfg, 0, replay=None, variables=None)
    out = worker.run(6)
    m = Metrics("rollout_worker", "rollout_worker_0", use_ray=False)
    record_rollout(m, out, envs=len(worker.envs), published_version=0)
    s = m.snapshot()
    assert s["frames"] == out["frames"] > 0 and s["decisions"] == 6
    assert s["rollout_seconds{phase=total}"] == pytest.approx(out["seconds"])
    assert s["episodes"] == len(out["episodes"]) >= 1  # 20-step episodes end within 6 decisions
    for phase in ("env", "search", "inference"):  # present once the worker reports its timings
        if f"{phase}_s" in out.get("timings", {}):
            assert s[f"rollout_seconds{{phase={phase}}}"] == pytest.approx(out["timings"][f"{phase}_s"])


def test_record_learner_sets_losses_by_term_and_times_publishes():
    from deploy.actor_metrics import PublishTimer, record_learner

    timer = PublishTimer(lambda w: ("ref", w))
    assert timer({"w": 1}) == ("ref", {"w": 1})
    m = Metrics("learner", "learner", use_ray=False)
    stats = {"loss/total": 1.5, "loss/map": 0.25, "loss/pose_position": float("nan"), "lr": 3e-4,
             "grad_norm": 2.5, "learner_step": 40.0, "weight_version": 4.0, "learner_steps_per_s": 8.0,
             "data_wait_fraction": 0.125, "value/predicted": 0.3, "step": 40.0}
    record_learner(m, stats, 5, timer.take(), checkpoint_every=20)  # steps 36..40: one checkpoint (40)
    record_learner(m, {**stats, "learner_step": 45.0}, 5, timer.take(), checkpoint_every=20)  # 41..45: none
    s = m.snapshot()
    assert s["learner_steps"] == 10 and s["loss{term=total}"] == 1.5 and s["loss{term=map}"] == 0.25
    assert "loss{term=pose_position}" not in s  # NaN is not recorded
    assert s["learning_rate"] == 3e-4 and s["grad_norm"] == 2.5 and s["data_wait_fraction"] == 0.125
    assert s["weight_version"] == 4 and s["learner_steps_per_second"] == 8.0 and s["checkpoints"] == 1
    assert 0 <= s["publish_seconds"] < 1 and timer.take() == []


def test_slam_figures_become_gauges_by_figure():
    """Episodes' slam_*/dr_* figures are averaged (NaN and missing left out); the learner's slam/* metrics too."""
    from deploy.actor_metrics import record_learner, record_rollout

    m = Metrics("rollout_worker", "rollout_worker_0", use_ray=False)
    episodes = [{"coverage": 0.5, "slam_iou_explored": 0.8, "dr_iou_explored": 0.7, "slam_pose_err_m": 0.25},
                {"coverage": 0.7, "slam_iou_explored": 0.6, "dr_iou_explored": 0.9, "slam_pose_err_m": float("nan")}]
    record_rollout(m, _rollout_stats(episodes=episodes))
    s = m.snapshot()
    assert s["episode_slam{figure=slam_iou_explored}"] == pytest.approx(0.7)
    assert s["episode_slam{figure=dr_iou_explored}"] == pytest.approx(0.8)
    assert s["episode_slam{figure=slam_pose_err_m}"] == 0.25  # the NaN episode is left out
    assert "episode_slam{figure=dr_pose_err_m}" not in s
    learner = Metrics("learner", "learner", use_ray=False)
    record_learner(learner, {"slam/pose_err_m": 0.125, "slam/odometry_err_m": 0.25, "slam/x": float("nan")}, 1)
    s = learner.snapshot()
    assert s["learner_slam{figure=pose_err_m}"] == 0.125 and s["learner_slam{figure=odometry_err_m}"] == 0.25
    assert "learner_slam{figure=x}" not in s


def test_shard_reporter_turns_a_real_shards_totals_into_increases():
    import numpy as np

    from deploy.actor_metrics import ShardReporter
    from replay.config import ReplayConfig
    from replay.shard import ReplayShard
    from tests.replay.segments import SMALL, make_segment

    shard = ReplayShard(ReplayConfig(capacity=8, min_size_to_sample=1), 0, SMALL)
    m = Metrics("replay_shard", "replay_shard_0", use_ray=False)
    reporter = ShardReporter(m, shard.stats)
    shard.insert_many([make_segment(SMALL, seed=i) for i in range(3)])
    reporter.record()
    shard.insert_many([make_segment(SMALL, seed=9)])
    shard.sample(4)
    reporter.record()
    s = m.snapshot()
    assert s["replay_inserts"] == 4 and s["replay_samples"] == 4 and s["replay_size"] == 4
    assert s["replay_bytes"] == shard.stats()["bytes"] > 0 and s["replay_items"] > 0
    assert s["replay_wait_seconds{side=insert}"] >= 0 and s["replay_waits{side=sample}"] >= 0
    assert np.isfinite(s["replay_samples_per_insert"])
    reporter.start(every_s=0.05)
    reporter.stop()  # the thread ends promptly
