"""Random but valid segments for the replay tests."""

from __future__ import annotations

import numpy as np

from shared.types import SegmentLayout

SMALL = SegmentLayout(
    length=4,
    tail=3,
    num_actions=9,
    map_size=8,
    obs_shapes=(("occ_map", (2, 8, 8), "uint8"), ("pose", (3,), "float32")),
)
BENCH = SegmentLayout(obs_shapes=(("rgb", (4, 3, 64, 64), "uint8"), ("pose", (3,), "float32")))


def make_segment(layout: SegmentLayout, seed: int, valid_core: int | None = None) -> dict:
    """A segment whose arrays are a function of ``seed`` (so a test can rebuild and compare it)."""
    rng = np.random.default_rng(seed)
    seg: dict = {}
    for name, (shape, dtype) in layout.array_specs().items():
        if dtype == np.bool_:
            seg[name] = np.zeros(shape, np.bool_)
        elif dtype.kind == "f":
            seg[name] = rng.standard_normal(shape).astype(dtype)
        else:
            seg[name] = rng.integers(0, 2, shape).astype(dtype)
    seg["action"] = rng.integers(0, layout.num_actions, layout.total).astype(np.int32)
    p = rng.random((layout.total, layout.num_actions)).astype(np.float32)
    seg["policy"] = p / p.sum(1, keepdims=True)
    n_valid = layout.total if valid_core is None else valid_core
    seg["valid"][:n_valid] = True
    seg.update(
        episode_start=bool(seed % 2),
        weight_version=seed,
        worker_id=seed % 3,
        env_id=seed % 5,
        episode_id=seed,
        start_decision=0,
    )
    return seg
