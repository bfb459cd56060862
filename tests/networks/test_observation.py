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
from shared.networks.observation import features_to_pose, frame_targets, pose_features, sample_frame_indices
from shared.types import SegmentLayout
from shared.world.maps import FREE, OBSTACLE, UNKNOWN


def spec_for(mode="scan", kind="slamuzero", **kw):
    obs = dict(mode=mode, frames=4, rgb_size=32, map_size=16, patch_rows=6, patch_cols=8, patch_resolution_m=0.25)
    obs.update(kw)
    return ObservationSpec.from_config(ModelConfig(kind=kind, observation=ObservationConfig(**obs), hidden_size=4))


def env_obs(size=48, h=40, w=56):
    rng = np.random.default_rng(0)
    return {
        "agent_map": rng.integers(0, 2, (2, size, size)).astype(np.uint8),
        "pose": np.array([12.0, 11.0, 0.3], np.float32),
        "rgb": rng.integers(0, 255, (h, w, 3)).astype(np.uint8),
        "scan_patch": rng.integers(0, 3, (6, 8)).astype(np.uint8),
    }


def interval(n):
    """n frames: frame i's patch is filled with code i % 3, its rgb with value i, its odometry x with i."""
    return {
        "scan_patch": np.stack([np.full((6, 8), i % 3, np.uint8) for i in range(n)]),
        "rgb": np.stack([np.full((40, 56, 3), i, np.uint8) for i in range(n)]),
        "odometry": np.stack([np.array([i, 2 * i, 0.1 * i], np.float32) for i in range(n)]),
        "action": np.array([i % 3 for i in range(n)], np.int8),
        "collision": np.array([i % 6 == 0 for i in range(n)]),
    }


CARRY = {"map": np.full((2, 16, 16), 0.25, np.float32), "pose": np.array([1.0, 2.0, 0.5]),
         "odom": np.array([1.1, 2.1, 0.4]), "ego": np.full((2, 6, 8), 0.75, np.float32)}


def check_fields(o, spec):
    shapes = {name: (shape, dtype) for name, shape, dtype in spec.obs_shapes()}
    assert set(o) == set(shapes)
    for name, arr in o.items():
        assert arr.shape == shapes[name][0] and arr.dtype == np.dtype(shapes[name][1]), name


def test_frame_indices_all_when_few_else_even_with_last_included():
    assert sample_frame_indices(25, 4).tolist() == [6, 12, 18, 24]
    assert sample_frame_indices(25, 13).tolist() == [1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 24]
    assert sample_frame_indices(8, 4).tolist() == [1, 3, 5, 7]
    assert sample_frame_indices(2, 4).tolist() == [0, 1]
    assert sample_frame_indices(1, 3).tolist() == [0]
    with pytest.raises(ValueError, match="no frames"):
        sample_frame_indices(0, 3)


def test_map_mode_fields_and_carry():
    spec = spec_for("map")
    o = build_observation(None, env_obs(), None, spec)
    check_fields(o, spec)
    assert set(o) == {"occ_map", "prev_map", "pose"} and not o["prev_map"].any()
    o = build_observation(None, env_obs(), CARRY, spec)
    assert np.allclose(o["prev_map"], 0.25)
    SegmentLayout(map_size=16, obs_shapes=spec.obs_shapes()).array_specs()  # a valid layout


def test_scan_mode_interval_padding_mask_and_carry():
    spec = spec_for("scan")
    o = build_observation(interval(3), env_obs(), CARRY, spec)
    check_fields(o, spec)
    assert o["frame_mask"].tolist() == [1, 1, 1, 0]
    assert [int(o["patch"][i, 0, 0]) for i in range(3)] == [0, 1, 2] and (o["patch"][3] == UNKNOWN).all()
    assert np.allclose(o["frame_odom"][:, 0], [0, 1, 2, 2])  # padding repeats the last pose: zero motion
    assert np.allclose(o["prev_pose"], CARRY["pose"]) and np.allclose(o["prev_odom"], CARRY["odom"])
    assert np.allclose(o["prev_map"], 0.25) and np.allclose(o["prev_ego"], 0.75)
    # a longer interval is sampled evenly, last frame included
    o = build_observation(interval(10), env_obs(), CARRY, spec)
    assert o["frame_mask"].all() and np.allclose(o["frame_odom"][:, 0], sample_frame_indices(10, 4))
    SegmentLayout(map_size=16, obs_shapes=spec.obs_shapes(), core_shapes=spec.core_shapes()).array_specs()


