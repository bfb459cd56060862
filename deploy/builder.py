"""One builder: a TrainConfig becomes the in-process system (tests, debugging) or the Ray system.

    system = build_system(cfg, run_dir, mode="local")      # or mode="ray" (deploy/remote.py)
    summary = run_training(system, cfg, on_report=print)   # until run.max_* or Ctrl-C; final checkpoint

Both systems answer the same small interface (:class:`System`); ``run_training`` is the driver loop
that counts frames and episodes, stops the run, writes the run log and progress rows. The factories
below are what the Ray actors call too, so both systems are built from the same code.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from actors.agent import SearchAgent
from actors.rollout import RolloutWorker
from learner.worker import LearnerWorker, resolve_device

from .config import TrainConfig

log = logging.getLogger(__name__)


# -- factories (shared by both systems) --------------------------------------------------------------
def make_plans(source: str) -> Any:
    from shared.world.sources import open_plans

    return open_plans(source)


def make_env(cfg: TrainConfig, plans: Any, seed: int) -> Any:
    from shared.world.goal import GoalEnv
    from shared.world.world import ExploreWorld

    return GoalEnv(ExploreWorld(cfg.world, plans, seed=seed), cfg.goal)


def make_observe(cfg: TrainConfig) -> Callable:
    from shared.networks.observation import ObservationSpec, build_observation

    spec = ObservationSpec.from_config(cfg.model)
    return lambda frames, env_obs, prev_map: build_observation(frames, env_obs, prev_map, spec)


def make_agent(cfg: TrainConfig, rng: np.random.Generator, device: str = "cpu") -> SearchAgent:
    from actors.model import ConfiguredSearch, TorchPolicyModel

    model = TorchPolicyModel(cfg.model, cfg.learner.discount, device)
    return SearchAgent(model, ConfiguredSearch(cfg.search), cfg.model.num_actions, rng)


def make_rollout_worker(
    cfg: TrainConfig,
    worker_id: int,
    replay: Any,
    variables: Any,
    eval_mode: bool = False,
    plans: str | None = None,
) -> RolloutWorker:
    import torch

    torch.set_num_threads(cfg.actors.torch_threads)
    seed = cfg.actors.seed + 1000 * worker_id
    source = make_plans(plans or cfg.actors.plans)
    envs = [make_env(cfg, source, seed + e) for e in range(cfg.actors.envs_per_worker)]
    agent = make_agent(cfg, np.random.default_rng(seed))
    # version v was published at learner step v * W: the search's schedule is by learner step
    every = cfg.run.learner.publish_every
    return RolloutWorker(
        envs,
        source,
        agent,
        make_observe(cfg),
        replay,
        variables,
        cfg.actors,
        cfg.layout(),
        worker_id=worker_id,
        eval_mode=eval_mode,
        seed=seed,
        temperature=lambda version: cfg.search.temperature_at(version * every),
    )


class ReplayBatchSource:
    """The learner's BatchSource over a ReplayClient: sample, make K-step windows with IS weights."""

    def __init__(self, client: Any, cfg: TrainConfig) -> None:
        self.client, self.cfg = client, cfg
        self.rng = np.random.default_rng(cfg.run.seed + 17)

    def sample_batch(self) -> tuple[Any, Any]:
        from learner.targets import make_windows

        c = self.cfg.learner
        sb = self.client.sample(c.batch_size)
        batch = make_windows(
            sb.item_segments(),
            sb.steps,
            c.unroll_steps,
            c.td_steps,
            c.discount,
            weights=sb.weights,
            rng=self.rng,
        )
        return batch, sb.keys

    def update_priorities(self, keys: Any, priorities: np.ndarray) -> None:
        self.client.update_priorities(keys, priorities, wait=False)


