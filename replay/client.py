"""ReplayClient: routes inserts to shards and merges prioritized samples from all of them.

Works with plain ReplayShard objects (in-process) and with any ShardSet (deploy/ray_replay.py's
RayShardSet runs the calls on shard actors; this package never imports Ray)::

    client = ReplayClient(shards, cfg)                       # ReplayShard list, or a ShardSet
    client.insert_many(segments)                             # dicts (encoded here) or IPC bytes
    batch = client.sample(256, learner_step=step)            # SampleBatch, IS weights over all shards
    wb = client.sample_windows(256, cutter, learner_step=step)   # WindowBatch: shards cut the windows
    client.update_priorities(batch.keys, priorities)
    tb = client.take(8, learner_version=v)                   # on_policy mode: whole segments, once each
    client.snapshot(directory); client.restore(directory)    # exact resume (replay/snapshot.py)

Sample requests are split across shards in proportion to their total mass (sum of p^alpha), so the
merged batch follows P(i) = p_i^alpha / sum over all shards; the IS weights use that global P(i)
and the global item count N, with beta annealed by learner step (ReplayConfig.beta_at).

Here: the client's state, routing of inserts, on_policy ``take``, snapshots and stats. Sampling whole
segments is replay/client_sample.py, windows cut by the shards and deferred priority updates
replay/client_windows.py (their public names are importable from here too).
"""

from __future__ import annotations

import threading
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shared.segment import encode_segment
from shared.types import SegmentLayout

from . import client_snapshot
from .batch import TakeBatch
from .client_sample import ClientSampling, importance_weights
from .client_windows import ClientWindows, PendingWindows  # noqa: F401  (PendingWindows: also imported from here)
from .config import ReplayConfig
from .on_policy import take_from_shards
from .shard_set import Call, LocalShardSet, ShardSet, split_counts

__all__ = ["Call", "LocalShardSet", "ReplayClient", "ShardSet", "importance_weights", "split_counts"]