def test_frame_moves_count_the_commands_since_the_previous_observed_frame():
    spec = spec_for("scan")
    o = build_observation(interval(3), env_obs(), CARRY, spec)  # actions 0, 1, 2: one each
    assert o["frame_moves"][:3].tolist() == [[1, 0, 0], [0, 1, 0], [0, 0, 1]] and not o["frame_moves"][3].any()
    o = build_observation(interval(10), env_obs(), CARRY, spec)  # frames 2, 4, 7, 9 of actions i % 3
    assert o["frame_moves"].tolist() == [[1, 1, 1], [1, 1, 0], [1, 1, 1], [1, 0, 1]]
    assert o["frame_moves"].sum() == 10  # every move counted once
    assert not build_observation(None, env_obs(), None, spec)["frame_moves"].any()  # the reset frame


def test_frame_bumps_count_the_blocked_steps_since_the_previous_observed_frame():
    spec = spec_for("scan")
    o = build_observation(interval(10), env_obs(), CARRY, spec)  # bumps at steps 0 and 6; frames 2, 4, 7, 9
    assert o["frame_bumps"].tolist() == [1, 0, 1, 0]
    assert not build_observation(None, env_obs(), None, spec)["frame_bumps"].any()  # the reset frame
    frames = interval(3)
    del frames["collision"]
    with pytest.raises(KeyError, match="collision"):
        build_observation(frames, env_obs(), CARRY, spec)


def test_scan_mode_episode_start_reads_the_reset_frame_and_starts_the_belief_at_the_odometry():
    spec = spec_for("scan")
    e = env_obs()
    o = build_observation(None, e, None, spec)
    assert o["frame_mask"].tolist() == [1, 0, 0, 0] and np.array_equal(o["patch"][0], e["scan_patch"])
    assert np.allclose(o["prev_pose"], e["pose"]) and np.allclose(o["prev_odom"], e["pose"])
    assert not o["prev_map"].any() and not o["prev_ego"].any()


def test_muzero_gets_the_same_sensing_and_nothing_it_did_not_build():
    spec = spec_for("scan", kind="muzero")
    o = build_observation(interval(3), env_obs(), None, spec)
    # no map (it has none), no classical map
    assert set(o) == {"patch", "frame_odom", "frame_mask", "frame_moves", "frame_bumps"}
    assert spec.core_shapes() == ()


def test_rgb_mode_samples_interval_frames_and_poses():
    spec = spec_for("rgb")
    o = build_observation(interval(10), env_obs(), CARRY, spec)
    check_fields(o, spec)
    assert o["rgb"].shape == (4, 3, 32, 32) and o["rgb"].dtype == np.uint8
    idx = sample_frame_indices(10, 4)
    assert o["rgb"][:, 0, 0, 0].tolist() == idx.tolist()  # frame i is filled with value i
    assert np.allclose(o["frame_odom"][:, 0], idx)
    o0 = build_observation(None, env_obs(), None, spec)  # at reset: the current frame alone
    assert o0["frame_mask"].tolist() == [1, 0, 0, 0] and np.allclose(o0["frame_odom"][0], env_obs()["pose"])


