"""ReplayShard's inserts in prioritized mode: validate a batch, then store it FIFO under the rate limiter.

:class:`ShardInserts` is a mixin of :class:`replay.shard.ReplayShard` (which holds the state).
``insert_many`` validates every segment before any state changes (a rejected batch leaves the shard
untouched), then stores as many as the rate limiter admits at a time: storage first, then the index, and
only then are the inserts committed to the limiter, so a waiting sample never counts an unindexed item.
on_policy shards hand the validated batch to replay/shard_on_policy.py instead.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from shared.segment import SegmentError
from shared.types import SegmentLayout

from .batch import segment_ids
from .checks import prepare_segment, spec_of
from .config import ReplayConfig
from .index import SegmentIndex
from .rate_limiter import RateLimiter, RateLimitTimeout, RateMeter
from .storage import SegmentStorage


class ShardInserts:
    """``insert_many`` and its storing step (prioritized mode)."""

    cfg: ReplayConfig
    shard_id: int
    layout: SegmentLayout | None
    capacity: int
    limiter: RateLimiter
    storage: SegmentStorage
    on_policy: bool
    inserts: int
    evictions: int
    rejected: int
    _lock: threading.RLock
    _spec: dict[str, tuple] | None
    _index: SegmentIndex | None
    _decoded: dict[int, dict[str, Any]]
    _keep_decoded: bool
    _next_seq: int
    _insert_rate: RateMeter

    if TYPE_CHECKING:  # ReplayShard's and ShardOnPolicy's

        @property
        def length(self) -> int: ...

        def _make_index(self, length: int) -> SegmentIndex: ...

        def _insert_on_policy(
            self, prepared: list[tuple[bytes, np.ndarray, dict[str, Any]]], timeout: float | None
        ) -> list[int]: ...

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
        if self.on_policy:
            return self._insert_on_policy(prepared, timeout)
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
