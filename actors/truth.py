"""Ground-truth fields recorded with segment steps: training targets only, never an agent input.

The rollout worker calls ``truth(env, info)`` after each reset (info None) and each step; the result
belongs to the segment step whose observation is the env's current one (shared/types.py: ``true_map[i]``
and ``true_pose[i]`` are taken at the time of ``obs[i]``)::

    truth = muzero_truth(map_size=32)
    fields = truth(env, info)       # {"true_map": uint8 [2, M, M], "true_pose": float32 [3]}
    truth = muzero_truth(32, GoalGainConfig(enabled=True))   # + "aux/goal_gain": float32 [G*G]
    truth = muzero_truth(32, spec=ObservationSpec.from_config(model_cfg))   # + "aux/frame_true_pose", ...
    truth = muzero_truth(32, branches=BranchValueConfig(goals=4), discount=0.99)   # + "aux/branch_*" (branch_value.py)

With a registering spec (scan/rgb SLAMuZero) it adds the mapper's core-only targets
(shared.networks.observation.frame_targets): each observed frame's true pose after the true pose at the
previous decision, which the probe remembers per env from its previous call.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def muzero_truth(
    map_size: int, goal_gain: Any = None, spec: Any = None, branches: Any = None, discount: float = 0.99,
    seed: int | None = None,
) -> Callable[[Any, dict | None], dict[str, np.ndarray]]:
    """SLAMuZero/MuZero targets: the true map of what has been seen, at network resolution, and the true pose;
    with ``goal_gain`` (an enabled shared.world.goal_gain.GoalGainConfig) also ``aux/goal_gain`` [G*G], the
    per-goal gain proxy of shared/world/goal_gain.py (a core-only field of the segment layout); with a
    registering ``spec`` each frame's true pose (``aux/frame_true_pose``, and rgb's ``aux/frame_patch``); with
    enabled ``branches`` (actors.branch_value.BranchValueConfig) the counterfactual branches of a sampled fraction
    of decisions (``aux/branch_*``, future gains discounted by ``discount``; ``seed`` seeds the sampling)."""
    gains = None
    if goal_gain is not None and goal_gain.enabled:
        from shared.world.goal_gain import goal_gains

        def gains(env: Any) -> np.ndarray:
            return goal_gains(env, goal_gain)

    branch_rng = np.random.default_rng(seed)
    last_pose: dict[int, np.ndarray] = {}  # per env: the true pose at its previous call (its previous decision)

    def truth(env: Any, info: dict | None) -> dict[str, np.ndarray]:
        world = env.world
        pose = np.asarray(world.true_pose, np.float32).copy()
        out = {"true_map": np.asarray(world.true_map(map_size), np.uint8), "true_pose": pose}
        if gains is not None:
            out["aux/goal_gain"] = gains(env)
        if branches is not None and branches.enabled:
            from .branch_value import branch_fields

            out.update(branch_fields(env, branches, discount, branch_rng))
        if spec is not None and spec.registers:
            from shared.networks.observation import frame_targets

            frames = None if info is None else (info.get("truth") or {}).get("frames")
            prev = pose if info is None else last_pose.get(id(env), pose)
            out.update(frame_targets(frames, prev, spec, None if info is None else info.get("frames")))
        last_pose[id(env)] = pose
        return out

    return truth
