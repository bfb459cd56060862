import numpy as np
import pytest

from learner.checkpoint import list_checkpoints
from learner.worker import LearnerWorker, LearnerWorkerConfig, WorkerClosed, resolve_device
from shared.config import ConfigError, from_dict

from .fakes import FakeSource, FakeTrainer


def _worker(tmp_path, prefetch=2, source=None, **kw):
    cfg = LearnerWorkerConfig(publish_every=3, checkpoint_every=4, prefetch=prefetch, **kw)
    puts = []

    def publish(w):
        puts.append(w)
        return ("ref", len(puts))

    w = LearnerWorker(FakeTrainer(), source or FakeSource(), cfg, tmp_path, {"run": {"x": 1}}, publish)
    return w, puts


@pytest.mark.parametrize("prefetch", [0, 2])
def test_loop_publishes_checkpoints_and_updates_priorities(tmp_path, prefetch):
    w, puts = _worker(tmp_path, prefetch)
    assert w.get_variables() == (0, ("ref", 1))  # initial weights published once at start
    m = w.train(7)
    assert m["learner_step"] == 7 and m["weight_version"] == 2
    assert len(puts) == 3  # versions 0, 1 (step 3), 2 (step 6): one publish call per version
    assert w.get_variables() == (2, ("ref", 3))
    assert np.allclose(puts[-1]["bias"], 1 - 0.5**6)
    assert len(w.source.updates) == 7
    keys, prios = w.source.updates[-1]
    assert len(keys) == 8 and prios.shape == (8,)
    assert [p.name for p in list_checkpoints(tmp_path)] == ["ckpt-000000004.pt"]
    assert 0.0 <= m["data_wait_fraction"] <= 1.0 and m["loss"] > 0
    w.close()
    assert [p.name for p in list_checkpoints(tmp_path)] == ["ckpt-000000004.pt", "ckpt-000000007.pt"]
    assert w.close() is None  # nothing new: no extra checkpoint


def test_resume_continues_step_version_and_optimizer(tmp_path):
    w, _ = _worker(tmp_path)
    w.train(5)
    w.save(extra={"frames": 123})
    w.close(save=False)
    w2, puts2 = _worker(tmp_path)
    assert w2.restore_latest().name == "ckpt-000000005.pt"
    assert (w2.step_count, w2.version, w2.trainer.step, w2.trainer.opt_state) == (5, 1, 5, 5.0)
    assert w2.extra == {"frames": 123}
    assert w2.get_variables()[0] == 1 and np.allclose(puts2[-1]["bias"], w.trainer.w)
    w2.train(1)
    assert w2.step_count == 6 and w2.version == 2
    w2.close(save=False)


def test_data_wait_fraction_reflects_slow_source(tmp_path):
    w, _ = _worker(tmp_path, prefetch=0, source=FakeSource(delay_s=0.02))
    m = w.train(5)
    assert m["data_wait_fraction"] > 0.5
    w.close(save=False)


def test_prefetch_error_surfaces(tmp_path):
    class Broken(FakeSource):
        def sample_batch(self):
            raise KeyError("replay gone")

    w, _ = _worker(tmp_path, prefetch=2, source=Broken())
    with pytest.raises(KeyError, match="replay gone"):
        w.step()
    w.close(save=False)


def test_config_validation():
    with pytest.raises(ConfigError, match="publish_every"):
        LearnerWorkerConfig(publish_every=0)
    with pytest.raises(ConfigError, match="device"):
        from_dict(LearnerWorkerConfig, {"device": "tpu"})
    assert resolve_device("cpu") == "cpu" and resolve_device("auto") in ("cpu", "cuda")


