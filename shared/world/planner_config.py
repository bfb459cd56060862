"""The Fast Marching planner's settings (:class:`PlannerConfig`) and what it reports (:class:`PlanStep` per
call, :class:`PlannerStats` over its life); the planner itself is in shared/world/planner.py."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from shared.config import ConfigError, field_doc
from shared.world.fields import Cell


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of the Fast Marching planner."""

    unknown_free: bool = field_doc(True, "Unknown (unexplored) cells count as traversable.")
    obstacle_threshold: float = field_doc(0.5, "A supplied map's obstacle probability >= this is an obstacle.")
    explored_threshold: float = field_doc(0.5, "A supplied map's explored probability >= this is explored.")
    speck_cells: int = field_doc(
        6,
        "Obstacle components (8-connected) of fewer map cells than this are not obstacles to the planner: odometry "
        "drift leaves isolated obstacle cells in doorways, which the robot-radius dilation turns into closed "
        "doors (collision marks are kept; docs/world.md). 0 or 1 = off (the planner before 2026-12-24).",
    )
    robot_radius_m: float | None = field_doc(
        None, "Obstacle dilation radius in metres; None = the world's robot radius."
    )
    clearance_margin_m: float = field_doc(
        0.05, "Added to the radius when dilating: the world's collision test is conservative by ~half a cell."
    )
    lookahead_m: float = field_doc(0.25, "Distance of the waypoint ahead of the robot along the field.")
    gap_field: Literal["loose_blocks", "map_grid"] = field_doc(
        "loose_blocks",
        "A goal behind a gap that the conservative blocks of field_resolution_m close (a door barely wider than "
        "the robot): its field on loose blocks (free when any of their cells is; a quarter of the cells), kept "
        "when its descent from the start reaches the goal on the map grid and else recomputed there "
        "(loose_blocks); or always on the map grid (map_grid, the planner before 2026-12-24's eighth session).",
    )
    replan_resume: bool = field_doc(
        True,
        "A replan of a goal's block field (new walls across its path) stays on that field's window while the robot "
        "is inside it and re-marches only the blocks at least as far from the goal as the nearest change: the "
        "field a fresh march on that window gives (shared/world/fmm.py). False: every replan marches a fresh "
        "window around the robot and the goal (the planner before 2026-12-24's eighth session).",
    )
    beyond_start_m: float = field_doc(
        1.0,
        "A block field is marched only this far past the robot's own travel distance (at least the waypoint's "
        "reach: the waypoint, the corridor and the replan rules read nothing farther); inf = the whole window "
        "(the planner before 2026-12-24's eighth session).",
    )
    crop_margin_m: float = field_doc(
        3.0, "FMM runs on the start+goal bounding box grown by this margin; 0 = always the full map."
    )
    field_resolution_m: float = field_doc(
        0.1,
        "Cell size the distance field is computed at: the map grid coarsened by the largest whole factor whose "
        "cells are at most this (0.1 on a 0.05 m map = 2x2 cells); 0 or <= the map's = the map grid itself.",
    )
    replan: Literal["every_step", "on_change", "on_path"] = field_doc(
        "on_path",
        "Recompute the field every step; when new obstacles may change any distance the next waypoint "
        "reads (on_change); or only when they touch a corridor around the current path (on_path).",
    )
    replan_horizon_m: float = field_doc(
        0.0,
        "on_path: new obstacles on the path farther ahead than this (travel distance) replan only once the robot "
        "is this near them (fewer fields; the robot may head on towards a known blockage); 0 = at once.",
    )
    unreachable: Literal["nearest", "fail"] = field_doc(
        "nearest",
        "Goal in an obstacle or disconnected: retarget to the nearest reachable cell (counted), or fail.",
    )

    def __post_init__(self) -> None:
        for name in ("obstacle_threshold", "explored_threshold"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ConfigError(f"planner.{name}: must be in (0, 1], got {v}")
        if self.gap_field not in ("loose_blocks", "map_grid"):
            raise ConfigError(f"planner.gap_field: must be loose_blocks or map_grid, got {self.gap_field!r}")
        if self.speck_cells < 0:
            raise ConfigError(f"planner.speck_cells: must be >= 0, got {self.speck_cells}")
        if self.robot_radius_m is not None and self.robot_radius_m < 0:
            raise ConfigError(f"planner.robot_radius_m: must be >= 0, got {self.robot_radius_m}")
        if self.clearance_margin_m < 0:
            raise ConfigError(f"planner.clearance_margin_m: must be >= 0, got {self.clearance_margin_m}")
        if self.lookahead_m <= 0:
            raise ConfigError(f"planner.lookahead_m: must be > 0, got {self.lookahead_m}")
        if not self.beyond_start_m > 0:
            raise ConfigError(f"planner.beyond_start_m: must be > 0 (inf: the whole window), got {self.beyond_start_m}")
        if self.crop_margin_m < 0:
            raise ConfigError(f"planner.crop_margin_m: must be >= 0, got {self.crop_margin_m}")
        if not self.replan_horizon_m >= 0:
            raise ConfigError(f"planner.replan_horizon_m: must be >= 0, got {self.replan_horizon_m}")
        if not self.field_resolution_m >= 0:
            raise ConfigError(f"planner.field_resolution_m: must be >= 0, got {self.field_resolution_m}")

    def field_factor(self, resolution: float) -> int:
        """Map cells per field cell along each axis on a map of ``resolution`` m/cell (1 = the map grid)."""
        return max(1, int(math.floor(self.field_resolution_m / resolution + 1e-6)))


@dataclass
class PlanStep:
    """The planner's answer for one low-level step."""

    status: Literal["ok", "reached", "unreachable"]
    waypoint: tuple[float, float] | None  # (row, col) to head for
    target: Cell  # the goal actually planned to (differs from the request after retargeting)
    distance: float  # geodesic distance start -> target in cells (inf if unreachable)
    retargeted: bool = False
    recomputed: bool = False


@dataclass
class PlannerStats:
    """Counters for benchmarks and info dicts."""

    fmm_calls: int = 0
    full_fallbacks: int = 0
    fine_fallbacks: int = 0  # the blocks found no path, the map grid did: the goal's fields follow gap_field
    loose_fields: int = 0  # of the fallbacks' fields, those kept on loose blocks (gap_field: loose_blocks)
    resumed: int = 0  # replans that re-marched only what the map's change could reach (replan_resume)
    retargets: int = 0
    unreachable: int = 0
    cache_hits: int = 0
    fmm_cells: int = 0
    extra: dict = field(default_factory=dict)
