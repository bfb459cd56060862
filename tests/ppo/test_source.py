"""PPOBatchSource over a fake on-policy replay: whole segments, stale ones never in a batch and counted."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from learner.ppo import PPOBatchSource


def _seg(version: int, t: int = 4) -> dict:
    return {"obs/local_map": np.zeros((t, 2, 16, 16), np.uint8), "action": np.zeros(t + 1, np.int32),
            "reward": np.zeros(t + 1, np.float32), "log_prob": np.zeros(t + 1, np.float32),
            "value": np.zeros(t + 1, np.float32), "bootstrap_value": np.zeros(t + 1, np.float32),
            "valid": np.ones(t + 1, bool),
            "episode_end": np.zeros(t + 1, bool), "start/lstm_h": np.zeros(8, np.float32),
            "start/lstm_c": np.zeros(8, np.float32), "weight_version": version}


@dataclass
class Taken:
    segments: list
    segment_ids: list
    stale_dropped: int


class FakeReplay:
    """A FIFO that, like the replay's on-policy mode, drops segments older than learner_version - lag."""

    def __init__(self, lag: int | None, result_type: str = "object"):
        self.queue: list[tuple[int, dict]] = []
        self.lag, self.result_type = lag, result_type
        self.calls: list[tuple[int, int]] = []
        self._next = 0

    def put(self, version: int, n: int = 1) -> None:
        for _ in range(n):
            self.queue.append((self._next, _seg(version)))
            self._next += 1

    def take(self, n, learner_version, timeout):
        self.calls.append((n, learner_version))
        dropped = 0
        if self.lag is not None:
            keep = [(i, s) for i, s in self.queue if s["weight_version"] >= learner_version - self.lag]
            dropped, self.queue = len(self.queue) - len(keep), keep
        out, self.queue = self.queue[:n], self.queue[n:]
        if self.result_type == "list":
            return [s for _, s in out]
        return Taken([s for _, s in out], [i for i, _ in out], dropped)


def test_batches_of_whole_segments_with_keys_and_the_replays_stale_count():
    replay = FakeReplay(lag=1)
    version = {"v": 0}
    source = PPOBatchSource(replay, segments_per_batch=4, timeout_s=0.2, learner_version=lambda: version["v"])
    replay.put(0, 3)
    replay.put(3, 5)
    version["v"] = 3  # the segments of version 0 are now 3 versions behind: dropped by the replay
    batch, keys = source.sample_batch()
    assert len(batch) == 4 and batch.weight_version.tolist() == [3] * 4
    assert keys.tolist() == [3, 4, 5, 6] and batch.stale_dropped == 3
    assert replay.calls[0] == (4, 3)  # takes name the learner's version
    source.update_priorities(keys, np.zeros(4))  # a no-op


def test_the_source_itself_never_hands_out_a_stale_segment():
    replay = FakeReplay(lag=None, result_type="list")  # a replay that forgot to check
    source = PPOBatchSource(replay, segments_per_batch=2, timeout_s=0.2, max_version_lag=1)
    source.bind(lambda: 5)
    replay.put(2, 3)  # too old for version 5 with lag 1
    replay.put(4, 1)
    replay.put(5, 1)
    batch, _ = source.sample_batch()
    assert sorted(batch.weight_version.tolist()) == [4, 5]
    assert batch.stale_dropped == 3 and source.stats()["stale_dropped"] == 3


def test_a_short_take_waits_keeps_what_it_has_and_rechecks_it():
    replay = FakeReplay(lag=None)
    version = {"v": 0}
    source = PPOBatchSource(replay, segments_per_batch=3, timeout_s=0.05, max_version_lag=0,
                            learner_version=lambda: version["v"])
    replay.put(0, 2)
    with pytest.raises(TimeoutError, match="2 of 3"):
        source.sample_batch()
    replay.put(1, 3)
    version["v"] = 1  # the two kept segments became stale while waiting
    batch, _ = source.sample_batch()
    assert batch.weight_version.tolist() == [1, 1, 1] and batch.stale_dropped == 2


def test_min_segments_trains_on_a_partial_batch_after_a_timeout():
    replay = FakeReplay(lag=None)
    source = PPOBatchSource(replay, segments_per_batch=4, timeout_s=0.05, min_segments=2)
    replay.put(0, 2)
    batch, _ = source.sample_batch()
    assert len(batch) == 2
