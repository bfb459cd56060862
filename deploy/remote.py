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

Here: :class:`RaySystem`, which starts, polls and tears down the actors. The actor classes and their names
are in deploy/ray_actors.py, the workers' view of the learner's weights (RayVariableSource) in
deploy/ray_weights.py (both importable from here too).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import ray

from .builder import EvalSchedule, Event
from .config import TrainConfig
from .ray_actors import (  # noqa: F401  (the actor names and classes: also imported from here)
    EVALUATOR_NAME,
    LEARNER_NAME,
    WORKER_NAME,
    EvaluatorActor,
    LearnerActor,
    RolloutWorkerActor,
)
from .ray_weights import (  # noqa: F401  (also imported from here)
    ASK_TIMEOUT_S,
    FETCH_TIMEOUT_S,
    FIRST_WEIGHTS_WAIT_S,
    MAX_ASK_BACKOFF_S,
    RayVariableSource,
)

log = logging.getLogger(__name__)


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
