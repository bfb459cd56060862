"""The Ray system: named actors for the learner, the rollout workers and the replay shards.

    system = RaySystem(cfg, run_dir)       # after deploy.ray_init.connect()
    run_training(system, cfg)              # deploy/driver.py drives it

Actors (namespace of the connection; see docs/monitoring.md): ``learner`` (threaded, so workers can
pull weights while it trains), ``rollout_worker_i``, ``replay_shard_j`` and, with Reanalyse,
``reanalyse_i`` (deploy/ray_reanalyse.py), each with the resources of its config section and
``max_restarts``. Every actor builds its component from the config dict
in its constructor, so a restarted actor comes back by itself: a worker reconnects to the shards and
the learner by name and picks up the current weights; a restarted learner reloads the newest
checkpoint. Weights travel as one ``ray.put`` per version: ``learner.get_variables()`` returns
``(version, ObjectRef)`` and a worker fetches the object only when the version changed.

Deaths and restarts (``python -m benchmarks.chaos`` kills each kind once a minute): a worker whose
learner is away (restarting, or its weight object lost with the old learner process) keeps acting with
the weights it has and asks again with backoff; replay calls wait out a restarting shard
(deploy/ray_replay.py) and a Redis outage (replay/redis_storage.py); the driver resubmits the work of
a dead worker or learner until its ``max_restarts`` are used up, and stops the run when an actor's own
code raised (a RayTaskError), whatever its cause.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import ray

from .actor_metrics import PublishTimer, record_learner, record_rollout, record_slam_figures
from .builder import EvalSchedule, Event, make_evaluator, make_learner_worker, make_rollout_worker, replay_summary
from .config import TrainConfig, config_from_dict
from .metrics import Metrics

log = logging.getLogger(__name__)

LEARNER_NAME = "learner"
WORKER_NAME = "rollout_worker_{}"
EVALUATOR_NAME = "evaluator"

FIRST_WEIGHTS_WAIT_S = 300.0  # a new worker waits this long for its first weights (a learner restarting)
ASK_TIMEOUT_S = 5.0  # a learner that does not answer get_variables within this is treated as away
FETCH_TIMEOUT_S = 60.0  # fetching one weight object
MAX_ASK_BACKOFF_S = 10.0


def _learner_away(exc: BaseException) -> bool:
    """The learner is dead, restarting or slow, or its weight object died with it (not: its code raised)."""
    away = (ray.exceptions.RayActorError, ray.exceptions.ObjectLostError, ray.exceptions.GetTimeoutError)
    return isinstance(exc, away) and not isinstance(exc, ray.exceptions.RayTaskError)


class RayVariableSource:
    """The learner's weights as seen from a worker: fetched by ObjectRef only when the version changes.

    While the learner is away the worker acts with the weights it has and asks again after a backoff
    (0.5 s doubling to 10 s); only a worker without any weights yet waits (up to ``first_wait_s``).
    """

    def __init__(
        self,
        learner: Any,
        first_wait_s: float = FIRST_WEIGHTS_WAIT_S,
        get: Callable[..., Any] = ray.get,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.learner = learner
        self.first_wait_s = first_wait_s
        self._get, self._clock, self._sleep = get, clock, sleep
        self._version: int | None = None
        self._weights: Any = None
        self._ask_at, self._delay = 0.0, 0.5
        self.learner_away = 0  # asks that found the learner away

    def _fetch(self) -> None:
        version, ref = self._get(self.learner.get_variables.remote(), timeout=ASK_TIMEOUT_S)
        if version != self._version:
            self._weights = self._get(ref, timeout=FETCH_TIMEOUT_S) if isinstance(ref, ray.ObjectRef) else ref
            self._version = version

    def _away(self, exc: BaseException) -> None:
        self.learner_away += 1
        self._ask_at = self._clock() + self._delay
        log.warning("learner unavailable (%s); acting with weight version %s, asking again in %.1f s",
                    type(exc).__name__, self._version, self._delay)
        self._delay = min(2 * self._delay, MAX_ASK_BACKOFF_S)

    def get_variables(self) -> tuple[int, Any]:
        deadline = self._clock() + self.first_wait_s
        while True:
            if self._version is not None and self._clock() < self._ask_at:
                return self._version, self._weights  # the learner was away a moment ago
            try:
                self._fetch()
                self._delay = 0.5
                return self._version, self._weights
            except Exception as exc:
                if not _learner_away(exc):
                    raise
                self._away(exc)
                if self._version is not None:
                    return self._version, self._weights
                if self._clock() >= deadline:
                    raise
                self._sleep(max(0.0, self._ask_at - self._clock()))

    def published_version(self) -> int | None:
        """The learner's newest version, for the lag metric (None while the learner is unreachable)."""
        try:
            return int(ray.get(self.learner.get_variables.remote(), timeout=5)[0])
        except ray.exceptions.RayError:  # restarting or gone: the worker's own calls will say so
            return None


