"""Windows cut by the shards: same targets as the learner-side path, exact P(i) and IS weights in both
batch_from modes, beta annealing, deferred priority updates, the prefetcher and the batch buffer."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from replay.batch import split_keys
from replay.client import ReplayClient
from replay.config import ReplayConfig
from replay.prefetch import WindowPrefetcher
from replay.shard import ReplayShard
from shared.config import ConfigError

from .segments import SMALL, make_segment

targets = pytest.importorskip("learner.targets")
torch = pytest.importorskip("torch")
from learner.batch_buffer import BatchBuffer  # noqa: E402
from learner.window_cutter import WindowCutter, batch_from_arrays  # noqa: E402

K, N = 2, 2
CUT = WindowCutter(K, N, 0.9)


def _client(n=2, layout=SMALL, **kw):
    cfg = ReplayConfig(num_shards=n, **{"capacity": 64, "seed": 3, **kw})
    shards = [ReplayShard(cfg, j, layout) for j in range(n)]
    return ReplayClient(shards, cfg, layout), shards


def _segments(count=6):
    segs = [make_segment(SMALL, i, valid_core=5 + i % 3) for i in range(count)]
    for i, s in enumerate(segs):
        s["episode_end"][4 + i % 3] = i % 2 == 0  # some windows cross an episode end
    return segs


def test_shard_cut_windows_equal_make_windows_on_the_same_items():
    client, _ = _client(2)
    segs = _segments()
    client.insert_many(segs[:3])
    client.insert_many(segs[3:])
    wb = client.sample_windows(32, CUT, learner_step=0)
    assert len(wb) == 32 and sum(len(p["actions"]) for p in wb.parts) == 32
    batch = batch_from_arrays({k: np.concatenate([p[k] for p in wb.parts]) for k in wb.parts[0]}, wb.weights)
    # Rebuild every window from the original segments, named by the item keys.
    shard, seq, t = split_keys(wb.keys)
    by_id = {}
    for j, group in ((0, segs[:3]), (1, segs[3:])):
        for q, seg in enumerate(group):
            by_id[(j, q)] = seg
    ref = targets.make_windows([by_id[(s, q)] for s, q in zip(shard, seq)], t, K, N, 0.9)
    for name in ("target_value", "target_reward", "target_policy", "target_map", "target_pose",
                 "mask_value", "mask_reward", "mask_policy", "mask_state"):
        np.testing.assert_array_equal(getattr(batch, name), getattr(ref, name), err_msg=name)
    for k in ref.obs:
        np.testing.assert_array_equal(batch.obs[k], ref.obs[k], err_msg=k)
    real = ref.mask_policy[:, :K] > 0  # past the real steps actions are random draws (shard's generator)
    np.testing.assert_array_equal(batch.actions[real], ref.actions[real])


@pytest.mark.parametrize("batch_from", ["all_shards", "one_shard"])
def test_window_probabilities_and_weights_are_global(batch_from):
    client, shards = _client(2, alpha=1.0, beta=0.6, batch_from=batch_from)
    prios = {0: np.array([1.0, 2.0, 3.0, 4.0]), 1: np.array([5.0, 1.0, 2.0, 2.0])}  # totals 10 and 10
    client.insert_many([make_segment(SMALL, 0)], priorities=[prios[0]])
    client.insert_many([make_segment(SMALL, 1)], priorities=[prios[1]])
    for _ in range(8):
        wb = client.sample_windows(16, CUT)
        sid, _, t = split_keys(wb.keys)
        p = np.array([prios[s][i] for s, i in zip(sid, t)]) / 20.0  # global P(i) = p_i / sum over shards
        np.testing.assert_allclose(wb.probabilities, p, rtol=1e-12)
        w = (8 * p) ** -0.6  # N = 8 sampleable items over both shards
        np.testing.assert_allclose(wb.weights, w / w.max(), rtol=1e-6)
        if batch_from == "one_shard":
            assert len(set(sid.tolist())) == 1 and wb.counts.max() == 16  # the whole batch from one shard
        else:
            assert wb.counts.tolist() == [8, 8]


def test_one_shard_picks_shards_in_proportion_to_their_mass():
    client, _ = _client(2, alpha=1.0, batch_from="one_shard")
    client.insert_many([make_segment(SMALL, 0)], priorities=[np.full(4, 1.0)])  # shard 0: mass 4
    client.insert_many([make_segment(SMALL, 1)], priorities=[np.full(4, 3.0)])  # shard 1: mass 12
    picks = [int(np.argmax(client.sample_windows(4, CUT).counts)) for _ in range(400)]
    frac = np.mean(picks)  # expected 0.75; binomial sd over 400 draws is 0.022
    assert abs(frac - 0.75) < 0.08


def test_beta_anneals_by_learner_step():
    cfg = ReplayConfig(beta=0.4, beta_final=1.0, beta_anneal_steps=100)
    assert [cfg.beta_at(s) for s in (None, 0, 50, 100, 1000)] == pytest.approx([0.4, 0.4, 0.7, 1.0, 1.0])
    assert ReplayConfig(beta=0.5).beta_at(10_000) == 0.5  # no annealing by default
    client, _ = _client(1, alpha=1.0, beta=0.4, beta_final=1.0, beta_anneal_steps=100)
    client.insert_many([make_segment(SMALL, 0)], priorities=[np.array([1.0, 2.0, 4.0, 8.0])])
    for step, beta in ((0, 0.4), (50, 0.7), (200, 1.0)):
        wb = client.sample_windows(8, CUT, learner_step=step)
        w = (4 * wb.probabilities) ** -beta
        assert wb.beta == pytest.approx(beta)
        np.testing.assert_allclose(wb.weights, w / w.max(), rtol=1e-6)
        sb = client.sample(8, learner_step=step)  # the segment path anneals the same way
        w = (4 * sb.probabilities) ** -beta
        np.testing.assert_allclose(sb.weights, w / w.max(), rtol=1e-6)
    for bad in ({"beta_anneal_steps": -1}, {"beta_final": -0.1}, {"batch_from": "two"}):
        with pytest.raises(ConfigError, match=f"replay.{next(iter(bad))}"):
            ReplayConfig(**bad)


def test_deferred_priority_updates_ride_with_the_next_request():
    client, shards = _client(2, alpha=1.0)
    client.insert_many([make_segment(SMALL, 0)], priorities=[np.ones(4)])
    client.insert_many([make_segment(SMALL, 1)], priorities=[np.ones(4)])
    wb = client.sample_windows(8, CUT)
    sid, _, t = split_keys(wb.keys)
    touched = {j: len(set(t[sid == j].tolist())) for j in (0, 1)}
    calls = []
    original = shards[0].update_priorities
    shards[0].update_priorities = lambda k, p: calls.append(len(k)) or original(k, p)
    assert client.update_priorities(wb.keys, np.full(8, 5.0), wait=False) is None
    assert shards[0].totals()[0] == 4.0 and not calls  # not sent yet
    client.sample_windows(8, CUT)  # ... but with this request, applied before its draw
    assert calls == [int((sid == 0).sum())]
    assert shards[0].totals()[0] == pytest.approx(5.0 * touched[0] + (4 - touched[0]))
    client.update_priorities(wb.keys, np.full(8, 2.0), wait=False)
    client.stats()  # stats (like snapshots and wait=True updates) flush what is deferred
    assert shards[1].totals()[0] == pytest.approx(2.0 * touched[1] + (4 - touched[1]))


class _FakeClient:
    """submit/collect like ReplayClient; request ``fail_at`` raises when collected."""

    def __init__(self, fail_at=-1):
        self.submitted, self.fail_at = 0, fail_at

    def submit_windows(self, batch_size, windows, timeout):
        self.submitted += 1
        return self.submitted - 1

    def collect_windows(self, pending, learner_step):
        if pending == self.fail_at:
            raise TimeoutError(f"request {pending}")
        return (pending, learner_step)


def test_prefetcher_keeps_order_depth_and_surfaces_errors():
    fake = _FakeClient(fail_at=3)
    pf = WindowPrefetcher(fake, 8, None, depth=2)
    got = [pf.get(learner_step=i) for i in range(3)]
    assert got == [(0, 0), (1, 1), (2, 2)] and pf.in_flight == 2 and fake.submitted == 5
    with pytest.raises(TimeoutError, match="request 3"):
        pf.get()
    assert pf.in_flight == 2  # the failed request is spent, the pipeline stays full
    assert pf.get(7) == (4, 7) and pf.get(8) == (5, 8)
    pf.close()
    assert pf.in_flight == 0
    assert WindowPrefetcher(_FakeClient(), 8, None, depth=0).get(1) == (0, 1)  # depth 0: synchronous


def test_prefetched_windows_equal_unprefetched_ones():
    a, _ = _client(2, alpha=1.0)
    b, _ = _client(2, alpha=1.0)
    segs = _segments()
    for c in (a, b):
        c.insert_many(segs[:3])
        c.insert_many(segs[3:])
    pf = WindowPrefetcher(b, 16, CUT, depth=3)
    for _ in range(5):
        x, y = a.sample_windows(16, CUT), pf.get()
        np.testing.assert_array_equal(x.keys, y.keys)
        for p, q in zip(x.parts, y.parts):
            for name in p:
                np.testing.assert_array_equal(p[name], q[name], err_msg=name)


def test_batch_buffer_copies_once_and_reuses_released_slots():
    from learner.loss import to_tensors
    from shared.networks.observation import ObservationSpec
    from shared.types import SegmentLayout

    layout = SegmentLayout(4, 3, 9, 8, (("occ_map", (2, 8, 8), "uint8"), ("prev_map", (2, 8, 8), "float16"),
                                        ("pose", (3,), "float32")))
    spec = ObservationSpec(mode="map", map_size=8, frames=1, rgb_size=8, patch_rows=18, patch_cols=24,
                           patch_resolution_m=0.1875, pose_scale_m=12.0)
    client, _ = _client(2, layout=layout)
    client.insert_many([make_segment(layout, i) for i in range(4)])
    buffer = BatchBuffer("cpu")
    wb = client.sample_windows(8, CUT)
    batch = buffer.fill(wb.parts, wb.weights)
    assert batch.target_map.dtype == np.float32 and batch.actions.dtype == np.int64
    assert batch.obs["occ_map"].dtype == np.float32
    np.testing.assert_array_equal(batch.target_map, np.concatenate([p["target_map"] for p in wb.parts]))
    tb = to_tensors(batch, spec)  # no further copy on CPU: the tensors are the buffer's memory
    assert tb.target_map.data_ptr() == batch.target_map.ctypes.data
    assert tb.obs["occ_map"].data_ptr() == batch.obs["occ_map"].ctypes.data
    assert tb.obs["prev_map"].data_ptr() == batch.obs["prev_map"].ctypes.data  # float16 -> float32 in fill
    assert tb.weights.data_ptr() == batch.weights.ctypes.data
    held = batch.target_map.ctypes.data
    other = buffer.fill(wb.parts, wb.weights)  # the first batch is alive: another slot
    second = other.target_map.ctypes.data
    assert second != held
    del batch, tb, other
    gc.collect()
    again = buffer.fill(wb.parts, wb.weights)  # released: slots are reused, nothing allocated
    assert again.target_map.ctypes.data in {held, second} and buffer.allocations == 2
    with pytest.raises(ValueError, match="weights"):
        buffer.fill(wb.parts, wb.weights[:3])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (none on this machine)")
def test_batch_buffer_pins_host_memory_for_cuda():
    from learner.loss import to_tensors
    from shared.networks.observation import ObservationSpec
    from shared.types import SegmentLayout

    layout = SegmentLayout(4, 3, 9, 8, (("occ_map", (2, 8, 8), "uint8"), ("prev_map", (2, 8, 8), "float16"),
                                        ("pose", (3,), "float32")))
    client, _ = _client(2, layout=layout)
    client.insert_many([make_segment(layout, i) for i in range(4)])
    buffer = BatchBuffer("cuda")
    wb = client.sample_windows(8, CUT)
    batch = buffer.fill(wb.parts, wb.weights)
    assert buffer.pin and all(t.is_pinned() for t in buffer._slots[0].tensors.values())
    tb = to_tensors(batch, ObservationSpec("map", 8, 1, 8, True, 12.0), "cuda")
    assert tb.target_map.is_cuda
    np.testing.assert_array_equal(tb.target_map.cpu().numpy(), batch.target_map)


def test_client_refuses_ray_handles_without_a_shard_set():
    class Method:
        def remote(self, *a):
            return None

    class Handle:
        insert_many = Method()

    with pytest.raises(TypeError, match="RayShardSet"):
        ReplayClient([Handle()], ReplayConfig())


def test_replay_does_not_import_learner_or_deploy():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "replay"
    for path in root.glob("*.py"):
        text = path.read_text()
        assert "from learner" not in text and "import learner" not in text, path
        assert "from deploy" not in text and "import deploy" not in text, path