def make_learner_worker(
    cfg: TrainConfig,
    run_dir: str | Path,
    client: Any,
    publish: Callable | None = None,
    prefetch: int | None = None,
) -> LearnerWorker:
    import dataclasses

    import torch

    from learner.trainer import Trainer

    torch.manual_seed(cfg.run.seed)  # every fresh run starts from the same initial weights
    wcfg = cfg.run.learner if prefetch is None else dataclasses.replace(cfg.run.learner, prefetch=prefetch)
    trainer = Trainer(cfg.model, cfg.learner, resolve_device(wcfg.device))
    return LearnerWorker(trainer, ReplayBatchSource(client, cfg), wcfg, run_dir, cfg.to_dict(), publish)


# -- the system interface ----------------------------------------------------------------------------
@dataclass
class Event:
    kind: str  # "worker" | "learner" | "error"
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
        return {**self.learner.extra, "learner_step": self.learner.step_count}

    def _can_sample(self) -> bool:
        n = math.ceil(self.cfg.learner.batch_size / len(self.shards))
        return all(s.limiter.can_sample(n) for s in self.shards)

    def _can_insert(self) -> bool:
        return all(s.limiter.can_insert(1) for s in self.shards)

    def poll(self, timeout_s: float = 0.0) -> list[Event]:
        events = []
        if self._can_insert():
            for w in self.workers:
                events.append(Event("worker", w.run(self.cfg.actors.decisions_per_call)))
        steps = 0
        while steps < self.cfg.run.learner_steps_per_call and self._can_sample():
            m = self.learner.train(1)
            steps += 1
        if steps:
            m["learner_steps"] = steps
            events.append(Event("learner", m))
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


# -- the driver loop ---------------------------------------------------------------------------------
COUNTERS = ("frames", "decisions", "episodes", "segments")


def run_training(
    system: Any,
    cfg: TrainConfig,
    resume: bool = False,
    on_report: Callable[[dict[str, Any]], None] | None = None,
    metrics: Any = None,
) -> dict[str, Any]:
    """Runs until a ``run.max_*`` limit (or KeyboardInterrupt); always ends with a checkpoint."""
    run = cfg.run
    extra = system.start(resume)
    counters = {k: int(extra.get(k, 0)) for k in COUNTERS}
    runlog = RunLog(system.run_dir / "log.csv")
    t_start = last = time.perf_counter()
    window: dict[str, Any] = _new_window()
    learner_step, version, final = int(extra.get("learner_step", 0)), 0, None
    worker_versions: dict[int, int] = {}
    interrupted = False
    try:
        while True:
            for ev in system.poll(0.5):
                if ev.kind == "worker":
                    d = ev.data
                    for k in ("frames", "decisions", "segments"):
                        counters[k] += int(d.get(k, 0))
                        window[k] += int(d.get(k, 0))
                    counters["episodes"] += len(d["episodes"])
                    window["episodes"] += d["episodes"]
                    worker_versions[d["worker_id"]] = d["weight_version"]
                    if d.get("map_sample") is not None:
                        save_map_sample(system.run_dir, d["map_sample"], learner_step)
                elif ev.kind == "learner":
                    learner_step, version = int(ev.data["learner_step"]), int(ev.data["weight_version"])
                    window["learner"].append(ev.data)
                    window["learner_steps"] += int(ev.data.get("learner_steps", 0))
            now = time.perf_counter()
            minutes = (now - t_start) / 60
            done = (
                (run.max_learner_steps and learner_step >= run.max_learner_steps)
                or (run.max_frames and counters["frames"] >= run.max_frames)
                or (run.max_minutes and minutes >= run.max_minutes)
            )
            if now - last >= run.report_every_s or done:
                row = _report_row(
                    window,
                    now - last,
                    now - t_start,
                    counters,
                    learner_step,
                    version,
                    worker_versions,
                    system.replay_stats(),
                )
                runlog.write(row)
                if metrics is not None:
                    metrics.record(row)
                if on_report is not None:
                    on_report(row)
                window, last = _new_window(), now
            if done:
                break
    except KeyboardInterrupt:
        interrupted = True
        log.warning("interrupted: writing a final checkpoint")
    finally:
        final = system.close(dict(counters))
        runlog.close()
    if final:  # the learner may have gone on past the last step the driver saw
        learner_step = max(learner_step, int(Path(final).stem.split("-")[-1]))
    return {
        **counters,
        "learner_step": learner_step,
        "weight_version": version,
        "checkpoint": final,
        "interrupted": interrupted,
        "seconds": time.perf_counter() - t_start,
    }


