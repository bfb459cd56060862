"""Project metrics for the Ray dashboard / Prometheus, with a no-op fallback outside Ray.

One catalogue (:data:`CATALOGUE`) names every metric, its kind and its tags, so typos fail loudly and
docs/monitoring.md can list them. Components record through a :class:`Metrics` bound to their identity::

    m = Metrics("rollout_worker", "rollout_worker_3")      # role, actor (= the Ray actor name)
    while running:
        stats = worker.run(decisions)
        m.inc("frames", stats["frames"])                    # counter  -> slamuzero_frames
        m.set("coverage", stats["mean_coverage"])           # gauge    -> slamuzero_coverage
        m.observe("episode_coverage", stats["coverage"])    # histogram
        m.set("loss", 0.31, term="map")                     # extra tag declared in the catalogue
    m.snapshot()                                            # {"frames": 512.0, ...} for logs and tests

When Ray is not initialised (plain in-process runs, unit tests) the values only go to the in-memory
snapshot. Ray's metric objects are created lazily on first use once Ray is up and shared per process.
In Prometheus, Ray 2.60 exports gauge ``slamuzero_coverage`` as ``ray_slamuzero_coverage`` and counter
``slamuzero_frames`` as ``ray_slamuzero_frames_total`` (see docs/monitoring.md), provided the exporter
does not add a unit: :func:`exporter_env` says how a new local cluster keeps these names.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

PREFIX = "slamuzero_"
# Not "component"/"instance": Ray already exports a "Component" label and Prometheus sets "instance"
# to the scrape target, which would rename ours to "exported_instance".
BASE_TAGS = ("role", "actor")

Kind = Literal["counter", "gauge", "histogram"]


@dataclass(frozen=True)
class MetricSpec:
    """One metric: short name (without prefix), kind, description, extra tag keys, histogram bounds."""

    name: str
    kind: Kind
    description: str
    tags: tuple[str, ...] = ()
    boundaries: tuple[float, ...] = ()

    @property
    def full_name(self) -> str:
        return PREFIX + self.name

    @property
    def tag_keys(self) -> tuple[str, ...]:
        return BASE_TAGS + self.tags


_FRACTION_BOUNDS = tuple(round(0.1 * i, 1) for i in range(1, 10))
_SECONDS_BOUNDS = (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0)
# What a rollout worker's time goes to (RolloutWorker.run()'s "timings": env_s, plan_s, ...; "total" is the
# whole call): rate(ray_slamuzero_rollout_seconds_total[1m]) by phase is the share of its wall time.
ROLLOUT_PHASES = ("env", "plan", "observe", "inference", "search", "segment", "insert", "total")

CATALOGUE: dict[str, MetricSpec] = {
    s.name: s
    for s in [
        # rollout workers (role rollout_worker, actor rollout_worker_i): deploy/actor_metrics.record_rollout
        MetricSpec("frames", "counter", "Low-level environment steps taken."),
        MetricSpec("decisions", "counter", "Goal decisions (one search each)."),
        MetricSpec("episodes", "counter", "Episodes finished."),
        MetricSpec("collisions", "counter", "Robot collisions."),
        MetricSpec("planner_failures", "counter", "Goals the FMM planner could not reach."),
        MetricSpec("segments", "counter", "Segments pushed to the replay."),
        MetricSpec("skipped_plans", "counter", "Floor plans a worker skipped (failed to load or broke mid-episode)."),
        MetricSpec("coverage", "gauge", "Mean coverage ratio of the episodes finished in the last report."),
        MetricSpec("covered_area_m2", "gauge", "Mean covered area in square metres, last report."),
        MetricSpec("episode_coverage", "histogram", "Final coverage per episode.", (), _FRACTION_BOUNDS),
        MetricSpec("frames_per_second", "gauge", "Environment frames per second, last report."),
        MetricSpec("decisions_per_second", "gauge", "Decisions per second, last report."),
        MetricSpec("search_seconds", "histogram", "Mean wall time of one batched search in a worker round.",
                   (), _SECONDS_BOUNDS),
        MetricSpec("rollout_seconds", "counter",
                   f"Worker wall time by phase ({', '.join(ROLLOUT_PHASES)}); rate() is the share of time.",
                   ("phase",)),
        MetricSpec("episode_slam", "gauge",
                   "SLAM figures of the episodes finished in the last report, by figure: slam_* the network's map "
                   "and belief, dr_* dead reckoning (iou_obstacle, iou_explored, accuracy_m2, pose_err_m, "
                   "pose_err_deg).", ("figure",)),
        MetricSpec("weight_version", "gauge", "Weight version in use (workers) or published (learner)."),
        MetricSpec("weight_version_lag", "gauge", "Published version minus the version a worker uses."),
        # learner (role learner, actor learner): deploy/actor_metrics.record_learner
        MetricSpec("learner_steps", "counter", "Learner training steps."),
        MetricSpec("learner_steps_per_second", "gauge", "Learner steps per second, last report."),
        MetricSpec("loss", "gauge", "Loss by term (total, reward, value, policy, map, pose_*, l2).", ("term",)),
        MetricSpec("data_wait_fraction", "gauge", "Fraction of learner time spent waiting for batches."),
        MetricSpec("grad_norm", "gauge", "Global gradient norm before clipping, mean of the last round."),
        MetricSpec("learning_rate", "gauge", "Learning rate of the last step."),
        MetricSpec("publish_seconds", "histogram", "Time to publish one weight version (ray.put).",
                   (), _SECONDS_BOUNDS),
        MetricSpec("checkpoints", "counter", "Checkpoints written."),
        MetricSpec("learner_slam", "gauge",
                   "The learner's SLAM figures of the last round, by figure (the slam/* metrics without the prefix: "
                   "pose_err_m, odometry_err_m, true_iou_explored, correction_rmse_m, ...).", ("figure",)),
        # the evaluator (role evaluator, actor evaluator; deploy/ray_actors.py registers the same two specs)
        MetricSpec("eval_coverage", "gauge", "Held-out coverage of the newest weights (evaluator)."),
        MetricSpec("eval_auc", "gauge", "Held-out coverage AUC of the newest weights (evaluator)."),
        MetricSpec("eval_slam", "gauge", "Held-out SLAM figures of the newest weights (evaluator), by figure as "
                   "episode_slam.", ("figure",)),
        # replay shards (role replay_shard, actor replay_shard_j): deploy/actor_metrics.ShardReporter
        MetricSpec("replay_size", "gauge", "Segments held by a replay shard."),
        MetricSpec("replay_items", "gauge", "Sampleable items (segment, step) held by a replay shard."),
        MetricSpec("replay_bytes", "gauge", "Bytes of segment data held by a replay shard."),
        MetricSpec("replay_inserts", "counter", "Segments inserted (rate() gives the insert rate)."),
        MetricSpec("replay_samples", "counter", "Items sampled (rate() gives the sample rate)."),
        MetricSpec("replay_evictions", "counter", "Segments evicted to stay within capacity."),
        MetricSpec("replay_samples_per_insert", "gauge", "Observed samples per insert (rate limiter)."),
        MetricSpec("replay_wait_seconds", "counter", "Time inserts or samples waited on the rate limiter.",
                   ("side",)),
        MetricSpec("replay_waits", "counter", "Insert or sample calls that had to wait on the rate limiter.",
                   ("side",)),
    ]
}


def register(spec: MetricSpec) -> MetricSpec:
    """Adds a metric to the catalogue (for a component that needs one not listed). Names are unique."""
    old = CATALOGUE.get(spec.name)
    if old is not None and old != spec:
        raise ValueError(f"metric {spec.name!r} is already registered as {old}")
    if spec.kind == "histogram" and not spec.boundaries:
        raise ValueError(f"histogram {spec.name!r} needs boundaries")
    CATALOGUE[spec.name] = spec
    return spec


# -- exporter names --------------------------------------------------------------------------------
# Ray 2.60 creates every OpenTelemetry instrument with unit "1" and serves them through
# opentelemetry-exporter-prometheus in each node's agent. From 0.46b0 that exporter maps "1" to no suffix;
# up to 0.45b0 it hands the unit to prometheus_client, which appends it: ray_slamuzero_frames_1_total, and
# Ray's own ray_node_cpu_utilization_1. Ray's other export path (OpenCensus, RAY_enable_open_telemetry=0)
# names metrics without units; with RAY_EXPORT_COUNTER_AS_GAUGE=0 it skips the legacy gauge copy of each
# counter, so its names are the same as the new exporter's.
OPENCENSUS_ENV = {"RAY_enable_open_telemetry": "0", "RAY_EXPORT_COUNTER_AS_GAUGE": "0"}


def exporter_appends_unit() -> bool:
    """True when the installed OpenTelemetry Prometheus exporter would put Ray's unit "1" into names."""
    try:
        import opentelemetry.exporter.prometheus  # noqa: F401
    except ImportError:  # not installed: Ray cannot use the OpenTelemetry path at all
        return False
    try:
        from opentelemetry.exporter.prometheus._mapping import map_unit
    except ImportError:  # before 0.46b0 there is no unit mapping: the unit goes into the name as it is
        return True
    return map_unit("1") != ""


