"""Replay throughput, each number with its baseline measured in the same run.

    python -m benchmarks.replay [--quick] [--skip-ray] [--skip-redis]

Segment: 16 core steps + 15 tail, obs/rgb [4, 3, 64, 64] uint8 per core step, true_map [2, 64, 64]
per step, poses, policy over 64 actions (~1.05 MB uncompressed). Prints one JSON object:

- memory_insert_segments_per_s: ReplayClient -> one memory shard actor, batches of 8 pre-encoded blobs,
  vs ray_raw_segments_per_s: the same bytes in the same batches to a bare actor that keeps them;
  ray_raw_threaded_*: that bare actor threaded like a shard actor (same concurrency options), so
  memory_insert_vs_threaded_raw_ratio is the shard's own work alone.
- redis_insert_segments_per_s: an in-process Redis-backed shard (MULTI/EXEC per batch of 8, AOF on),
  vs redis_raw_segments_per_s: redis-py pipelined SET of the same blobs on the same server.
- sample_batches_per_s: 256 windows (K=5, n=10, with maps) from 4 in-process shards, decoded and built
  by learner.targets.make_windows into torch tensors; sample_gather_batches_per_s: the same with a
  minimal local gather instead of make_windows (what the replay itself costs); *_crop_*: shards send
  window crops (K+n+1 steps per item) instead of whole segments; ray_sample_*: through 4 shard actors.
Measurements alternate between candidate and baseline in rounds; ratios are medians of per-round ratios.
On a shared machine wall rates mostly measure contention, so CPU costs come with them:
*_actor_cpu_ms_per_segment / *_driver_cpu_ms_per_segment (the receiving actor's and this process's CPU
per inserted segment) and sample*_cpu_ms_per_batch, split into *_build_cpu_ms_per_batch (make_windows
or the gather, plus tensors) and *_replay_cpu_ms_per_batch (sampling, merging, priority updates).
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


def process_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc; 0 elsewhere), clock-tick resolution."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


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

    from deploy.ray_replay import GROUPS, actor_threading, make_ray_client, make_shard_actors

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:

        class RawSink:
            def __init__(self, capacity: int):
                self.kept: deque = deque(maxlen=capacity)

            def put(self, items: list[bytes]) -> int:
                self.kept.extend(items)
                return len(items)

            def pid(self) -> int:
                return os.getpid()

        cfg = ReplayConfig(capacity=128, num_shards=1, run_name="bench")
        shard = make_shard_actors(cfg, LAYOUT, name_format="bench_insert_shard_{}")[0]
        client = make_ray_client(cfg, [shard], LAYOUT)
        sink = ray.remote(num_cpus=0)(RawSink).remote(128)
        # The same bare sink run as a shard actor is (threaded, concurrency groups): what the actor model
        # costs by itself, so the rest of the gap is the shard's own work (validation, index, storage).
        threaded = ray.remote(num_cpus=0, **actor_threading(cfg))(RawSink).remote(128)
        threaded_put = threaded.put.options(concurrency_group=GROUPS["insert_many"])
        batches = [blobs[(i * BATCH) % len(blobs) :][:BATCH] for i in range(n_calls)]
        batches = [b if len(b) == BATCH else blobs[:BATCH] for b in batches]

        pids = {
            "memory_insert": ray.get(shard.stats.remote())["pid"],
            "ray_raw": ray.get(sink.pid.remote()),
            "ray_raw_threaded": ray.get(threaded.pid.remote()),
        }
        cpu = {k: [0.0, 0.0] for k in pids}  # CPU seconds of (the receiving actor, this driver)

        def measured(key: str, fn: Callable[[], None]) -> float:
            actor0, driver0 = process_cpu_s(pids[key]), time.process_time()
            out = rate(n_calls * BATCH, fn)
            cpu[key][0] += process_cpu_s(pids[key]) - actor0
            cpu[key][1] += time.process_time() - driver0
            return out

        def ours() -> float:
            return measured("memory_insert", lambda: [client.insert_many(b) for b in batches])

        def raw() -> float:
            return measured("ray_raw", lambda: [ray.get(sink.put.remote(b)) for b in batches])

        def raw_threaded() -> float:
            return measured("ray_raw_threaded", lambda: [ray.get(threaded_put.remote(b)) for b in batches])

        ours(), raw(), raw_threaded()  # warm-up
        cpu = {k: [0.0, 0.0] for k in pids}
        res = rounds(
            {
                "memory_insert_segments_per_s": ours,
                "ray_raw_segments_per_s": raw,
                "ray_raw_threaded_segments_per_s": raw_threaded,
            },
            n_rounds,
        )
        out = summarise(res, "memory_insert_segments_per_s", "ray_raw_segments_per_s")
        out.update(summarise(res, "ray_raw_threaded_segments_per_s", "ray_raw_segments_per_s"))
        out["memory_insert_vs_threaded_raw_ratio"] = summarise(
            res, "memory_insert_segments_per_s", "ray_raw_threaded_segments_per_s"
        )["memory_insert_segments_per_s_ratio"]
        segments = n_rounds * n_calls * BATCH
        for key, (actor_s, driver_s) in cpu.items():  # per segment: what contention does not inflate
            out[f"{key}_actor_cpu_ms_per_segment"] = round(1e3 * actor_s / segments, 3)
            out[f"{key}_driver_cpu_ms_per_segment"] = round(1e3 * driver_s / segments, 3)
        for actor in (shard, sink, threaded):
            ray.kill(actor)
        # Sampling through 4 shard actors.
        cfg4 = ReplayConfig(capacity=128, num_shards=4, run_name="bench4")
        shards = make_shard_actors(cfg4, LAYOUT, name_format="bench_sample_shard_{}")
        client4 = make_ray_client(cfg4, shards, LAYOUT)
        for i in range(0, len(blobs), BATCH):
            client4.insert_many(blobs[i : i + BATCH])
        out["ray_sample_gather_batches_per_s"] = round(sample_rate(client4, sample_s, gather=True)[0], 2)
        try:
            import learner.targets  # noqa: F401

            out["ray_sample_crop_batches_per_s"] = round(sample_rate(client4, sample_s, gather=False, crop=CROP)[0], 2)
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


def sample_rate(
    client: ReplayClient, seconds: float, gather: bool, crop: int | None = None
) -> tuple[float, float, float]:
    """(batches/s wall, CPU ms per batch of this process, of which building windows + tensors).

    CPU time is what contention on a shared machine inflates least: wall = CPU / the share of a core
    this process gets. In-process shards are included; Ray shard actors are not (they run elsewhere).
    """
    if gather:

        def make(segs, starts):
            return minimal_gather(segs, starts, 5, 10)
    else:
        from learner.targets import make_windows

        def make(segs, starts):
            return make_windows(segs, starts, K=5, n=10, discount=0.99)

    build_cpu = [0.0]

    def build(segs, starts):
        t0 = time.process_time()
        out = make(segs, starts)
        to_tensors(out)
        build_cpu[0] += time.process_time() - t0
        return out

    client.sample_windows(256, build, crop=crop)  # warm-up (and the torch import)
    build_cpu[0] = 0.0
    n, start, cpu0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - start < seconds:
        _, batch = client.sample_windows(256, build, crop=crop)
        client.update_priorities(batch.keys, np.abs(np.sin(batch.keys.astype(np.float64))) + 0.1)
        n += 1
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu0
    return n / wall, 1e3 * cpu / n, 1e3 * build_cpu[0] / n


def bench_sample(blobs: list[bytes], seconds: float) -> dict[str, float | str]:
    cfg = ReplayConfig(capacity=len(blobs), num_shards=4)
    shards = [ReplayShard(cfg, j, LAYOUT) for j in range(4)]
    client = ReplayClient(shards, cfg, LAYOUT)
    for i in range(0, len(blobs), BATCH):
        client.insert_many(blobs[i : i + BATCH])
    out: dict[str, float | str] = {}

    def record(prefix: str, res: tuple[float, float, float]) -> None:
        rate_, cpu, build = res
        out[f"{prefix}_batches_per_s"] = round(rate_, 2)
        out[f"{prefix}_cpu_ms_per_batch"] = round(cpu, 2)
        out[f"{prefix}_build_cpu_ms_per_batch"] = round(build, 2)  # make_windows (or gather) + tensors
        out[f"{prefix}_replay_cpu_ms_per_batch"] = round(cpu - build, 2)  # sample, merge, priority update

    try:
        import learner.targets  # noqa: F401

        record("sample", sample_rate(client, seconds, gather=False))
        out["sample_batches_per_cpu_s"] = round(1e3 / out["sample_cpu_ms_per_batch"], 1)
        out["sample_window_builder"] = "learner.targets.make_windows"
    except ImportError:
        out["sample_window_builder"] = "minimal local gather (learner.targets missing)"
    record("sample_gather", sample_rate(client, seconds, gather=True))
    if "learner.targets.make_windows" == out.get("sample_window_builder"):
        record("sample_crop", sample_rate(client, seconds, gather=False, crop=CROP))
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
        "load_average_1m": round(os.getloadavg()[0], 2),  # contention when the run started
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
