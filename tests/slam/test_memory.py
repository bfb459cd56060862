"""The replay's memory is stated at start and a replay that cannot fit the machine is refused by name."""

import pytest

from deploy.config import load_train_config
from replay.config import ReplayConfig
from shared.config import ConfigError
from shared.memory import check_replay_memory, segment_bytes
from shared.segment import encode_segment, segment_nbytes
from shared.types import SegmentLayout
from tests.system.conftest import REPO

GB = 10**9


def test_segment_bytes_is_what_a_segment_weighs():
    import numpy as np

    layout = SegmentLayout(length=4, tail=3, num_actions=16, map_size=8,
                           obs_shapes=(("patch", (5, 6, 7), "uint8"), ("prev_map", (2, 8, 8), "float16")),
                           core_shapes=(("aux/frame_true_pose", (6, 3), "float32"),))
    seg = {k: np.zeros(s, d) for k, (s, d) in layout.array_specs().items()}
    assert segment_bytes(layout) == segment_nbytes(seg)
    assert abs(len(encode_segment(seg)) - segment_bytes(layout)) < 0.2 * segment_bytes(layout) + 4096


def test_the_paper_preset_fits_a_128_gb_machine_and_its_old_capacity_is_refused_by_name():
    cfg = load_train_config(REPO / "configs" / "paper.yaml")
    line = check_replay_memory(cfg.layout(), cfg.replay, ram_bytes=128 * GB)
    assert line.startswith("replay memory: 4,500 segments x 13.2 MB")
    old = load_train_config(REPO / "configs" / "paper.yaml", ["replay.capacity=100000"])
    with pytest.raises(ConfigError, match=r"replay\.capacity: 100,000 segments of 13\.2 MB need 1\.3 TB.*obs/rgb"):
        check_replay_memory(old.layout(), old.replay, ram_bytes=128 * GB)


def test_local_fits_here_and_redis_without_the_cache_is_not_counted():
    cfg = load_train_config(REPO / "configs" / "local.yaml")
    assert "4,000 segments" in check_replay_memory(cfg.layout(), cfg.replay, ram_bytes=24 * GB)
    huge = ReplayConfig(capacity=10**7, backend="redis", redis_cache_blobs=False)
    assert "in Redis" in check_replay_memory(cfg.layout(), huge, ram_bytes=GB)
    with pytest.raises(ConfigError, match="replay.capacity"):
        check_replay_memory(cfg.layout(), ReplayConfig(capacity=10**7, backend="redis"), ram_bytes=GB)
