"""ReplayClient's windows cut by the shards (submit now, collect later) and its deferred priority updates.

:class:`ClientWindows` is a mixin of :class:`replay.client.ReplayClient` (which holds the state).
``submit_windows`` sends one batch's requests without waiting (replay/prefetch.py keeps several in flight),
each seeded by the client's id and request number; ``collect_windows`` merges them with the global P(i),
N and IS weights. Priority updates made with ``wait=False`` travel with the next window request to their
shard (one Ray call less per batch) and are flushed on their own when that shard is not asked for a while.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .batch import ShardWindows, WindowBatch, split_keys
from .client_sample import importance_weights
from .config import ReplayConfig
from .shard_set import Call, ShardSet, split_counts
from .windows import WindowBuilder


@dataclass
class PendingWindows:
    """A window request in flight: which shards were asked, and how draws were shared among them."""

    batch_size: int
    share: np.ndarray  # [S] probability that a draw of this batch goes to shard j
    shards: list[int]  # shard of each handle
    handles: list[Any]


class ClientWindows:
    """``submit_windows`` / ``collect_windows`` / ``sample_windows`` and ``update_priorities``."""

    shards: ShardSet
    cfg: ReplayConfig
    client_id: int
    num_shards: int
    _masses: np.ndarray
    _counts: np.ndarray
    _fresh: bool
    _ticket: int  # window requests issued: with client_id, seeds each request's draws
    _deferred: dict[int, list]  # shard -> [ticket, keys list, priorities list] not yet sent
    _deferred_lock: threading.Lock

    if TYPE_CHECKING:  # ClientSampling's

        def _refresh(self) -> None: ...

    def submit_windows(
        self, batch_size: int, windows: WindowBuilder | None = None, timeout: float | None = -1.0
    ) -> PendingWindows:
        """Sends one batch's window requests to the shards without waiting for them.

        ``cfg.batch_from = all_shards`` splits the batch over every shard by mass; ``one_shard``
        draws the whole batch from one shard picked with probability mass_j / total (one request
        per batch: what keeps small batches cheap through Ray; the other shards' totals are asked
        for now and then). Either way an item's probability is exactly P(i) = p_i^alpha / sum over
        all shards in expectation, and the merged batch records the probability of the procedure.
        Returns a pending request for :meth:`collect_windows`; ``windows`` is the builder the shards
        apply (None: the one each shard was constructed with).
        """
        if not self._fresh:
            self._refresh()
        ticket = (self.client_id, self._ticket)
        self._ticket += 1
        kwargs = {"windows": windows, "ticket": ticket, "timeout": timeout}
        if self.cfg.batch_from == "one_shard":
            total = self._masses.sum()
            share = self._masses / total if total > 0 else np.full(self.num_shards, 1.0 / self.num_shards)
            pick = int(np.random.default_rng([self.cfg.seed, 7919, *ticket]).choice(self.num_shards, p=share))
            counts = np.zeros(self.num_shards, np.int64)
            counts[pick] = batch_size
            # the others' masses come from their last answer; refresh them every few batches (and while
            # one looks empty, so that it is picked again once it fills)
            refresh = ticket[1] % (4 * self.num_shards) == 0 or bool((self._masses <= 0).any())
            calls: list[Call] = [(pick, "sample_windows", (batch_size,), kwargs)]
            calls += [(j, "totals", (), {}) for j in range(self.num_shards) if refresh and j != pick]
        else:
            counts = split_counts(batch_size, self._masses)
            share = counts / batch_size
            calls = [
                (j, "sample_windows", (int(n),), kwargs) if n > 0 else (j, "totals", (), {})
                for j, n in enumerate(counts)
            ]
        if self._deferred:  # deferred priority updates ride along with this request (see update_priorities)
            calls = [(j, m, a, {**kw, "updates": self._deferred_for(j)} if m == "sample_windows" else kw)
                     for j, m, a, kw in calls]
            self.flush_updates(older_than=self.num_shards, wait=False)
        return PendingWindows(batch_size, share, [c[0] for c in calls], self.shards.submit(calls))

    def collect_windows(self, pending: PendingWindows, learner_step: int | None = None) -> WindowBatch:
        """Waits for a :meth:`submit_windows` request and merges it: global P(i), N and IS weights.

        The first shard error (a rate-limiter timeout, a dead actor) is raised here; the request is
        then spent. Shard masses are updated here, in the order requests are collected, so the
        splits (and hence the draws) are the same in process and through Ray.
        """
        results = self.shards.wait(pending.handles)
        parts: list[ShardWindows] = []
        counts = np.zeros(self.num_shards, np.int64)
        for j, res in zip(pending.shards, results):
            if isinstance(res, ShardWindows):
                self._masses[j], self._counts[j] = res.total, res.count
                counts[j] = len(res.keys)
                parts.append(res)
            else:
                self._masses[j], self._counts[j] = res
        # P(i) = (probability that a draw goes to shard j) * (probability of i within shard j)
        probs = np.concatenate([pending.share[p.shard_id] * p.masses / p.total for p in parts])
        beta = self.cfg.beta_at(learner_step)
        return WindowBatch(
            parts=[p.arrays for p in parts],
            keys=np.concatenate([p.keys for p in parts]),
            weights=importance_weights(probs, int(self._counts.sum()), beta),
            probabilities=probs,
            counts=counts,
            beta=beta,
            build_s=float(sum(p.build_s for p in parts)),
        )

    def sample_windows(
        self,
        batch_size: int,
        windows: WindowBuilder | None = None,
        learner_step: int | None = None,
        timeout: float | None = -1.0,
    ) -> WindowBatch:
        """One batch of windows cut by the shards (replay/prefetch.py keeps several in flight)."""
        return self.collect_windows(self.submit_windows(batch_size, windows, timeout), learner_step)

    # -- priorities and stats ------------------------------------------------------------------------
    def update_priorities(self, keys: np.ndarray, priorities: np.ndarray, wait: bool = True) -> int | None:
        """Routes priority updates to the shards named in the keys; returns items updated (if ``wait``).

        Once window requests flow (:meth:`submit_windows`), updates with ``wait=False`` travel with
        the next window request to their shard instead of as calls of their own (one Ray call less
        per batch); a shard not asked for windows within ``num_shards`` requests gets them on their
        own. The shard applies them before it draws. ``wait=True``, stats and snapshots flush first.
        """
        keys = np.asarray(keys, np.int64).reshape(-1)
        priorities = np.asarray(priorities, np.float64).reshape(-1)
        if keys.shape != priorities.shape:
            raise ValueError(f"update_priorities: {keys.size} keys but {priorities.size} priorities")
        if not np.all(np.isfinite(priorities)) or np.any(priorities < 0):
            raise ValueError("update_priorities: priorities must be finite and >= 0")
        shard = split_keys(keys)[0]
        if shard.size and (shard.min() < 0 or shard.max() >= self.num_shards):
            raise ValueError(f"update_priorities: keys name shards outside [0, {self.num_shards})")
        groups = {int(j): (keys[shard == j], priorities[shard == j]) for j in np.unique(shard)}
        if not wait and self._ticket > 0:
            with self._deferred_lock:
                for j, (k, p) in groups.items():
                    entry = self._deferred.setdefault(j, [self._ticket, [], []])
                    entry[1].append(k)
                    entry[2].append(p)
            return None
        self.flush_updates()
        calls: list[Call] = [(j, "update_priorities", kp, {}) for j, kp in groups.items()]
        results = self.shards.call(calls, wait=wait)
        return int(sum(results)) if wait else None

    def _deferred_for(self, j: int) -> tuple[np.ndarray, np.ndarray] | None:
        with self._deferred_lock:
            entry = self._deferred.pop(j, None)
        return None if entry is None else (np.concatenate(entry[1]), np.concatenate(entry[2]))

    def flush_updates(self, older_than: int | None = None, wait: bool = True) -> None:
        """Sends deferred priority updates now (those deferred ``older_than`` requests ago or more)."""
        with self._deferred_lock:
            due = [j for j, e in self._deferred.items() if older_than is None or self._ticket - e[0] >= older_than]
        calls: list[Call] = []
        for j in due:
            kp = self._deferred_for(j)
            if kp is not None:
                calls.append((j, "update_priorities", kp, {}))
        if calls:
            self.shards.call(calls, wait=wait)
