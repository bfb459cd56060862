"""The learner's batch source with Reanalyse, in process: the fraction, the merged IS weights, the version lag."""

from __future__ import annotations

import numpy as np
import pytest

from actors.config import ActorsConfig
from actors.segments import SegmentBuilder, StepRecord
from deploy.algorithms.muzero import WindowBatchSource
from deploy.builder import make_local_reanalyse_pool
from deploy.config import TrainConfig
from learner.reanalyse_config import ReanalyseConfig
from learner.window_cutter import split_meta
from replay.client import ReplayClient, importance_weights
from replay.config import ReplayConfig
from replay.shard import ReplayShard
from shared.config import ConfigError
from shared.search import SearchConfig
from shared.world.goal import GoalConfig

from .helpers import segment, tiny_setup


def _config(fraction: float, batch_size: int = 10, **reanalyse) -> TrainConfig:
    import dataclasses

    model_cfg, lcfg, _, _ = tiny_setup()
    return TrainConfig(
        model=model_cfg, learner=dataclasses.replace(lcfg, batch_size=batch_size), goal=GoalConfig(grid=4),
        search=SearchConfig(num_simulations=4),
        actors=ActorsConfig(segment_length=8, segment_tail=8),
        replay=ReplayConfig(num_shards=2, capacity=64, min_size_to_sample=1, samples_per_insert=0, alpha=0.6),
        reanalyse=ReanalyseConfig(fraction=fraction, **reanalyse),
    )


class _Learner:
    """The learner's weights and version, as the in-process reanalysers and the batch source see them."""

    def __init__(self, weights, version: int) -> None:
        self.weights, self.version = weights, version

    def get_variables(self):
        return self.version, self.weights


def _source(cfg: TrainConfig, versions: list[int], learner: _Learner, reanalyse: bool = True):
    layout = cfg.layout()
    shards = [ReplayShard(cfg.replay, j, layout) for j in range(cfg.replay.num_shards)]
    client = ReplayClient(shards, cfg.replay, layout)
    rng = np.random.default_rng(0)
    client.insert_many([segment(layout, rng, version=v) for v in versions])
    pool = None
    if reanalyse:
        pool = make_local_reanalyse_pool(cfg, client)
        pool.set_variables(learner)
    source = WindowBatchSource(client, cfg, reanalyse=pool)
    source.learner_step = lambda: 0
    source.learner_version = lambda: learner.version
    return source, pool


def test_fraction_of_each_batch_is_reanalysed_and_lag_is_measured():
    cfg = _config(0.3, batch_size=10)
    _, _, _, weights = tiny_setup()
    learner = _Learner(weights, version=9)
    source, pool = _source(cfg, versions=[2] * 6, learner=learner)
    assert source.num_reanalysed == 3 and source.prefetcher.batch_size == 7
    batch, keys = source.sample_batch()
    assert batch.size == 10 and len(keys) == 10
    m = source.metrics()
    assert m["reanalyse/fraction"] == pytest.approx(0.3)
    assert m["lag/acting"] == pytest.approx(9 - 2)  # every segment was played with version 2
    assert m["lag/reanalyse"] == pytest.approx(0)  # the reanalyser took version 9 on its first batch
    assert m["lag/target"] == pytest.approx((7 * 7 + 3 * 0) / 10)
    assert m["reanalyse/policy_refreshed"] == 1.0 and m["reanalyse/value_refreshed"] == 1.0
    # the learner moves on: targets are refreshed only every target_update_every (4) versions
    learner.version = 12
    source.sample_batch()
    assert source.metrics()["lag/reanalyse"] == pytest.approx(3)
    learner.version = 13
    source.sample_batch()
    m = source.metrics()
    assert m["lag/reanalyse"] == pytest.approx(0) and m["lag/acting"] == pytest.approx(11)
    assert source.metrics() == {}  # the window restarts after each report
    assert source.stats()["reanalyse/fraction"] == pytest.approx(0.3)  # the run so far