@pytest.mark.parametrize("prefetch", [0, 2])
def test_rate_limiter_timeouts_are_retried(tmp_path, prefetch):
    class Slow(FakeSource):
        def sample_batch(self):
            self.sampled += 1
            if self.sampled <= 2:
                raise TimeoutError("rate limiter: waiting for inserts")
            return super().sample_batch()

    w, _ = _worker(tmp_path, prefetch=prefetch, source=Slow())
    assert w.train(2)["learner_step"] == 2
    w.close(save=False)


def test_a_closed_worker_takes_no_more_steps_so_its_final_checkpoint_stays_the_newest(tmp_path):
    """Bug (CI, 2026-12-24): under Ray a train() call still running when close() returned went on stepping (it even
    restarted the prefetch thread close() had stopped) and checkpointing, and the pruning removed the final
    checkpoint close() had just returned. A closed worker now refuses the next step."""
    import threading

    from learner.checkpoint import list_checkpoints, load_checkpoint

    in_step, release = threading.Event(), threading.Event()

    def hook(step, path):
        if threading.current_thread().name == "stepper" and step == 2:
            in_step.set()
            release.wait(10)

    cfg = LearnerWorkerConfig(publish_every=1, checkpoint_every=1, prefetch=2)
    w = LearnerWorker(FakeTrainer(), FakeSource(), cfg, tmp_path, {}, on_checkpoint=hook)
    errors, results = [], []

    def run():
        try:
            results.append(w.train(20))
        except RuntimeError as exc:
            errors.append(str(exc))

    stepper = threading.Thread(target=run, name="stepper")
    stepper.start()
    assert in_step.wait(10)
    closer = threading.Thread(target=lambda: errors.append(("closed", w.close())), name="closer")
    closer.start()
    release.set()
    stepper.join(10)
    closer.join(10)
    assert not stepper.is_alive() and [e[0] for e in errors] == ["closed"], errors  # close() ran; train raised nothing
    # the overtaken call ends after the steps it took, without an error (Ray logged one at every run's end)
    assert len(results) == 1 and results[0]["learner_step"] == w.step_count, (results, errors)
    newest = list_checkpoints(tmp_path)[-1]
    assert load_checkpoint(newest)["learner_step"] == w.step_count <= 3  # nothing was trained after the close
    with pytest.raises(WorkerClosed, match="closed"):
        w.step()
    with pytest.raises(WorkerClosed, match="closed"):  # a call on a worker closed before it is an error
        w.train(1)


def test_a_save_from_another_thread_waits_for_the_steps_checkpoint(tmp_path):
    """Bug (CI, 2026-12-24): under Ray the learner actor runs close() on one thread while train() checkpoints on
    another; both snapshotted the replay of the same step into one temporary directory, and one deleted the
    other's files mid-write. A step's update and every save now hold one lock: the hooks never overlap."""
    import threading

    active, overlaps, calls = [0], [0], []
    in_step_hook, release = threading.Event(), threading.Event()

    def hook(step, path):
        active[0] += 1
        overlaps[0] = max(overlaps[0], active[0])
        if threading.current_thread().name == "stepper":
            in_step_hook.set()
            release.wait(10)  # the step's replay snapshot is still being written
        calls.append((threading.current_thread().name, step))
        active[0] -= 1

    cfg = LearnerWorkerConfig(publish_every=1, checkpoint_every=2, prefetch=0)
    w = LearnerWorker(FakeTrainer(), FakeSource(), cfg, tmp_path, {}, on_checkpoint=hook)
    stepper = threading.Thread(target=w.train, args=(2,), name="stepper")
    stepper.start()
    assert in_step_hook.wait(10)
    saver = threading.Thread(target=w.save, args=({"frames": 1},), name="saver")  # the actor's close()
    saver.start()
    saver.join(0.3)  # without the lock the saver is inside the hook by now
    assert saver.is_alive() and overlaps[0] == 1
    release.set()
    stepper.join(10)
    saver.join(10)
    assert overlaps[0] == 1 and calls == [("stepper", 2), ("saver", 2)]
    assert w.extra == {"frames": 1} and w.close() is None
