"""The Ray actors of a run: the learner, the rollout workers and the evaluator (their names and classes).

Each actor builds its component from the config dict in its constructor, so a restarted actor comes back
by itself: ``LearnerActor`` (threaded, so workers can pull weights while it trains) publishes with
``ray.put`` and reloads the newest checkpoint after a restart; ``RolloutWorkerActor`` finds the shards and
the learner by name and takes a fresh incarnation so that it never replays its predecessor's episodes;
``EvaluatorActor`` runs greedy held-out episodes and the value probe. deploy/remote.py's RaySystem starts
and drives them; the replay shard actors are deploy/ray_replay.py.
"""

from __future__ import annotations

import logging
import os
from typing import Any

import ray

from .actor_metrics import PublishTimer, record_learner, record_rollout, record_slam_figures
from .builder import make_evaluator, make_learner_worker, make_rollout_worker, replay_summary
from .config import TrainConfig, config_from_dict
from .metrics import Metrics
from .ray_weights import RayVariableSource

LEARNER_NAME = "learner"
WORKER_NAME = "rollout_worker_{}"
EVALUATOR_NAME = "evaluator"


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
