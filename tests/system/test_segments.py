import numpy as np
import pytest

from actors.segments import SegmentBuilder, StepRecord
from shared.types import SegmentLayout

LAYOUT = SegmentLayout(length=4, tail=3, num_actions=5, map_size=8, obs_shapes=(("pose", (3,), "float32"),))


def _rec(i: int, end: bool = False, version: int = 0) -> StepRecord:
    true_map = np.zeros((2, 8, 8), np.uint8)
    true_map[1, 0, i % 8] = 1
    return StepRecord(
        {"pose": np.full(3, i, np.float32)},
        i % 5,
        float(i),
        np.eye(5, dtype=np.float32)[i % 5],
        10.0 + i,
        true_map,
        np.full(3, i, np.float32),
        end,
        version,
    )


def _check_layout(seg):
    for name, (shape, dtype) in LAYOUT.array_specs().items():
        assert seg[name].shape == shape and seg[name].dtype == dtype, name


def test_cores_are_disjoint_and_tails_carry_targets():
    b = SegmentBuilder(LAYOUT, worker_id=2, env_id=1)
    b.start_episode(77)
    out = []
    for i in range(10):
        out += b.add(_rec(i, end=(i == 9), version=i // 5))
    assert len(out) == 1  # first full core+tail after 7 decisions
    out += b.end_episode()
    assert len(out) == 3
    for s in out:
        _check_layout(s)
    starts = [s["start_decision"] for s in out]
    assert starts == [0, 4, 8]
    assert [s["episode_start"] for s in out] == [True, False, False]
    assert [s["weight_version"] for s in out] == [0, 0, 1]  # oldest version of the core
    assert all(s["episode_id"] == 77 and s["worker_id"] == 2 and s["env_id"] == 1 for s in out)
    s0, s1, s2 = out
    # core steps are the observations; tail holds the following decisions' targets
    assert s0["obs/pose"][:, 0].tolist() == [0, 1, 2, 3]
    assert s0["reward"].tolist() == [0, 1, 2, 3, 4, 5, 6]
    assert s1["reward"].tolist() == [4, 5, 6, 7, 8, 9, 0]
    assert s1["valid"].tolist() == [True] * 6 + [False]
    assert s1["episode_end"].tolist() == [False] * 5 + [True, False]
    assert s2["valid"].tolist() == [True, True] + [False] * 5
    assert s2["obs/pose"][:, 0].tolist() == [8, 9, 0, 0]
    # padded steps keep policies valid distributions; true maps follow the step
    assert np.allclose(s2["policy"].sum(1), 1.0)
    assert s1["true_map"][2, 1, 0, 6] == 1 and s1["root_value"][0] == 14.0


def test_new_episode_discards_unfinished_buffer_and_unknown_fields_rejected():
    b = SegmentBuilder(LAYOUT, 0, 0)
    b.start_episode(1)
    b.add(_rec(0))
    b.start_episode(2)
    assert b.end_episode() == []
    bad = _rec(0, end=True)
    bad.obs["rgb"] = np.zeros(3)
    b.add(bad)
    with pytest.raises(ValueError, match="obs/rgb"):
        b.end_episode()
