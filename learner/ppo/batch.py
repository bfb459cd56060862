"""PPOBatch: whole PPO segments (actors/ppo_agent.ppo_layout) stacked for one update.

    batch = collate_segments(segments)         # decoded segments: dicts of arrays + metadata
    trainer.train_step(batch)

Core steps are the first T of each segment; ``values`` and ``valid`` keep the tail step too (the bootstrap).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

_REQUIRED = ("obs/local_map", "action", "reward", "log_prob", "value", "bootstrap_value", "valid", "episode_end",
             "start/lstm_h", "start/lstm_c")


@dataclass
class PPOBatch:
    """B segments of T core steps (numpy). See actors/ppo_agent.ppo_layout for the per-step semantics."""

    local_map: np.ndarray  # [B, T, F, S, S] uint8
    actions: np.ndarray  # [B, T] int
    rewards: np.ndarray  # [B, T] float32, as the env gave them (the trainer scales)
    log_probs: np.ndarray  # [B, T] float32, behaviour policy
    values: np.ndarray  # [B, T + 1] float32, behaviour values; [:, T] is the tail's (bootstrap)
    ends: np.ndarray  # [B, T] bool: the episode ended after this step
    valid: np.ndarray  # [B, T + 1] bool
    lstm_h: np.ndarray  # [B, H] float32: the state before core step 0
    lstm_c: np.ndarray  # [B, H] float32
    weight_version: np.ndarray  # [B] int64: the weights that acted
    bootstraps: np.ndarray | None = None  # [B, T] float32: value after a time-limit end, 0 elsewhere
    stale_dropped: int = 0
    """Segments the source found too old for the learner and dropped while gathering this batch (not in it)."""
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def core_steps(self) -> int:
        return int(self.actions.shape[1])

    def select(self, idx: np.ndarray) -> PPOBatch:
        """The segments ``idx`` (a minibatch)."""
        return PPOBatch(
            self.local_map[idx], self.actions[idx], self.rewards[idx], self.log_probs[idx], self.values[idx],
            self.ends[idx], self.valid[idx], self.lstm_h[idx], self.lstm_c[idx], self.weight_version[idx],
            None if self.bootstraps is None else self.bootstraps[idx],
        )


def collate_segments(segments: Sequence[dict[str, Any]], stale_dropped: int = 0) -> PPOBatch:
    """Stacks decoded PPO segments; a missing field or a shape that differs names the segment and the field."""
    if not segments:
        raise ValueError("collate_segments: no segments")
    for i, seg in enumerate(segments):
        missing = [k for k in _REQUIRED if k not in seg]
        if missing:
            raise ValueError(f"collate_segments: segment {i} lacks field {missing[0]!r} (not a PPO segment?)")
    t = int(np.shape(segments[0]["obs/local_map"])[0])
    for i, seg in enumerate(segments):
        for k in _REQUIRED:
            if k.startswith("start/") or k.startswith("obs/"):
                continue
            if np.shape(seg[k])[0] < t + 1:
                raise ValueError(f"collate_segments: segment {i} field {k!r} has {np.shape(seg[k])[0]} steps, "
                                 f"expected at least {t + 1} (core {t} + a tail step)")

    def stack(key: str, sl: slice | None = None) -> np.ndarray:
        try:
            return np.stack([np.asarray(s[key]) if sl is None else np.asarray(s[key])[sl] for s in segments])
        except ValueError as exc:
            raise ValueError(f"collate_segments: field {key!r} differs in shape across segments: {exc}") from None

    core, boot = slice(0, t), slice(0, t + 1)
    return PPOBatch(
        local_map=stack("obs/local_map"),
        actions=stack("action", core).astype(np.int64),
        rewards=stack("reward", core).astype(np.float32),
        log_probs=stack("log_prob", core).astype(np.float32),
        values=stack("value", boot).astype(np.float32),
        ends=stack("episode_end", core).astype(bool),
        valid=stack("valid", boot).astype(bool),
        lstm_h=stack("start/lstm_h").astype(np.float32),
        lstm_c=stack("start/lstm_c").astype(np.float32),
        weight_version=np.array([int(s.get("weight_version", 0)) for s in segments], np.int64),
        bootstraps=stack("bootstrap_value", core).astype(np.float32),
        stale_dropped=int(stale_dropped),
    )
