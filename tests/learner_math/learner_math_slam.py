"""Real scan-mode data for the learning tests: noisy goal mode with random goals, the network in the loop.

Each decision's observation is built as an agent builds it: the interval's frames, and the carry (map, belief,
odometry, last view) from the previous decision's root inference of ``model``; the targets are the world's true
map and pose and each frame's true pose (``frame_targets``). Policy targets are the random goal's one-hot and
root values the discounted return-to-go, as in learner_math_world.py.
"""

from __future__ import annotations

import numpy as np
import torch

from actors.slam_carry import env_rows, next_carry
from shared.config import from_dict
from shared.networks import ObservationSpec, build_observation, root_inference
from shared.networks.observation import frame_targets

WORLD = {"local_map": {"enabled": False}, "noise": {"actuation": True, "odometry": True}}


def play_scan_episode(model, seed: int, decisions: int, split: str = "train") -> dict[str, np.ndarray]:
    from shared.world.config import WorldConfig
    from shared.world.goal import GoalConfig, GoalEnv
    from shared.world.sources import open_plans
    from shared.world.world import ExploreWorld

    cfg = model.cfg
    spec = ObservationSpec.from_config(cfg)
    world = ExploreWorld(from_dict(WorldConfig, WORLD), open_plans(f"procedural:{split}"), seed=seed)
    env = GoalEnv(world, GoalConfig(grid=cfg.action_grid))
    rng = np.random.default_rng(seed)
    env_obs, frames, truth, carry = env.reset(seed=seed), None, None, None
    prev_true = world.true_pose.copy()
    rows: dict[str, list[np.ndarray]] = {}
    model.eval()
    for _ in range(decisions):
        o = build_observation(frames, env_obs, carry, spec)
        with torch.no_grad():
            carry = next_carry(o, env_rows(root_inference(model, [o]), 0), spec, carry)
        step = {f"obs/{k}": v for k, v in o.items()}
        step.update(frame_targets(truth, prev_true, spec))
        step["true_map"] = world.true_map(spec.map_size)
        step["true_pose"] = np.asarray(world.true_pose, np.float32)
        prev_true = world.true_pose.copy()
        goal = int(rng.integers(env.num_actions))
        env_obs, reward, term, trunc, info = env.step(goal, planning_map=carry["planning_map"])
        frames, truth = info["frames"], info["truth"]["frames"]
        step.update(action=np.int32(goal), reward=np.float32(reward), episode_end=np.bool_(term or trunc))
        for k, v in step.items():
            rows.setdefault(k, []).append(np.asarray(v))
        if term or trunc:
            break
    ep = {k: np.stack(v) for k, v in rows.items()}
    ep["episode_end"][-1] = True
    n = len(ep["action"])
    ep["policy"] = np.eye(cfg.num_actions, dtype=np.float32)[ep["action"]]
    ret, g = np.zeros(n, np.float32), 0.0
    for i in reversed(range(n)):
        g = ep["reward"][i] + 0.99 * g
        ret[i] = g
    ep["root_value"] = ret
    ep["valid"] = np.ones(n, bool)
    return ep
