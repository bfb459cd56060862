"""One builder: a TrainConfig becomes the in-process system (tests, debugging) or the Ray system.

    system = build_system(cfg, run_dir, mode="local")      # or mode="ray" (deploy/remote.py)
    summary = run_training(system, cfg, on_report=print)   # deploy/driver.py

Both systems answer the same small interface (:class:`System`), which the driver loop
(deploy/driver.py) runs. The factories below are what the Ray actors call too, so both systems are
built from the same code.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from actors.rollout import RolloutWorker
from learner.worker import LearnerWorker, resolve_device
from shared.core import Actor, Agent, Learner

from .algorithms import get_algorithm
from .config import TrainConfig, evaluation_config

log = logging.getLogger(__name__)

# -- factories (shared by both systems) --------------------------------------------------------------
def make_plans(source: str) -> Any:
    from shared.world.sources import open_plans

    return open_plans(source)


def make_env(cfg: TrainConfig, plans: Any, seed: int, max_steps: int | None = None) -> Any:
    """One environment of the run's algorithm (GoalEnv for goal decisions)."""
    return get_algorithm(cfg.algorithm).make_env(cfg, plans, seed, max_steps)


def make_agent(cfg: TrainConfig, num_envs: int, rng: np.random.Generator, device: str = "cpu") -> Agent:
    """The run's acting side for ``num_envs`` envs (a shared.core.Agent)."""
    agent = get_algorithm(cfg.algorithm).make_agent(cfg, num_envs, rng, device)
    if not isinstance(agent, Agent):
        raise TypeError(f"algorithm {cfg.algorithm!r}: its agent does not follow shared.core.Agent")
    return agent


def worker_device(cfg: TrainConfig) -> str:
    """Where a rollout worker runs inference: the GPU its ``actors.num_gpus`` reserves, else the CPU."""
    if cfg.actors.num_gpus <= 0:
        return "cpu"
    import torch

    if not torch.cuda.is_available():
        raise RuntimeError(
            f"actors.num_gpus = {cfg.actors.num_gpus}, but this rollout worker sees no CUDA device "
            "(set actors.num_gpus: 0 for CPU inference)"
        )
    return "cuda"


def make_rollout_worker(
    cfg: TrainConfig,
    worker_id: int,
    replay: Any,
    variables: Any,
    eval_mode: bool = False,
    plans: str | None = None,
    incarnation: int = 0,
) -> RolloutWorker:
    import torch

    torch.set_num_threads(cfg.actors.torch_threads)
    algo = get_algorithm(cfg.algorithm)
    seed = cfg.actors.seed + 1000 * worker_id + 7_919 * incarnation  # a restarted worker draws new episodes
    source = make_plans(plans or cfg.actors.plans)
    n = cfg.actors.envs_per_worker
    envs = [algo.make_env(cfg, source, seed + e) for e in range(n)]
    worker = RolloutWorker(
        envs,
        source,
        make_agent(cfg, n, np.random.default_rng(seed), worker_device(cfg)),
        algo.truth(cfg, seed, targets=not eval_mode),  # an eval worker stores no training targets
        replay,
        variables,
        cfg.actors,
        cfg.layout(),
        worker_id=worker_id,
        eval_mode=eval_mode,
        seed=seed,
        temperature=algo.temperature(cfg),
        incarnation=incarnation,
    )
    assert isinstance(worker, Actor)
    return worker


