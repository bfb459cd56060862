"""Multi-node runs on this machine: placement by config resources on a ray.cluster_utils.Cluster, and
`slamuzero train --address` joining a `ray start --head` on loopback with token auth."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from .helpers import ROOT
from .raytools import BIN, RayHead, free_port

ray = pytest.importorskip("ray")
# A run that cannot be placed waits forever in ray.get: fail instead.
pytestmark = [pytest.mark.ray, pytest.mark.timeout(300)]

SMALL = ["world.max_steps=60", "actors.decisions_per_call=2", "run.report_every_s=0.5"]


@pytest.fixture
def two_nodes():
    """A head offering `learner` and `replay`, a second node offering `rollout` (Ray's test harness)."""
    from ray.cluster_utils import Cluster

    from deploy.ray_init import shutdown

    if ray.is_initialized():
        ray.shutdown()
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 2, "resources": {"learner": 1, "replay": 2}, "include_dashboard": True,
                        "dashboard_port": free_port()},
    )
    rollout_node = cluster.add_node(num_cpus=2, resources={"rollout": 2})
    cluster.wait_for_nodes()
    ray.init(address=cluster.address, namespace="slamuzero")
    try:
        yield cluster, rollout_node
    finally:
        shutdown()
        cluster.shutdown()


def test_actors_are_placed_on_the_nodes_their_config_resources_name(two_nodes, tmp_path):  # ~20-35 s
    from ray.util.state import list_actors

    from deploy.config import load_train_config
    from deploy.remote import RaySystem

    cluster, rollout_node = two_nodes
    overrides = [*SMALL, f"run.run_dir={tmp_path / 'run'}", "actors.num_workers=2", "replay.num_shards=2",
                 "actors.resources.rollout=1", "run.learner.resources.learner=1", "replay.resources.replay=1"]
    cfg = load_train_config(ROOT / "configs" / "smoke.yaml", overrides)
    system = RaySystem(cfg, cfg.run.resolved_run_dir())
    try:
        system.start()
        head_id, rollout_id = cluster.head_node.node_id, rollout_node.node_id
        deadline = time.monotonic() + 60
        while True:
            alive = {a.name: a.node_id for a in list_actors(filters=[("state", "=", "ALIVE")]) if a.name}
            wanted = {"learner", "rollout_worker_0", "rollout_worker_1", "replay_shard_0", "replay_shard_1"}
            if wanted <= set(alive) or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert alive["learner"] == head_id, "the learner needs `learner`, which only the head offers"
        assert alive["rollout_worker_0"] == alive["rollout_worker_1"] == rollout_id
        assert alive["replay_shard_0"] == alive["replay_shard_1"] == head_id, "shards need `replay`"
        # And the system runs across the two nodes: worker rounds come back from the rollout node.
        events, t0 = [], time.monotonic()
        while not any(e.kind == "worker" for e in events):
            assert time.monotonic() - t0 < 90, [e.kind for e in events]
            events += system.poll(0.5)
    finally:
        system.abort()


@pytest.mark.slow  # ~55 s: a whole smoke run, plus Ray's 20 s of retries before refusing a bad token
def test_slamuzero_train_joins_a_ray_start_head_on_loopback(tmp_path):
    if ray.is_initialized():
        ray.shutdown()
    head = RayHead(num_cpus=3)
    try:
        env = {k: v for k, v in os.environ.items() if k not in ("RAY_AUTH_MODE", "RAY_ADDRESS")}
        # Only the token: deploy.ray_init turns token mode on for an explicit address by itself.
        env["RAY_AUTH_TOKEN"] = head.token
        run_dir = tmp_path / "run"
        exe = BIN / "slamuzero"  # the installed entry point
        cmd = [str(exe) if exe.exists() else "slamuzero", "train", "--address", head.address,
               "--config", "configs/smoke.yaml", "--run-dir", str(run_dir), *SMALL,
               "run.max_learner_steps=10"]
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
        out = proc.stdout + proc.stderr
        assert proc.returncode == 0, out[-3000:]
        assert f"ray: {head.address} (joined)" in out
        assert list((run_dir / "checkpoints").glob("*")), out[-2000:]
        # A driver without the token is refused, with the fix named.
        env.pop("RAY_AUTH_TOKEN")
        env["RAY_AUTH_TOKEN_PATH"] = str(tmp_path / "no-such-token")
        probe = subprocess.run(
            [sys.executable, "-c", f"from deploy.ray_init import connect; connect({head.address!r})"],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
        assert probe.returncode != 0 and "set RAY_AUTH_TOKEN" in probe.stderr, probe.stderr[-2000:]
    finally:
        head.stop()
    time.sleep(2)
    assert head.leftover_pids() == [], "ray start --block left processes behind"
