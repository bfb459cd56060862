"""Nothing in the network's input path reads ground truth.

Two lockstep episodes on the same house and seeds: one world is normal; in the other every ground-truth
attribute (true pose, true map, explored mask, plan-frame pose) returns garbage, and the ``info["truth"]``
the agent would see is garbage or raises on any access. Observations, network outputs, the carried map and
belief, the planner's map and pose correction, and the goals must be identical. If any of them read the
truth, the garbage would show (or the poison would raise).
"""

from collections.abc import Mapping

import numpy as np
import pytest
import torch

from actors.slam_carry import env_rows, next_carry, step_kwargs
from shared.config import from_dict
from shared.networks import ModelConfig, ObservationSpec, build_model, build_observation, root_inference
from shared.world.world import ExploreWorld

from .helpers import goal_env


class GarbageTruthWorld(ExploreWorld):
    """The world with its ground truth replaced by random garbage (its physics keeps using the real state)."""

    _garbage = np.random.default_rng(123)

    @property
    def true_pose(self):
        return self._garbage.uniform(-50, 50, 3)

    @property
    def plan_pose(self):
        return self._garbage.uniform(-50, 50, 3)

    @property
    def explored(self):
        return self._garbage.random(self.plan.free.shape) < 0.5

    def true_map(self, size=None):
        s = size or self.grid.size
        return (self._garbage.random((2, s, s)) < 0.5).astype(np.uint8)


class Poison(Mapping):
    """Raises on any read: what an agent must never open."""

    def __getitem__(self, key):
        raise AssertionError(f"the input path read info['truth'][{key!r}]")

    def __iter__(self):
        raise AssertionError("the input path iterated over info['truth']")

    def __len__(self):
        raise AssertionError("the input path asked the size of info['truth']")


def agent_view(info, poison: bool):
    """What the rollout worker hands an agent: the info with the truth garbled or poisoned."""
    if info is None:
        return None
    out = dict(info)
    if poison:
        out["truth"] = Poison()
    else:
        rng = np.random.default_rng(7)
        frames = info["truth"]["frames"]
        out["truth"] = {"frames": {k: rng.random(np.shape(v)).astype(np.float32) for k, v in frames.items()}}
    return out


def agent_step(model, spec, frames_info, env_obs, carry):
    o = build_observation(None if frames_info is None else frames_info["frames"], env_obs, carry, spec)
    root = root_inference(model, [o])
    new = next_carry(o, env_rows(root, 0), spec, carry)
    return o, root, new, step_kwargs(new)


@pytest.mark.parametrize("manhattan", [False, True])
def test_observations_outputs_carry_and_actions_ignore_the_ground_truth(manhattan):
    cfg = from_dict(ModelConfig, {"observation": {"mode": "scan", "map_size": 32, "frames": 13},
                                  "mapper": {"manhattan": manhattan}})
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    for p in model.parameters():  # an arbitrary trained-looking net: corrections and refinements are non-zero
        p.data.add_(0.05 * torch.randn_like(p))
    prior = model.representation.pose_head.prior  # a fitted motion prior, as the learner leaves it
    prior.weight.copy_(0.05 * torch.randn_like(prior.weight))
    spec = ObservationSpec.from_config(cfg)
    walls = {"wall_compass": manhattan}
    clean = goal_env(5, noise=True, **walls)
    dirty = goal_env(5, noise=True, world_cls=GarbageTruthWorld, **walls)
    obs_c, obs_d = clean.reset(seed=5), dirty.reset(seed=5)
    info_c = info_d = None
    carry_c = carry_d = None
    rng = np.random.default_rng(0)
    checked = 0
    for decision in range(12):
        o_c, r_c, carry_c, kw_c = agent_step(model, spec, info_c, obs_c, carry_c)
        o_d, r_d, carry_d, kw_d = agent_step(model, spec, agent_view(info_d, poison=decision % 2 == 0), obs_d, carry_d)
        for k in o_c:
            assert np.array_equal(o_c[k], o_d[k]), (decision, k)
        for a, b in zip(r_c, r_d):
            if isinstance(a, np.ndarray):
                assert np.array_equal(a, b), decision
        assert all(np.array_equal(carry_c[k], carry_d[k]) for k in carry_c)
        assert kw_c["pose_correction"] == kw_d["pose_correction"]
        assert np.array_equal(kw_c["planning_map"], kw_d["planning_map"])
        goal = int(np.argmax(r_c.prior_logits[0] + rng.gumbel(size=64)))  # the same policy for both
        obs_c, _, _, _, info_c = clean.step(goal, planning_map=kw_c["planning_map"])
        obs_d, _, _, _, info_d = dirty.step(goal, planning_map=kw_d["planning_map"])
        checked += 1
    # the garbage was real: the dirty world's truth has nothing to do with the clean one's
    assert not np.allclose(clean.world.true_pose, dirty.world.true_pose)
    assert np.allclose(clean.world.odom_pose, dirty.world.odom_pose)
    assert checked == 12 and carry_c["planning_map"].any()
    assert ("frame_walls" in o_c) == manhattan
