"""ReplayShard in-process: FIFO bound, prioritized sampling, IS weights, validation, state, threads."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from replay.batch import split_keys
from replay.client import ReplayClient
from replay.config import ReplayConfig
from replay.shard import ReplayShard
from shared.config import ConfigError
from shared.segment import SegmentError, encode_segment

from .segments import SMALL, make_segment


def _shard(**kw) -> ReplayShard:
    return ReplayShard(ReplayConfig(**kw), 0, SMALL)


def _rss_kib() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS"))


def test_fifo_eviction_keeps_size_and_memory_bounded():
    layout_blob = encode_segment(make_segment(SMALL, 0))
    cap = 200
    shard = _shard(capacity=cap)
    seg = make_segment(SMALL, 0)
    big = dict(seg)
    big["true_map"] = np.ones_like(seg["true_map"])
    rss0 = None
    for i in range(10 * cap // 20):
        shard.insert_many([encode_segment({**big, "episode_id": 20 * i + k}) for k in range(20)])
        if i == cap // 20:  # after the first capacity's worth, memory should stop growing
            rss0 = _rss_kib()
    st = shard.stats()
    assert st["size"] == cap and st["evictions"] == 9 * cap and st["inserts"] == 10 * cap
    assert st["bytes"] == cap * len(layout_blob)
    growth_kib = _rss_kib() - rss0
    assert growth_kib < 4 * cap * len(layout_blob) / 1024 + 8192, growth_kib  # stated bound: 4 shards' worth + 8 MiB
    # The oldest went first: only the last `cap` episode ids remain.
    s = shard.sample(400)
    ids = {seg["episode_id"] for seg in s.segments}
    assert min(ids) >= 9 * cap


def test_prioritized_sampling_follows_priorities_chi_square():
    alpha = 0.7
    shard = _shard(capacity=8, alpha=alpha, seed=123)
    prios = [np.arange(1, 5) * (j + 1.0) for j in range(4)]
    shard.insert_many([make_segment(SMALL, j) for j in range(4)], priorities=prios)
    counts: dict[int, int] = {}
    draws = 200 * 50
    for _ in range(200):
        s = shard.sample(50)
        for k in s.keys.tolist():
            counts[k] = counts.get(k, 0) + 1
    keys = sorted(counts)
    _, seq, t = split_keys(np.array(keys))
    p = np.array([prios[s][i] for s, i in zip(seq, t)]) ** alpha
    expected = p / p.sum() * draws
    observed = np.array([counts[k] for k in keys])
    assert len(keys) == 16
    chi2 = float(((observed - expected) ** 2 / expected).sum())
    assert chi2 < 37.7, chi2  # 99.9 % quantile of chi-square with 15 degrees of freedom


def test_importance_weights_exact():
    cfg = ReplayConfig(capacity=8, alpha=0.5, beta=0.4, num_shards=1)
    shard = ReplayShard(cfg, 0, SMALL)
    prios = [np.array([1.0, 4.0, 9.0, 16.0]), np.array([2.0, 2.0, 2.0, 2.0])]
    shard.insert_many([make_segment(SMALL, 0), make_segment(SMALL, 1)], priorities=prios)
    batch = ReplayClient([shard], cfg).sample(64)
    _, seq, t = split_keys(batch.keys)
    m = np.array([prios[s][i] for s, i in zip(seq, t)]) ** 0.5
    total = sum((p**0.5).sum() for p in prios)
    np.testing.assert_allclose(batch.probabilities, m / total, rtol=1e-12)
    w = (8 * m / total) ** -0.4
    np.testing.assert_allclose(batch.weights, w / w.max(), rtol=1e-6)
    assert batch.weights.max() == 1.0


def test_uniform_and_invalid_steps():
    shard = _shard(capacity=8, alpha=0.0)
    shard.insert_many([make_segment(SMALL, 0, valid_core=2)], priorities=[np.array([1.0, 100.0, 5.0, 5.0])])
    s = shard.sample(2000)
    assert set(s.steps.tolist()) == {0, 1}  # steps 2, 3 are past the episode end: never sampled
    assert abs((s.steps == 0).mean() - 0.5) < 0.01  # alpha = 0: uniform over valid items
    # Updates to invalid steps or evicted segments are skipped, not applied.
    keys = s.keys[:1] | 3  # step 3 of the same segment
    assert shard.update_priorities(keys, [1.0]) == 0
    assert shard.stats()["stale_priority_updates"] == 1


def test_update_priorities_moves_mass():
    shard = _shard(capacity=4, alpha=1.0)
    shard.insert_many([make_segment(SMALL, 0)])
    s = shard.sample(4)
    hot = s.keys[0]
    assert shard.update_priorities(np.array([hot, hot]), np.array([5.0, 1000.0])) == 2  # last wins
    s = shard.sample(1000)
    assert (s.keys == hot).mean() > 0.98
    with pytest.raises(ValueError, match="finite"):
        shard.update_priorities(np.array([hot]), np.array([np.nan]))


def test_bad_segments_rejected_and_shard_untouched():
    shard = _shard(capacity=8)
    shard.insert_many([make_segment(SMALL, 0), make_segment(SMALL, 1)])
    before = shard.get_state()
    good = encode_segment(make_segment(SMALL, 2))
    bad_nan = make_segment(SMALL, 3)
    bad_nan["reward"] = bad_nan["reward"].copy()
    bad_nan["reward"][1] = np.inf
    cases = [
        ([good, good[:-30]], "<bytes>"),
        ([good, encode_segment(bad_nan, validate=False)], "reward"),
        (
            [good, encode_segment({**make_segment(SMALL, 4), "policy": np.zeros((7, 3), np.float32)})],
            "policy",
        ),
        ([good, {**make_segment(SMALL, 5), "valid": np.ones(7, np.int8)}], "valid"),
        ([good, 17], "<bytes>"),
    ]
    for batch, field in cases:
        with pytest.raises(SegmentError) as err:
            shard.insert_many(batch)
        assert err.value.field == field and "batch item 1" in str(err.value)
    after = shard.get_state()
    assert after["seqs"].tolist() == before["seqs"].tolist() and after["blobs"] == before["blobs"]
    assert shard.stats()["rejected"] == 2 * len(cases) and shard.stats()["size"] == 2
    shard.insert_many([good])  # still serving
    assert shard.stats()["size"] == 3


def test_get_state_set_state_round_trip():
    shard = _shard(capacity=6, samples_per_insert=2.0, error_buffer=16.0)
    shard.insert_many([make_segment(SMALL, i) for i in range(5)], priorities=[np.full(4, i + 1.0) for i in range(5)])
    shard.sample(4)
    state = shard.get_state()
    other = _shard(capacity=6, samples_per_insert=2.0, error_buffer=16.0)
    other.set_state(state)
    assert other.stats()["size"] == 5 and other.totals() == shard.totals()
    assert other.limiter.describe() == shard.limiter.describe()
    a, b = shard.sample(8), other.sample(8)
    assert a.keys.tolist() != [] and set(b.keys.tolist()) <= {k for k in _all_keys(shard)}
    with pytest.raises(ValueError, match="version"):
        other.set_state({**state, "version": 99})


def _all_keys(shard):
    return [
        (int(sid) << 8) | t
        for sid in [(shard.shard_id << 32) | s for s in shard.get_state()["seqs"]]
        for t in range(SMALL.length)
    ]


def test_concurrent_producers_and_sampler_lose_nothing():
    cfg = ReplayConfig(capacity=10_000, samples_per_insert=4.0, error_buffer=64.0, min_size_to_sample=4)
    shard = ReplayShard(cfg, 0, SMALL)
    blobs = [encode_segment(make_segment(SMALL, i)) for i in range(8)]
    acked: list[list[int]] = [[] for _ in range(4)]
    stop = threading.Event()
    sampled = []
    errors = []

    def produce(w):
        try:
            for i in range(60):
                acked[w].extend(shard.insert_many([blobs[(w + i) % 8]] * 2, timeout=10.0))
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    def consume():
        while not stop.is_set() or shard.limiter.can_sample(8):
            try:
                s = shard.sample(8, timeout=0.2)
            except TimeoutError:
                continue
            sampled.append(s.keys)
            shard.update_priorities(s.keys, np.abs(np.sin(s.keys.astype(float))) + 0.1)

    producers = [threading.Thread(target=produce, args=(w,)) for w in range(4)]
    sampler = threading.Thread(target=consume)
    sampler.start()
    for t in producers:
        t.start()
    for t in producers:
        t.join(60)
    stop.set()
    sampler.join(60)
    assert not errors
    ids = [i for a in acked for i in a]
    assert len(ids) == 4 * 60 * 2 and len(set(ids)) == len(ids)
    assert sorted(ids) == list(range(len(ids)))  # dense: no id lost or duplicated
    st = shard.stats()
    assert st["size"] == len(ids) and st["items"] == len(ids) * SMALL.length
    # Priorities consistent: the tree's total is the sum of the stored priorities.
    index = shard._index
    assert index.total == pytest.approx(index.masses(index.prio).sum(), rel=1e-9)
    assert index.count == int((index.prio > 0).sum())
    # The sampler kept the ratio within the buffer.
    diff = shard.limiter.inserts * 4.0 - shard.limiter.samples
    assert 4 * 4.0 - 64 <= diff <= 4 * 4.0 + 64


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="replay.error_buffer"):
        ReplayConfig(samples_per_insert=16.0, error_buffer=20.0, num_shards=4)
    with pytest.raises(ConfigError, match="replay.min_size_to_sample"):
        ReplayConfig(capacity=10, min_size_to_sample=11)
    with pytest.raises(ConfigError, match="replay.run_name"):
        ReplayConfig(run_name="a:b")


def test_insert_timeout_acknowledges_what_fit():
    from replay.rate_limiter import RateLimitTimeout

    shard = _shard(capacity=16, samples_per_insert=1.0, error_buffer=2.0)
    with pytest.raises(RateLimitTimeout) as err:
        shard.insert_many([make_segment(SMALL, i) for i in range(6)], timeout=0.05)
    assert err.value.segment_ids == [0, 1, 2]  # 1 below min size + 2 in the buffer; the rest was not stored
    assert shard.stats()["size"] == 3 and shard.stats()["insert_waits"] == 0
    shard.sample(2)
    assert shard.insert_many([make_segment(SMALL, 9)], timeout=0.05) == [3]


def test_sample_waits_until_inserted_segments_are_stored():
    """The limiter admits a waiting sample only once the insert's segments are in the index, even
    when the inserting thread is descheduled between its reservation and the store."""
    shard = ReplayShard(ReplayConfig(capacity=8, min_size_to_sample=1), 0, SMALL)
    release = threading.Event()
    reserve = shard.limiter.acquire_inserts

    def reserve_then_stall(*args, **kwargs):
        k = reserve(*args, **kwargs)
        assert release.wait(5.0)
        return k

    shard.limiter.acquire_inserts = reserve_then_stall
    results: list = []

    def sample() -> None:
        try:
            results.append(shard.sample(2, timeout=5.0))
        except Exception as exc:  # noqa: BLE001 - the assertion below reports it
            results.append(exc)

    inserter = threading.Thread(target=shard.insert_many, args=([encode_segment(make_segment(SMALL, 1))],))
    sampler = threading.Thread(target=sample)
    sampler.start()
    inserter.start()
    time.sleep(0.3)  # the insert holds its reservation, nothing stored: the sample must still wait
    assert not results and sampler.is_alive(), results
    release.set()
    inserter.join(5.0)
    sampler.join(5.0)
    assert len(results) == 1 and not isinstance(results[0], Exception), results
    assert len(results[0].keys) == 2