def _was_restarted() -> bool:
    import warnings

    with warnings.catch_warnings():  # Ray's property reads a deprecated actor_id accessor internally
        warnings.simplefilter("ignore")
        return bool(ray.get_runtime_context().was_current_actor_reconstructed)


def _client(cfg: TrainConfig, client_id: int) -> Any:
    from .ray_replay import get_shard_actors, make_ray_client

    return make_ray_client(cfg.replay, get_shard_actors(cfg.replay), cfg.layout(), client_id=client_id)


class LearnerActor:
    """LearnerWorker inside Ray; publishes with ``ray.put`` and restores itself after a restart."""

    def __init__(self, cfg_dict: dict[str, Any], run_dir: str, resume: bool) -> None:
        logging.basicConfig(level=logging.INFO)
        cfg = config_from_dict(cfg_dict)
        self.publish, self.metrics = PublishTimer(ray.put), Metrics("learner", LEARNER_NAME)
        reanalyse = None
        if cfg.reanalyse.enabled:  # the named reanalyse_i actors (deploy/ray_reanalyse.py), found on first use
            from .ray_reanalyse import RayReanalysePool

            reanalyse = RayReanalysePool(cfg.reanalyse.num_actors, cfg.reanalyse.prefetch)
        self.worker = make_learner_worker(cfg, run_dir, _client(cfg, client_id=10_000), publish=self.publish,
                                          reanalyse=reanalyse)
        self.restored = None
        restarted = _was_restarted()
        if resume or restarted:
            path = self.worker.restore_latest()
            self.restored = str(path) if path else None

    def train(self, num_steps: int) -> dict[str, float]:
        m = self.worker.train(num_steps)
        m["learner_steps"] = num_steps
        record_learner(self.metrics, m, num_steps, self.publish.take(), self.worker.cfg.checkpoint_every)
        return m

    def get_variables(self) -> tuple[int, Any]:
        return self.worker.get_variables()

    def state(self) -> dict[str, Any]:
        return {
            "learner_step": self.worker.step_count,
            "version": self.worker.version,
            "extra": dict(self.worker.extra),
            "restored": self.restored,
            "restored_replay": replay_summary(self.worker.restored_replay),
            "pid": os.getpid(),
        }

    def save(self, extra: dict[str, Any] | None = None) -> str:
        return self.worker.save(extra)

    def close(self, extra: dict[str, Any] | None = None) -> str:
        path = self.worker.save(extra)
        self.worker.close(save=False)
        return path


class RolloutWorkerActor:
    """RolloutWorker inside Ray; on (re)start it finds the shards and the learner by name."""

    def __init__(self, cfg_dict: dict[str, Any], worker_id: int) -> None:
        logging.basicConfig(level=logging.INFO)
        cfg = config_from_dict(cfg_dict)
        self.source, self.metrics = RayVariableSource(ray.get_actor(LEARNER_NAME)), Metrics(
            "rollout_worker", WORKER_NAME.format(worker_id))
        self.restarted = _was_restarted()
        # A restarted worker must not replay its predecessor's episodes (same seeds, same episode ids)
        incarnation = int.from_bytes(os.urandom(3), "little") % 999_999 + 1 if self.restarted else 0
        self.worker = make_rollout_worker(cfg, worker_id, _client(cfg, worker_id), self.source,
                                          incarnation=incarnation)

    def run(self, num_decisions: int) -> dict[str, Any]:
        out = self.worker.run(num_decisions)
        out["restarted"] = self.restarted
        record_rollout(self.metrics, out, len(self.worker.envs), self.source.published_version())
        return out

    def info(self) -> dict[str, Any]:
        return {
            "pid": os.getpid(),
            "version": self.worker.version,
            "restarted": self.restarted,
            "frames": self.worker.frames,
        }


class EvaluatorActor:
    """Evaluator inside Ray: greedy held-out episodes of the learner's newest weights, recorded as its own
    metrics (``eval_coverage``, ``eval_auc``) and returned to the driver for the run log."""

    def __init__(self, cfg_dict: dict[str, Any]) -> None:
        logging.basicConfig(level=logging.INFO)
        import torch

        from .metrics import Metrics, MetricSpec, register

        cfg = config_from_dict(cfg_dict)
        torch.set_num_threads(cfg.actors.torch_threads)
        self.evaluator = make_evaluator(cfg, RayVariableSource(ray.get_actor(LEARNER_NAME)))
        for name, doc in (("eval_coverage", "Held-out coverage of the newest weights (evaluator)."),
                          ("eval_auc", "Held-out coverage AUC of the newest weights (evaluator).")):
            register(MetricSpec(name, "gauge", doc))
        self.metrics = Metrics("evaluator", EVALUATOR_NAME)

    def ready(self) -> bool:
        return True

    def evaluate(self, learner_step: int) -> dict[str, Any]:
        out = {**self.evaluator.evaluate(), "learner_step": learner_step}
        self.metrics.set("eval_coverage", out["coverage"])
        self.metrics.set("eval_auc", out["auc"])
        record_slam_figures(self.metrics, "eval_slam", [out])
        return out

    def probe(self, learner_step: int) -> dict[str, Any]:
        """The value probe (run.probe_every_steps): rho and regrets of the newest weights' reward, Q and prior."""
        return {**self.evaluator.probe(), "learner_step": learner_step}


