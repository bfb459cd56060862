"""World configuration: frozen dataclasses, one per section; every field documented."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from shared.config import ConfigError, field_doc


def _positive(obj, *names: str) -> None:
    for n in names:
        if not getattr(obj, n) > 0:
            raise ConfigError(f"{n}: must be > 0, got {getattr(obj, n)}")


@dataclass(frozen=True)
class RobotConfig:
    radius_m: float = field_doc(0.18, "Robot radius for collisions (m).")
    forward_m: float = field_doc(0.25, "Forward step (m).")
    turn_deg: float = field_doc(10.0, "Turn step (degrees).")
    sense_every_m: float = field_doc(0.0, "Extra scans every this many metres of a step (0: at its end).")
    sense_every_deg: float = field_doc(0.0, "Extra scans every this many degrees of a turn (0: at its end).")

    def __post_init__(self) -> None:
        _positive(self, "radius_m", "forward_m", "turn_deg")
        if self.sense_every_m < 0 or self.sense_every_deg < 0:
            raise ConfigError("sense_every_m/sense_every_deg: must be >= 0")


@dataclass(frozen=True)
class RangeSensorConfig:
    enabled: bool = field_doc(True, "Emit the 'scan' observation (mapping always uses the sensor).")
    fov_deg: float = field_doc(90.0, "Field of view (degrees), centred on the heading.")
    range_m: float = field_doc(3.2, "Maximum range (m); 64 cells at 0.05 m.")
    beams: int = field_doc(64, "Beams in the 'scan' observation, left to right.")

    def __post_init__(self) -> None:
        _positive(self, "range_m", "beams")
        if not 0 < self.fov_deg <= 360:
            raise ConfigError(f"fov_deg: must be in (0, 360], got {self.fov_deg}")


@dataclass(frozen=True)
class CameraConfig:
    rgb: bool = field_doc(False, "Emit the first-person 'rgb' observation.")
    depth: bool = field_doc(False, "Emit the 'depth' observation (metres, planar z-depth).")
    width: int = field_doc(128, "Image width (px), 64..256 typical.")
    height: int = field_doc(128, "Image height (px).")
    hfov_deg: float = field_doc(90.0, "Horizontal field of view (degrees).")
    camera_height_m: float = field_doc(1.25, "Camera height above the floor (m).")
    wall_height_m: float = field_doc(2.5, "Wall height (m).")
    max_depth_m: float = field_doc(10.0, "Render distance (m); farther walls show as floor/ceiling.")
    textures: bool = field_doc(True, "Per-room stripe textures on walls (else flat per-room colours).")

    def __post_init__(self) -> None:
        _positive(self, "width", "height", "camera_height_m", "max_depth_m")
        if not 0 < self.hfov_deg < 180:
            raise ConfigError(f"hfov_deg: must be in (0, 180), got {self.hfov_deg}")
        if self.wall_height_m <= self.camera_height_m:
            raise ConfigError(f"wall_height_m: must exceed camera_height_m, got {self.wall_height_m}")


@dataclass(frozen=True)
class MapConfig:
    size: int = field_doc(480, "Agent/true map side (cells); the start is at the centre.")
    resolution: float = field_doc(0.05, "Map cell size (m).")

    def __post_init__(self) -> None:
        _positive(self, "size", "resolution")


@dataclass(frozen=True)
class LocalMapConfig:
    enabled: bool = field_doc(True, "Emit the egocentric 'local_map' (0 free, 1 unknown, 2 obstacle).")
    size: int = field_doc(64, "Local map side (cells).")
    resolution: float = field_doc(0.0, "Local map cell size (m); 0 = the agent map's resolution.")
    stack: int = field_doc(1, "Frames stacked (newest last).")
    anchor: Literal["centre", "bottom"] = field_doc("centre", "Robot at the centre or at the bottom middle.")

    def __post_init__(self) -> None:
        _positive(self, "size", "stack")
        if self.resolution < 0:
            raise ConfigError(f"resolution: must be >= 0, got {self.resolution}")


@dataclass(frozen=True)
class ScanPatchConfig:
    enabled: bool = field_doc(True, "Emit 'scan_patch': the current scan alone as an egocentric grid (scanpatch.py).")
    rows: int = field_doc(18, "Patch rows, along the heading (the robot sits at the bottom edge's centre).")
    cols: int = field_doc(24, "Patch columns, across the heading (left to right).")
    resolution_m: float = field_doc(0.1875, "Patch cell size (m); 18 x 0.1875 m covers the 3.2 m range.")

    def __post_init__(self) -> None:
        _positive(self, "rows", "cols", "resolution_m")


@dataclass(frozen=True)
class NoiseConfig:
    actuation: bool = field_doc(True, "Gaussian actuation noise (LoCoBot-like, Active Neural SLAM); on by default.")
    odometry: bool = field_doc(True, "Gaussian odometry noise: the estimate drifts from the true pose; on by default.")
    forward_gain: float = field_doc(0.984, "Mean executed/commanded forward distance (0.246 of 0.25 m).")
    forward_std_m: float = field_doc(0.005, "Std of the forward distance (m).")
    forward_lateral_std_m: float = field_doc(0.005, "Std of sideways drift on a forward step (m).")
    forward_turn_std_deg: float = field_doc(0.5, "Std of heading change on a forward step (deg).")
    turn_gain: float = field_doc(1.1, "Mean executed/commanded turn (11 of 10 degrees).")
    turn_std_deg: float = field_doc(1.0, "Std of the turn angle (deg).")
    turn_drift_std_m: float = field_doc(0.02, "Std of sideways/forward drift on a turn (m).")
    odom_trans_std_m: float = field_doc(0.01, "Odometry std per step of each position component (m).")
    odom_rot_std_deg: float = field_doc(0.5, "Odometry std per step of the heading (deg).")

    def __post_init__(self) -> None:
        for name in ("forward_std_m", "forward_lateral_std_m", "forward_turn_std_deg", "turn_std_deg",
                     "turn_drift_std_m", "odom_trans_std_m", "odom_rot_std_deg"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}: must be >= 0, got {getattr(self, name)}")

    @property
    def label(self) -> str:
        """Which noise is on, for results: 'actuation+odometry', 'actuation', 'odometry' or 'off'."""
        on = [n for n in ("actuation", "odometry") if getattr(self, n)]
        return "+".join(on) or "off"


@dataclass(frozen=True)
class WorldConfig:
    robot: RobotConfig = field_doc(RobotConfig(), "Robot body and motion.")
    sensor: RangeSensorConfig = field_doc(RangeSensorConfig(), "Range sensor (drives all mapping).")
    camera: CameraConfig = field_doc(CameraConfig(), "First-person RGB / depth render.")
    map: MapConfig = field_doc(MapConfig(), "Agent and true map grid.")
    local_map: LocalMapConfig = field_doc(LocalMapConfig(), "Egocentric local map observation.")
    scan_patch: ScanPatchConfig = field_doc(ScanPatchConfig(), "Egocentric patch of each scan alone (no map).")
    noise: NoiseConfig = field_doc(NoiseConfig(), "Actuation and odometry noise.")
    odometry_obs: bool = field_doc(True, "Emit the 'odometry' observation (odom pose, map frame).")
    wall_compass: bool = field_doc(
        False, "Emit 'scan_walls': the scan's dominant wall direction mod 90 deg in the robot frame (walls.py)."
    )
    max_steps: int = field_doc(1000, "Episode length (truncation).")
    goal_coverage: float = field_doc(1.0, "Terminate once coverage reaches this ratio (1.0 = never early).")
    collision_penalty: float = field_doc(0.0, "Subtracted from the reward on a collision.")
    reward: Literal["coverage", "coverage_auc"] = field_doc(
        "coverage", "What a step earns: 'coverage', the coverage it adds; 'coverage_auc', that gain times the "
        "share of the episode still to come, (T - t - 0.5) / T for the step from t to t + 1, so an episode's "
        "undiscounted return is its coverage AUC less the first scan's part: early gains count more. Goal mode "
        "sums its interval's steps. Scoring (coverage, AUC) is the same either way."
    )

    def __post_init__(self) -> None:
        _positive(self, "max_steps")
        if not 0 < self.goal_coverage <= 1:
            raise ConfigError(f"goal_coverage: must be in (0, 1], got {self.goal_coverage}")