def exporter_env() -> dict[str, str]:
    """Environment a new local cluster needs so its endpoint serves the catalogue's names.

    Empty with a current exporter; with an old one, Ray's OpenCensus path. Variables the user set win.
    ``deploy.ray_init.connect`` applies it before ``ray.init`` (Ray's processes inherit the environment);
    nodes started with ``ray start`` need it in their own environment (the images install the lock).
    """
    if not exporter_appends_unit():
        return {}
    return {k: v for k, v in OPENCENSUS_ENV.items() if k not in os.environ}


# Ray metric objects per full name, shared by every Metrics in this process: Ray keeps one
# registry per process and the tags tell the instances apart.
_ray_metrics: dict[str, object] = {}
_lock = threading.Lock()


def _ray_ready() -> bool:
    try:
        import ray
    except ImportError:  # pragma: no cover - ray is a dependency, but keep the fallback honest
        return False
    return ray.is_initialized()


def _ray_metric(spec: MetricSpec) -> object:
    with _lock:
        metric = _ray_metrics.get(spec.full_name)
        if metric is None:
            from ray.util import metrics as rm

            if spec.kind == "counter":
                metric = rm.Counter(spec.full_name, spec.description, tag_keys=spec.tag_keys)
            elif spec.kind == "gauge":
                metric = rm.Gauge(spec.full_name, spec.description, tag_keys=spec.tag_keys)
            else:
                metric = rm.Histogram(
                    spec.full_name, spec.description, boundaries=list(spec.boundaries), tag_keys=spec.tag_keys
                )
            _ray_metrics[spec.full_name] = metric
        return metric


