"""ReplayShard's on_policy mode (PPO): whole segments queued oldest first, each taken once, stale ones dropped.

:class:`ShardOnPolicy` is a mixin of :class:`replay.shard.ReplayShard` (which holds the state); the queue
itself, with its back-pressure and version-lag rule, is replay/on_policy.py's OnPolicyQueue. Segments are
stored like prioritized ones (so a Redis-backed shard reloads them) and removed from storage once taken or
dropped.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from shared.segment import SegmentError

from .batch import TakeResult, segment_ids
from .config import ReplayConfig
from .on_policy import OnPolicyQueue, Queued
from .rate_limiter import RateLimitTimeout, RateMeter
from .storage import SegmentStorage


class ShardOnPolicy:
    """``take`` and the on_policy insert path of ``insert_many``."""

    cfg: ReplayConfig
    shard_id: int
    on_policy: bool
    queue: OnPolicyQueue | None
    storage: SegmentStorage
    inserts: int
    _lock: threading.RLock
    _decoded: dict[int, dict[str, Any]]
    _keep_decoded: bool
    _next_seq: int
    _insert_rate: RateMeter

    if TYPE_CHECKING:  # ReplayShard's

        def _segments(self, seqs: list[int]) -> list[dict[str, Any]]: ...

    def _insert_on_policy(
        self, prepared: list[tuple[bytes, np.ndarray, dict[str, Any]]], timeout: float | None
    ) -> list[int]:
        """on_policy: queue the segments, waiting while the queue is full (back-pressure on the actors)."""
        for i, (_, _, seg) in enumerate(prepared):
            if "weight_version" not in seg:
                raise SegmentError("weight_version", f"shard {self.shard_id}, batch item {i}: on_policy needs it")
        ids: list[int] = []
        deadline = None if timeout is None else time.monotonic() + timeout
        pos = 0
        while pos < len(prepared):
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                k = self.queue.reserve(len(prepared) - pos, remaining)
            except RateLimitTimeout as exc:
                exc.segment_ids = ids  # type: ignore[attr-defined]
                raise
            batch = prepared[pos : pos + k]
            try:
                with self._lock:
                    seqs = list(range(self._next_seq, self._next_seq + k))
                    meta = {"next_seq": self._next_seq + k, "inserts": self.inserts + k}
                    self.storage.put_many([(q, b, p.astype(np.float32)) for q, (b, p, _) in zip(seqs, batch)], [], meta)
                    if self._keep_decoded:
                        self._decoded.update(zip(seqs, (seg for _, _, seg in batch)))
                    self._next_seq += k
                    self.inserts += k
                    self._insert_rate.add(self.inserts)
            except BaseException:
                self.queue.cancel(k)
                raise
            items = [Queued(q, int(seg["weight_version"]), len(b)) for q, (b, _, seg) in zip(seqs, batch)]
            self._forget(self.queue.commit(items, k))  # already stale for the learner: dropped at once
            ids.extend(segment_ids(self.shard_id, np.array(seqs)).tolist())
            pos += k
        return ids

    def _forget(self, items: list[Queued]) -> None:
        """Removes taken or dropped on_policy segments from storage."""
        if items:
            seqs = [q.seq for q in items]
            with self._lock:
                self.storage.put_many([], seqs, {"next_seq": self._next_seq, "inserts": self.inserts})
                for q in seqs:
                    self._decoded.pop(q, None)

    def take(
        self, n: int, learner_version: int, timeout: float | None = -1.0, min_segments: int = 1
    ) -> TakeResult:
        """on_policy: up to ``n`` whole decoded segments, oldest first, removed from the shard.

        Waits (``timeout`` s; -1: the config's sample_timeout_s; None: forever) until at least
        ``min(min_segments, n)`` fresh segments are queued, then hands out what is there, up to ``n``;
        on a timeout it returns what it has (maybe nothing, ``timed_out`` set). A segment whose
        ``weight_version < learner_version - max_version_lag`` is dropped and counted, never returned.
        """
        if not self.on_policy:
            raise RuntimeError(f"shard {self.shard_id}: take() needs replay.mode=on_policy (this is {self.cfg.mode})")
        if n < 0:
            raise ValueError(f"take: n must be >= 0, got {n}")
        timeout = self.cfg.timeout("sample") if timeout == -1.0 else timeout
        taken, dropped, timed_out = self.queue.take(n, int(learner_version), timeout, min_segments)
        with self._lock:
            segments = self._segments([q.seq for q in taken])
        self._forget(taken + dropped)
        return TakeResult(
            shard_id=self.shard_id,
            segments=segments,
            segment_ids=segment_ids(self.shard_id, np.array([q.seq for q in taken], np.int64)).tolist(),
            stale_dropped=len(dropped),
            size=len(self.queue),
            timed_out=timed_out,
        )