def test_merged_weights_are_the_importance_weights_of_the_whole_batch():
    cfg = _config(0.5, batch_size=8)
    _, _, _, weights = tiny_setup()
    source, pool = _source(cfg, versions=list(range(6)), learner=_Learner(weights, 5))
    # fix a reanalysed part whose draw probabilities we know
    part = pool.workers[0].next_batch()
    part["probabilities"] = np.linspace(0.01, 0.05, 4)
    pool.get = lambda: part
    wb = source.prefetcher.get(learner_step=0)
    source.prefetcher.get = lambda learner_step=None: wb
    batch, keys = source.sample_batch()
    beta = cfg.replay.beta_at(0)
    expected = importance_weights(np.concatenate([wb.probabilities, part["probabilities"]]), 1, beta)
    np.testing.assert_allclose(batch.weights, expected, rtol=1e-6)
    np.testing.assert_array_equal(keys, np.concatenate([wb.keys, part["keys"]]))
    arrays, _ = split_meta(part["arrays"])
    np.testing.assert_array_equal(batch.target_value[4:], arrays["target_value"])  # reanalysed windows last


def test_without_reanalyse_the_acting_lag_is_still_reported():
    cfg = _config(0.0, batch_size=6)
    source, _ = _source(cfg, versions=[1, 3], learner=_Learner(None, 4), reanalyse=False)
    assert source.num_reanalysed == 0
    batch, _ = source.sample_batch()
    m = source.metrics()
    assert batch.size == 6 and set(m) == {"lag/acting", "lag/target"}
    assert m["lag/acting"] == m["lag/target"] and 1.0 <= m["lag/acting"] <= 3.0  # segments of versions 3 and 1


def test_fraction_one_reanalyses_every_window():
    cfg = _config(1.0, batch_size=4)
    _, _, _, weights = tiny_setup()
    source, _ = _source(cfg, versions=[0, 0], learner=_Learner(weights, 2))
    assert source.prefetcher is None
    batch, keys = source.sample_batch()
    assert batch.size == 4 and source.metrics()["reanalyse/fraction"] == 1.0


def test_reanalyse_windows_per_batch_and_config_errors():
    assert ReanalyseConfig(fraction=0.25).windows_per_batch(32) == 8
    assert ReanalyseConfig(fraction=0.01).windows_per_batch(32) == 1  # on means at least one window
    assert ReanalyseConfig().windows_per_batch(32) == 0
    with pytest.raises(ConfigError, match="reanalyse.fraction"):
        ReanalyseConfig(fraction=1.5)
    with pytest.raises(ConfigError, match="reanalyse.value_source"):
        ReanalyseConfig(fraction=0.5, value_source="oracle")
    assert _config(0.5).layout().tail_obs and not _config(0.5, tail_observations=False).layout().tail_obs
    assert not _config(0.0).layout().tail_obs


def test_segment_builder_stores_tail_observations():
    cfg = _config(0.5)
    layout = cfg.layout()
    builder = SegmentBuilder(layout, 0, 0)
    builder.start_episode(1)
    out = []
    for i in range(layout.total):
        obs = {name: np.full(shape, i, dtype) for name, shape, dtype in layout.obs_shapes}
        fields = {"action": 0, "reward": 0.0, "policy": np.full(16, 1 / 16), "root_value": 0.0,
                  "true_map": np.zeros((2, 32, 32)), "true_pose": np.zeros(3)}
        out += builder.add(StepRecord(obs, fields, False, 0))
    seg = out[0]
    # every observation field (whatever the sensing mode): the segment's own steps, then the tail's
    floats = [name for name, _, dtype in layout.obs_shapes if np.dtype(dtype).kind == "f"]
    assert floats
    for name in floats:
        np.testing.assert_array_equal(seg[f"obs/{name}"].reshape(8, -1)[:, 0], np.arange(8))
        np.testing.assert_array_equal(seg[f"tail_obs/{name}"].reshape(8, -1)[:, 0], np.arange(8, 16))


def test_a_reanalyse_timeout_keeps_the_sampled_part_for_the_retry():
    cfg = _config(0.5, batch_size=8)
    _, _, _, weights = tiny_setup()
    source, pool = _source(cfg, versions=[0, 1, 2], learner=_Learner(weights, 3))
    real_get, calls = pool.get, []

    def flaky():
        calls.append(1)
        if len(calls) == 1:
            raise TimeoutError("rate limiter")
        return real_get()

    pool.get = flaky
    kept = []
    real_prefetch = source.prefetcher.get
    source.prefetcher.get = lambda learner_step=None: kept.append(real_prefetch(learner_step=learner_step)) or kept[-1]
    with pytest.raises(TimeoutError):
        source.sample_batch()
    _, keys = source.sample_batch()
    assert len(kept) == 1  # the retry did not sample the main part again
    np.testing.assert_array_equal(keys[:4], kept[0].keys)
