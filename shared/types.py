"""Data contracts shared by the world, the actors, the replay and the learner.

A *decision* is one goal choice in goal mode (up to 25 low-level frames). A *segment* is
``length`` consecutive decisions of one environment plus ``tail`` further decisions of
targets, so that K-step windows starting anywhere in the core get correct n-step and
K-step targets without reading the next segment::

    index:   0 .. length-1 | length .. length+tail-1
    obs/*:   stored          (not stored: windows only start in the core)
    targets: stored          stored (actions, rewards, policies, values, maps, poses, flags)

Per-step semantics, for step ``i``:
  ``obs/*[i]``       what the agent saw when it chose ``action[i]``
  ``action[i]``      goal index in [0, num_actions)
  ``reward[i]``      reward received after ``action[i]`` (gain in coverage ratio)
  ``policy[i]``      the search's visit distribution at ``obs[i]`` (sums to 1)
  ``root_value[i]``  the search's value at ``obs[i]``
  ``true_map[i]``    [2, M, M] uint8 in {0, 1}: obstacle-seen and explored, *after* the previous
                     action, at the time of ``obs[i]`` (the target d_t), network resolution M
  ``true_pose[i]``   [3] float32 (x, y, theta) true pose at ``obs[i]``, metres / radians in the map frame
  ``valid[i]``       the step exists (False past the episode end or not yet played)
  ``episode_end[i]`` the episode ended after ``action[i]`` (no bootstrap beyond it)
  ``episode_start``  scalar: core step 0 is the first decision of its episode

A segment travels as a dict ``{name: np.ndarray}`` plus the scalar metadata below; the
codec in ``shared/segment.py`` turns it into Arrow IPC and back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SEGMENT_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class SegmentLayout:
    """Shapes and dtypes of one segment, derived from the run's config."""

    length: int = 16
    """Core decisions per segment (windows start here)."""
    tail: int = 15
    """Extra decisions of targets after the core (>= K + n for exact targets)."""
    num_actions: int = 64
    """Size of the goal action space (G*G)."""
    map_size: int = 64
    """Network map resolution M (true_map and map observations are [2, M, M])."""
    obs_shapes: tuple[tuple[str, tuple[int, ...], str], ...] = (
        ("occ_map", (2, 64, 64), "uint8"),
        ("prev_map", (2, 64, 64), "float16"),
        ("pose", (3,), "float32"),
    )
    """Observation fields as (name, per-step shape, numpy dtype); e.g. ("rgb", (F, 3, H, W), "uint8")."""

    @property
    def total(self) -> int:
        return self.length + self.tail

    def array_specs(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Every array field of a segment with its full shape (leading step axis) and dtype."""
        n, t = self.total, self.length
        specs: dict[str, tuple[tuple[int, ...], np.dtype]] = {
            f"obs/{name}": ((t, *shape), np.dtype(dtype)) for name, shape, dtype in self.obs_shapes
        }
        specs.update(
            {
                "action": ((n,), np.dtype(np.int32)),
                "reward": ((n,), np.dtype(np.float32)),
                "policy": ((n, self.num_actions), np.dtype(np.float32)),
                "root_value": ((n,), np.dtype(np.float32)),
                "true_map": ((n, 2, self.map_size, self.map_size), np.dtype(np.uint8)),
                "true_pose": ((n, 3), np.dtype(np.float32)),
                "valid": ((n,), np.dtype(np.bool_)),
                "episode_end": ((n,), np.dtype(np.bool_)),
            }
        )
        return specs


SEGMENT_METADATA_FIELDS = {
    "episode_start": bool,  # core step 0 is the first decision of its episode
    "weight_version": int,  # weights that produced the actions
    "worker_id": int,
    "env_id": int,
    "episode_id": int,  # unique per (worker, env) episode counter
    "start_decision": int,  # decision index within the episode of core step 0
}
