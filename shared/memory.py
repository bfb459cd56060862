"""Will the in-memory replay fit? Bytes per segment from the layout, times the capacity, against the RAM.

Called when a run starts (``slamuzero train``); a configuration that cannot fit is refused before anything
starts, naming the fields to change::

    line = check_replay_memory(cfg.layout(), cfg.replay)      # "replay memory: 4,800 segments x 12.9 MB ..."
    print(line)                                                # or ConfigError naming replay.capacity

The estimate is the raw array bytes of a segment (what an uncompressed Arrow blob weighs, within a few
hundred bytes of schema). Compression (``replay.compression``) only shrinks it: first-person RGB compresses
little with lz4, so the raw figure is the one to plan with. The largest observation fields are named in
the message: they are what a smaller ``model.observation`` (frames, rgb_size, patch size) would shrink.
"""

from __future__ import annotations

import os
from typing import Any

from shared.config import ConfigError
from shared.types import SegmentLayout

DEFAULT_FRACTION = 0.5
"""Share of the machine's RAM the replay may take (the learner, the workers and the OS need the rest)."""


def segment_bytes(layout: SegmentLayout) -> int:
    """Raw bytes of one segment of ``layout``: every array field at its full shape."""
    total = 0
    for shape, dtype in layout.array_specs().values():
        n = 1
        for s in shape:
            n *= int(s)
        total += n * dtype.itemsize
    return total


def field_bytes(layout: SegmentLayout) -> list[tuple[str, int]]:
    """(field, bytes per segment), largest first."""
    out = []
    for name, (shape, dtype) in layout.array_specs().items():
        n = 1
        for s in shape:
            n *= int(s)
        out.append((name, n * dtype.itemsize))
    return sorted(out, key=lambda x: -x[1])


def machine_ram_bytes() -> int:
    """Physical RAM of this machine (0 where the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 0


def _fmt(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n:.0f} B"


def check_replay_memory(
    layout: SegmentLayout, replay: Any, ram_bytes: int | None = None, fraction: float = DEFAULT_FRACTION
) -> str:
    """The replay's memory as one line; ConfigError when ``replay.capacity`` segments exceed ``fraction`` of RAM.

    ``replay`` is a ReplayConfig (capacity, backend, redis_cache_blobs). A Redis backend without the blob cache
    keeps segments in the Redis server, not in the shards: then nothing is checked here.
    """
    per = segment_bytes(layout)
    total = per * int(replay.capacity)
    in_memory = replay.backend == "memory" or bool(getattr(replay, "redis_cache_blobs", False))
    ram = machine_ram_bytes() if ram_bytes is None else int(ram_bytes)
    where = "in the shards' memory" if in_memory else "in Redis"
    line = (
        f"replay memory: {int(replay.capacity):,} segments x {_fmt(per)} = {_fmt(total)} {where}"
        + (f" (machine RAM {_fmt(ram)})" if ram else "")
    )
    if in_memory and ram and total > fraction * ram:
        fits = int(fraction * ram // per)
        big = ", ".join(f"{name} {_fmt(b)}" for name, b in field_bytes(layout)[:3])
        raise ConfigError(
            f"replay.capacity: {int(replay.capacity):,} segments of {_fmt(per)} need {_fmt(total)}, more than "
            f"{fraction:.0%} of this machine's {_fmt(ram)} RAM; set replay.capacity <= {fits:,}, or shrink the "
            f"segment (largest fields: {big}; see model.observation and actors.segment_length)"
        )
    return line