class Metrics:
    """Records catalogue metrics for one component instance; Ray-backed when Ray is up, else in memory."""

    def __init__(self, role: str, actor: str | None = None, *, use_ray: bool | None = None) -> None:
        """``role``: rollout_worker, replay_shard, learner, driver; ``actor``: the Ray actor name (default
        ``role``). ``use_ray=None`` follows ``ray.is_initialized()`` at each call; False: memory only."""
        if not role:
            raise ValueError("Metrics needs a role (rollout_worker, replay_shard, learner, ...)")
        self.role = role
        self.actor = actor or role
        self._use_ray = use_ray
        self._values: dict[str, float] = {}

    def inc(self, name: str, value: float = 1.0, **tags: str) -> None:
        """Adds ``value`` (>= 0) to a counter; zero is a no-op (Ray rejects it)."""
        spec = self._spec(name, "counter", tags)
        if value < 0:
            raise ValueError(f"counter {spec.full_name} cannot decrease (got {value})")
        key = self._key(name, tags)
        self._values[key] = self._values.get(key, 0.0) + float(value)
        if value > 0 and self._ray():
            _ray_metric(spec).inc(float(value), tags=self._tags(tags))

    def set(self, name: str, value: float, **tags: str) -> None:
        """Sets a gauge."""
        spec = self._spec(name, "gauge", tags)
        self._values[self._key(name, tags)] = float(value)
        if self._ray():
            _ray_metric(spec).set(float(value), tags=self._tags(tags))

    def observe(self, name: str, value: float, **tags: str) -> None:
        """Records one histogram observation (the snapshot keeps the last one)."""
        spec = self._spec(name, "histogram", tags)
        self._values[self._key(name, tags)] = float(value)
        if self._ray():
            _ray_metric(spec).observe(float(value), tags=self._tags(tags))

    def report(self, values: Mapping[str, float]) -> list[str]:
        """Records a stats dict by catalogue kind (counter += , gauge =, histogram observe).

        Keys that are not tag-free catalogue metrics are skipped and returned, so a caller can pass a
        worker's whole stats dict and log what did not map.
        """
        skipped = []
        for name, value in values.items():
            spec = CATALOGUE.get(name)
            if spec is None or spec.tags or not isinstance(value, (int, float)):
                skipped.append(name)
            elif spec.kind == "counter":
                self.inc(name, value)
            elif spec.kind == "gauge":
                self.set(name, value)
            else:
                self.observe(name, value)
        return skipped

    def snapshot(self) -> dict[str, float]:
        """Counter totals, last gauge and histogram values; keys are ``name`` or ``name{tag=value}``."""
        return dict(self._values)

    # -- helpers ---------------------------------------------------------------------------------
    def _spec(self, name: str, kind: Kind, tags: dict[str, str]) -> MetricSpec:
        spec = CATALOGUE.get(name)
        if spec is None:
            raise KeyError(f"unknown metric {name!r}; known: {', '.join(sorted(CATALOGUE))}")
        if spec.kind != kind:
            raise TypeError(f"metric {spec.full_name} is a {spec.kind}, not a {kind}")
        if set(tags) != set(spec.tags):
            raise ValueError(f"metric {spec.full_name} takes tags {list(spec.tags)}, got {sorted(tags)}")
        return spec

    def _ray(self) -> bool:
        return _ray_ready() if self._use_ray is None else self._use_ray

    def _tags(self, extra: dict[str, str]) -> dict[str, str]:
        return {"role": self.role, "actor": self.actor, **{k: str(v) for k, v in extra.items()}}

    @staticmethod
    def _key(name: str, tags: dict[str, str]) -> str:
        if not tags:
            return name
        return name + "{" + ",".join(f"{k}={tags[k]}" for k in sorted(tags)) + "}"


__all__ = ["CATALOGUE", "PREFIX", "ROLLOUT_PHASES", "MetricSpec", "Metrics", "exporter_env", "register"]
