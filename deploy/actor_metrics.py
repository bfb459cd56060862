"""Each actor's own metrics: small functions from a component's stats dict to its ``Metrics``.

The Ray actors (deploy/ray_actors.py, deploy/ray_replay.py) call them in their own process, so every series
carries the actor's name (``actor="rollout_worker_3"``) and the dashboard can show each one::

    m = Metrics("rollout_worker", "rollout_worker_3")
    out = worker.run(decisions)                              # RolloutWorker.run()'s dict
    record_rollout(m, out, envs=len(worker.envs), published_version=learner_version)

    m = Metrics("learner", "learner")
    record_learner(m, learner_worker.train(steps), steps, timer.take(), checkpoint_every=500)

    reporter = ShardReporter(Metrics("replay_shard", "replay_shard_0"), shard.stats)
    reporter.start(every_s=2.0)                              # a daemon thread; cumulative stats -> deltas

The functions are plain (no Ray): without Ray the values only reach ``Metrics.snapshot()``, which is what
the unit tests read. Names, kinds and tags are the catalogue's (deploy/metrics.py).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from .metrics import ROLLOUT_PHASES, Metrics

log = logging.getLogger(__name__)


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def record_rollout(
    m: Metrics, stats: Mapping[str, Any], envs: int = 1, published_version: int | None = None
) -> None:
    """One ``RolloutWorker.run()`` result: counts, finished episodes, throughput, phase times, weights.

    ``envs``: environments per worker (one batched search covers all of them, so searches per round =
    decisions / envs). ``published_version``: the learner's newest version, for the lag gauge.
    """
    for key in ("frames", "decisions", "segments"):
        m.inc(key, float(stats.get(key, 0)))
    episodes = list(stats.get("episodes") or [])
    m.inc("episodes", len(episodes))
    if episodes:
        cov = [float(e["coverage"]) for e in episodes]
        for c in cov:
            m.observe("episode_coverage", c)
        m.set("coverage", sum(cov) / len(cov))
        m.set("covered_area_m2", sum(float(e.get("covered_m2", 0.0)) for e in episodes) / len(episodes))
        m.inc("collisions", sum(int(e.get("collisions", 0)) for e in episodes))
        m.inc("planner_failures", sum(int(e.get("planner_failures", 0)) for e in episodes))
        record_slam_figures(m, "episode_slam", episodes)
    for key, name in (("frames_per_s", "frames_per_second"), ("decisions_per_s", "decisions_per_second")):
        if _finite(stats.get(key)):
            m.set(name, float(stats[key]))
    timings = dict(stats.get("timings") or {})
    if _finite(stats.get("seconds")):
        timings.setdefault("total_s", stats["seconds"])
    for phase in ROLLOUT_PHASES:
        value = timings.get(f"{phase}_s")
        if _finite(value) and value > 0:
            m.inc("rollout_seconds", float(value), phase=phase)
    searches = float(stats.get("decisions", 0)) / max(envs, 1)
    if _finite(timings.get("search_s")) and searches >= 1:
        m.observe("search_seconds", float(timings["search_s"]) / searches)
    version = stats.get("weight_version")
    if _finite(version):
        m.set("weight_version", float(version))
        if published_version is not None:
            m.set("weight_version_lag", float(max(0, published_version - version)))
    skipped = stats.get("skipped_plans")
    if _finite(skipped):  # cumulative in the worker: record the increase
        last = m.snapshot().get("skipped_plans", 0.0)
        m.inc("skipped_plans", max(0.0, float(skipped) - last))


def record_slam_figures(m: Metrics, name: str, rows: list[Mapping[str, Any]]) -> None:
    """The mean of each ``slam_*`` / ``dr_*`` figure over ``rows`` (episodes or one evaluation) as gauge ``name``
    tagged ``figure``; figures no row has (map mode without odometry, PPO) are left out."""
    keys = sorted({k for r in rows for k in r if k.startswith(("slam_", "dr_"))})
    for key in keys:
        vals = [float(r[key]) for r in rows if _finite(r.get(key))]
        if vals:
            m.set(name, sum(vals) / len(vals), figure=key)


def record_learner(
    m: Metrics, stats: Mapping[str, Any], steps: int, publish_seconds: list[float] = (), checkpoint_every: int = 0
) -> None:
    """One ``LearnerWorker.train()`` result: steps, losses by term, data wait, gradient norm, lr, publishes.

    ``checkpoint_every``: the worker's C; the periodic checkpoints this round wrote are counted from the steps.
    """
    m.inc("learner_steps", float(steps))
    step = stats.get("learner_step")
    if checkpoint_every > 0 and _finite(step):
        m.inc("checkpoints", int(step) // checkpoint_every - (int(step) - steps) // checkpoint_every)
    for key, value in stats.items():
        if key.startswith("loss/") and _finite(value):
            m.set("loss", float(value), term=key[5:])
        elif key.startswith("slam/") and _finite(value):
            m.set("learner_slam", float(value), figure=key[5:])
    for key, name in (
        ("learner_steps_per_s", "learner_steps_per_second"),
        ("data_wait_fraction", "data_wait_fraction"),
        ("grad_norm", "grad_norm"),
        ("lr", "learning_rate"),
        ("weight_version", "weight_version"),
    ):
        if _finite(stats.get(key)):
            m.set(name, float(stats[key]))
    for s in publish_seconds:
        m.observe("publish_seconds", float(s))


class PublishTimer:
    """Wraps the learner's publish function (``ray.put``) and keeps how long each call took."""

    def __init__(self, publish: Callable[[Any], Any]) -> None:
        self.publish = publish
        self._seconds: list[float] = []
        self._lock = threading.Lock()

    def __call__(self, weights: Any) -> Any:
        t0 = time.perf_counter()
        out = self.publish(weights)
        with self._lock:
            self._seconds.append(time.perf_counter() - t0)
        return out

    def take(self) -> list[float]:
        """The durations since the last call (and forgets them)."""
        with self._lock:
            out, self._seconds = self._seconds, []
        return out


