"""The 2D exploration world: floor plans, the low-level robot world, sensors, maps and metrics.

    from shared.world import ExploreWorld, WorldConfig, open_plans
    world = ExploreWorld(WorldConfig(), open_plans("procedural:train"), seed=0)
    obs = world.reset(seed=1)
    obs, reward, terminated, truncated, info = world.step(0)     # 0 forward, 1 left, 2 right

Importing this package registers the gymnasium environment ``slamuzero/Explore-v0``.
"""

from shared.world.config import (
    CameraConfig,
    LocalMapConfig,
    MapConfig,
    NoiseConfig,
    RangeSensorConfig,
    RobotConfig,
    WorldConfig,
)
from shared.world.floorplan import FloorPlan, PlanError
from shared.world.loaders import load_houseexpo, load_image
from shared.world.maps import FREE, OBSTACLE, UNKNOWN, AgentMap, MapGrid
from shared.world.procedural import HouseConfig, generate_house
from shared.world.robot import FORWARD, LEFT, RIGHT
from shared.world.sources import SPLITS, PlanSource, open_plans
from shared.world.world import ExploreWorld

__all__ = [
    "FORWARD", "FREE", "LEFT", "OBSTACLE", "RIGHT", "SPLITS", "UNKNOWN",
    "AgentMap", "CameraConfig", "ExploreWorld", "FloorPlan", "HouseConfig", "LocalMapConfig", "MapConfig",
    "MapGrid", "NoiseConfig", "PlanError", "PlanSource", "RangeSensorConfig", "RobotConfig", "WorldConfig",
    "generate_house", "load_houseexpo", "load_image", "open_plans",
]

try:  # registration needs gymnasium; the plain world does not
    from shared.world.env import register_env

    register_env()
except ImportError:  # pragma: no cover
    pass
