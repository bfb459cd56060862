"""The Redis backend against a real redis-server: restart reloads, AOF crash safety, passwords, kill -9."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from replay.config import ReplayConfig
from replay.shard import ReplayShard
from shared.segment import decode_segment
from tests.support.redis_server import RedisServer, require_redis

from .segments import SMALL, make_segment

pytestmark = pytest.mark.redis
REPO = Path(__file__).resolve().parents[2]


def _cfg(server, **kw) -> ReplayConfig:
    kw = {"capacity": 8, "redis_password": server.password or "", "run_name": "t", **kw}
    return ReplayConfig(backend="redis", redis_port=server.port, **kw)


def _assert_serves(shard: ReplayShard, seeds: list[int]) -> None:
    """The shard holds exactly these segments and each decodes to the arrays it was built from."""
    state = shard.get_state()
    got = {}
    for blob in state["blobs"]:
        seg = decode_segment(blob, SMALL)
        got[seg["episode_id"]] = seg
    assert sorted(got) == sorted(seeds)
    for seed in seeds:
        want = make_segment(SMALL, seed)
        for name in SMALL.array_specs():
            np.testing.assert_array_equal(got[seed][name], want[name], err_msg=f"{seed} {name}")
    s = shard.sample(64)
    assert {seg["episode_id"] for seg in s.segments} <= set(seeds)


@pytest.mark.parametrize("cache", [True, False])
def test_restarted_shard_reloads_index_and_priorities(redis_server, cache):
    cfg = _cfg(redis_server, redis_cache_blobs=cache)
    shard = ReplayShard(cfg, 1, SMALL)
    for i in range(0, 12, 3):
        shard.insert_many(
            [make_segment(SMALL, i + k) for k in range(3)],
            priorities=[np.full(4, 1.0 + i + k) for k in range(3)],
        )
    s = shard.sample(16)
    shard.update_priorities(s.keys[:3], [50.0, 60.0, 70.0])
    before = shard.get_state()
    del shard
    again = ReplayShard(cfg, 1, SMALL)
    after = again.get_state()
    assert after["seqs"].tolist() == before["seqs"].tolist() == list(range(4, 12))
    np.testing.assert_array_equal(after["priorities"], before["priorities"].astype(np.float32))
    st = again.stats()
    assert st["size"] == 8 and st["inserts"] == 12 and st["evictions"] == 4 and st["redis_aof_enabled"] == 1
    _assert_serves(again, list(range(4, 12)))
    # Keys are namespaced by run and shard: another shard id or run sees nothing.
    assert ReplayShard(cfg, 2, SMALL).stats()["size"] == 0
    assert redis_server.client().exists("slamuzero:t:shard1:order")
    assert again.insert_many([make_segment(SMALL, 99)]) == [(1 << 32) | 12]  # seqs continue, never reused


def test_restarted_on_policy_shard_keeps_its_insert_count(redis_server):
    """An on_policy shard restarted twice still counts every insert (it used to start again at 0 and write the
    smaller count back to storage) and serves its queue oldest first."""
    cfg = _cfg(redis_server, mode="on_policy", max_version_lag=5, run_name="onp")

    def seg(i):
        return {**make_segment(SMALL, i), "weight_version": np.int64(1)}

    shard = ReplayShard(cfg, 0, SMALL)
    shard.insert_many([seg(i) for i in range(3)])
    del shard
    again = ReplayShard(cfg, 0, SMALL)
    assert again.stats()["inserts"] == 3
    again.insert_many([seg(3)])
    assert again.stats()["inserts"] == 4
    del again
    third = ReplayShard(cfg, 0, SMALL)
    assert third.stats()["inserts"] == 4 and third.stats()["size"] == 4
    taken = third.take(2, learner_version=1, timeout=1.0)
    assert [s["episode_id"] for s in taken.segments] == [0, 1]


def test_redis_server_crash_keeps_acknowledged_segments(redis_server):
    cfg = _cfg(redis_server)
    shard = ReplayShard(cfg, 0, SMALL)
    shard.insert_many([make_segment(SMALL, i) for i in range(5)])
    redis_server.kill()  # SIGKILL right after the acknowledgement: appendfsync always has it on disk
    redis_server.start()
    _assert_serves(ReplayShard(cfg, 0, SMALL), list(range(5)))


def test_password_required_and_read_from_env(tmp_path, monkeypatch):
    require_redis()
    with RedisServer(tmp_path / "r", password="s3cret-pw") as server:
        with pytest.raises(ConnectionError, match="redis at 127.0.0.1"):
            ReplayShard(_cfg(server, redis_password="wrong"), 0, SMALL)
        monkeypatch.setenv("SLAMUZERO_REDIS_PASSWORD", "s3cret-pw")
        cfg = ReplayConfig(backend="redis", redis_port=server.port, capacity=4)
        shard = ReplayShard(cfg, 0, SMALL)
        shard.insert_many([make_segment(SMALL, 0)])
        assert shard.stats()["size"] == 1


def test_non_loopback_redis_without_a_password_is_refused(monkeypatch):
    from replay.redis_storage import connect
    from shared.netaddr import is_loopback as is_loopback_host

    monkeypatch.delenv("SLAMUZERO_REDIS_PASSWORD", raising=False)
    assert is_loopback_host("127.0.0.1") and is_loopback_host("localhost") and is_loopback_host("::1")
    assert not is_loopback_host("10.0.0.5") and not is_loopback_host("redis")
    with pytest.raises(ConnectionError, match="not on loopback and no password"):
        connect("192.0.2.10", 6380, password=None, timeout_s=0.5)
    with pytest.raises(ConnectionError, match="not on loopback and no password"):
        ReplayShard(ReplayConfig(backend="redis", redis_host="redis", redis_port=6380, capacity=4), 0, SMALL)


_PRODUCER = """
import sys
from replay.config import ReplayConfig
from replay.shard import ReplayShard
from tests.replay.segments import SMALL, make_segment
cfg = ReplayConfig(backend="redis", redis_port=int(sys.argv[1]), run_name="k", capacity=100000)
shard = ReplayShard(cfg, 0, SMALL)
print("ready", flush=True)
i = 0
while True:
    ids = shard.insert_many([make_segment(SMALL, i), make_segment(SMALL, i + 1)])
    print(*ids, i, flush=True)   # acknowledged: ids and the seed of the first segment
    i += 2