def make_evaluator(cfg: TrainConfig, variables: Any) -> Any:
    """The held-out evaluation of the newest weights during training (run.eval_*)."""
    from actors.evaluation import Evaluator

    cfg = evaluation_config(cfg)  # the trained agent as it is evaluated (run.eval_overrides)
    r = cfg.run
    algo = get_algorithm(cfg.algorithm)
    plans = make_plans(r.eval_plans)
    agent = make_agent(cfg, min(r.eval_envs, r.eval_episodes), np.random.default_rng(cfg.run.seed + 99))
    probe = None
    if r.probe_every_steps:  # the value probe's own one-env agent (run.probe_*)
        from actors.value_probe import ValueProbe

        probe = ValueProbe(make_agent(cfg, 1, np.random.default_rng(cfg.run.seed + 98)),
                           lambda: algo.make_env(cfg, plans, cfg.run.seed, max_steps=r.probe_steps), plans,
                           r.probe_episodes, r.probe_steps, r.probe_every_decision, cfg.learner.discount,
                           r.probe_horizon, draws=r.probe_draws, leaf_value_weight=cfg.search.leaf_value_weight)
    return Evaluator(agent, lambda: algo.make_env(cfg, plans, cfg.run.seed, max_steps=r.eval_steps), plans,
                     variables, r.eval_episodes, r.eval_steps, seed=0, probe=probe)


