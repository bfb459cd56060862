import numpy as np
import pytest
import torch

from shared.networks import (
    ModelConfig,
    ObservationConfig,
    ObservationSpec,
    build_observation,
    collate,
    resize_map,
)
from shared.networks.observation import features_to_pose, pose_features, sample_frame_indices
from shared.types import SegmentLayout


def rgb_spec(**kw):
    return ObservationSpec.from_config(
        ModelConfig(observation=ObservationConfig(mode="rgb", frames=4, rgb_size=32, map_size=16, **kw), hidden_size=4)
    )


def env_obs(size=48, h=40, w=56):
    rng = np.random.default_rng(0)
    return {
        "agent_map": rng.integers(0, 2, (2, size, size)).astype(np.uint8),
        "pose": np.array([12.0, 11.0, 0.3], np.float32),
        "rgb": rng.integers(0, 255, (h, w, 3)).astype(np.uint8),
    }


def test_frame_indices_even_with_last_included():
    assert sample_frame_indices(25, 4).tolist() == [6, 12, 18, 24]
    assert sample_frame_indices(8, 4).tolist() == [1, 3, 5, 7]
    assert sample_frame_indices(2, 4).tolist() == [0, 0, 1, 1]
    assert sample_frame_indices(1, 3).tolist() == [0, 0, 0]


def test_map_mode_fields_match_obs_shapes():
    spec = ObservationSpec.from_config(ModelConfig(observation=ObservationConfig(map_size=16), hidden_size=4))
    o = build_observation(None, env_obs(), None, spec)
    shapes = {name: (shape, dtype) for name, shape, dtype in spec.obs_shapes()}
    assert set(o) == set(shapes) == {"occ_map", "prev_map", "pose"}
    for name, arr in o.items():
        assert arr.shape == shapes[name][0] and arr.dtype == np.dtype(shapes[name][1]), name
    assert not o["prev_map"].any()  # episode start: nothing mapped yet
    SegmentLayout(map_size=16, obs_shapes=spec.obs_shapes()).array_specs()  # a valid layout


def test_rgb_mode_samples_interval_frames_and_poses():
    spec = rgb_spec(use_occ_map=True)
    n = 10
    frames = {
        "rgb": np.stack([np.full((40, 56, 3), i, np.uint8) for i in range(n)]),
        "odometry": np.stack([np.array([i, 2 * i, 0.1 * i], np.float32) for i in range(n)]),
    }
    prev = np.random.default_rng(1).random((2, 16, 16)).astype(np.float32)
    o = build_observation(frames, env_obs(), prev, spec)
    assert o["rgb"].shape == (4, 3, 32, 32) and o["rgb"].dtype == np.uint8
    idx = sample_frame_indices(n, 4)
    assert o["rgb"][:, 0, 0, 0].tolist() == idx.tolist()  # frame i is filled with value i
    assert np.allclose(o["rgb_pose"][:, 0], idx)
    assert np.allclose(o["prev_map"], prev, atol=1e-3)
    assert "occ_map" in o
    # at reset there are no interval frames: the current frame is repeated
    o0 = build_observation(None, env_obs(), None, spec)
    assert np.allclose(o0["rgb_pose"], env_obs()["pose"][None].repeat(4, 0))


def test_resize_map_keeps_thin_walls_and_majority_explored():
    m = np.zeros((2, 64, 64), np.uint8)
    m[0, 10, :] = 1  # a one-cell wall
    m[1, :32, :] = 1  # top half explored
    m[1, 32, :8] = 1  # a sliver below: less than half of a coarse cell
    small = resize_map(m, 16)
    assert small[0, 2].all() and small[0].sum() == 16
    assert small[1, :8].all() and not small[1, 8:].any()


def test_collate_shapes_ranges_and_missing_field():
    spec = rgb_spec()
    obs = [build_observation(None, env_obs(), None, spec) for _ in range(3)]
    t = collate(obs, spec)
    assert t["rgb"].shape == (3, 4, 3, 32, 32) and float(t["rgb"].max()) <= 1.0
    assert t["pose4"].shape == (3, 4) and t["rgb_pose4"].shape == (3, 4, 4)
    stacked = collate({k: np.stack([o[k] for o in obs]) for k in obs[0]}, spec)
    assert all(torch.equal(stacked[k], t[k]) for k in t)
    del obs[0]["rgb"]
    with pytest.raises(KeyError, match="rgb"):
        collate(obs, spec)


def test_pose_features_round_trip():
    pose = torch.tensor([[3.0, 20.0, 2.5], [0.0, 1.0, -3.0]])
    assert torch.allclose(features_to_pose(pose_features(pose, 24.0), 24.0), pose, atol=1e-5)


def test_bad_inputs_are_named():
    spec = ObservationSpec.from_config(ModelConfig(observation=ObservationConfig(map_size=16), hidden_size=4))
    with pytest.raises(ValueError, match="prev_map"):
        build_observation(None, env_obs(), np.zeros((2, 8, 8)), spec)
    with pytest.raises(KeyError, match="agent_map"):
        build_observation(None, {"pose": np.zeros(3)}, None, spec)
