"""Reverb's SampleToInsertRatio rate limiter, with condition variables and timeouts.

Units: one *insert* is one segment, one *sample* is one sampled item (window). With
``offset = samples_per_insert * min_size_to_sample`` and ``diff = inserts * spi - samples``:

- a sample of ``n`` items may proceed when ``size >= min_size_to_sample`` and
  ``diff - n >= offset - error_buffer`` (otherwise sampling is ahead: wait for inserts);
- an insert of ``k`` segments may proceed when ``size + k <= min_size_to_sample`` or
  ``diff + k * spi <= offset + error_buffer`` (otherwise inserting is ahead: wait for samples).

Reserved inserts hold back further inserts at once, but samples only count them once committed
(stored): a sampler woken between the reservation and the store would find them missing.
``samples_per_insert <= 0`` turns the ratio off (Reverb's MinSize limiter). The calling loop::

    k = limiter.acquire_inserts(len(batch), timeout=5.0, commit=False)  # >= 1, or RateLimitTimeout
    store(batch[:k])                                      # on failure: limiter.cancel_inserts(k)
    limiter.commit_inserts(k)                             # now samples may count them
    limiter.acquire_samples(256, timeout=5.0)             # blocks until the 256 items may be drawn
    limiter.on_delete(evicted)                            # FIFO evictions shrink the size
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque


class RateLimitTimeout(TimeoutError):
    """The rate limiter did not allow the insert or sample within the timeout."""


class RateLimiter:
    """Blocks inserts or samples so that samples/inserts stays within ``spi ± error_buffer / inserts``."""

    def __init__(self, samples_per_insert: float, min_size_to_sample: int, error_buffer: float):
        if min_size_to_sample < 1:
            raise ValueError(f"min_size_to_sample must be >= 1, got {min_size_to_sample}")
        if samples_per_insert > 0 and error_buffer < max(1.0, samples_per_insert):
            # A narrower window can leave neither side able to move (Reverb enforces the same bound).
            raise ValueError(
                f"error_buffer ({error_buffer}) must be >= max(1, samples_per_insert={samples_per_insert})"
            )
        self.samples_per_insert = float(samples_per_insert)
        self.min_size_to_sample = int(min_size_to_sample)
        offset = self.samples_per_insert * self.min_size_to_sample
        self.min_diff = offset - float(error_buffer)
        self.max_diff = offset + float(error_buffer)
        self._cond = threading.Condition()
        self.inserts = 0  # reserved, stored or not
        self.pending = 0  # reserved but not yet committed (stored)
        self.samples = 0
        self.deletes = 0
        self.insert_waits = 0
        self.sample_waits = 0
        self.insert_wait_s = 0.0
        self.sample_wait_s = 0.0

    # -- predicates (call with the lock held) -------------------------------------------------------
    @property
    def size(self) -> int:
        return self.inserts - self.deletes

    def _diff(self) -> float:
        return self.inserts * self.samples_per_insert - self.samples

    def can_sample(self, n: int) -> bool:
        stored = self.inserts - self.pending  # samples wait for what is actually stored
        if stored - self.deletes < self.min_size_to_sample:
            return False
        if self.samples_per_insert <= 0:
            return True
        return stored * self.samples_per_insert - self.samples - n >= self.min_diff

    def _insertable(self, k_max: int) -> int:
        """The largest k <= k_max such that an insert of k may proceed now."""
        if self.samples_per_insert <= 0:
            return k_max
        by_size = self.min_size_to_sample - self.size
        room = (self.max_diff + self.samples) / self.samples_per_insert - self.inserts
        by_ratio = math.floor(room + 1e-9)
        return max(0, min(k_max, max(by_size, by_ratio)))

    def can_insert(self, k: int = 1) -> bool:
        return self._insertable(k) >= k

    # -- blocking acquisitions ----------------------------------------------------------------------
    def _wait(self, ready, timeout: float | None, what: str) -> float:
        """Waits on the condition until ``ready()``; returns seconds waited. Lock must be held."""
        if ready():
            return 0.0
        start = time.monotonic()
        deadline = None if timeout is None else start + timeout
        while not ready():
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                raise RateLimitTimeout(f"rate limiter: {what} not allowed within {timeout} s ({self.describe()})")
            self._cond.wait(remaining)
        return time.monotonic() - start

    def acquire_inserts(self, k_max: int, timeout: float | None = None, commit: bool = True) -> int:
        """Reserves between 1 and ``k_max`` inserts, waiting until at least one is allowed.

        ``commit=False`` (the shard) leaves them pending until :meth:`commit_inserts`, after the store.
        """
        if k_max < 1:
            return 0
        with self._cond:
            waited = self._wait(lambda: self._insertable(k_max) >= 1, timeout, "insert")
            if waited:
                self.insert_waits += 1
                self.insert_wait_s += waited
            k = self._insertable(k_max)
            self.inserts += k
            if commit:
                self._cond.notify_all()
            else:
                self.pending += k
            return k

    def acquire_samples(self, n: int, timeout: float | None = None) -> None:
        """Reserves ``n`` samples at once, waiting until they are allowed."""
        if self.samples_per_insert > 0 and n > self.max_diff - self.min_diff:
            raise ValueError(
                f"a sample of {n} items can never fit the error buffer window "
                f"({self.max_diff - self.min_diff:g}); raise error_buffer or split the batch"
            )
        with self._cond:
            waited = self._wait(lambda: self.can_sample(n), timeout, f"sample of {n}")
            if waited:
                self.sample_waits += 1
                self.sample_wait_s += waited
            self.samples += n
            self._cond.notify_all()

    # -- bookkeeping --------------------------------------------------------------------------------
    def commit_inserts(self, k: int) -> None:
        """Marks ``k`` reserved inserts as stored: from now on samples may count them."""
        with self._cond:
            self.pending -= k
            self._cond.notify_all()

    def cancel_inserts(self, k: int, committed: bool = False) -> None:
        """Returns reserved inserts that were not stored (e.g. a storage error); ``committed``: they
        were acquired with ``commit=True``."""
        with self._cond:
            self.inserts -= k
            if not committed:
                self.pending -= k
            self._cond.notify_all()

    def on_delete(self, k: int) -> None:
        """Records evicted segments (they leave the size but not the insert count)."""
        if k:
            with self._cond:
                self.deletes += k
                self._cond.notify_all()

    def restore(self, inserts: int, samples: int, deletes: int) -> None:
        """Sets the counters (after a shard restart or set_state)."""
        with self._cond:
            self.inserts, self.samples, self.deletes = int(inserts), int(samples), int(deletes)
            self.pending = 0
            self._cond.notify_all()

    def describe(self) -> str:
        return (
            f"size={self.size}, inserts={self.inserts}, samples={self.samples}, "
            f"spi={self.samples_per_insert:g}, diff={self._diff():g}, "
            f"window=[{self.min_diff:g}, {self.max_diff:g}]"
        )

    def stats(self) -> dict[str, float]:
        with self._cond:
            return {
                "limiter_inserts": self.inserts,
                "limiter_samples": self.samples,
                "limiter_diff": self._diff(),
                "insert_waits": self.insert_waits,
                "sample_waits": self.sample_waits,
                "insert_wait_s": self.insert_wait_s,
                "sample_wait_s": self.sample_wait_s,
            }


class RateMeter:
    """Events per second over a sliding window of recent observations."""

    def __init__(self, window_s: float = 10.0):
        self.window_s = window_s
        self._points: deque[tuple[float, int]] = deque()

    def add(self, cumulative: int) -> None:
        now = time.monotonic()
        self._points.append((now, cumulative))
        while len(self._points) > 2 and now - self._points[0][0] > self.window_s:
            self._points.popleft()

    def rate(self) -> float:
        if len(self._points) < 2:
            return 0.0
        (t0, c0), (t1, c1) = self._points[0], self._points[-1]
        now = time.monotonic()
        return (c1 - c0) / max(now - t0, 1e-9) if now - t1 < self.window_s else 0.0
