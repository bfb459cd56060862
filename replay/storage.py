"""Where a shard keeps its segment blobs: one small interface, a memory and a Redis implementation.

The shard owns the sampling index (sum-tree, FIFO order) in memory; storage keeps the blobs and,
when it is durable, enough of the index to rebuild it after a restart::

    storage.put_many([(seq, blob, prios)], evict=[old_seq], meta={"next_seq": seq + 1})  # atomic
    blobs = storage.get_many([seq, ...])
    storage.set_priorities([seq], [prios])           # durable backends persist learner updates
    index = storage.load()                           # on (re)start: segments in insertion order

``prios`` is the effective per-core-step priority vector (float32, 0 for invalid steps).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

NewSegment = tuple[int, bytes, np.ndarray]


@dataclass
class StoredIndex:
    """What a durable storage hands back on restart, oldest segment first."""

    seqs: list[int] = field(default_factory=list)
    priorities: list[np.ndarray] = field(default_factory=list)
    meta: dict[str, int] = field(default_factory=dict)


class SegmentStorage(Protocol):
    durable: bool

    def put_many(self, new: Sequence[NewSegment], evict: Sequence[int], meta: Mapping[str, int]) -> None:
        """Stores the new segments and drops ``evict`` in one atomic step."""
        ...

    def get_many(self, seqs: Sequence[int]) -> list[bytes]:
        """The blobs of stored segments, in order."""
        ...

    def set_priorities(self, seqs: Sequence[int], priorities: Sequence[np.ndarray]) -> None:
        """Persists updated priority vectors (a no-op for non-durable storage)."""
        ...

    def load(self) -> StoredIndex:
        """The stored index (empty for memory storage)."""
        ...

    def clear(self) -> None:
        """Removes every segment of this shard."""
        ...


class MemoryStorage:
    """Blobs in a dict; nothing survives the process."""

    durable = False

    def __init__(self) -> None:
        self._blobs: dict[int, bytes] = {}
        self._lock = threading.Lock()

    def put_many(self, new: Sequence[NewSegment], evict: Sequence[int], meta: Mapping[str, int]) -> None:
        with self._lock:
            for seq in evict:
                self._blobs.pop(seq, None)
            for seq, blob, _ in new:
                self._blobs[seq] = blob

    def get_many(self, seqs: Sequence[int]) -> list[bytes]:
        blobs = self._blobs
        return [blobs[s] for s in seqs]

    def set_priorities(self, seqs: Sequence[int], priorities: Sequence[np.ndarray]) -> None:
        return None

    def load(self) -> StoredIndex:
        return StoredIndex()

    def clear(self) -> None:
        with self._lock:
            self._blobs.clear()

    def stats(self) -> dict[str, float]:
        return {}