# ReplayShard.stats() counters (cumulative) -> catalogue counters, and its gauges.
_SHARD_COUNTERS = {"inserts": "replay_inserts", "samples": "replay_samples", "evictions": "replay_evictions"}
_SHARD_GAUGES = {"size": "replay_size", "items": "replay_items", "bytes": "replay_bytes"}


class ShardReporter:
    """Records a replay shard's ``stats()`` every few seconds from a daemon thread in the shard's process.

    Counters in ``stats()`` are totals since the shard started; the reporter records their increase. A
    reporter never raises into the shard: a failed round is logged and the next one tries again.
    """

    def __init__(self, m: Metrics, stats: Callable[[], Mapping[str, Any]]) -> None:
        self.m, self.stats = m, stats
        self._last: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _delta(self, key: str, value: float) -> float:
        d = value - self._last.get(key, 0.0)
        self._last[key] = value
        return max(d, 0.0)  # a restarted shard's totals start again from what it reloaded

    def record(self) -> None:
        s = self.stats()
        m = self.m
        for key, name in _SHARD_COUNTERS.items():
            if _finite(s.get(key)):
                m.inc(name, self._delta(key, float(s[key])))
        for side in ("insert", "sample"):
            if _finite(s.get(f"{side}_wait_s")):
                m.inc("replay_wait_seconds", self._delta(f"{side}_wait_s", float(s[f"{side}_wait_s"])), side=side)
            if _finite(s.get(f"{side}_waits")):
                m.inc("replay_waits", self._delta(f"{side}_waits", float(s[f"{side}_waits"])), side=side)
        for key, name in _SHARD_GAUGES.items():
            if _finite(s.get(key)):
                m.set(name, float(s[key]))
        inserts, samples = s.get("limiter_inserts"), s.get("limiter_samples")
        if _finite(inserts) and _finite(samples) and inserts > 0:
            m.set("replay_samples_per_insert", float(samples) / float(inserts))

    def start(self, every_s: float = 2.0) -> ShardReporter:
        def loop() -> None:
            while True:
                try:
                    self.record()
                except Exception as exc:  # metrics must never take the shard down
                    log.warning("replay shard metrics: %s", exc)
                if self._stop.wait(every_s):
                    return

        self._thread = threading.Thread(target=loop, name="shard-metrics", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)


def actor_name(default: str) -> str:
    """This actor's Ray name (``default`` outside an actor or for an unnamed one)."""
    try:
        import ray

        if ray.is_initialized():
            return ray.get_runtime_context().get_actor_name() or default
    except Exception:  # not in an actor, or an older Ray without the accessor
        pass
    return default


__all__ = ["PublishTimer", "ShardReporter", "actor_name", "record_learner", "record_rollout"]