def _new_window() -> dict[str, Any]:
    return {"frames": 0, "decisions": 0, "segments": 0, "episodes": [], "learner": [], "learner_steps": 0}


def _report_row(
    w: dict[str, Any],
    dt: float,
    elapsed: float,
    counters: dict[str, int],
    learner_step: int,
    version: int,
    worker_versions: dict[int, int],
    replay: dict[str, Any],
) -> dict[str, Any]:
    dt = max(dt, 1e-9)
    eps = w["episodes"]
    row: dict[str, Any] = {
        "time_s": round(elapsed, 2),
        "frames": counters["frames"],
        "frames_per_s": w["frames"] / dt,
        "decisions_per_s": w["decisions"] / dt,
        "episodes": counters["episodes"],
        "coverage": float(np.mean([e["coverage"] for e in eps])) if eps else math.nan,
        "covered_m2": float(np.mean([e["covered_m2"] for e in eps])) if eps else math.nan,
        "collisions": float(np.mean([e["collisions"] for e in eps])) if eps else math.nan,
        "planner_failures": float(np.mean([e["planner_failures"] for e in eps])) if eps else math.nan,
        "learner_step": learner_step,
        "learner_steps_per_s": w["learner_steps"] / dt,
        "weight_version": version,
        "version_lag": float(version - np.mean(list(worker_versions.values()))) if worker_versions else 0.0,
        "replay_size": int(replay.get("size", 0)),
        "replay_inserts": int(replay.get("inserts", 0)),
        "segments": counters["segments"],
    }
    if w["learner"]:
        skip = ("learner_step", "weight_version", "learner_steps", "step", "learner_steps_per_s")
        for k in w["learner"][-1]:
            if k not in skip:
                row[k.replace("/", "_")] = float(np.mean([m[k] for m in w["learner"] if k in m]))
    return row


# -- the run log and map samples ---------------------------------------------------------------------
class RunLog:
    """CSV, one row per report interval. A row with new columns (the learner's losses appear after
    its first step) rewrites the file with the wider header, so it stays one plain table for
    ``slamuzero plot`` and pandas; a resumed run appends to the same file."""

    def __init__(self, path: Path) -> None:
        import csv

        self.path = path
        self._rows: list[dict[str, Any]] = []
        self._columns: list[str] = []
        if path.exists() and path.stat().st_size > 0:
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                self._rows = list(reader)
                self._columns = list(reader.fieldnames or [])

    def write(self, row: dict[str, Any]) -> None:
        import csv

        self._rows.append(row)
        new = [c for c in row if c not in self._columns]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if new or not self.path.exists():
            self._columns += new
            tmp = self.path.with_suffix(".csv.tmp")
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, self._columns, restval="")
                w.writeheader()
                w.writerows(self._rows)
            tmp.replace(self.path)
        else:
            with open(self.path, "a", newline="") as f:
                csv.DictWriter(f, self._columns, restval="").writerow(row)

    def close(self) -> None:
        pass


def save_map_sample(run_dir: Path, sample: dict[str, Any], learner_step: int, keep: int = 12) -> Path:
    """Predicted vs true map of a finished episode, as .npz (read with allow_pickle=False)."""
    d = Path(run_dir) / "maps"
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"map-{learner_step:09d}-{time.time_ns() % 10**9:09d}.npz"
    np.savez_compressed(
        path,
        predicted=np.asarray(sample["predicted"], np.float16),
        true=np.asarray(sample["true"], np.uint8),
        plan=np.array(str(sample.get("plan", ""))),
        learner_step=np.array(learner_step),
    )
    for old in sorted(d.glob("map-*.npz"))[:-keep]:
        old.unlink(missing_ok=True)
    return path
