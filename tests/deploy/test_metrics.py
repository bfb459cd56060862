"""deploy.metrics: the catalogue, the in-memory fallback and what reaches Ray's metric objects."""

from __future__ import annotations

import re

import pytest

from deploy import metrics as dm
from deploy.metrics import CATALOGUE, Metrics, MetricSpec, register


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
    base = {"role": "replay_shard", "actor": "replay_shard_2"}
    assert fakes["slamuzero_replay_inserts"].calls == [("inc", 4.0, base)]
    assert fakes["slamuzero_replay_size"].calls == [("set", 37.0, base)]
    assert fakes["slamuzero_loss"].calls == [("set", 0.5, {**base, "term": "value"})]
    assert fakes["slamuzero_search_seconds"].calls == [("observe", 0.02, base)]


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
