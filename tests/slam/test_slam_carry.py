"""The agent's carry: what the next observation needs, the fine planning map, the pose correction."""

import math

import numpy as np
import pytest

from actors.slam_carry import apply_correction, env_rows, next_carry, planning_size, pose_correction, step_kwargs
from shared.config import from_dict
from shared.networks import ModelConfig, ObservationSpec, build_model, build_observation, root_inference
from shared.networks.geometry import np_compose, np_relative


def test_pose_correction_maps_the_odometry_onto_the_belief_and_moves_with_it():
    rng = np.random.default_rng(0)
    for _ in range(20):
        odom = np.array([rng.uniform(0, 24), rng.uniform(0, 24), rng.uniform(-3, 3)])
        belief = odom + np.array([rng.normal(0, 0.5), rng.normal(0, 0.5), rng.normal(0, 0.3)])
        c = pose_correction({"pose": belief, "odom": odom})
        got = apply_correction(c, odom)
        assert np.allclose(got[:2], belief[:2], atol=1e-9)
        assert abs(math.remainder(got[2] - belief[2], 2 * math.pi)) < 1e-9
        # a motion measured by the odometry after the decision moves the belief by the same motion
        motion = np.array([0.25, 0.01, math.radians(10)])
        later = apply_correction(c, np_compose(odom, motion))
        assert np.allclose(np_relative(belief, later), motion, atol=1e-9)
    assert pose_correction({"pose": [1.0, 2.0, 0.3], "odom": [1.0, 2.0, 0.3]}) == pytest.approx((0.0, 0.0, 0.0))


def test_next_carry_holds_what_the_next_decision_needs():
    cfg = from_dict(ModelConfig, {"observation": {"mode": "scan", "map_size": 32, "frames": 13}})
    model = build_model(cfg).eval()
    spec = ObservationSpec.from_config(cfg)
    rng = np.random.default_rng(1)
    odom = (np.array([12.0, 12.0, 0.2]) + np.cumsum(rng.normal(0, 0.1, (7, 3)), 0)).astype(np.float32)
    frames = {"odometry": odom, "scan_patch": rng.integers(0, 3, (7, 18, 24)).astype(np.uint8),
              "action": rng.integers(0, 3, 7).astype(np.int8),
              "collision": np.zeros(7, bool)}
    o = build_observation(frames, {"pose": odom[-1], "scan_patch": frames["scan_patch"][-1]}, None, spec)
    root = root_inference(model, [o])
    carry = next_carry(o, env_rows(root, 0), spec, None)
    size = planning_size(spec, spec.planning_resolution_m)
    assert size == 240 and carry["planning_map"].shape == (2, 240, 240) and carry["planning_map"].any()
    assert np.allclose(carry["odom"], odom[-1]) and np.allclose(carry["pose"], root.pose[0])
    assert np.array_equal(carry["ego"], root.frame_ego[0, 6]) and carry["map"].shape == (2, 32, 32)
    again = next_carry(o, env_rows(root, 0), spec, carry)  # the fine map keeps what it had (max-fusion)
    assert (again["planning_map"] >= carry["planning_map"]).all()
    kw = step_kwargs(carry)
    assert kw["planning_map"] is carry["planning_map"] and len(kw["pose_correction"]) == 3
    assert step_kwargs(carry, use_slam_map=False) == {} and step_kwargs(None) == {}
    # map mode carries the decoded map alone and plans on it
    mcfg = from_dict(ModelConfig, {"observation": {"mode": "map", "map_size": 32}})
    mspec = ObservationSpec.from_config(mcfg)
    mo = build_observation(None, {"pose": odom[-1], "agent_map": np.zeros((2, 480, 480), np.uint8)}, None, mspec)
    mc = next_carry(mo, env_rows(root_inference(build_model(mcfg).eval(), [mo]), 0), mspec, None)
    assert set(mc) == {"map"} and set(step_kwargs(mc)) == {"planning_map"}
    with pytest.raises(ValueError, match="planning_map"):
        next_carry(o, env_rows(root, 0), spec, dict(carry, planning_map=np.zeros((2, 8, 8))))
