"""The Ray system on a real local cluster: named actors, weights to workers, segments to shards,
checkpoints, a killed worker that Ray restarts, a killed learner resumed from its checkpoint."""

import time

import pytest

from deploy.config import load_train_config
from learner.checkpoint import list_checkpoints, load_checkpoint

from .conftest import REPO

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def cluster():
    from deploy.ray_init import connect, shutdown

    # the dashboard hosts the state API that list_actors reads; port 0 is not allowed, Ray picks a free one
    from tests.deploy.raytools import free_port

    # a free port: other engineers' clusters on this machine may hold any fixed one
    info = connect(num_cpus=4, include_dashboard=True, dashboard_port=free_port())
    yield info
    shutdown()


def _alive_names(info) -> list[str]:
    from ray.util.state import list_actors

    # the address is explicit: other Ray clusters may be running on this machine
    alive = list_actors(address=info.dashboard_url, filters=[("state", "=", "ALIVE")])
    return sorted(a.name for a in alive if a.name)


def _drive(system, until, timeout_s=90.0):
    events, t0 = [], time.monotonic()
    while not until(events):
        assert time.monotonic() - t0 < timeout_s, f"timed out; events so far: {[e.kind for e in events]}"
        events += system.poll(0.5)
    return events


def _learner_step(events) -> int:
    return max([int(e.data["learner_step"]) for e in events if e.kind == "learner"] or [0])


def test_ray_run_kill_worker_kill_learner_resume(cluster, smoke_overrides):
    from deploy.remote import RaySystem

    cfg = load_train_config(
        REPO / "configs" / "smoke.yaml", [*smoke_overrides, "actors.num_workers=2", "replay.num_shards=2"]
    )
    run_dir = cfg.run.resolved_run_dir()
    system = RaySystem(cfg, run_dir)
    try:
        system.start()
        names = _alive_names(cluster)
        assert [n for n in names if n.startswith("rollout_worker_")] == [
            "rollout_worker_0",
            "rollout_worker_1",
        ]
        assert "learner" in names and {"replay_shard_0", "replay_shard_1"} <= set(names)

        # train until version >= 2 has been published and a worker acted with a version >= 1
        events = _drive(
            system,
            lambda ev: (
                _learner_step(ev) >= 10
                and any(e.kind == "worker" and e.data["weight_version"] >= 1 for e in ev)
            ),
        )
        shards = system.replay_stats()["shards"]
        assert all(s["size"] > 0 for s in shards), shards  # segments arrived in both shards
        assert list_checkpoints(run_dir)  # checkpoint_every = 10

        # kill a worker: Ray restarts it, it picks up the current weights, training goes on
        pid = ray.get(system.workers[0].info.remote())["pid"]
        version_at_kill = system.learner_state()["version"]
        ray.kill(system.workers[0], no_restart=False)
        events = _drive(
            system,
            lambda ev: any(
                e.kind == "worker" and e.data["worker_id"] == 0 and e.data["restarted"] for e in ev
            ),
            timeout_s=120,
        )
        assert any(e.kind == "error" and e.data["actor"] == "rollout_worker_0" for e in events)
        back = [e.data for e in events if e.kind == "worker" and e.data["worker_id"] == 0][-1]
        assert back["weight_version"] >= version_at_kill
        info = ray.get(system.workers[0].info.remote())
        assert info["pid"] != pid and info["restarted"]
        before = system.learner_state()["learner_step"]
        events = _drive(system, lambda ev: _learner_step(ev) > before)

        # kill the learner outright: nothing is saved at the kill
        state = system.learner_state()
        ray.kill(system.learner, no_restart=True)
    finally:
        system.abort()
    newest = load_checkpoint(list_checkpoints(run_dir)[-1])
    assert state["learner_step"] - newest["learner_step"] < cfg.run.learner.checkpoint_every

    # resume with one worker: the step and version of the newest checkpoint, then training continues
    cfg1 = load_train_config(REPO / "configs" / "smoke.yaml", [*smoke_overrides, "actors.num_workers=1"])
    system = RaySystem(cfg1, run_dir)
    try:
        system.start(resume=True)
        st = system.learner_state()
        assert (st["learner_step"], st["version"]) == (newest["learner_step"], newest["version"])
        assert [n for n in _alive_names(cluster) if n.startswith("rollout_worker_")] == ["rollout_worker_0"]
        events = _drive(system, lambda ev: _learner_step(ev) > newest["learner_step"])
        assert _learner_step(events) == newest["learner_step"] + cfg.run.learner_steps_per_call
        path = system.close({"frames": 1})
    finally:
        system.abort()
    assert load_checkpoint(path)["learner_step"] == _learner_step(events)


def test_ray_evaluator_actor_reports_held_out_coverage(cluster, smoke_overrides):
    """run.eval_every_steps: the named ``evaluator`` actor plays held-out episodes of the newest weights off the
    training path and its results come back as eval events (the driver writes them to eval.csv)."""
    from deploy.remote import RaySystem

    cfg = load_train_config(
        REPO / "configs" / "smoke.yaml",
        [*smoke_overrides, "actors.num_workers=1", "run.eval_every_steps=5", "run.eval_episodes=2",
         "run.eval_steps=40", "run.eval_envs=2"],
    )
    system = RaySystem(cfg, cfg.run.resolved_run_dir())
    try:
        system.start()
        assert "evaluator" in _alive_names(cluster)
        events = _drive(system, lambda ev: any(e.kind == "eval" for e in ev), timeout_s=120)
        # training went on while the evaluation ran: learner rounds arrived after it was submitted
        ev = next(e.data for e in events if e.kind == "eval")
        assert ev["episodes"] == 2 and 0 < ev["coverage"] <= 1 and ev["learner_step"] >= 5
        assert ev["weight_version"] >= 1
    finally:
        system.abort()


def test_close_during_an_in_flight_train_call_leaves_whole_checkpoints(cluster, smoke_overrides):
    # The learner actor is threaded (max_concurrency 4): save() and close() may run while a train() call
    # checkpoints. Two saves of one step once wrote its replay snapshot into one temporary directory and one of
    # them failed (FileNotFoundError); the worker's lock now orders them. Every checkpoint left behind loads, and
    # a resumed run restores the replay the close saved.
    from deploy.remote import RaySystem

    over = [*smoke_overrides, "run.learner.checkpoint_every=1"]
    cfg = load_train_config(REPO / "configs" / "smoke.yaml", over)
    run_dir = cfg.run.resolved_run_dir()
    system = RaySystem(cfg, run_dir)
    try:
        system.start()
        _drive(system, lambda ev: _learner_step(ev) >= 2)
        inflight = system.learner.train.remote(40)  # a checkpoint at every step
        # saves from other threads of the actor, at whatever step the train call has reached (often its own)
        ray.get([system.learner.save.remote({"frames": 1}) for _ in range(3)], timeout=120)
        path = system.close({"frames": 1})
    finally:
        system.abort()
    del inflight
    saved = load_checkpoint(path)
    for ckpt in list_checkpoints(run_dir):
        load_checkpoint(ckpt)
    system = RaySystem(load_train_config(REPO / "configs" / "smoke.yaml", over), run_dir)
    try:
        state = system.start(resume=True)
    finally:
        system.abort()
    assert state["learner_step"] >= saved["learner_step"]
    assert state["restored_replay"] and state["restored_replay"]["segments"] > 0, state["restored_replay"]
