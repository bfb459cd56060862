"""ReplayShard: one shard of the replay, a plain class (Ray wraps it in deploy/ray_replay.py).

It validates and stores segment blobs (FIFO at capacity), keeps a sum-tree over their core steps,
and gates inserts and samples with the rate limiter. The calling loops::

    # producers (rollout workers, through ReplayClient)
    seg_ids = shard.insert_many([blob, ...], priorities=None)   # blocks while sampling lags behind
    # the learner
    s = shard.sample(64)                                         # ShardSample; blocks while inserts lag
    shard.update_priorities(s.keys, new_priorities)
    shard.stats()                                                # size, rates, bytes, waits, evictions

Thread-safe: inserts and samples may run in parallel threads (a threaded Ray actor). Segment
validation happens before any state changes, so a rejected batch leaves the shard untouched.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from shared.segment import SegmentError, decode_segment
from shared.types import SegmentLayout

from .batch import MAX_CORE_STEPS, MAX_SHARDS, ShardSample, item_keys, segment_ids, split_keys
from .checks import prepare_segment, spec_of
from .config import ReplayConfig
from .index import SegmentIndex
from .rate_limiter import RateLimiter, RateLimitTimeout, RateMeter
from .redis_storage import RedisStorage, connect, key_prefix
from .storage import MemoryStorage, SegmentStorage
from .windows import crop_windows

STATE_VERSION = 1


def make_storage(cfg: ReplayConfig, shard_id: int) -> SegmentStorage:
    if cfg.backend == "memory":
        return MemoryStorage()
    client = connect(cfg.redis_host, cfg.redis_port, cfg.password(), cfg.redis_db)
    return RedisStorage(client, key_prefix(cfg.run_name, shard_id), cache_blobs=cfg.redis_cache_blobs)


class ReplayShard:
    """Prioritized, rate-limited storage of segments; items are (segment, core step)."""

    def __init__(
        self,
        cfg: ReplayConfig,
        shard_id: int = 0,
        layout: SegmentLayout | None = None,
        storage: SegmentStorage | None = None,
    ):
        if not 0 <= shard_id < MAX_SHARDS:
            raise ValueError(f"shard_id {shard_id} outside [0, {MAX_SHARDS})")
        self.cfg = cfg
        self.shard_id = shard_id
        self.layout = layout
        limits = cfg.per_shard()
        self.capacity = limits.capacity
        self.limiter = RateLimiter(cfg.samples_per_insert, limits.min_size_to_sample, limits.error_buffer)
        self.storage = storage if storage is not None else make_storage(cfg, shard_id)
        self._rng = np.random.default_rng(cfg.seed + shard_id)
        self._lock = threading.RLock()
        self._insert_rate, self._sample_rate = RateMeter(), RateMeter()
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
        sizes = []
        for start in range(0, len(stored.seqs), 64):  # bounded reads: a shard may hold gigabytes
            sizes += [len(b) for b in self.storage.get_many(stored.seqs[start : start + 64])]
        index.add(stored.seqs, [p.astype(np.float64) for p in stored.priorities], sizes)
        self._next_seq = max(self._next_seq, stored.seqs[-1] + 1)
        self.inserts = stored.meta.get("inserts", len(stored.seqs))
        self.evictions = stored.meta.get("evictions", 0)
        # Restart the ratio at its balanced point rather than replaying history we did not persist.
        size, spi = len(stored.seqs), self.limiter.samples_per_insert
        self.limiter.restore(size, max(0, int(size * spi - spi * self.limiter.min_size_to_sample)), 0)

    # -- insert --------------------------------------------------------------------------------------
    def _prepare(
        self, i: int, segment: bytes | Mapping[str, Any], priorities: Any
    ) -> tuple[bytes, np.ndarray, dict[str, Any]]:
        base = self.cfg.initial_priority or (self._index.max_priority if self._index else 1.0)
        return prepare_segment(
            i, segment, priorities, self.cfg, self.layout, self._spec, self.length, base
        )

    def insert_many(
        self,
        segments: Sequence[bytes | Mapping[str, Any]],
        priorities: Sequence[Any] | None = None,
        timeout: float | None = -1.0,
    ) -> list[int]:
        """Stores segments (IPC bytes or dicts) and returns their segment ids once they are acknowledged.

        ``priorities``: per segment a [length] vector or None (= the initial priority). ``timeout``: seconds
        to wait on the rate limiter (-1: the config's insert_timeout_s; None: forever). A segment that fails
        validation raises SegmentError before anything is stored; a rate-limiter timeout raises
        RateLimitTimeout after storing (and acknowledging in ``.segment_ids``) the segments that fit.
        """
        if priorities is not None and len(priorities) != len(segments):
            raise SegmentError("priorities", f"{len(priorities)} vectors for {len(segments)} segments")
        timeout = self.cfg.timeout("insert") if timeout == -1.0 else timeout
        prepared = []
        try:
            for i, seg in enumerate(segments):
                prepared.append(self._prepare(i, seg, None if priorities is None else priorities[i]))
                if self._spec is None:
                    with self._lock:  # the first segment ever fixes the shard's fields and core length
                        if self._spec is None:
                            self._spec = spec_of(prepared[0][2])
                            if self._index is None:
                                self._make_index(len(prepared[0][1]))
        except SegmentError as exc:
            with self._lock:
                self.rejected += len(segments)
            raise SegmentError(exc.field, f"shard {self.shard_id}, batch item {len(prepared)}: {exc}") from None
        ids: list[int] = []
        deadline = None if timeout is None else time.monotonic() + timeout
        pos = 0
        while pos < len(prepared):
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                k = self.limiter.acquire_inserts(len(prepared) - pos, remaining, commit=False)
            except RateLimitTimeout as exc:
                exc.segment_ids = ids  # type: ignore[attr-defined]
                raise
            try:
                ids.extend(self._store(prepared[pos : pos + k]))
            except BaseException:
                self.limiter.cancel_inserts(k)
                raise
            self.limiter.commit_inserts(k)  # only now may a waiting sample count them: they are indexed
            pos += k
        return ids

    def _store(self, batch: list[tuple[bytes, np.ndarray, dict[str, Any]]]) -> list[int]:
        with self._lock:
            index = self._index
            batch = batch[-self.capacity :]  # a batch larger than the shard keeps its newest part
            evict = index.oldest(max(0, len(index) + len(batch) - self.capacity))
            seqs = list(range(self._next_seq, self._next_seq + len(batch)))
            meta = {
                "next_seq": self._next_seq + len(batch),
                "inserts": self.inserts + len(batch),
                "evictions": self.evictions + len(evict),
            }
            # Storage first: if it fails, the in-memory index is untouched.
            self.storage.put_many([(s, b, p.astype(np.float32)) for s, (b, p, _) in zip(seqs, batch)], evict, meta)
            index.replace(evict, seqs, [p for _, p, _ in batch], [len(b) for b, _, _ in batch])
            for s in evict:
                self._decoded.pop(s, None)
            if self._keep_decoded:
                self._decoded.update(zip(seqs, (seg for _, _, seg in batch)))
            self._next_seq += len(batch)
            self.inserts += len(batch)
            self.evictions += len(evict)
            self._insert_rate.add(self.inserts)
        self.limiter.on_delete(len(evict))
        return segment_ids(self.shard_id, np.array(seqs)).tolist()

    # -- sample --------------------------------------------------------------------------------------
    def sample(self, batch_size: int, timeout: float | None = -1.0, crop: int | None = None) -> ShardSample:
        """Draws ``batch_size`` items with P(i) ~ p_i^alpha (stratified); waits on the rate limiter.

        With ``crop`` (= K + n + 1) the items come back as stacked window crops (replay/windows.py)
        instead of whole segments: what a Ray learner wants, since it moves far fewer bytes.
        """
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        timeout = self.cfg.timeout("sample") if timeout == -1.0 else timeout
        self.limiter.acquire_samples(batch_size, timeout)
        with self._lock:
            index = self._index
            if index is None or index.count == 0:
                raise RuntimeError(f"shard {self.shard_id}: no sampleable items (size {self.size})")
            seqs, item_index, steps, masses, total = index.sample(self._rng, batch_size)
            segments = self._segments(seqs.tolist())
            self.samples += batch_size
            self._sample_rate.add(self.samples)
            count = index.count
        windows = None
        if crop is not None:
            windows = crop_windows(segments, item_index, steps, crop)
            segments = []
        return ShardSample(
            shard_id=self.shard_id,
            segments=segments,
            windows=windows,
            segment_index=item_index,
            steps=steps,
            keys=item_keys(self.shard_id, seqs[item_index], steps),
            masses=masses,
            total=total,
            count=count,
        )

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
        return len(self._index) if self._index is not None else 0

    def totals(self) -> tuple[float, int]:
        """(sum of p^alpha, sampleable items): what the client splits sample requests by."""
        with self._lock:
            return (self._index.total, self._index.count) if self._index is not None else (0.0, 0)

    # -- priorities ----------------------------------------------------------------------------------
    def update_priorities(self, keys: np.ndarray, priorities: np.ndarray) -> int:
        """Sets new priorities of items by key; keys of evicted segments or other shards are skipped.

        Returns the number of items updated. NaN, inf or negative priorities raise ValueError.
        """
        keys = np.asarray(keys, np.int64).reshape(-1)
        prio = np.asarray(priorities, np.float64).reshape(-1)
        if keys.shape != prio.shape:
            raise ValueError(f"update_priorities: {keys.size} keys but {prio.size} priorities")
        if not np.all(np.isfinite(prio)) or np.any(prio < 0):
            raise ValueError("update_priorities: priorities must be finite and >= 0")
        shard, seq, t = split_keys(keys)
        mine = shard == self.shard_id
        with self._lock:
            if self._index is None:
                self.stale_updates += int(keys.size)
                return 0
            applied, touched = self._index.update(seq[mine], t[mine], np.maximum(prio[mine], self.cfg.min_priority))
            self.stale_updates += int(keys.size - applied)
            self.priority_updates += applied
            if touched and self.storage.durable:
                self.storage.set_priorities(touched, list(self._index.priorities(touched).astype(np.float32)))
            return applied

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
            }
        out.update(self.limiter.stats())
        stats = getattr(self.storage, "stats", None)
        if stats is not None:
            out.update(stats())
        return out

    def get_state(self) -> dict[str, Any]:
        """Everything needed to rebuild the shard: plain numpy arrays, bytes and ints (no pickled objects)."""
        with self._lock:
            seqs = self._index.seqs() if self._index is not None else []
            return {
                "version": STATE_VERSION,
                "shard_id": self.shard_id,
                "seqs": np.array(seqs, np.int64),
                "blobs": self.storage.get_many(seqs),
                "priorities": self._index.priorities(seqs) if seqs else np.zeros((0, self.length)),
                "next_seq": self._next_seq,
                "counters": {
                    "inserts": self.inserts,
                    "samples": self.samples,
                    "evictions": self.evictions,
                    "limiter_inserts": self.limiter.inserts,
                    "limiter_samples": self.limiter.samples,
                    "limiter_deletes": self.limiter.deletes,
                },
            }

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Replaces the shard's content with ``state`` (from get_state); blobs are re-validated."""
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"shard state version {state.get('version')!r} != {STATE_VERSION}")
        seqs = [int(s) for s in state["seqs"]]
        if len(seqs) > self.capacity:
            raise ValueError(f"shard state holds {len(seqs)} segments > capacity {self.capacity}")
        prios = np.asarray(state["priorities"], np.float64)
        blobs = [bytes(b) for b in state["blobs"]]
        decoded = [decode_segment(b, self.layout, validate=self.cfg.validate_inserts) for b in blobs]
        counters = state["counters"]
        with self._lock:
            self.storage.clear()
            self._reset()
            if seqs:
                self._spec = spec_of(decoded[0])
                index = self._index or self._make_index(prios.shape[1])
                meta = {
                    "next_seq": int(state["next_seq"]),
                    "inserts": int(counters["inserts"]),
                    "evictions": int(counters["evictions"]),
                }
                new = [(s, b, p.astype(np.float32)) for s, b, p in zip(seqs, blobs, prios)]
                self.storage.put_many(new, [], meta)
                index.add(seqs, list(prios), [len(b) for b in blobs])
                if self._keep_decoded:
                    self._decoded.update(zip(seqs, decoded))
            self._next_seq = int(state["next_seq"])
            self.inserts, self.samples = int(counters["inserts"]), int(counters["samples"])
            self.evictions = int(counters["evictions"])
            self.limiter.restore(counters["limiter_inserts"], counters["limiter_samples"], counters["limiter_deletes"])
