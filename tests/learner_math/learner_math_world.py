"""Real exploration-world data for the learning tests: goal mode with random goals, cut into segments.

Policy targets are the one-hot of the random goal (there is no search here) and root values the
discounted return-to-go, so that every target in the window is a real, learnable function of the data.
play_episode is the classical-map (map mode, debugging) study: prev_map is the true map of the previous
decision (a stand-in for a well-trained SLAM estimate). The scan-mode data is in learner_math_slam.py.
"""

from __future__ import annotations

import numpy as np

from shared.config import from_dict
from shared.networks import ModelConfig, ObservationSpec, build_observation
from shared.types import SegmentLayout

# 240 cells x 0.1 m: the default 24 m extent at half the cost; no local map or scan observation needed.
WORLD = {"map": {"size": 240, "resolution": 0.1}, "local_map": {"enabled": False}, "sensor": {"enabled": False},
         "noise": {"actuation": False, "odometry": False}}  # the decoder study of map mode was measured without noise


def play_episode(model_cfg: ModelConfig, seed: int, decisions: int, split: str = "train") -> dict[str, np.ndarray]:
    """One episode of ``decisions`` random goals; arrays over decisions (obs/* included)."""
    from shared.world.config import WorldConfig
    from shared.world.goal import GoalConfig, GoalEnv
    from shared.world.sources import open_plans
    from shared.world.world import ExploreWorld

    spec = ObservationSpec.from_config(model_cfg)
    m = spec.map_size
    world = ExploreWorld(from_dict(WorldConfig, WORLD), open_plans(f"procedural:{split}"), seed=seed)
    env = GoalEnv(world, GoalConfig(grid=model_cfg.action_grid))
    rng = np.random.default_rng(seed)
    obs, frames, prev = env.reset(seed=seed), None, None
    rows: dict[str, list[np.ndarray]] = {}
    for _ in range(decisions):
        o = build_observation(frames, obs, None if prev is None else {"map": prev}, spec)
        true_map = world.true_map(m)
        step = {f"obs/{k}": v for k, v in o.items()}
        step["true_map"] = true_map
        step["true_pose"] = np.asarray(world.true_pose, np.float32)
        goal = int(rng.integers(env.num_actions))
        obs, reward, term, trunc, info = env.step(goal)
        frames, prev = info["frames"], true_map.astype(np.float32)
        step["action"] = np.int32(goal)
        step["reward"] = np.float32(reward)
        step["episode_end"] = np.bool_(term or trunc)
        for k, v in step.items():
            rows.setdefault(k, []).append(np.asarray(v))
        if term or trunc:
            break
    ep = {k: np.stack(v) for k, v in rows.items()}
    ep["episode_end"][-1] = True  # we stop here: no bootstrap beyond the last decision
    n = len(ep["action"])
    ep["policy"] = np.eye(model_cfg.num_actions, dtype=np.float32)[ep["action"]]
    ret, g = np.zeros(n, np.float32), 0.0
    for i in reversed(range(n)):
        g = ep["reward"][i] + 0.99 * g
        ret[i] = g
    ep["root_value"] = ret
    ep["valid"] = np.ones(n, bool)
    return ep


def cut_segments(ep: dict[str, np.ndarray], layout: SegmentLayout) -> list[dict[str, np.ndarray]]:
    """Segments of ``layout.length`` core steps plus tail, padded (valid False) past the episode."""
    n = len(ep["action"])
    segs = []
    for start in range(0, n, layout.length):
        seg = {}
        for name, (shape, dtype) in layout.array_specs().items():
            arr = np.zeros(shape, dtype)
            src = ep[name][start : start + shape[0]]
            arr[: len(src)] = src
            seg[name] = arr
        seg["episode_start"] = np.bool_(start == 0)
        segs.append(seg)
    return segs


def layout_for(model_cfg: ModelConfig, length: int, tail: int) -> SegmentLayout:
    spec = ObservationSpec.from_config(model_cfg)
    return SegmentLayout(length, tail, model_cfg.num_actions, spec.map_size, spec.obs_shapes(),
                         core_shapes=spec.core_shapes())


def world_available() -> bool:
    try:
        import shared.world.goal  # noqa: F401
        import shared.world.world  # noqa: F401
    except ImportError:
        return False
    return True