class EvalSchedule:
    """Due every ``run.eval_every_steps`` learner steps, one evaluation at a time."""

    def __init__(self, every: int, start_step: int = 0) -> None:
        self.every = every
        self.next = (start_step // every + 1) * every if every else 0

    def due(self, learner_step: int) -> bool:
        if not self.every or learner_step < self.next:
            return False
        self.next = (learner_step // self.every + 1) * self.every
        return True


def replay_summary(restored: dict[str, Any] | None) -> dict[str, int] | None:
    """What the driver needs of a replay restore: the segments it brought back and the inserts it had seen."""
    if not restored:
        return None
    return {"segments": int(restored.get("segments", 0)), "inserts": int(restored.get("inserts", 0))}


class ReplaySnapshots:
    """The replay's half of checkpoints, for any algorithm: a snapshot of every shard beside each learner
    checkpoint (``replay-<step>/``), restored into empty shards on resume (replay/snapshot.py)."""

    def __init__(self, client: Any, cfg: TrainConfig) -> None:
        self.client, self.cfg = client, cfg

    def on_checkpoint(self, step: int, path: str | Path) -> None:
        """Writes the replay as ``replay-<step>/`` beside the checkpoint; prunes snapshots without one."""
        from learner.checkpoint import list_checkpoints
        from replay.snapshot import prune_snapshots, snapshot_dir

        if not self.cfg.replay.snapshot_with_checkpoints:
            return
        ckpt_dir = Path(path).parent
        out = self.client.snapshot(snapshot_dir(ckpt_dir, step))
        log.info("replay snapshot %s: %d segments", out["path"], out["segments"])
        prune_snapshots(ckpt_dir, {int(p.stem.split("-")[1]) for p in list_checkpoints(ckpt_dir.parent)})

    def on_restore(self, step: int, path: str | Path) -> dict[str, Any] | None:
        """Restores the newest snapshot at or before the checkpoint's step into empty shards."""
        from replay.snapshot import latest_snapshot

        if not self.cfg.replay.snapshot_with_checkpoints:
            return None
        found = latest_snapshot(Path(path).parent, max_step=step)
        if found is None:
            log.warning("no replay snapshot for %s: the replay starts empty", path)
            return None
        if found[0] != step:
            log.warning("replay snapshot of step %d missing; restoring the older one of step %d", step, found[0])
        out = self.client.restore(found[1], if_empty=True)
        log.info("replay restored from %s: %d segments", found[1], out["segments"])
        return out


def make_reanalyse_worker(cfg: TrainConfig, worker_id: int, client: Any, variables: Any) -> Any:
    """One reanalyse loop (learner/reanalyse_worker.py) over a replay client and the learner's weights."""
    from learner.reanalyse import Reanalyser
    from learner.reanalyse_cutter import ReanalyseCutter
    from learner.reanalyse_worker import ReanalyseWorker

    c, r = cfg.learner, cfg.reanalyse
    reanalyser = Reanalyser(cfg.model, cfg.search, r, c.unroll_steps, c.td_steps, c.discount, seed=r.seed + worker_id)
    cutter = ReanalyseCutter(c.unroll_steps, c.td_steps, c.discount)
    return ReanalyseWorker(reanalyser, client, variables, r.windows_per_batch(c.batch_size), cutter, worker_id)


def make_local_reanalyse_pool(cfg: TrainConfig, client: Any) -> Any:
    """In-process reanalysis (LocalSystem): ``reanalyse.num_actors`` workers on the learner's shards, each with
    its own replay client; the learner's weights are attached once the learner exists."""
    from learner.reanalyse_worker import LocalReanalysePool
    from replay.client import ReplayClient

    workers = [make_reanalyse_worker(cfg, i, ReplayClient(client.shards, client.cfg, client.layout,
                                                          client_id=REANALYSE_CLIENT_ID + i), None)
               for i in range(cfg.reanalyse.num_actors)]
    return LocalReanalysePool(workers)


REANALYSE_CLIENT_ID = 20_000
"""Replay client id of reanalyse worker 0 (worker i: + i); its request tickets seed its draws."""


def make_learner_worker(
    cfg: TrainConfig,
    run_dir: str | Path,
    client: Any,
    publish: Callable | None = None,
    prefetch: int | None = None,
    reanalyse: Any = None,
) -> LearnerWorker:
    """The learner; with ``reanalyse.fraction > 0`` its batches mix in reanalysed windows from ``reanalyse``
    (a learner.reanalyse_worker.ReanalysePool; None: in-process workers, make_local_reanalyse_pool)."""
    import dataclasses

    import torch

    torch.manual_seed(cfg.run.seed)  # every fresh run starts from the same initial weights
    algo = get_algorithm(cfg.algorithm)
    wcfg = cfg.run.learner if prefetch is None else dataclasses.replace(cfg.run.learner, prefetch=prefetch)
    device = resolve_device(wcfg.device)
    trainer = algo.make_trainer(cfg, device)
    kwargs = {}
    if cfg.reanalyse.enabled:
        reanalyse = reanalyse if reanalyse is not None else make_local_reanalyse_pool(cfg, client)
        kwargs["reanalyse"] = reanalyse
    source = algo.make_batch_source(cfg, client, device=device, depth=wcfg.prefetch, **kwargs)
    snapshots = ReplaySnapshots(client, cfg)
    worker = LearnerWorker(trainer, source, wcfg, run_dir, cfg.to_dict(), publish,
                           on_checkpoint=snapshots.on_checkpoint, on_restore=snapshots.on_restore)
    algo.bind_learner(source, worker)
    if cfg.reanalyse.enabled and hasattr(kwargs["reanalyse"], "set_variables"):
        kwargs["reanalyse"].set_variables(worker)  # in process: the reanalysers read the learner's weights
    assert isinstance(worker, Learner)
    return worker


# -- the system interface ----------------------------------------------------------------------------
@dataclass
class Event:
    kind: str  # "worker" | "learner" | "eval" | "probe" | "error"
    data: dict[str, Any] = field(default_factory=dict)


class System(Protocol):
    """What the driver loop needs from either system."""

    def start(self, resume: bool) -> dict[str, Any]:
        """Builds the components (with ``resume``, from the newest checkpoint); returns its counters."""
        ...

    def poll(self, timeout_s: float) -> list[Event]:
        """Advances the run a little; returns finished work (worker rounds, learner rounds)."""
        ...

    def replay_stats(self) -> dict[str, Any]: ...

    def close(self, extra: dict[str, Any]) -> str | None:
        """Final checkpoint (with the driver's counters) and teardown; returns the checkpoint path."""
        ...


class LocalSystem:
    """Everything in this process, one thread: workers act, then the learner trains when replay allows."""

    def __init__(self, cfg: TrainConfig, run_dir: str | Path) -> None:
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.learner: LearnerWorker | None = None
        self.workers: list[RolloutWorker] = []
        self.client: Any = None
        self.evaluator: Any = None

    def start(self, resume: bool = False) -> dict[str, Any]:
        from replay.client import ReplayClient
        from replay.shard import ReplayShard

        layout = self.cfg.layout()
        shards = [ReplayShard(self.cfg.replay, j, layout) for j in range(self.cfg.replay.num_shards)]
        self.shards = shards
        self.client = ReplayClient(shards, self.cfg.replay, layout)
        # One thread: a prefetch thread would block on the rate limiter while this thread inserts.
        self.learner = make_learner_worker(self.cfg, self.run_dir, self.client, prefetch=0)
        if resume:
            self.learner.restore_latest()
        self.workers = [
            make_rollout_worker(self.cfg, i, self.client, self.learner)
            for i in range(self.cfg.actors.num_workers)
        ]
        r = self.cfg.run
        self.schedule = EvalSchedule(r.eval_every_steps, self.learner.step_count)
        self.probe_schedule = EvalSchedule(r.probe_every_steps, self.learner.step_count)
        self.evaluator = make_evaluator(self.cfg, self.learner) if r.eval_every_steps or r.probe_every_steps else None
        return {**self.learner.extra, "learner_step": self.learner.step_count,
                "restored_replay": replay_summary(self.learner.restored_replay)}

    def _can_sample(self) -> bool:
        if self.cfg.replay.mode == "on_policy":  # a whole batch of *fresh* segments queued over the shards
            need = get_algorithm(self.cfg.algorithm).segments_per_batch(self.cfg)
            oldest = self.learner.version - self.cfg.replay.max_version_lag
            return sum(q.version >= oldest for s in self.shards for q in s.queue.items()) >= need
        n = math.ceil(self.cfg.learner.batch_size / len(self.shards))
        return all(s.limiter.can_sample(n) for s in self.shards)

    def _can_insert(self) -> bool:
        if self.cfg.replay.mode == "on_policy":
            # one thread: the workers' next round must fit in the queues, or its insert would wait forever
            a = self.cfg.actors
            room = a.num_workers * a.envs_per_worker * (a.decisions_per_call // a.segment_length + 2)
            for s in self.shards:  # stale segments would hold the room forever: drop (and count) them now
                s.take(0, self.learner.version, timeout=0)
            return all(s.capacity - s.size >= room for s in self.shards)
        return all(s.limiter.can_insert(1) for s in self.shards)

    def poll(self, timeout_s: float = 0.0) -> list[Event]:
        events = []
        if self._can_insert():
            for w in self.workers:
                events.append(Event("worker", w.run(self.cfg.actors.decisions_per_call)))
        steps, timings = 0, {}
        while steps < self.cfg.run.learner_steps_per_call and self._can_sample():
            m = self.learner.train(1)
            for k, v in m.pop("timings", {}).items():
                timings[k] = timings.get(k, 0.0) + v
            steps += 1
        if steps:
            m["learner_steps"] = steps
            m["timings"] = timings
            events.append(Event("learner", m))
            step = self.learner.step_count
            if self.evaluator is not None and self.schedule.due(step):
                # in process the evaluation blocks the loop; the Ray system runs it in its own actor
                events.append(Event("eval", {**self.evaluator.evaluate(), "learner_step": step}))
            if self.evaluator is not None and self.probe_schedule.due(step):
                events.append(Event("probe", {**self.evaluator.probe(), "learner_step": step}))
        return events

    def replay_stats(self) -> dict[str, Any]:
        return self.client.stats()

    def learner_state(self) -> tuple[int, int]:
        return self.learner.step_count, self.learner.version

    def close(self, extra: dict[str, Any]) -> str | None:
        if self.learner is None:
            return None
        path = self.learner.save(extra)
        self.learner.close(save=False)
        return path


def build_system(cfg: TrainConfig, run_dir: str | Path, mode: str = "local") -> Any:
    if mode == "local":
        return LocalSystem(cfg, run_dir)
    if mode == "ray":
        from .remote import RaySystem

        return RaySystem(cfg, run_dir)
    raise ValueError(f"mode must be local or ray, got {mode!r}")
