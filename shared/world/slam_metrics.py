"""SLAM quality: a map and a pose against the ground truth, and the same figures for dead reckoning.

Scoring only (it reads ground truth by design; nothing here feeds an agent)::

    figs = slam_figures(map_prob, pose, world.true_map(M), world.true_pose, cell_m2=(24 / M) ** 2)
    base = dead_reckoning_figures(world, M)          # the classical odometry map and the odometry pose
    figs["iou_explored"], figs["pose_err_m"], base["pose_err_deg"], ...

Figures (maps are [2, M, M]: obstacle, explored; a predicted probability >= ``threshold`` counts):

- ``iou_obstacle``, ``iou_explored``: intersection over union per channel (1.0 when both are empty);
- ``accuracy_m2``: Active Neural SLAM's map accuracy, the area (m^2) the map gets right: cells explored in
  both maps whose obstacle / free label agrees, times the cell area (adapted: ANS counts correctly
  predicted cells of its 2D map the same way);
- ``pose_err_m``, ``pose_err_deg``: Euclidean position error and absolute wrapped heading error.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _binary(m: np.ndarray, threshold: float) -> np.ndarray:
    a = np.asarray(m)
    if a.ndim != 3 or a.shape[0] != 2:
        raise ValueError(f"map: expected [2, M, M], got shape {a.shape}")
    return a >= threshold if a.dtype.kind == "f" else a > 0


def map_iou(pred: np.ndarray, true: np.ndarray, threshold: float = 0.5) -> dict[str, float]:
    """{"iou_obstacle", "iou_explored"} of a predicted map (probabilities or {0, 1}) against the true map."""
    p, t = _binary(pred, threshold), _binary(true, 0.5)
    if p.shape != t.shape:
        raise ValueError(f"map_iou: shapes {p.shape} and {t.shape} differ")
    out = {}
    for c, name in ((0, "obstacle"), (1, "explored")):
        union = np.count_nonzero(p[c] | t[c])
        out[f"iou_{name}"] = float(np.count_nonzero(p[c] & t[c]) / union) if union else 1.0
    return out


def map_accuracy_m2(pred: np.ndarray, true: np.ndarray, cell_m2: float, threshold: float = 0.5) -> float:
    """Area (m^2) explored in both maps with the same obstacle / free label."""
    p, t = _binary(pred, threshold), _binary(true, 0.5)
    both = p[1] & t[1]
    return float(np.count_nonzero(both & (p[0] == t[0])) * cell_m2)


def pose_error(pose: np.ndarray, true_pose: np.ndarray) -> tuple[float, float]:
    """(metres, degrees) between two poses (x, y, theta)."""
    a, b = np.asarray(pose, np.float64).reshape(3), np.asarray(true_pose, np.float64).reshape(3)
    dth = (a[2] - b[2] + math.pi) % (2 * math.pi) - math.pi
    return float(math.hypot(a[0] - b[0], a[1] - b[1])), float(abs(math.degrees(dth)))


def slam_figures(
    map_prob: np.ndarray, pose: np.ndarray, true_map: np.ndarray, true_pose: np.ndarray, cell_m2: float,
    threshold: float = 0.5,
) -> dict[str, float]:
    """All the figures of one map and pose (module docstring)."""
    out: dict[str, float] = dict(map_iou(map_prob, true_map, threshold))
    out["accuracy_m2"] = map_accuracy_m2(map_prob, true_map, cell_m2, threshold)
    out["pose_err_m"], out["pose_err_deg"] = pose_error(pose, true_pose)
    return out


def dead_reckoning_figures(world: Any, map_size: int) -> dict[str, float]:
    """The figures of the classical odometry map (the world's agent map, resampled to the network grid as the
    network's targets are: obstacle if any fine cell is, explored if at least half is) and the odometry pose."""
    from shared.world.maps import downscale

    classical = downscale(world.agent_map.as_array(), map_size)
    extent = world.grid.size * world.grid.resolution
    return slam_figures(classical, world.odom_pose, world.true_map(map_size), world.true_pose,
                        (extent / map_size) ** 2)


def episode_figures(
    map_estimate: np.ndarray | None, pose_estimate: np.ndarray | None, world: Any,
    true_pose_then: np.ndarray | None = None, odom_then: np.ndarray | None = None,
) -> dict[str, float]:
    """An agent's SLAM figures at the end of an evaluation episode next to dead reckoning's, flat for a table:
    ``slam_*`` (its map and belief) and ``dr_*`` (the classical odometry map and the odometry pose).

    The agent's map and belief are those of its last decision: the poses are scored against the true pose and
    the odometry of that decision (``*_then``; without them dead reckoning is scored at the episode's end and
    the belief not at all); the maps against the final true map (the agent's map lacks only the last
    interval, a small handicap late in an episode).
    """
    out: dict[str, float] = {}
    if map_estimate is None:
        return out
    m = np.asarray(map_estimate).shape[-1]
    extent = world.grid.size * world.grid.resolution
    cell = (extent / m) ** 2
    true_map = world.true_map(m)
    out.update({f"slam_{k}": v for k, v in map_iou(map_estimate, true_map).items()})
    out["slam_accuracy_m2"] = map_accuracy_m2(map_estimate, true_map, cell)
    dr = dead_reckoning_figures(world, m)
    out.update({f"dr_{k}": dr[k] for k in ("iou_obstacle", "iou_explored", "accuracy_m2")})
    if true_pose_then is not None and odom_then is not None:
        if pose_estimate is not None:
            out["slam_pose_err_m"], out["slam_pose_err_deg"] = pose_error(pose_estimate, true_pose_then)
        out["dr_pose_err_m"], out["dr_pose_err_deg"] = pose_error(odom_then, true_pose_then)
    else:
        out["dr_pose_err_m"], out["dr_pose_err_deg"] = dr["pose_err_m"], dr["pose_err_deg"]
    return out
