"""ReplayShard: one shard of the replay, a plain class (Ray wraps it in deploy/ray_replay.py).

It validates and stores segment blobs (FIFO at capacity), keeps a sum-tree over their core steps,
and gates inserts and samples with the rate limiter. The calling loops::

    # producers (rollout workers, through ReplayClient)
    seg_ids = shard.insert_many([blob, ...], priorities=None)   # blocks while sampling lags behind
    # the learner
    s = shard.sample(64)                                         # ShardSample; blocks while inserts lag
    w = shard.sample_windows(64, windows=cutter, ticket=(0, i))  # ShardWindows: windows cut here
    shard.update_priorities(s.keys, new_priorities)
    shard.stats()                                                # size, rates, bytes, waits, evictions
    # on_policy mode (PPO): whole segments, each once, oldest first, stale ones dropped
    t = shard.take(8, learner_version=12, timeout=5.0)          # TakeResult
    # exact resume (replay/shard_state.py): items, priorities, counters, RNG
    shard.snapshot(directory); shard.restore(directory)

Thread-safe: inserts and samples may run in parallel threads (a threaded Ray actor). Segment
validation happens before any state changes, so a rejected batch leaves the shard untouched.

Here: the shard's state, its reload from durable storage, reads, stats and the state/snapshot entry
points. The operations are mixins in their own modules: inserts (replay/shard_insert.py), on_policy
queueing and take (replay/shard_on_policy.py), sampling and priority updates (replay/shard_sample.py);
persistence is replay/shard_state.py.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping
from typing import Any

import numpy as np

from shared.segment import SegmentError, decode_segment
from shared.types import SegmentLayout

from . import shard_state
from .batch import MAX_CORE_STEPS, MAX_SHARDS
from .checks import spec_of
from .config import ReplayConfig
from .index import SegmentIndex
from .on_policy import OnPolicyQueue, Queued
from .rate_limiter import RateLimiter, RateMeter
from .redis_storage import RedisStorage, connect, key_prefix
from .shard_insert import ShardInserts
from .shard_on_policy import ShardOnPolicy
from .shard_sample import ShardSampling
from .storage import MemoryStorage, SegmentStorage
from .windows import WindowBuilder

STATE_VERSION = shard_state.STATE_VERSION


def make_storage(cfg: ReplayConfig, shard_id: int) -> SegmentStorage:
    if cfg.backend == "memory":
        return MemoryStorage()
    # A shard restarted while redis-server restarts too waits for it (up to outage_timeout_s).
    client = connect(cfg.redis_host, cfg.redis_port, cfg.password(), cfg.redis_db, wait_s=cfg.outage_timeout_s)
    return RedisStorage(
        client, key_prefix(cfg.run_name, shard_id), cache_blobs=cfg.redis_cache_blobs, wait_s=cfg.outage_timeout_s
    )


class ReplayShard(ShardInserts, ShardOnPolicy, ShardSampling):
    """Prioritized, rate-limited storage of segments; items are (segment, core step)."""

    def __init__(
        self,
        cfg: ReplayConfig,
        shard_id: int = 0,
        layout: SegmentLayout | None = None,
        storage: SegmentStorage | None = None,
        windows: WindowBuilder | None = None,
    ):
        if not 0 <= shard_id < MAX_SHARDS:
            raise ValueError(f"shard_id {shard_id} outside [0, {MAX_SHARDS})")
        self.cfg = cfg
        self.shard_id = shard_id
        self.layout = layout
        self.windows = windows  # default window builder of sample_windows (deploy/ injects it)
        limits = cfg.per_shard()
        self.capacity = limits.capacity
        self.limiter = RateLimiter(cfg.samples_per_insert, limits.min_size_to_sample, limits.error_buffer)
        self.storage = storage if storage is not None else make_storage(cfg, shard_id)
        self._rng = np.random.default_rng(cfg.seed + shard_id)
        self._lock = threading.RLock()
        self._insert_rate, self._sample_rate = RateMeter(), RateMeter()
        self.on_policy = cfg.mode == "on_policy"
        self.queue = OnPolicyQueue(self.capacity, cfg.max_version_lag) if self.on_policy else None
        self._snapshot_files: dict[str, dict[str, Any]] = {}  # chunks of the last snapshot (hard-link reuse)
        self._staged: Any = None  # a verified snapshot waiting for commit_restore
        # Decoded views of uncompressed blobs cost no memory (they point into the blob): keep them.
        self._keep_decoded = cfg.compression == "none" and (
            cfg.backend == "memory" or cfg.redis_cache_blobs or storage is not None
        )
        self._reset()
        self._reload()

    # -- setup ---------------------------------------------------------------------------------------
    def _reset(self) -> None:
        self._spec: dict[str, tuple] | None = None  # fields of the first segment: all must match it
        self._index: SegmentIndex | None = None  # created once the core length is known
        self._decoded: dict[int, dict[str, Any]] = {}
        self._next_seq = 0
        self.inserts = self.samples = self.evictions = 0
        self.rejected = self.priority_updates = self.stale_updates = 0
        self.windows_built, self.window_build_s = 0, 0.0
        if self.on_policy:
            self.queue = OnPolicyQueue(self.capacity, self.cfg.max_version_lag)
        if self.layout is not None:
            self._make_index(self.layout.length)

    def _make_index(self, length: int) -> SegmentIndex:
        if not 0 < length <= MAX_CORE_STEPS:
            raise SegmentError("valid", f"core length {length} outside (0, {MAX_CORE_STEPS}]")
        self._index = SegmentIndex(self.capacity, length, self.cfg.alpha)
        return self._index

    @property
    def length(self) -> int:
        """Core steps per segment (0 until the first segment when the shard has no layout)."""
        return self._index.length if self._index is not None else 0

    def _reload(self) -> None:
        """Rebuilds the index from durable storage (a restarted shard serves what it acknowledged)."""
        stored = self.storage.load()
        self._next_seq = stored.meta.get("next_seq", 0)
        if not stored.seqs:
            return
        if len(stored.seqs) > self.capacity:
            raise ValueError(
                f"shard {self.shard_id}: storage holds {len(stored.seqs)} segments > capacity {self.capacity}"
            )
        first = decode_segment(self.storage.get_many(stored.seqs[:1])[0], validate=False)
        self._spec = spec_of(first)
        index = self._index or self._make_index(len(stored.priorities[0]))
        sizes, versions = [], []
        for start in range(0, len(stored.seqs), 64):  # bounded reads: a shard may hold gigabytes
            blobs = self.storage.get_many(stored.seqs[start : start + 64])
            sizes += [len(b) for b in blobs]
            if self.on_policy:  # the queue's order needs each segment's acting version (blob metadata)
                versions += [int(decode_segment(b, validate=False)["weight_version"]) for b in blobs]
        self._next_seq = max(self._next_seq, stored.seqs[-1] + 1)
        if self.on_policy:  # the queue again, oldest first
            # The durable insert count carries on: it was written back as 0 + k after every restart before.
            self.inserts = int(stored.meta.get("inserts", len(sizes)))
            counters = {"inserts": self.inserts, "consumed": 0, "stale_dropped": 0}
            self.queue.restore(
                [Queued(s, v, n) for s, v, n in zip(stored.seqs, versions, sizes)], {**counters, "learner_version": -1}
            )
            return
        index.add(stored.seqs, [p.astype(np.float64) for p in stored.priorities], sizes)
        self.inserts = stored.meta.get("inserts", len(stored.seqs))
        self.evictions = stored.meta.get("evictions", 0)
        # Restart the ratio at its balanced point rather than replaying history we did not persist.
        size, spi = len(stored.seqs), self.limiter.samples_per_insert
        self.limiter.restore(size, max(0, int(size * spi - spi * self.limiter.min_size_to_sample)), 0)

    # -- reads (inserts: shard_insert.py, on_policy: shard_on_policy.py, sampling: shard_sample.py) --------
    def _segments(self, seqs: list[int]) -> list[dict[str, Any]]:
        """Decoded segments; uncompressed in-memory blobs keep their decoded views (decoding is free)."""
        missing = [s for s in seqs if s not in self._decoded]
        found: dict[int, dict[str, Any]] = {}
        if missing:
            blobs = self.storage.get_many(missing)
            found = {s: decode_segment(b, validate=False) for s, b in zip(missing, blobs)}
            if self._keep_decoded:
                self._decoded.update(found)
        return [self._decoded.get(s) or found[s] for s in seqs]

    @property
    def size(self) -> int:
        if self.on_policy:
            return len(self.queue)
        return len(self._index) if self._index is not None else 0

    def totals(self) -> tuple[float, int]:
        """(sum of p^alpha, sampleable items): what the client splits sample requests by."""
        with self._lock:
            return (self._index.total, self._index.count) if self._index is not None else (0.0, 0)

    # -- state ---------------------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """Counters and gauges for metrics and the progress line."""
        with self._lock:
            index = self._index
            out: dict[str, Any] = {
                "shard_id": self.shard_id,
                "pid": os.getpid(),
                "backend": self.cfg.backend,
                "size": self.size,
                "capacity": self.capacity,
                "items": index.count if index else 0,
                "inserts": self.inserts,
                "samples": self.samples,
                "evictions": self.evictions,
                "rejected": self.rejected,
                "priority_updates": self.priority_updates,
                "stale_priority_updates": self.stale_updates,
                "bytes": index.nbytes if index else 0,
                "total_priority": index.total if index else 0.0,
                "max_priority": index.max_priority if index else 1.0,
                "inserts_per_s": self._insert_rate.rate(),
                "samples_per_s": self._sample_rate.rate(),
                "mode": self.cfg.mode,
                "windows_built": self.windows_built,
                "window_build_s": self.window_build_s,
            }
        out.update(self.limiter.stats())
        if self.on_policy:  # the queue's counts replace the (unused) sampling ones
            out.update(self.queue.stats(), bytes=self.queue.nbytes, items=len(self.queue))
        stats = getattr(self.storage, "stats", None)
        if stats is not None:
            out.update(stats())
        return out

    def get_state(self) -> dict[str, Any]:
        """Everything needed to rebuild the shard in memory: numpy arrays, bytes and ints (no pickles)."""
        return shard_state.get_state(self)

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Replaces the shard's content with ``state`` (from get_state); blobs are re-validated."""
        shard_state.set_state(self, state)

    # -- snapshots (exact resume; format in replay/snapshot.py) --------------------------------------
    def snapshot(self, directory: str, final_dir: str | None = None) -> dict[str, Any]:
        """Writes this shard's items, priorities, counters and RNG into ``directory`` (atomically, with
        hashes); returns {file, sha256, size}. ``final_dir``: where the directory will live once the
        client commits it (unchanged blob chunks of that snapshot are hard-linked next time)."""
        return shard_state.snapshot(self, directory, final_dir)

    def prepare_restore(
        self, directory: str, manifest_sha256: str | None = None, if_empty: bool = False
    ) -> dict[str, Any]:
        """Reads and verifies this shard's snapshot without changing anything (SnapshotError naming the
        file on any problem); :meth:`commit_restore` then installs it. With ``if_empty`` a shard that
        already holds segments keeps them (a restarted learner beside live shards)."""
        return shard_state.prepare_restore(self, directory, manifest_sha256, if_empty)

    def commit_restore(self) -> dict[str, Any]:
        return shard_state.commit_restore(self)

    def abort_restore(self) -> None:
        self._staged = None

    def restore(self, directory: str, if_empty: bool = False) -> dict[str, Any]:
        """prepare_restore + commit_restore: the shard afterwards samples exactly as when it was saved."""
        self.prepare_restore(directory, None, if_empty)
        return self.commit_restore()