"""


def test_kill_9_shard_process_mid_inserts(redis_server):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _PRODUCER, str(redis_server.port)],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    acked: list[int] = []
    try:
        assert proc.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 60
        while len(acked) < 60 and time.monotonic() < deadline:
            line = proc.stdout.readline().split()
            acked += [int(line[2]), int(line[2]) + 1]
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(10)
        proc.stdout.close()
    assert len(acked) >= 60
    cfg = ReplayConfig(backend="redis", redis_port=redis_server.port, run_name="k", capacity=100000)
    shard = ReplayShard(cfg, 0, SMALL)
    state = shard.get_state()
    stored = {decode_segment(b)["episode_id"]: b for b in state["blobs"]}
    assert set(acked) <= set(stored)  # every acknowledged one (maybe one more batch that was in flight)
    assert len(stored) - len(acked) in (0, 2)
    for seed in acked[::7]:
        want = make_segment(SMALL, seed)
        got = decode_segment(stored[seed], SMALL)
        for name in SMALL.array_specs():
            np.testing.assert_array_equal(got[name], want[name])


def test_orphan_blobs_of_an_uncommitted_batch_are_dropped(redis_server):
    cfg = _cfg(redis_server)
    shard = ReplayShard(cfg, 0, SMALL)
    shard.insert_many([make_segment(SMALL, 0)])
    r = redis_server.client()
    r.set("slamuzero:t:shard0:seg:7", b"half-written batch")  # blob written, index commit never happened
    again = ReplayShard(cfg, 0, SMALL)
    assert again.stats()["size"] == 1 and again.storage.orphans_dropped == 1
    assert not r.exists("slamuzero:t:shard0:seg:7")
    assert r.exists("slamuzero:t:shard0:seg:0")