def test_frame_targets_pick_the_observed_frames_with_the_previous_true_pose_first():
    spec = spec_for("rgb")
    frames = interval(10)
    truth = {"true_pose": frames["odometry"] + np.float32([100, 0, 0])}
    prev = np.array([7.0, 8.0, 0.2])
    aux = frame_targets(truth, prev, spec, frames)
    assert set(aux) == {"aux/frame_true_pose", "aux/frame_patch"} == {n for n, _, _ in spec.core_shapes()}
    poses = aux["aux/frame_true_pose"]
    assert poses.shape == (5, 3) and np.allclose(poses[0], prev)
    assert np.allclose(poses[1:, 0] - 100, sample_frame_indices(10, 4))  # the frames build_observation picks
    assert [int(p[0, 0]) for p in aux["aux/frame_patch"]] == [i % 3 for i in sample_frame_indices(10, 4)]
    short = frame_targets({"true_pose": truth["true_pose"][:2]}, prev, spec_for("scan"))
    assert np.allclose(short["aux/frame_true_pose"][:, 0], [7, 100, 101, 101, 101])  # padding repeats
    start = frame_targets(None, prev, spec_for("scan"))
    assert np.allclose(start["aux/frame_true_pose"], prev)
    assert frame_targets(truth, prev, spec_for("map")) == {}


def test_resize_map_keeps_thin_walls_and_majority_explored():
    m = np.zeros((2, 64, 64), np.uint8)
    m[0, 10, :] = 1  # a one-cell wall
    m[1, :32, :] = 1  # top half explored
    m[1, 32, :8] = 1  # a sliver below: less than half of a coarse cell
    small = resize_map(m, 16)
    assert small[0, 2].all() and small[0].sum() == 16
    assert small[1, :8].all() and not small[1, 8:].any()


def test_collate_shapes_ranges_and_missing_field():
    spec = spec_for("rgb")
    obs = [build_observation(interval(i + 1), env_obs(), CARRY, spec) for i in range(3)]
    t = collate(obs, spec)
    assert t["rgb"].shape == (3, 4, 3, 32, 32) and float(t["rgb"].max()) <= 1.0
    assert t["frame_odom"].shape == (3, 4, 3) and t["frame_pose4"].shape == (3, 4, 4)
    assert t["frame_mask"].dtype == torch.bool and t["frame_mask"].sum(1).tolist() == [1, 2, 3]
    stacked = collate({k: np.stack([o[k] for o in obs]) for k in obs[0]}, spec)
    assert all(torch.equal(stacked[k], t[k]) for k in t)
    del obs[0]["rgb"]
    with pytest.raises(KeyError, match="rgb"):
        collate(obs, spec)


def test_collate_decodes_patch_codes_into_obstacle_and_explored():
    spec = spec_for("scan")
    o = build_observation(None, dict(env_obs(), scan_patch=np.array([[FREE, UNKNOWN, OBSTACLE] + [1] * 5] * 6,
                                                                     np.uint8)), None, spec)
    p = collate([o], spec)["patch"][0, 0]  # [2, R, C]
    assert p[:, 0, :3].tolist() == [[0, 0, 1], [1, 0, 1]]


def test_pose_features_round_trip():
    pose = torch.tensor([[3.0, 20.0, 2.5], [0.0, 1.0, -3.0]])
    assert torch.allclose(features_to_pose(pose_features(pose, 24.0), 24.0), pose, atol=1e-5)


def test_bad_inputs_are_named():
    spec = spec_for("map")
    with pytest.raises(ValueError, match="prev_map"):
        build_observation(None, env_obs(), {"map": np.zeros((2, 8, 8))}, spec)
    with pytest.raises(KeyError, match="agent_map"):
        build_observation(None, {"pose": np.zeros(3)}, None, spec)
    scan = spec_for("scan")
    with pytest.raises(KeyError, match="scan_patch"):
        build_observation(None, {"pose": np.zeros(3)}, None, scan)
    with pytest.raises(ValueError, match="patch_"):
        build_observation(None, dict(env_obs(), scan_patch=np.zeros((5, 5), np.uint8)), None, scan)
    with pytest.raises(ValueError, match="ego"):
        build_observation(interval(2), env_obs(), dict(CARRY, ego=np.zeros((2, 3, 3))), scan)
