"""Replay throughput, each number with its baseline measured in the same run.

    python -m benchmarks.replay [--quick] [--skip-ray] [--skip-redis]

Segment: 16 core steps + 15 tail, obs/rgb [4, 3, 64, 64] uint8 per core step, true_map [2, 64, 64]
per step, poses, policy over 64 actions (~1.05 MB uncompressed). Prints one JSON object:

- memory_insert_segments_per_s: ReplayClient -> one memory shard actor, batches of 8 pre-encoded blobs,
  vs ray_raw_segments_per_s: the same bytes in the same batches to a bare actor that keeps them.
- redis_insert_segments_per_s: an in-process Redis-backed shard (MULTI/EXEC per batch of 8, AOF on),
  vs redis_raw_segments_per_s: redis-py pipelined SET of the same blobs on the same server.
- sample_batches_per_s: 256 windows (K=5, n=10, with maps) from 4 in-process shards, decoded and built
  by learner.targets.make_windows into torch tensors; sample_gather_batches_per_s: the same with a
  minimal local gather instead of make_windows (what the replay itself costs); *_crop_*: shards send
  window crops (K+n+1 steps per item) instead of whole segments; ray_sample_*: through 4 shard actors.
Measurements alternate between candidate and baseline in rounds; ratios are medians of per-round ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from replay.client import ReplayClient
from replay.config import ReplayConfig
from replay.shard import ReplayShard
from shared.segment import encode_segment
from shared.types import SegmentLayout

LAYOUT = SegmentLayout(obs_shapes=(("rgb", (4, 3, 64, 64), "uint8"), ("pose", (3,), "float32")))
BATCH = 8
CROP = 5 + 10 + 1  # K + n + 1: the steps one window reads


def bench_segment(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    seg: dict = {}
    for name, (shape, dtype) in LAYOUT.array_specs().items():
        if dtype.kind == "f":
            seg[name] = rng.random(shape, dtype=np.float32).astype(dtype)
        elif dtype.kind == "b":
            seg[name] = np.ones(shape, bool) if name == "valid" else np.zeros(shape, bool)
        else:
            seg[name] = rng.integers(0, 2 if name == "true_map" else 256, shape, dtype=np.uint8).astype(dtype)
    seg["action"] = rng.integers(0, LAYOUT.num_actions, LAYOUT.total).astype(np.int32)
    seg.update(episode_start=False, weight_version=0, worker_id=0, env_id=seed, episode_id=seed, start_decision=0)
    return seg


def rounds(fns: dict[str, Callable[[], float]], n_rounds: int) -> dict[str, list[float]]:
    """Runs each rate function once per round, alternating, so contention hits all alike."""
    out: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(n_rounds):
        for k, fn in fns.items():
            out[k].append(fn())
    return out


def summarise(res: dict[str, list[float]], a: str, b: str) -> dict[str, float]:
    return {
        a: round(statistics.median(res[a]), 1),
        b: round(statistics.median(res[b]), 1),
        f"{a}_ratio": round(statistics.median([x / y for x, y in zip(res[a], res[b])]), 3),
    }


def rate(n_items: int, fn: Callable[[], None]) -> float:
    start = time.perf_counter()
    fn()
    return n_items / (time.perf_counter() - start)


def minimal_gather(segments, starts, K: int, n: int) -> dict[str, np.ndarray]:
    """Local stand-in for make_windows: copies the window slices, no target math."""
    w = K + 1
    return {
        "obs": np.stack([s["obs/rgb"][t] for s, t in zip(segments, starts)]),
        "true_map": np.stack([s["true_map"][t : t + w] for s, t in zip(segments, starts)]),
        "policy": np.stack([s["policy"][t : t + w] for s, t in zip(segments, starts)]),
        "reward": np.stack([s["reward"][t : t + K + n] for s, t in zip(segments, starts)]),
        "action": np.stack([s["action"][t : t + K] for s, t in zip(segments, starts)]),
    }


def to_tensors(windows) -> int:
    import torch

    arrays = windows if isinstance(windows, dict) else {k: v for k, v in vars(windows).items()}
    flat = {}
    for k, v in arrays.items():
        if isinstance(v, dict):
            flat.update({f"{k}/{kk}": vv for kk, vv in v.items()})
        elif isinstance(v, np.ndarray):
            flat[k] = v
    return len({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in flat.items()})


def bench_ray(blobs: list[bytes], n_calls: int, n_rounds: int, sample_s: float) -> dict[str, float]:
    import ray

    from deploy.ray_replay import make_ray_client, make_shard_actors

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:

        @ray.remote(num_cpus=0)
        class RawSink:
            def __init__(self, capacity: int):
                self.kept: deque = deque(maxlen=capacity)

            def put(self, items: list[bytes]) -> int:
                self.kept.extend(items)
                return len(items)

        cfg = ReplayConfig(capacity=128, num_shards=1, run_name="bench")
        shard = make_shard_actors(cfg, LAYOUT, name_format="bench_insert_shard_{}")[0]
        client = make_ray_client(cfg, [shard], LAYOUT)
        sink = RawSink.remote(128)
        batches = [blobs[(i * BATCH) % len(blobs) :][:BATCH] for i in range(n_calls)]
        batches = [b if len(b) == BATCH else blobs[:BATCH] for b in batches]

        def ours() -> float:
            return rate(n_calls * BATCH, lambda: [client.insert_many(b) for b in batches])

        def raw() -> float:
            return rate(n_calls * BATCH, lambda: [ray.get(sink.put.remote(b)) for b in batches])

        ours(), raw()  # warm-up
        out = summarise(
            rounds({"memory_insert_segments_per_s": ours, "ray_raw_segments_per_s": raw}, n_rounds),
            "memory_insert_segments_per_s",
            "ray_raw_segments_per_s",
        )
        ray.kill(shard)
        ray.kill(sink)
        # Sampling through 4 shard actors.
        cfg4 = ReplayConfig(capacity=128, num_shards=4, run_name="bench4")
        shards = make_shard_actors(cfg4, LAYOUT, name_format="bench_sample_shard_{}")
        client4 = make_ray_client(cfg4, shards, LAYOUT)
        for i in range(0, len(blobs), BATCH):
            client4.insert_many(blobs[i : i + BATCH])
        out["ray_sample_gather_batches_per_s"] = round(sample_rate(client4, sample_s, gather=True), 2)
        try:
            import learner.targets  # noqa: F401

            out["ray_sample_crop_batches_per_s"] = round(sample_rate(client4, sample_s, gather=False, crop=CROP), 2)
        except ImportError:
            pass
        for h in shards:
            ray.kill(h)
        return out
    finally:
        ray.shutdown()


def bench_redis(blobs: list[bytes], n_calls: int, n_rounds: int, appendfsync: str) -> dict[str, float]:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from tests.support.redis_server import RedisServer

    with RedisServer(appendonly=True, appendfsync=appendfsync) as server:
        cfg = ReplayConfig(backend="redis", redis_port=server.port, capacity=64, run_name="bench")
        shard = ReplayShard(cfg, 0, LAYOUT)
        client = ReplayClient([shard], cfg, LAYOUT)
        r = server.client()
        batches = [[blobs[(i * BATCH + k) % len(blobs)] for k in range(BATCH)] for i in range(n_calls)]
        slot = [0]

        def ours() -> float:
            return rate(n_calls * BATCH, lambda: [client.insert_many(b) for b in batches])

        def raw_once() -> None:
            for b in batches:
                pipe = r.pipeline(transaction=False)
                for blob in b:
                    pipe.set(f"raw:{slot[0] % 64}", blob)
                    slot[0] += 1
                pipe.execute()

        def raw() -> float:
            return rate(n_calls * BATCH, raw_once)

        ours(), raw()
        out = summarise(
            rounds({"redis_insert_segments_per_s": ours, "redis_raw_segments_per_s": raw}, n_rounds),
            "redis_insert_segments_per_s",
            "redis_raw_segments_per_s",
        )
        out["redis_appendfsync"] = appendfsync
        return out


def sample_rate(client: ReplayClient, seconds: float, gather: bool, crop: int | None = None) -> float:
    if gather:

        def build(segs, starts):
            return minimal_gather(segs, starts, 5, 10)
    else:
        from learner.targets import make_windows

        def build(segs, starts):
            return make_windows(segs, starts, K=5, n=10, discount=0.99)

    to_tensors(client.sample_windows(256, build, crop=crop)[0])  # warm-up (and the torch import)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        windows, batch = client.sample_windows(256, build, crop=crop)
        to_tensors(windows)
        client.update_priorities(batch.keys, np.abs(np.sin(batch.keys.astype(np.float64))) + 0.1)
        n += 1
    return n / (time.perf_counter() - start)


def bench_sample(blobs: list[bytes], seconds: float) -> dict[str, float | str]:
    cfg = ReplayConfig(capacity=len(blobs), num_shards=4)
    shards = [ReplayShard(cfg, j, LAYOUT) for j in range(4)]
    client = ReplayClient(shards, cfg, LAYOUT)
    for i in range(0, len(blobs), BATCH):
        client.insert_many(blobs[i : i + BATCH])
    out: dict[str, float | str] = {}
    try:
        import learner.targets  # noqa: F401

        out["sample_batches_per_s"] = round(sample_rate(client, seconds, gather=False), 2)
        out["sample_window_builder"] = "learner.targets.make_windows"
    except ImportError:
        out["sample_window_builder"] = "minimal local gather (learner.targets missing)"
    out["sample_gather_batches_per_s"] = round(sample_rate(client, seconds, gather=True), 2)
    if "learner.targets.make_windows" == out.get("sample_window_builder"):
        out["sample_crop_batches_per_s"] = round(sample_rate(client, seconds, gather=False, crop=CROP), 2)
    out.setdefault("sample_batches_per_s", out["sample_gather_batches_per_s"])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short run (a few seconds per part)")
    p.add_argument("--skip-ray", action="store_true")
    p.add_argument("--skip-redis", action="store_true")
    p.add_argument("--appendfsync", default="everysec", choices=["always", "everysec", "no"])
    args = p.parse_args(argv)
    n_segments = 64 if args.quick else 128
    n_calls, n_rounds, sample_s = (16, 3, 2.0) if args.quick else (24, 10, 6.0)
    blobs = [encode_segment(bench_segment(i), layout=LAYOUT) for i in range(n_segments)]
    out: dict[str, object] = {
        "segment_bytes": len(blobs[0]),
        "batch_segments": BATCH,
        "quick": args.quick,
        "cpu_count": os.cpu_count(),
    }
    out.update(bench_sample(blobs, sample_s))
    if not args.skip_redis:
        out.update(bench_redis(blobs, n_calls, n_rounds, args.appendfsync))
    if not args.skip_ray:
        out.update(bench_ray(blobs, n_calls, n_rounds, sample_s))
    targets = {
        "memory_insert_segments_per_s_ratio": 0.8,
        "redis_insert_segments_per_s_ratio": 0.5,
        "sample_batches_per_s": 20.0,
    }
    out["targets_met"] = {k: (out[k] >= v) for k, v in targets.items() if k in out}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
