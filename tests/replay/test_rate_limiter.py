"""The SampleToInsertRatio rate limiter as an object on its own."""

from __future__ import annotations

import threading
import time

import pytest

from replay.rate_limiter import RateLimiter, RateLimitTimeout


def test_deterministic_ratio_stays_in_error_buffer():
    spi, min_size, eb = 4.0, 10, 12.0
    lim = RateLimiter(spi, min_size, eb)
    offset = spi * min_size
    # Inserts alone run until the ratio window closes: min_size free, then eb / spi more.
    inserted = 0
    while lim._insertable(1):
        assert lim.acquire_inserts(1, timeout=0) == 1
        inserted += 1
    assert inserted == min_size + int(eb / spi)
    with pytest.raises(RateLimitTimeout):
        lim.acquire_inserts(1, timeout=0)
    # A greedy producer and consumer, alternating without ever blocking: the diff stays in the window.
    for step in range(2000):
        if step % 3:
            try:
                lim.acquire_samples(3, timeout=0)
            except RateLimitTimeout:
                pass
        else:
            try:
                lim.acquire_inserts(2, timeout=0)
            except RateLimitTimeout:
                pass
        diff = lim.inserts * spi - lim.samples
        assert offset - eb <= diff <= offset + eb, step
    assert lim.inserts > 300
    ratio = lim.samples / (lim.inserts - min_size)
    assert abs(ratio - spi) < eb / (lim.inserts - min_size) + 1e-9


def test_min_size_gates_sampling():
    lim = RateLimiter(0.0, 3, 0.0)  # ratio off: a MinSize limiter
    for _ in range(2):
        lim.acquire_inserts(1, timeout=0)
    with pytest.raises(RateLimitTimeout):
        lim.acquire_samples(1, timeout=0)
    lim.acquire_inserts(1, timeout=0)
    lim.acquire_samples(1000, timeout=0)
    lim.on_delete(1)  # eviction drops below min size again
    assert not lim.can_sample(1)


def test_insert_batch_is_granted_partially():
    lim = RateLimiter(2.0, 2, 4.0)
    assert lim.acquire_inserts(100, timeout=0) == 4  # 2 below min size + 4 / 2 within the buffer
    lim.acquire_samples(4, timeout=0)
    assert lim.acquire_inserts(100, timeout=0) == 2


def test_blocked_sample_wakes_on_insert_without_polling():
    lim = RateLimiter(1.0, 1, 1.0)
    got = []

    def sampler():
        start = time.monotonic()
        lim.acquire_samples(1, timeout=5.0)
        got.append(time.monotonic() - start)

    t = threading.Thread(target=sampler)
    t.start()
    time.sleep(0.2)
    assert not got
    lim.acquire_inserts(1, timeout=0)
    t.join(2.0)
    assert got and 0.15 < got[0] < 1.0
    assert lim.stats()["sample_waits"] == 1


def test_blocked_insert_wakes_on_sample():
    lim = RateLimiter(1.0, 1, 1.0)
    assert lim.acquire_inserts(5, timeout=0) == 2
    done = threading.Event()

    def producer():
        lim.acquire_inserts(1, timeout=5.0)
        done.set()

    t = threading.Thread(target=producer)
    t.start()
    assert not done.wait(0.2)
    lim.acquire_samples(1, timeout=0)
    assert done.wait(2.0)
    t.join()
    assert lim.stats()["insert_waits"] == 1 and lim.insert_wait_s > 0.15


def test_timeout_and_impossible_requests():
    lim = RateLimiter(1.0, 1, 2.0)
    start = time.monotonic()
    with pytest.raises(RateLimitTimeout, match="sample of 1"):
        lim.acquire_samples(1, timeout=0.1)
    assert 0.09 < time.monotonic() - start < 1.0
    with pytest.raises(ValueError, match="error buffer"):
        lim.acquire_samples(5, timeout=0)  # wider than the whole window: would deadlock
    with pytest.raises(ValueError, match="error_buffer"):
        RateLimiter(8.0, 1, 2.0)


def test_samples_count_only_committed_inserts():
    lim = RateLimiter(2.0, 2, 8.0)
    assert lim.acquire_inserts(2, timeout=0, commit=False) == 2
    assert not lim.can_sample(1)  # reserved, not stored yet
    assert lim.can_insert(1)  # but inserts already count them (the ratio window is shared)
    lim.commit_inserts(1)
    assert not lim.can_sample(1)  # one stored < min size
    lim.commit_inserts(1)
    assert lim.can_sample(1)
    assert lim.acquire_inserts(1, timeout=0, commit=False) == 1
    lim.cancel_inserts(1)
    assert (lim.inserts, lim.pending) == (2, 0)
    # A sampler waiting on reserved inserts wakes once they are committed, not before.
    lim2 = RateLimiter(1.0, 1, 4.0)
    lim2.acquire_inserts(1, timeout=0, commit=False)
    got = []
    t = threading.Thread(target=lambda: got.append(lim2.acquire_samples(1, timeout=5.0) or "ok"))
    t.start()
    time.sleep(0.2)
    assert t.is_alive() and not got
    lim2.commit_inserts(1)
    t.join(5.0)
    assert got == ["ok"]