class RaySystem:
    """Drives the actors: one ``run`` call in flight per worker, one ``train`` call for the learner."""

    worker_actor: type = RolloutWorkerActor  # the class behind rollout_worker_i (a subclass may record more)

    def __init__(self, cfg: TrainConfig, run_dir: str | Path) -> None:
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.learner: Any = None
        self.workers: list[Any] = []
        self.shards: list[Any] = []
        self._inflight: dict[Any, tuple[str, int]] = {}
        self._dead: set[int] = set()
        self._deaths: dict[int, int] = {}
        self._learner_deaths = 0
        self._learner_retry_at = 0.0  # after a failed train call: resubmit no earlier than this
        self._retry: list[tuple[float, int]] = []  # (when, worker) resubmissions after a transient error
        self.evaluator: Any = None
        self.reanalysers: list[Any] = []

    def start(self, resume: bool = False) -> dict[str, Any]:
        try:
            return self._start(resume)
        except Exception:
            self.abort()  # no half-built run left behind (names would clash on the next start)
            raise

    def _start(self, resume: bool) -> dict[str, Any]:
        from .ray_replay import make_ray_client, make_shard_actors

        cfg, d = self.cfg, self.cfg.to_dict()
        self.shards = make_shard_actors(cfg.replay, cfg.layout())
        self.client = make_ray_client(cfg.replay, self.shards, cfg.layout(), client_id=99_999)
        lc = cfg.run.learner
        self.learner = (
            ray.remote(
                num_cpus=lc.num_cpus,
                num_gpus=lc.num_gpus,
                resources=lc.resources or None,
                max_restarts=lc.max_restarts,
                max_concurrency=4,
            )(LearnerActor)
            .options(name=LEARNER_NAME)
            .remote(d, str(self.run_dir.resolve()), resume)
        )
        state = ray.get(self.learner.state.remote())  # constructor errors surface here
        if cfg.reanalyse.enabled:
            from .ray_reanalyse import make_reanalyse_actors

            self.reanalysers = make_reanalyse_actors(cfg)
        ac = cfg.actors
        cls = ray.remote(
            num_cpus=ac.num_cpus,
            num_gpus=ac.num_gpus,
            resources=ac.resources or None,
            max_restarts=ac.max_restarts,
            max_task_retries=0,
        )(self.worker_actor)
        self.workers = [cls.options(name=WORKER_NAME.format(i)).remote(d, i) for i in range(ac.num_workers)]
        ray.get([w.info.remote() for w in self.workers])  # constructor errors (bad plans source, ...) here
        for i in range(ac.num_workers):
            self._submit_worker(i)
        self.schedule = EvalSchedule(cfg.run.eval_every_steps, state["learner_step"])
        self.probe_schedule = EvalSchedule(cfg.run.probe_every_steps, state["learner_step"])
        if cfg.run.eval_every_steps or cfg.run.probe_every_steps:
            self.evaluator = (
                ray.remote(num_cpus=cfg.run.eval_num_cpus, max_restarts=1)(EvaluatorActor)
                .options(name=EVALUATOR_NAME)
                .remote(d)
            )
            ray.get(self.evaluator.ready.remote())  # constructor errors (a bad eval_plans source) surface here
        return {**state["extra"], "learner_step": state["learner_step"], "restored_replay": state["restored_replay"]}

    def _submit_worker(self, i: int) -> None:
        ref = self.workers[i].run.remote(self.cfg.actors.decisions_per_call)
        self._inflight[ref] = ("worker", i)

    def _learner_busy(self) -> bool:
        return any(kind == "learner" for kind, _ in self._inflight.values())

    def _replay_ready(self) -> bool:
        return self.client.stats()["size"] >= self.cfg.replay.min_size_to_sample

    def poll(self, timeout_s: float = 0.5) -> list[Event]:
        now = time.monotonic()
        for when, i in [r for r in self._retry if r[0] <= now]:
            self._retry.remove((when, i))
            self._submit_worker(i)
        if not self._learner_busy() and now >= self._learner_retry_at and self._replay_ready():
            ref = self.learner.train.remote(self.cfg.run.learner_steps_per_call)
            self._inflight[ref] = ("learner", 0)
        if not self._inflight:
            time.sleep(timeout_s)
            return []
        ready, _ = ray.wait(list(self._inflight), num_returns=1, timeout=timeout_s)
        events = []
        for ref in ready:
            kind, i = self._inflight.pop(ref)
            try:
                data = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:
                # The actor is alive and its own code raised: fatal for training (this also covers a replay
                # or learner outage that outlasted the waits inside the actor, RayTaskError(RayActorError)).
                if kind not in ("eval", "probe"):
                    raise
                events.append(self._actor_died(kind, i, exc))
                continue
            except ray.exceptions.RayActorError as exc:  # the actor died or is restarting
                events.append(self._actor_died(kind, i, exc))
                continue
            events.append(Event(kind, data))
            if kind == "worker":
                self._submit_worker(i)
            elif kind == "learner":
                step = int(data["learner_step"])
                for what, schedule in (("eval", self.schedule), ("probe", self.probe_schedule)):
                    busy = any(k == what for k, _ in self._inflight.values())
                    if self.evaluator is not None and schedule.due(step) and not busy:
                        call = self.evaluator.evaluate if what == "eval" else self.evaluator.probe
                        self._inflight[call.remote(step)] = (what, 0)
        return events

    def _actor_died(self, kind: str, i: int, exc: Exception) -> Event:
        if kind in ("eval", "probe"):  # evaluations are off the training path: a lost one is logged, not fatal
            log.error("evaluator actor failed: %s", exc)
            return Event("error", {"actor": EVALUATOR_NAME, "error": str(exc)})
        transient = isinstance(exc, ray.exceptions.ActorUnavailableError)
        if kind == "learner":
            limit = self.cfg.run.learner.max_restarts
            if limit == 0:
                raise RuntimeError(f"the learner actor died: {exc}") from exc
            self._learner_deaths += 0 if transient else 1
            if limit != -1 and self._learner_deaths > limit:
                raise RuntimeError(f"the learner actor died for good ({limit} restarts used): {exc}") from exc
            # its train call is resubmitted in a moment and runs once Ray has restarted it
            self._learner_retry_at = time.monotonic() + 1.0
            if transient:
                log.warning("learner unavailable (restarting); asking again in 1 s")
            else:
                log.error("learner actor died (%s); Ray restarts it from the newest checkpoint", type(exc).__name__)
            return Event("error", {"actor": LEARNER_NAME, "error": str(exc), "transient": transient})
        if transient:
            # restarting (or briefly unreachable): not a new death; ask again in a moment
            self._retry.append((time.monotonic() + 1.0, i))
            return Event("error", {"actor": WORKER_NAME.format(i), "error": str(exc), "transient": True})
        self._deaths[i] = self._deaths.get(i, 0) + 1
        limit = self.cfg.actors.max_restarts
        if limit != -1 and self._deaths[i] > limit:
            self._dead.add(i)
            log.error("rollout_worker_%d died for good (%d restarts used)", i, limit)
            if len(self._dead) == len(self.workers):
                raise RuntimeError(f"every rollout worker died: {exc}") from exc
        else:
            log.error("rollout_worker_%d died (%s); Ray restarts it", i, type(exc).__name__)
            self._submit_worker(i)  # queued until the restarted actor is up
        return Event("error", {"actor": WORKER_NAME.format(i), "error": str(exc)})

    def replay_stats(self) -> dict[str, Any]:
        return self.client.stats()

    def learner_state(self) -> dict[str, Any]:
        return ray.get(self.learner.state.remote())

    def close(self, extra: dict[str, Any]) -> str | None:
        path = None
        try:
            for attempt in range(3):  # a learner that is restarting right now answers once it is back
                if self.learner is None:
                    break
                try:
                    path = ray.get(self.learner.close.remote(extra), timeout=120)
                    break
                except ray.exceptions.RayActorError as exc:
                    if isinstance(exc, ray.exceptions.RayTaskError) or attempt == 2:
                        raise
                    log.warning("learner unavailable at close (%s); asking again", type(exc).__name__)
                    time.sleep(2.0)
        finally:
            self.abort()
        return path

    def abort(self) -> None:
        """Kills every actor of the run without a checkpoint (crash tests, failed starts)."""
        for h in [*self.workers, *self.reanalysers, self.learner, self.evaluator, *self.shards]:
            if h is not None:
                try:
                    ray.kill(h, no_restart=True)
                except Exception:  # already gone
                    pass
        self.workers, self.shards, self.learner, self.evaluator, self.reanalysers = [], [], None, None, []
        self._inflight.clear()
        self._retry.clear()
