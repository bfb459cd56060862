"""The learner worker: prefetch batches, train, update priorities, publish weights, checkpoint.

The math lives in ``learner/trainer.py`` (``Trainer``); the data in the replay. This class only owns
the loop, so it takes both as small objects::

    worker = LearnerWorker(trainer, source, cfg, run_dir, config_dict=to_dict(train_cfg))
    worker.restore_latest()                  # optional: resume step, version and optimizer state
    while worker.step_count < max_steps:
        metrics = worker.train(10)           # 10 steps; publishes every W, checkpoints every C
        version, payload = worker.get_variables()   # what the rollout workers pull
    worker.close()                           # final checkpoint, stops the prefetch thread

``publish`` turns a numpy weight dict into what ``get_variables`` hands out: the dict itself in
process, one ``ray.put`` per version under Ray (deploy/ray_actors.py), so N workers share one object.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from shared.config import ConfigError, field_doc, require_at_least

from .checkpoint import (
    CheckpointError,
    list_checkpoints,
    load_checkpoint,
    load_latest,
    remove_torn_writes,
    save_checkpoint,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LearnerWorkerConfig:
    publish_every: int = field_doc(10, "Learner steps between weight publications (W).")
    checkpoint_every: int = field_doc(
        500, "Learner steps between checkpoints (C); one is also written at close."
    )
    keep_checkpoints: int = field_doc(2, "Checkpoints kept on disk (older ones are deleted).")
    prefetch: int = field_doc(
        2, "Sampled batches buffered by the background prefetch thread (0 = no thread)."
    )
    device: str = field_doc("auto", "Torch device for training: auto (CUDA when present), cpu, cuda, cuda:N.")
    num_cpus: float = field_doc(1.0, "Ray CPUs reserved for the learner actor.")
    num_gpus: float = field_doc(
        0.0, "Ray GPUs reserved for the learner actor (auto device uses CUDA if > 0)."
    )
    resources: dict[str, float] = field_doc({}, "Extra Ray custom resources for the learner actor.")
    max_restarts: int = field_doc(0, "Ray restarts of the learner actor (it reloads the newest checkpoint).")

    def __post_init__(self) -> None:
        require_at_least(self, "run.learner.", 1, "publish_every", "checkpoint_every", "keep_checkpoints")
        if self.prefetch < 0:
            raise ConfigError(f"run.learner.prefetch: must be >= 0, got {self.prefetch}")
        if not (self.device in ("auto", "cpu", "cuda") or self.device.startswith("cuda:")):
            raise ConfigError(f"run.learner.device: expected auto, cpu, cuda or cuda:N, got {self.device!r}")
        if self.num_cpus < 0 or self.num_gpus < 0 or self.max_restarts < -1:
            raise ConfigError("run.learner: num_cpus, num_gpus must be >= 0 and max_restarts >= -1")


def resolve_device(name: str) -> str:
    """``auto`` -> ``cuda`` when torch sees a GPU, else ``cpu``."""
    if name != "auto":
        return name
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


class TrainerLike(Protocol):
    def train_step(self, batch: Any) -> dict[str, Any]: ...
    def state_dict(self) -> dict: ...
    def load_state_dict(self, d: dict) -> None: ...
    def get_weights(self) -> dict[str, np.ndarray]: ...


class BatchSource(Protocol):
    """Sampled training batches and their priority updates (the builder adapts the replay client)."""

    def sample_batch(self) -> tuple[Any, Any]:
        """Returns ``(batch, keys)``: a Batch for ``Trainer.train_step`` and the replay item keys."""
        ...

    def update_priorities(self, keys: Any, priorities: np.ndarray) -> None: ...


class WorkerClosed(RuntimeError):
    """A step asked of a LearnerWorker after close()."""


class _Prefetcher:
    """A daemon thread that keeps up to ``depth`` batches ready; errors surface on ``get``."""

    def __init__(self, source: BatchSource, depth: int) -> None:
        self._source = source
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="learner-prefetch", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                item = ("ok", self._source.sample_batch())
            except TimeoutError:  # the rate limiter waits for inserts: slow actors are not an error
                log.info("learner prefetch: replay sample timed out waiting for inserts; retrying")
                continue
            except Exception as exc:  # handed to the training thread, which raises it
                item = ("error", exc)
            while not self._stop.is_set():
                try:
                    self._queue.put(item, timeout=0.1)
                    break
                except queue.Full:
                    continue
            if item[0] == "error":
                return

    def get(self) -> tuple[Any, Any]:
        while True:
            try:
                kind, value = self._queue.get(timeout=0.5)
            except queue.Empty:
                if not self._thread.is_alive():
                    raise RuntimeError("learner prefetch thread stopped") from None
                continue
            if kind == "error":
                raise value
            return value

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


class LearnerWorker:
    """Owns the training loop around a Trainer; see the module docstring for the calling loop."""

    def __init__(
        self,
        trainer: TrainerLike,
        source: BatchSource,
        cfg: LearnerWorkerConfig,
        run_dir: str | Path,
        config_dict: dict[str, Any] | None = None,
        publish: Callable[[dict[str, np.ndarray]], Any] | None = None,
        on_checkpoint: Callable[[int, Path], Any] | None = None,
        on_restore: Callable[[int, Path], Any] | None = None,
    ) -> None:
        self.trainer, self.source, self.cfg = trainer, source, cfg
        # Hooks (the replay's snapshot beside each checkpoint): called with (step, checkpoint path)
        # after a checkpoint is written, and after restore_latest loaded one.
        self.on_checkpoint, self.on_restore = on_checkpoint, on_restore
        self.restored_replay: dict[str, Any] | None = None  # what on_restore reported (the replay snapshot)
        self.run_dir = Path(run_dir)
        self.config_dict = dict(config_dict or {})
        self._publish_fn = publish or (lambda w: w)
        self.step_count = 0
        self.version = 0
        self.extra: dict[str, Any] = {}  # driver counters (frames, episodes) kept in checkpoints
        self._prefetch: _Prefetcher | None = None
        self._wait_s = 0.0
        self._busy_s = 0.0
        # seconds by part of the loop (the profile: benchmarks/learn.py --profile)
        self.timings = {"wait_s": 0.0, "train_s": 0.0, "priority_s": 0.0, "publish_s": 0.0, "checkpoint_s": 0.0}
        self._last_ckpt_step = 0
        self._published: tuple[int, Any] = (0, None)
        # Under Ray the learner actor serves train, save and close on separate threads: a close (or save)
        # arriving while a step checkpoints would snapshot the same step twice at once into one temporary
        # directory (and read the trainer mid-update). A step's update and every checkpoint hold this lock.
        self._lock = threading.RLock()
        self._closed = False  # set by close(): no step after it (an in-flight train call stops at its next)
        self._publish()

    # -- weights --------------------------------------------------------------------------------
    def _publish(self) -> None:
        t0 = time.perf_counter()
        self._published = (self.version, self._publish_fn(self.trainer.get_weights()))
        if hasattr(self, "timings"):
            self.timings["publish_s"] += time.perf_counter() - t0

    def get_variables(self) -> tuple[int, Any]:
        """``(version, payload)``: payload is the numpy weight dict (in process) or its ObjectRef (Ray)."""
        return self._published

    # -- training -------------------------------------------------------------------------------
    def _next_batch(self) -> tuple[Any, Any]:
        if self.cfg.prefetch == 0:
            while True:
                try:
                    return self.source.sample_batch()
                except TimeoutError:  # as in the prefetch thread: wait for the actors
                    log.info("learner: replay sample timed out waiting for inserts; retrying")
        if self._prefetch is None:
            self._check_open()  # a closed worker starts no new prefetch thread
            self._prefetch = _Prefetcher(self.source, self.cfg.prefetch)
        return self._prefetch.get()

    def step(self) -> dict[str, float]:
        """One learner step: batch, train_step, priorities, then publish/checkpoint when due."""
        t0 = time.perf_counter()
        self._check_open()
        batch, keys = self._next_batch()
        with self._lock:
            self._check_open()  # (closed while the batch was coming)
            return self._update(batch, keys, t0)

    def _check_open(self) -> None:
        if self._closed:
            raise WorkerClosed("LearnerWorker: closed; its final checkpoint is written and it takes no more steps")

    def _update(self, batch: Any, keys: Any, t0: float) -> dict[str, float]:
        t1 = time.perf_counter()
        metrics = self.trainer.train_step(batch)
        t2 = time.perf_counter()
        priorities = metrics.get("priorities")
        if priorities is not None:
            self.source.update_priorities(keys, np.asarray(priorities, dtype=np.float64))
        t3 = time.perf_counter()
        self.step_count += 1
        if self.step_count % self.cfg.publish_every == 0:
            self.version += 1
            self._publish()
        if self.step_count % self.cfg.checkpoint_every == 0:
            tc = time.perf_counter()
            self.save()
            self.timings["checkpoint_s"] += time.perf_counter() - tc
        t4 = time.perf_counter()
        self._wait_s += t1 - t0
        self._busy_s += t4 - t0
        self.timings["wait_s"] += t1 - t0
        self.timings["train_s"] += t2 - t1
        self.timings["priority_s"] += t3 - t2
        return {k: float(v) for k, v in metrics.items() if np.ndim(v) == 0}

    def train(self, num_steps: int) -> dict[str, float]:
        """``num_steps`` steps; returns the mean of each scalar metric plus loop statistics. A call that
        close() overtakes (under Ray, on another thread of the actor) ends after the steps it took: that is
        the run's normal end, not an error (Ray logged it as an unhandled one at the end of every run)."""
        self._check_open()  # a worker closed before the call: an error
        t0 = time.perf_counter()
        wait0 = self._wait_s
        timings0 = dict(self.timings)
        source_timings0 = dict(getattr(self.source, "timings", {}))
        sums: dict[str, float] = {}
        done = 0
        try:
            for _ in range(num_steps):
                for k, v in self.step().items():
                    sums[k] = sums.get(k, 0.0) + v
                done += 1
        except WorkerClosed:
            pass  # overtaken by close(): the steps taken are the call's result
        dt = max(time.perf_counter() - t0, 1e-9)
        out = {k: v / max(done, 1) for k, v in sums.items()}
        out.update(
            learner_step=float(self.step_count),
            weight_version=float(self.version),
            learner_steps_per_s=done / dt,
            data_wait_fraction=(self._wait_s - wait0) / dt,
        )
        source_metrics = getattr(self.source, "metrics", None)
        if callable(source_metrics):  # e.g. the targets' version lag (deploy/algorithms/muzero.py)
            out.update(source_metrics())
        out["timings"] = {k: v - timings0.get(k, 0.0) for k, v in self.timings.items()}
        out["timings"].update({f"source_{k}": v - source_timings0.get(k, 0.0)
                               for k, v in getattr(self.source, "timings", {}).items()})
        out["timings"]["seconds"] = dt
        return out

    def data_wait_fraction(self) -> float:
        """Fraction of the learner's loop time spent waiting for a batch, since start."""
        return self._wait_s / self._busy_s if self._busy_s > 0 else 0.0

    # -- checkpoints ----------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "trainer": self.trainer.state_dict(),
            "learner_step": self.step_count,
            "version": self.version,
            "config": self.config_dict,
            "extra": dict(self.extra),
        }

    def save(self, extra: dict[str, Any] | None = None) -> str:
        """Writes a checkpoint now (atomic; keeps the newest ``keep_checkpoints``); returns its path."""
        with self._lock:
            if extra:
                self.extra.update(extra)
            path = save_checkpoint(self.run_dir, self.state(), self.step_count, keep=self.cfg.keep_checkpoints)
            self._last_ckpt_step = self.step_count
            if self.on_checkpoint is not None:
                self.on_checkpoint(self.step_count, path)
            return str(path)

    def load_state(self, state: dict[str, Any]) -> None:
        try:
            self.trainer.load_state_dict(state["trainer"])
            self.step_count = int(state["learner_step"])
            self.version = int(state["version"])
        except KeyError as exc:
            raise CheckpointError(f"checkpoint lacks the field {exc.args[0]!r}") from exc
        self.extra = dict(state.get("extra") or {})
        self._last_ckpt_step = self.step_count
        self._publish()

    def restore(self, path: str | Path) -> None:
        self.load_state(load_checkpoint(path))

    def restore_latest(self) -> Path | None:
        """Loads the newest checkpoint in ``run_dir`` that verifies (older one if the newest is damaged)."""
        for torn in remove_torn_writes(self.run_dir):
            log.warning("removed %s: a checkpoint write that a killed learner never finished", torn)
        if not list_checkpoints(self.run_dir):
            return None
        state, path = load_latest(self.run_dir)
        self.load_state(state)
        if self.on_restore is not None:
            self.restored_replay = self.on_restore(self.step_count, path)
        log.info("resumed from %s at step %d, version %d", path, self.step_count, self.version)
        return path

    def close(self, save: bool = True) -> str | None:
        """Stops the prefetch thread and writes a final checkpoint if anything changed since the last; the worker
        takes no step after it (a train call still running on another thread stops at its next step, so the
        final checkpoint stays the newest and is not pruned)."""
        self._closed = True
        if self._prefetch is not None:
            self._prefetch.close()
            self._prefetch = None
        with self._lock:
            if save and (self.step_count != self._last_ckpt_step or not list_checkpoints(self.run_dir)):
                return self.save()
        return None

    def stats(self) -> dict[str, float]:
        """Loop figures since start, plus the batch source's (e.g. the targets' version lag over the run)."""
        source_stats = getattr(self.source, "stats", None)
        return {
            "learner_step": float(self.step_count),
            "weight_version": float(self.version),
            "data_wait_fraction": self.data_wait_fraction(),
            **(source_stats() if callable(source_stats) else {}),
        }
