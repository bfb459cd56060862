"""Checks a segment must pass before a shard stores it: IPC decoding, the shard's field spec, priorities.

    blob, prio, seg = prepare_segment(i, segment, priorities, cfg, layout, spec, length, base_priority)

Everything here runs before the shard changes any state, so a rejected batch leaves it untouched.
Errors are :class:`SegmentError` naming the field.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from shared.segment import SegmentError, decode_segment, encode_segment
from shared.types import SegmentLayout

from .config import ReplayConfig

Spec = dict[str, tuple[tuple[int, ...], np.dtype]]


def spec_of(seg: Mapping[str, Any]) -> Spec:
    """Field -> (shape, dtype) of a decoded segment."""
    return {k: (v.shape, v.dtype) for k, v in seg.items() if isinstance(v, np.ndarray)}


def check_spec(seg: Mapping[str, Any], expected: Spec | None) -> None:
    """Every segment in a shard has the first segment's fields, shapes and dtypes."""
    spec = spec_of(seg)
    if expected is None or spec == expected:
        return
    for name in sorted(set(spec) | set(expected)):
        if name not in spec:
            raise SegmentError(name, "missing (present in this shard's earlier segments)")
        if name not in expected:
            raise SegmentError(name, "not in this shard's earlier segments")
        if spec[name] != expected[name]:
            raise SegmentError(name, f"shape/dtype {spec[name]} != this shard's {expected[name]}")


def core_length(seg: Mapping[str, Any]) -> int:
    """Core steps of a segment without a layout: the leading axis of its observations."""
    obs = [v for k, v in seg.items() if k.startswith("obs/") and isinstance(v, np.ndarray)]
    if not obs:
        raise SegmentError("obs/*", "no observation field, so the core length is unknown")
    length = obs[0].shape[0]
    for arr in obs:
        if arr.shape[0] != length:
            raise SegmentError("obs/*", f"observation fields disagree on the core length ({arr.shape[0]} != {length})")
    return length


def prepare_segment(
    i: int,
    segment: bytes | Mapping[str, Any],
    priorities: Any,
    cfg: ReplayConfig,
    layout: SegmentLayout | None,
    spec: Spec | None,
    length: int,
    base_priority: float,
) -> tuple[bytes, np.ndarray, dict[str, Any]]:
    """Validates batch item ``i``; returns (blob, priorities with 0 on invalid steps, decoded views).

    ``length`` is the shard's core length (0 before its first segment); ``base_priority`` is used
    when ``priorities`` is None.
    """
    if isinstance(segment, Mapping):
        blob = encode_segment(segment, compression=cfg.codec, layout=layout)
    elif isinstance(segment, (bytes, bytearray, memoryview)):
        blob = bytes(segment)
    else:
        raise SegmentError("<bytes>", f"segment {i}: expected IPC bytes or a dict, got {type(segment).__name__}")
    seg = decode_segment(blob, layout, validate=cfg.validate_inserts)
    if "valid" not in seg:
        raise SegmentError("valid", "missing (needed to know which core steps exist)")
    if layout is None or not cfg.validate_inserts:  # else the layout fixed every field already
        check_spec(seg, spec)
    length = length or core_length(seg)
    core_valid = np.asarray(seg["valid"])[:length]
    if priorities is None:
        prio = np.full(length, base_priority, np.float64)
    else:
        prio = np.asarray(priorities, np.float64).reshape(-1)
        if prio.shape != (length,):
            raise SegmentError("priorities", f"segment {i}: shape {prio.shape} != ({length},)")
        if not np.all(np.isfinite(prio)) or np.any(prio < 0):
            raise SegmentError("priorities", f"segment {i}: priorities must be finite and >= 0")
    prio = np.where(core_valid, np.maximum(prio, cfg.min_priority), 0.0)
    return blob, prio, seg
