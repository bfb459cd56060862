"""Segments and a tiny fixed model for the Reanalyse tests (no world, no Ray)."""

from __future__ import annotations

import numpy as np
import torch

from learner.config import load_preset
from shared.networks import ObservationSpec
from shared.networks.model import build_model
from shared.types import SegmentLayout


def tiny_setup(tail_obs: bool = True, length: int = 8, tail: int = 8):
    """(model_cfg, learner_cfg, layout, numpy weights of a fixed random model)."""
    model_cfg, learner_cfg = load_preset("tiny")
    layout = SegmentLayout(length=length, tail=tail, num_actions=model_cfg.num_actions,
                           map_size=model_cfg.observation.map_size,
                           obs_shapes=ObservationSpec.from_config(model_cfg).obs_shapes(), tail_obs=tail_obs,
                           core_shapes=ObservationSpec.from_config(model_cfg).core_shapes())
    torch.manual_seed(3)
    weights = {k: v.detach().numpy().copy() for k, v in build_model(model_cfg).state_dict().items()}
    return model_cfg, learner_cfg, layout, weights


def segment(layout: SegmentLayout, rng: np.random.Generator, end_at: int | None = None,
            valid_until: int | None = None, version: int = 0) -> dict:
    """Random observations and targets; ``end_at``: the episode ends after that step; ``valid_until``: the data
    stops there; ``version``: the acting weight version (segment metadata)."""
    seg: dict = {}
    for name, (shape, dtype) in layout.array_specs().items():
        if dtype == np.uint8:
            seg[name] = rng.integers(0, 2, size=shape).astype(np.uint8)
        elif dtype == np.bool_:
            seg[name] = np.zeros(shape, bool)
        else:
            seg[name] = rng.random(shape).astype(dtype)
    n = layout.total
    seg["action"] = rng.integers(0, layout.num_actions, n).astype(np.int32)
    seg["reward"] = (0.05 * rng.random(n)).astype(np.float32)
    seg["root_value"] = (0.5 * rng.random(n)).astype(np.float32)
    p = rng.random((n, layout.num_actions)) ** 4
    seg["policy"] = (p / p.sum(1, keepdims=True)).astype(np.float32)
    seg["valid"][:] = True
    if end_at is not None:
        seg["episode_end"][end_at] = True
        seg["valid"][end_at + 1:] = False
    if valid_until is not None:
        seg["valid"][valid_until:] = False
    for name in [k for k in seg if k.startswith(("obs/", "tail_obs/"))]:
        first = layout.length if name.startswith("obs/") else 0
        idx = np.arange(len(seg[name])) + (0 if first else layout.length)
        seg[name][~seg["valid"][idx]] = 0  # no observation where the step does not exist
    seg.update(episode_start=False, weight_version=version, worker_id=0, env_id=0, episode_id=1, start_decision=0)
    return seg


def observation_at(seg: dict, layout: SegmentLayout, j: int) -> dict | None:
    """The stored observation of segment step j (core obs/*, tail tail_obs/*), None if none is stored."""
    if not seg["valid"][j]:
        return None
    if j < layout.length:
        return {k[4:]: v[j] for k, v in seg.items() if k.startswith("obs/")}
    if layout.tail_obs:
        return {k[9:]: v[j - layout.length] for k, v in seg.items() if k.startswith("tail_obs/")}
    return None
