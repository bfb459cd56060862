"""ReplayClient: routes inserts to shards and merges prioritized samples from all of them.

Works with plain ReplayShard objects (in-process) and with Ray actor handles (deploy/ray_replay.py
provides the Ray ShardSet; handles passed here are wrapped automatically)::

    client = ReplayClient(shards, cfg)                       # shards: list of ReplayShard or actor handles
    client.insert_many(segments)                             # dicts (encoded here) or IPC bytes
    batch = client.sample(256)                               # SampleBatch, IS weights over all shards
    windows, batch = client.sample_windows(256, make_windows, K=5, n=10)
    client.update_priorities(batch.keys, priorities)

Sample requests are split across shards in proportion to their total mass (sum of p^alpha), so the
merged batch follows P(i) = p_i^alpha / sum over all shards; the IS weights use that global P(i)
and the global item count N.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, TypeVar

import numpy as np

from shared.segment import encode_segment
from shared.types import SegmentLayout

from .batch import SampleBatch, ShardSample, segment_ids, split_keys
from .config import ReplayConfig
from .windows import concat_windows, split_windows

T = TypeVar("T")
Call = tuple[int, str, tuple, dict]


class ShardSet(Protocol):
    """A group of shards that runs method calls, concurrently where it can."""

    def __len__(self) -> int: ...

    def call(self, calls: Sequence[Call], wait: bool = True) -> list[Any]:
        """Runs ``(shard index, method, args, kwargs)`` calls; returns their results in order."""
        ...


class LocalShardSet:
    """Plain in-process shards, called one after the other."""

    def __init__(self, shards: Sequence[Any]):
        self.shards = list(shards)

    def __len__(self) -> int:
        return len(self.shards)

    def call(self, calls: Sequence[Call], wait: bool = True) -> list[Any]:
        return [getattr(self.shards[i], method)(*args, **kwargs) for i, method, args, kwargs in calls]


def split_counts(total: int, masses: np.ndarray) -> np.ndarray:
    """Splits ``total`` draws in proportion to ``masses`` (largest remainder); all zero: evenly."""
    masses = np.asarray(masses, np.float64)
    if masses.sum() <= 0:
        masses = np.ones_like(masses)
    share = masses / masses.sum() * total
    counts = np.floor(share).astype(np.int64)
    rest = total - int(counts.sum())
    if rest:
        counts[np.argsort(-(share - counts), kind="stable")[:rest]] += 1
    return counts


def importance_weights(probabilities: np.ndarray, count: int, beta: float) -> np.ndarray:
    """(N P(i))^-beta divided by the batch maximum (so the least likely item gets weight 1)."""
    w = np.power(np.maximum(count * probabilities, 1e-300), -beta)
    return (w / w.max()).astype(np.float32)


class ReplayClient:
    """The replay as the workers and the learner see it."""

    def __init__(
        self,
        shards: ShardSet | Sequence[Any],
        cfg: ReplayConfig,
        layout: SegmentLayout | None = None,
        client_id: int = 0,
    ):
        if not isinstance(shards, (LocalShardSet,)) and not hasattr(shards, "call"):
            shards = _wrap(list(shards))
        if len(shards) == 0:
            raise ValueError("ReplayClient needs at least one shard")
        self.shards = shards
        self.cfg = cfg
        self.layout = layout
        self._rr = client_id  # round-robin position: different clients start on different shards
        self._masses = np.zeros(len(shards))
        self._fresh = False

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

    # -- sample --------------------------------------------------------------------------------------
    def _refresh(self) -> None:
        totals = self.shards.call([(j, "totals", (), {}) for j in range(self.num_shards)])
        self._masses = np.array([t[0] for t in totals], np.float64)
        self._fresh = True

    def sample(self, batch_size: int, timeout: float | None = -1.0, crop: int | None = None) -> SampleBatch:
        """Draws ``batch_size`` items over all shards and decodes each distinct segment once.

        ``crop = K + n + 1`` asks the shards for window crops instead of whole segments (replay/windows.py):
        the batch then holds one small segment per item with its window starting at step 0.
        """
        if not self._fresh:
            self._refresh()
        counts = split_counts(batch_size, self._masses)
        kwargs: dict[str, Any] = {"timeout": timeout} if crop is None else {"timeout": timeout, "crop": crop}
        calls: list[Call] = [
            (j, "sample", (int(n),), kwargs) if n > 0 else (j, "totals", (), {}) for j, n in enumerate(counts)
        ]
        results = self.shards.call(calls)
        parts: list[tuple[int, ShardSample]] = []
        count = 0
        for j, res in enumerate(results):
            if isinstance(res, ShardSample):
                self._masses[j] = res.total
                count += res.count
                parts.append((j, res))
            else:
                self._masses[j], c = res
                count += c
        return self._merge(parts, batch_size, count, crop)

    def _merge(
        self, parts: list[tuple[int, ShardSample]], batch_size: int, count: int, crop: int | None
    ) -> SampleBatch:
        segments: list[dict[str, Any]] = []
        seg_keys, index, steps, keys, probs = [], [], [], [], []
        if crop is not None:
            segments = split_windows(concat_windows([s.windows for _, s in parts]))
        for _, s in parts:
            n = s.keys.shape[0]
            index.append(s.segment_index + len(segments))
            segments.extend(s.segments)
            if s.segments:
                first = np.zeros(len(s.segments), np.int64)
                first[s.segment_index] = split_keys(s.keys)[1]
                seg_keys.append(segment_ids(s.shard_id, first))
            steps.append(s.steps)
            keys.append(s.keys)
            # P(i) = share of the batch sent to this shard * probability within the shard.
            probs.append((n / batch_size) * s.masses / s.total)
        probabilities = np.concatenate(probs)
        all_keys = np.concatenate(keys)
        if crop is not None:  # one crop per item, each starting at its window
            return SampleBatch(
                segments=segments,
                segment_index=np.arange(len(all_keys), dtype=np.int64),
                steps=np.zeros(len(all_keys), np.int64),
                keys=all_keys,
                weights=importance_weights(probabilities, count, self.cfg.beta),
                probabilities=probabilities,
                segment_keys=all_keys >> 8,
                crop=crop,
            )
        return SampleBatch(
            segments=segments,
            segment_index=np.concatenate(index),
            steps=np.concatenate(steps),
            keys=all_keys,
            weights=importance_weights(probabilities, count, self.cfg.beta),
            probabilities=probabilities,
            segment_keys=np.concatenate(seg_keys) if seg_keys else np.zeros(0, np.int64),
        )

    def sample_windows(
        self, batch_size: int, build: Callable[..., T], *args: Any, crop: int | None = None, **kwargs: Any
    ) -> tuple[T, SampleBatch]:
        """Samples and calls ``build(batch.item_segments(), batch.steps, *args, **kwargs)``.

        ``build`` is e.g. ``learner.targets.make_windows``; the SampleBatch comes back for its keys and
        weights (priority updates and the IS-weighted loss). ``crop`` as in :meth:`sample`.
        """
        batch = self.sample(batch_size, crop=crop)
        return build(batch.item_segments(), batch.steps, *args, **kwargs), batch

    # -- priorities and stats ------------------------------------------------------------------------
    def update_priorities(self, keys: np.ndarray, priorities: np.ndarray, wait: bool = True) -> int | None:
        """Routes priority updates to the shards named in the keys; returns items updated (if ``wait``)."""
        keys = np.asarray(keys, np.int64).reshape(-1)
        priorities = np.asarray(priorities, np.float64).reshape(-1)
        if keys.shape != priorities.shape:
            raise ValueError(f"update_priorities: {keys.size} keys but {priorities.size} priorities")
        if not np.all(np.isfinite(priorities)) or np.any(priorities < 0):
            raise ValueError("update_priorities: priorities must be finite and >= 0")
        shard = split_keys(keys)[0]
        if shard.size and (shard.min() < 0 or shard.max() >= self.num_shards):
            raise ValueError(f"update_priorities: keys name shards outside [0, {self.num_shards})")
        calls: list[Call] = []
        for j in np.unique(shard):
            sel = shard == j
            calls.append((int(j), "update_priorities", (keys[sel], priorities[sel]), {}))
        results = self.shards.call(calls, wait=wait)
        return int(sum(results)) if wait else None

    def stats(self) -> dict[str, Any]:
        """Sums over shards (size, items, inserts, samples, rates, bytes, waits, evictions) + per-shard."""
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
        ):
            out[key] = sum(s.get(key, 0) for s in per)
        return out

    def size(self) -> int:
        """Segments stored over all shards."""
        return int(self.stats()["size"])


def _wrap(shards: list[Any]) -> ShardSet:
    if shards and hasattr(getattr(shards[0], "insert_many", None), "remote"):
        from deploy.ray_replay import RayShardSet  # Ray stays out of the import path of in-process runs

        return RayShardSet(shards)
    return LocalShardSet(shards)
