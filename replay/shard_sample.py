"""ReplayShard's prioritized sampling: items drawn with P(i) ~ p_i^alpha, whole, cropped or cut into windows
here, and the priority updates that steer the draws.

:class:`ShardSampling` is a mixin of :class:`replay.shard.ReplayShard` (which holds the state). Every draw
first waits on the rate limiter; ``sample_windows`` with a ticket draws from a generator seeded by the ticket
alone, so concurrent requests give the same windows in any order (in process and through Ray).
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from .batch import ShardSample, ShardWindows, item_keys, split_keys
from .config import ReplayConfig
from .index import SegmentIndex
from .rate_limiter import RateLimiter, RateMeter
from .storage import SegmentStorage
from .windows import WindowBuilder, crop_windows


class ShardSampling:
    """``sample``, ``sample_windows`` and ``update_priorities`` (prioritized mode)."""

    cfg: ReplayConfig
    shard_id: int
    on_policy: bool
    windows: WindowBuilder | None
    limiter: RateLimiter
    storage: SegmentStorage
    samples: int
    windows_built: int
    window_build_s: float
    priority_updates: int
    stale_updates: int
    _lock: threading.RLock
    _rng: np.random.Generator
    _index: SegmentIndex | None
    _sample_rate: RateMeter

    if TYPE_CHECKING:  # ReplayShard's

        @property
        def size(self) -> int: ...

        def _segments(self, seqs: list[int]) -> list[dict[str, Any]]: ...

    def _check_prioritized(self) -> None:
        if self.on_policy:
            raise RuntimeError(f"shard {self.shard_id}: replay.mode=on_policy serves take(), not sampling")

    def _draw(self, batch_size: int, timeout: float | None, rng: np.random.Generator) -> tuple:
        """The draw both samplers share: waits on the rate limiter, then (seqs, item_index, steps, masses,
        total, segments, count) under the lock; ``timeout`` -1.0 means the config's sample timeout."""
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        timeout = self.cfg.timeout("sample") if timeout == -1.0 else timeout
        self.limiter.acquire_samples(batch_size, timeout)
        with self._lock:
            index = self._index
            if index is None or index.count == 0:
                raise RuntimeError(f"shard {self.shard_id}: no sampleable items (size {self.size})")
            seqs, item_index, steps, masses, total = index.sample(rng, batch_size)
            segments = self._segments(seqs.tolist())
            self.samples += batch_size
            self._sample_rate.add(self.samples)
            return seqs, item_index, steps, masses, total, segments, index.count

    def sample(self, batch_size: int, timeout: float | None = -1.0, crop: int | None = None) -> ShardSample:
        """Draws ``batch_size`` items with P(i) ~ p_i^alpha (stratified); waits on the rate limiter.

        With ``crop`` (= K + n + 1) the items come back as stacked window crops (replay/windows.py)
        instead of whole segments: what a Ray learner wants, since it moves far fewer bytes.
        """
        self._check_prioritized()
        seqs, item_index, steps, masses, total, segments, count = self._draw(batch_size, timeout, self._rng)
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

    def sample_windows(
        self,
        batch_size: int,
        windows: WindowBuilder | None = None,
        ticket: tuple[int, ...] | None = None,
        timeout: float | None = -1.0,
        updates: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> ShardWindows:
        """Draws like :meth:`sample` and cuts the items into training windows here, with ``windows``
        (or the builder given at construction): only the window arrays leave the shard.

        ``ticket`` (the client's id and request number) seeds this request's generator, so the draws
        and the builder's randomness depend on the ticket and the index only, not on the order in
        which concurrent requests run: the same seeds give the same windows in process and through
        Ray. Without a ticket the shard's own generator is used. ``updates``: (keys, priorities) the
        client deferred (ReplayClient.update_priorities), applied before the draw.
        """
        self._check_prioritized()
        if updates is not None:
            self.update_priorities(*updates)
        builder = windows if windows is not None else self.windows
        if builder is None:
            raise RuntimeError(f"shard {self.shard_id}: sample_windows needs a window builder (windows=...)")
        rng = self._rng if ticket is None else np.random.default_rng([self.cfg.seed, self.shard_id, *ticket])
        seqs, item_index, steps, masses, total, segments, count = self._draw(batch_size, timeout, rng)
        t0 = time.perf_counter()
        arrays = builder([segments[i] for i in item_index], steps, rng)
        build_s = time.perf_counter() - t0
        with self._lock:
            self.windows_built += batch_size
            self.window_build_s += build_s
        return ShardWindows(
            shard_id=self.shard_id,
            arrays=arrays,
            keys=item_keys(self.shard_id, seqs[item_index], steps),
            masses=masses,
            total=total,
            count=count,
            build_s=build_s,
        )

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
