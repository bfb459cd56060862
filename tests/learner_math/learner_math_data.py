"""Synthetic segments in the shared/types.py layout, for target and loss tests that need no world."""

from __future__ import annotations

import numpy as np

from shared.networks import ModelConfig, ObservationSpec
from shared.types import SegmentLayout


def layout_for(cfg: ModelConfig, length: int = 8, tail: int = 8) -> SegmentLayout:
    return SegmentLayout(
        length=length,
        tail=tail,
        num_actions=cfg.num_actions,
        map_size=cfg.observation.map_size,
        obs_shapes=ObservationSpec.from_config(cfg).obs_shapes(),
        core_shapes=ObservationSpec.from_config(cfg).core_shapes(),
    )


def synthetic_segment(
    layout: SegmentLayout,
    rng: np.random.Generator,
    end_at: int | None = None,
    valid_until: int | None = None,
) -> dict[str, np.ndarray]:
    """Random but learnable-shaped data; ``end_at``: episode_end index; ``valid_until``: first invalid index."""
    seg: dict[str, np.ndarray] = {}
    for name, (shape, dtype) in layout.array_specs().items():
        if dtype == np.uint8:
            seg[name] = rng.integers(0, 2, size=shape).astype(np.uint8)
        elif dtype == np.bool_:
            seg[name] = np.zeros(shape, bool)
        elif name == "action":
            seg[name] = rng.integers(0, layout.num_actions, size=shape).astype(np.int32)
        else:
            seg[name] = rng.random(shape).astype(dtype)
    n = layout.total
    seg["reward"] = (0.05 * rng.random(n)).astype(np.float32)
    seg["root_value"] = (0.5 * rng.random(n)).astype(np.float32)
    p = rng.random((n, layout.num_actions)) ** 4
    seg["policy"] = (p / p.sum(1, keepdims=True)).astype(np.float32)
    seg["true_pose"] = np.stack([rng.uniform(5, 20, n), rng.uniform(5, 20, n), rng.uniform(-3, 3, n)], 1).astype(
        np.float32
    )
    seg["valid"][:] = True
    if end_at is not None:
        seg["episode_end"][end_at] = True
        seg["valid"][end_at + 1 :] = False
    if valid_until is not None:
        seg["valid"][valid_until:] = False
    return seg
