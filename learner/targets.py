"""K-step training windows with MuZero targets, built from stored segments (shared/types.py layout).

    batch = make_windows(segments, starts, K=5, n=10, discount=0.99, weights=is_weights)
    metrics = trainer.train_step(batch)

Window step k = 0..K covers segment index j = t + k. Each step is one of:
  * real: the state exists (``valid[j]``) and no episode ended in [t, j-1];
  * absorbing: an episode ended at some index in [t, j-1]. As in MuZero, value and reward targets
    are 0 there and still trained (the model learns that nothing follows the end); the policy,
    map and pose targets are *masked* (the policy target is uniform but its mask is 0);
  * unknown: the data stops (``valid`` False, or j past the segment) without an episode end: every
    mask is 0.
Actions after a real state are the stored ones; elsewhere they are drawn uniformly at random, as
MuZero does for absorbing states.

Value target z at a real index j: the n-step return sum_{i<m} discount^i reward[j+i]
+ discount^m root_value[j+m], where m = n, or fewer steps when the data stops earlier (then it
bootstraps from the last stored state); an episode end at j+i < j+n ends the sum with no bootstrap.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

REQUIRED = ("action", "reward", "policy", "root_value", "true_map", "true_pose", "valid", "episode_end")


@dataclass
class Batch:
    """B windows of K steps (numpy). Targets have K+1 entries: step 0 is the window's first state."""

    obs: dict[str, np.ndarray]  # field -> [B, ...] observation at the first step
    actions: np.ndarray  # [B, K] int64
    target_value: np.ndarray  # [B, K+1] float32, z
    target_reward: np.ndarray  # [B, K+1] float32, u (entry 0 is unused and 0)
    target_policy: np.ndarray  # [B, K+1, A] float32, pi
    target_map: np.ndarray  # [B, K+1, 2, M, M] uint8, d
    target_pose: np.ndarray  # [B, K+1, 3] float32, e
    mask_value: np.ndarray  # [B, K+1] float32: real or absorbing
    mask_reward: np.ndarray  # [B, K+1] float32: entry k masks the transition k-1 -> k (entry 0 is 0)
    mask_policy: np.ndarray  # [B, K+1] float32: real
    mask_state: np.ndarray  # [B, K+1] float32: real (map and pose targets)
    weights: np.ndarray  # [B] float32 importance-sampling weights

    @property
    def size(self) -> int:
        return int(self.actions.shape[0])

    @property
    def unroll_steps(self) -> int:
        return int(self.actions.shape[1])


def _check_segment(seg: Mapping[str, np.ndarray], i: int) -> int:
    missing = [k for k in REQUIRED if k not in seg]
    if missing:
        raise KeyError(f"segment {i}: missing field(s) {missing}")
    if not any(k.startswith("obs/") for k in seg):
        raise KeyError(f"segment {i}: has no 'obs/<name>' fields")
    total = len(seg["valid"])
    for k in REQUIRED:
        if len(seg[k]) != total:
            raise ValueError(f"segment {i}: field {k!r} has {len(seg[k])} steps, 'valid' has {total}")
    return total


def value_target(
    reward: np.ndarray,
    root_value: np.ndarray,
    valid: np.ndarray,
    end: np.ndarray,
    j: int,
    n: int,
    discount: float,
) -> float:
    """The n-step bootstrapped return at real index j (see the module docstring)."""
    total = len(valid)
    z, g = 0.0, 1.0
    for i in range(n):
        idx = j + i
        z += g * float(reward[idx])
        if end[idx]:
            return z
        nxt = idx + 1
        if nxt >= total or not valid[nxt]:  # data stops: bootstrap from the last stored state instead
            return z - g * float(reward[idx]) + g * float(root_value[idx])
        g *= discount
    return z + g * float(root_value[j + n])


def make_windows(
    segments: Sequence[Mapping[str, np.ndarray]],
    starts: Sequence[int] | np.ndarray,
    K: int,
    n: int,
    discount: float,
    weights: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> Batch:
    """One window per (segments[b], starts[b]); starts are core indices of real (valid) steps."""
    if len(segments) != len(starts):
        raise ValueError(f"make_windows: {len(segments)} segments but {len(starts)} starts")
    if not len(segments):
        raise ValueError("make_windows: no windows requested")
    if K < 1 or n < 1:
        raise ValueError(f"make_windows: K and n must be >= 1, got K={K}, n={n}")
    rng = rng if rng is not None else np.random.default_rng(0)
    b_size = len(segments)
    first = segments[0]
    num_actions = first["policy"].shape[-1]
    map_shape = first["true_map"].shape[1:]
    out = Batch(
        obs={},
        actions=np.zeros((b_size, K), np.int64),
        target_value=np.zeros((b_size, K + 1), np.float32),
        target_reward=np.zeros((b_size, K + 1), np.float32),
        target_policy=np.full((b_size, K + 1, num_actions), 1.0 / num_actions, np.float32),
        target_map=np.zeros((b_size, K + 1, *map_shape), np.uint8),
        target_pose=np.zeros((b_size, K + 1, 3), np.float32),
        mask_value=np.zeros((b_size, K + 1), np.float32),
        mask_reward=np.zeros((b_size, K + 1), np.float32),
        mask_policy=np.zeros((b_size, K + 1), np.float32),
        mask_state=np.zeros((b_size, K + 1), np.float32),
        weights=np.ones(b_size, np.float32)
        if weights is None
        else np.asarray(weights, np.float32).reshape(b_size),
    )
    obs_names = sorted(k for k in first if k.startswith("obs/"))
    obs_rows: dict[str, list[np.ndarray]] = {k[4:]: [] for k in obs_names}
    for b, (seg, t) in enumerate(zip(segments, starts)):
        t = int(t)
        total = _check_segment(seg, b)
        core = len(seg[obs_names[0]])
        if not 0 <= t < core:
            raise ValueError(f"window {b}: start {t} is outside the segment's core [0, {core})")
        valid, end = np.asarray(seg["valid"], bool), np.asarray(seg["episode_end"], bool)
        if not valid[t]:
            raise ValueError(f"window {b}: start {t} is not a valid step")
        for name in obs_names:
            obs_rows[name[4:]].append(np.asarray(seg[name][t]))
        # state k: 0 real, 1 absorbing, 2 unknown
        state = 0
        for k in range(K + 1):
            j = t + k
            if k > 0:
                prev_j = j - 1
                if state == 0:
                    out.target_reward[b, k] = seg["reward"][prev_j]
                    out.mask_reward[b, k] = 1.0
                    if end[prev_j]:
                        state = 1
                    elif j >= total or not valid[j]:
                        state = 2
                elif state == 1:
                    out.mask_reward[b, k] = 1.0  # absorbing: reward target 0
            if state == 0:
                out.target_value[b, k] = value_target(
                    seg["reward"], seg["root_value"], valid, end, j, n, discount
                )
                out.target_policy[b, k] = seg["policy"][j]
                out.target_map[b, k] = seg["true_map"][j]
                out.target_pose[b, k] = seg["true_pose"][j]
                out.mask_value[b, k] = out.mask_policy[b, k] = out.mask_state[b, k] = 1.0
                if k < K:
                    out.actions[b, k] = seg["action"][j]
            else:
                out.mask_value[b, k] = 1.0 if state == 1 else 0.0
                if k < K:
                    out.actions[b, k] = rng.integers(num_actions)
    out.obs = {name: np.stack(rows) for name, rows in obs_rows.items()}
    return out