class ReplayClient(ClientSampling, ClientWindows):
    """The replay as the workers and the learner see it."""

    def __init__(
        self,
        shards: ShardSet | Sequence[Any],
        cfg: ReplayConfig,
        layout: SegmentLayout | None = None,
        client_id: int = 0,
    ):
        if not hasattr(shards, "call"):
            shards = _wrap(list(shards))
        if len(shards) == 0:
            raise ValueError("ReplayClient needs at least one shard")
        self.shards = shards
        self.cfg = cfg
        self.layout = layout
        self._rr = client_id  # round-robin position: different clients start on different shards
        self.client_id = client_id
        self._masses = np.zeros(len(shards))
        self._counts = np.zeros(len(shards), np.int64)  # sampleable items per shard, as last reported
        self._fresh = False
        self._ticket = 0  # window requests issued: with client_id, seeds each request's draws
        self._deferred: dict[int, list] = {}  # shard -> [ticket, keys list, priorities list] not yet sent
        self._deferred_lock = threading.Lock()  # the learner thread updates while a prefetch thread samples
        self._queued = np.zeros(len(shards))  # on_policy: segments each shard reported queued
        self._take_rr = 0

    def __getstate__(self) -> dict[str, Any]:  # the client pickles (workers get it through Ray)
        state = self.__dict__.copy()
        state["_deferred"], state["_deferred_lock"] = {}, None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._deferred_lock = threading.Lock()

    @property
    def num_shards(self) -> int:
        return len(self.shards)

    # -- insert --------------------------------------------------------------------------------------
    def _route(self, segments: Sequence[bytes | Mapping[str, Any]]) -> list[list[int]]:
        groups: list[list[int]] = [[] for _ in range(self.num_shards)]
        if self.cfg.routing == "round_robin":
            groups[self._rr % self.num_shards] = list(range(len(segments)))  # whole batch, one call
            self._rr += 1
            return groups
        for i, seg in enumerate(segments):
            if not isinstance(seg, Mapping):
                raise ValueError("routing=hash needs segment dicts with worker_id and env_id, got bytes")
            key = f"{seg.get('worker_id', 0)}:{seg.get('env_id', 0)}".encode()
            groups[zlib.crc32(key) % self.num_shards].append(i)
        return groups

    def insert_many(
        self, segments: Sequence[bytes | Mapping[str, Any]], priorities: Sequence[Any] | None = None
    ) -> list[int]:
        """Encodes dict segments here (off the shard's thread) and pushes them; returns acknowledged ids."""
        if not segments:
            return []
        groups = self._route(segments)
        blobs = [
            s
            if isinstance(s, (bytes, bytearray, memoryview))
            else encode_segment(s, compression=self.cfg.codec, layout=self.layout)
            for s in segments
        ]
        calls: list[Call] = []
        for j, idx in enumerate(groups):
            if idx:
                prios = None if priorities is None else [priorities[i] for i in idx]
                calls.append((j, "insert_many", ([blobs[i] for i in idx], prios), {}))
        results = self.shards.call(calls)
        ids: list[int] = [0] * len(segments)
        for (j, *_), res in zip(calls, results):
            for i, sid in zip(groups[j], res):
                ids[i] = sid
        return ids

    # -- on_policy mode -------------------------------------------------------------------------------
    def take(
        self,
        n: int,
        learner_version: int,
        timeout: float | None = -1.0,
        min_segments: int | None = None,
    ) -> TakeBatch:
        """on_policy: up to ``n`` whole decoded segments from all shards, each handed out once.

        Waits (``timeout`` s; -1: cfg.sample_timeout_s; None: forever) until ``min_segments``
        (default ``n``) are gathered, then returns; on a timeout it returns what it has (maybe
        nothing, ``timed_out`` set): segments once taken are never lost. Shares follow what each
        shard reported queued, so the oldest segments overall go first (replay/on_policy.py).
        """
        return take_from_shards(self, n, learner_version, timeout, min_segments)

    # -- snapshots (exact resume) ----------------------------------------------------------------------
    def snapshot(self, directory: str | Path) -> dict[str, Any]:
        """Writes every shard into ``directory`` atomically (replay/client_snapshot.py)."""
        return client_snapshot.snapshot(self, directory)

    def restore(self, directory: str | Path, if_empty: bool = False) -> dict[str, Any]:
        """Restores every shard from a :meth:`snapshot`, all or nothing (replay/client_snapshot.py)."""
        return client_snapshot.restore(self, directory, if_empty)

    def stats(self) -> dict[str, Any]:
        """Sums over shards (size, items, inserts, samples, rates, bytes, waits, evictions) + per-shard."""
        self.flush_updates(wait=False)
        per = self.shards.call([(j, "stats", (), {}) for j in range(self.num_shards)])
        out: dict[str, Any] = {"num_shards": self.num_shards, "shards": per}
        for key in (
            "size",
            "capacity",
            "items",
            "inserts",
            "samples",
            "evictions",
            "rejected",
            "bytes",
            "inserts_per_s",
            "samples_per_s",
            "insert_waits",
            "sample_waits",
            "insert_wait_s",
            "sample_wait_s",
            "priority_updates",
            "stale_priority_updates",
            "windows_built",
            "window_build_s",
            "consumed",
            "stale_dropped",
            "take_waits",
            "take_wait_s",
        ):
            out[key] = sum(s.get(key, 0) for s in per)
        return out

    def size(self) -> int:
        """Segments stored over all shards."""
        return int(self.stats()["size"])


def _wrap(shards: list[Any]) -> ShardSet:
    if shards and hasattr(getattr(shards[0], "insert_many", None), "remote"):
        # Ray stays at the edge: deploy/ builds the ShardSet of actor handles and passes it in.
        raise TypeError(
            "ReplayClient got Ray actor handles: pass a ShardSet instead "
            "(deploy.ray_replay.RayShardSet(handles), or deploy.ray_replay.make_ray_client)"
        )
    return LocalShardSet(shards)
