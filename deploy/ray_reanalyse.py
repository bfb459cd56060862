"""Reanalyse actors under Ray: ``reanalyse_i`` (learner/reanalyse_worker.py's ReanalyseWorker) and the pool the
learner's batch source draws their batches from.

    handles = make_reanalyse_actors(cfg)                  # the driver (deploy/remote.py), after the learner
    pool = RayReanalysePool(cfg.reanalyse.num_actors, cfg.reanalyse.prefetch)   # inside the learner actor
    part = pool.get()                                     # the next finished reanalysed batch, from any actor

Each actor builds its worker from the config dict (its own replay client, the learner found by name for the
target weights), so a restarted actor comes back by itself. The pool keeps ``prefetch`` calls in flight to
every actor and hands out whichever finishes first: reanalysis runs beside the learner, which only waits when
all actors together are slower than it (its ``data_wait_fraction`` and ``reanalyse_wait_s`` show it).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import ray

from .config import TrainConfig, config_from_dict

log = logging.getLogger(__name__)

REANALYSE_NAME = "reanalyse_{}"
_MAX_FAILURES = 20  # consecutive failed calls before the pool gives up (restarts take a few)


class ReanalyseActor:
    """ReanalyseWorker inside Ray; waits out rate-limiter timeouts (the replay waits for inserts)."""

    def __init__(self, cfg_dict: dict[str, Any], worker_id: int) -> None:
        logging.basicConfig(level=logging.INFO)
        import torch

        from .builder import REANALYSE_CLIENT_ID, make_reanalyse_worker
        from .ray_actors import LEARNER_NAME
        from .ray_replay import get_shard_actors, make_ray_client
        from .ray_weights import RayVariableSource

        cfg = config_from_dict(cfg_dict)
        torch.set_num_threads(cfg.reanalyse.torch_threads)
        client = make_ray_client(cfg.replay, get_shard_actors(cfg.replay), cfg.layout(),
                                 client_id=REANALYSE_CLIENT_ID + worker_id)
        variables = RayVariableSource(ray.get_actor(LEARNER_NAME))
        self.worker = make_reanalyse_worker(cfg, worker_id, client, variables)

    def next_batch(self) -> dict[str, Any]:
        while True:
            try:
                return self.worker.next_batch()
            except TimeoutError:  # the replay's rate limiter: not an error, the actors are just behind
                continue

    def info(self) -> dict[str, Any]:
        import os

        return {**self.worker.info(), "pid": os.getpid()}


def make_reanalyse_actors(cfg: TrainConfig, start_timeout_s: float = 120.0) -> list[Any]:
    """Starts ``reanalyse.num_actors`` named actors; constructor errors (and a cluster without the CPUs they
    ask for) surface here."""
    r = cfg.reanalyse
    cls = ray.remote(num_cpus=r.num_cpus, max_restarts=r.max_restarts, max_task_retries=0)(ReanalyseActor)
    d = cfg.to_dict()
    handles = [cls.options(name=REANALYSE_NAME.format(i)).remote(d, i) for i in range(r.num_actors)]
    try:
        ray.get([h.info.remote() for h in handles], timeout=start_timeout_s)
    except ray.exceptions.GetTimeoutError:
        for h in handles:
            ray.kill(h, no_restart=True)
        have = ray.cluster_resources().get("CPU", 0.0)
        raise RuntimeError(
            f"reanalyse: {r.num_actors} actor(s) did not start within {start_timeout_s:.0f} s; they need "
            f"reanalyse.num_cpus = {r.num_cpus} each and the cluster has {have:g} CPUs in all (lower "
            "reanalyse.num_cpus or raise run.ray_num_cpus)"
        ) from None
    return handles


class RayReanalysePool:
    """learner.reanalyse_worker.ReanalysePool over the actors ``reanalyse_0 .. N-1``, looked up by name on first
    use (the learner is built before them). ``prefetch`` calls stay in flight per actor."""

    def __init__(self, num_actors: int, prefetch: int, lookup_timeout_s: float = 120.0) -> None:
        self.num_actors, self.prefetch, self.lookup_timeout_s = num_actors, prefetch, lookup_timeout_s
        self._handles: list[Any] | None = None
        self._refs: dict[Any, int] = {}
        self._failures = 0

    def _lookup(self) -> list[Any]:
        deadline = time.monotonic() + self.lookup_timeout_s
        handles = []
        for i in range(self.num_actors):
            while True:
                try:
                    handles.append(ray.get_actor(REANALYSE_NAME.format(i)))
                    break
                except ValueError:  # not started yet
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"reanalyse actor {REANALYSE_NAME.format(i)!r} never appeared") from None
                    time.sleep(0.2)
        return handles

    def _top_up(self) -> None:
        for i, h in enumerate(self._handles or []):
            while sum(1 for j in self._refs.values() if j == i) < self.prefetch:
                self._refs[h.next_batch.remote()] = i

    def get(self) -> dict[str, Any]:
        if self._handles is None:
            self._handles = self._lookup()
        while True:
            self._top_up()
            ready, _ = ray.wait(list(self._refs), num_returns=1)
            i = self._refs.pop(ready[0])
            try:
                out = ray.get(ready[0])
            except ray.exceptions.RayActorError as exc:  # died or restarting: ask again (Ray restarts it)
                self._failures += 1
                if self._failures > _MAX_FAILURES:
                    raise RuntimeError(f"reanalyse actor {REANALYSE_NAME.format(i)} keeps failing: {exc}") from exc
                log.error("reanalyse_%d: %s; asking again", i, type(exc).__name__)
                time.sleep(0.5)
                continue
            self._failures = 0
            return out
