"""Durable segment storage on a real redis-server.

Keys, namespaced by run and shard (``prefix = slamuzero:<run>:shard<j>``):

- ``<prefix>:seg:<seq>``  the segment's Arrow IPC blob (a string)
- ``<prefix>:prio``       hash seq -> float32 bytes of the core-step priorities (0 = invalid step)
- ``<prefix>:order``      sorted set of seqs scored by seq: the insertion (FIFO) order
- ``<prefix>:meta``       hash of counters: next_seq, inserts, evictions

Every insert batch (with its evictions) is one MULTI/EXEC transaction, and the shard acknowledges
only after EXEC returns; with ``appendonly yes`` and ``appendfsync always`` an acknowledged segment
is on disk, so a restarted shard (or redis-server) serves it again. The blobs may also be cached in
the shard's memory (``cache_blobs``) so that sampling never waits on Redis.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence

import numpy as np
import redis

from shared.netaddr import is_loopback

from .storage import NewSegment, StoredIndex


def key_prefix(run_name: str, shard_id: int) -> str:
    return f"slamuzero:{run_name}:shard{shard_id}"


def connect(host: str, port: int, password: str | None = None, db: int = 0, timeout_s: float = 30.0) -> redis.Redis:
    """A redis-py client that fails with the server named when it cannot reach it.

    A Redis that listens beyond loopback must have a password: connecting to a non-loopback host
    without one is refused before any data moves.
    """
    if not password and not is_loopback(host):
        raise ConnectionError(
            f"redis at {host}:{port} is not on loopback and no password is set: set the password in the "
            "environment variable named by replay.redis_password_env (default SLAMUZERO_REDIS_PASSWORD)"
        )
    client = redis.Redis(
        host=host,
        port=port,
        password=password,
        db=db,
        socket_timeout=timeout_s,
        socket_connect_timeout=timeout_s,
    )
    try:
        client.ping()
    except redis.AuthenticationError as exc:
        raise ConnectionError(f"redis at {host}:{port}: authentication failed (replay.redis_password): {exc}") from exc
    except redis.RedisError as exc:
        raise ConnectionError(f"redis at {host}:{port}: cannot connect ({exc})") from exc
    return client


class RedisStorage:
    """Blobs, priorities and insertion order of one shard in Redis."""

    durable = True

    def __init__(self, client: redis.Redis, prefix: str, cache_blobs: bool = True):
        self.client = client
        self.prefix = prefix
        self.cache_blobs = cache_blobs
        self._cache: dict[int, bytes] = {}
        self._lock = threading.Lock()
        self.orphans_dropped = 0
        self._k_prio = f"{prefix}:prio"
        self._k_order = f"{prefix}:order"
        self._k_meta = f"{prefix}:meta"

    def _k_seg(self, seq: int) -> str:
        return f"{self.prefix}:seg:{seq}"

    def put_many(self, new: Sequence[NewSegment], evict: Sequence[int], meta: Mapping[str, int]) -> None:
        # Blobs go first in a plain pipeline (MULTI would make Redis queue and copy every megabyte);
        # the small index transaction after them is the commit point. One connection's commands are
        # applied and logged in order, so an index entry in the AOF implies its blob is there too.
        if new:
            pipe = self.client.pipeline(transaction=False)
            for seq, blob, _ in new:
                pipe.set(self._k_seg(seq), blob)
            pipe.execute()
        pipe = self.client.pipeline(transaction=True)
        if evict:
            pipe.hdel(self._k_prio, *[str(s) for s in evict])
            pipe.zrem(self._k_order, *[str(s) for s in evict])
            pipe.unlink(*[self._k_seg(s) for s in evict])
        if new:
            pipe.hset(self._k_prio, mapping={str(s): np.asarray(p, np.float32).tobytes() for s, _, p in new})
            pipe.zadd(self._k_order, {str(s): s for s, _, _ in new})
        if meta:
            pipe.hset(self._k_meta, mapping={k: int(v) for k, v in meta.items()})
        pipe.execute()
        if self.cache_blobs:
            with self._lock:
                for seq in evict:
                    self._cache.pop(seq, None)
                for seq, blob, _ in new:
                    self._cache[seq] = blob

    def get_many(self, seqs: Sequence[int]) -> list[bytes]:
        if self.cache_blobs:
            cache = self._cache
            return [cache[s] for s in seqs]
        blobs = self.client.mget([self._k_seg(s) for s in seqs])
        missing = [s for s, b in zip(seqs, blobs) if b is None]
        if missing:
            raise KeyError(f"redis {self.prefix}: segments {missing[:5]} are indexed but have no blob")
        return blobs

    def set_priorities(self, seqs: Sequence[int], priorities: Sequence[np.ndarray]) -> None:
        if len(seqs):
            mapping = {str(s): np.asarray(p, np.float32).tobytes() for s, p in zip(seqs, priorities)}
            self.client.hset(self._k_prio, mapping=mapping)

    def _drop_orphans(self, indexed: set[int]) -> int:
        """Deletes blobs written by a batch whose index commit never happened (a crash in between)."""
        orphans = []
        for key in self.client.scan_iter(match=f"{self.prefix}:seg:*", count=1000):
            seq = key.rsplit(b":", 1)[-1]
            if not seq.isdigit() or int(seq) not in indexed:
                orphans.append(key)
        for start in range(0, len(orphans), 512):
            self.client.unlink(*orphans[start : start + 512])
        return len(orphans)

    def load(self) -> StoredIndex:
        seqs = [int(s) for s in self.client.zrange(self._k_order, 0, -1)]
        self.orphans_dropped = self._drop_orphans(set(seqs))
        raw = self.client.hmget(self._k_prio, [str(s) for s in seqs]) if seqs else []
        meta = {k.decode(): int(v) for k, v in self.client.hgetall(self._k_meta).items()}
        index = StoredIndex(meta=meta)
        for seq, prio in zip(seqs, raw):
            if prio is None:
                raise KeyError(f"redis {self.prefix}: segment {seq} is in the order but has no priorities")
            index.seqs.append(seq)
            index.priorities.append(np.frombuffer(prio, dtype=np.float32).copy())
        if self.cache_blobs and seqs:
            self._cache = {}
            for start in range(0, len(seqs), 64):  # bounded MGETs so one reply is not the whole shard
                chunk = seqs[start : start + 64]
                self.cache_blobs = False
                try:
                    blobs = self.get_many(chunk)
                finally:
                    self.cache_blobs = True
                self._cache.update(zip(chunk, blobs))
        return index

    def clear(self) -> None:
        seqs = self.client.zrange(self._k_order, 0, -1)
        pipe = self.client.pipeline(transaction=True)
        for start in range(0, len(seqs), 512):
            pipe.delete(*[self._k_seg(int(s)) for s in seqs[start : start + 512]])
        pipe.delete(self._k_prio, self._k_order, self._k_meta)
        pipe.execute()
        with self._lock:
            self._cache.clear()

    def stats(self) -> dict[str, float]:
        try:
            persistence = self.client.info("persistence")
            return {"redis_aof_enabled": int(persistence.get("aof_enabled", 0))}
        except redis.RedisError:
            return {}
