"""Range sensor walks, no leaks through one-pixel walls, ranges, the RGB/depth render and the local map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.world import (
    CameraConfig,
    ExploreWorld,
    FloorPlan,
    LocalMapConfig,
    MapConfig,
    RangeSensorConfig,
    WorldConfig,
)
from shared.world.raycast import ray_table
from tests.world_core.helpers import box_plan


def test_walks_are_4_connected_and_sorted():
    t = ray_table(0.05, 3.2)
    valid = np.isfinite(t.dist)
    step = np.abs(np.diff(t.dr.astype(int), axis=1)) + np.abs(np.diff(t.dc.astype(int), axis=1))
    assert (step[valid[:, 1:]] == 1).all()  # one edge-neighbour per step: no diagonal jumps
    d = np.where(valid, t.dist, 1e9)
    assert (np.diff(d, axis=1)[valid[:, 1:]] >= 0).all()
    # the walk reaches the range in every direction
    reach = np.hypot(t.dr, t.dc).max(1) * 0.05
    assert (reach >= 3.2 - 0.1).all()


def diagonal_plan(anti: bool) -> FloorPlan:
    """A 60x60 room cut in two by a one-pixel diagonal wall (8-connected, no 4-connected gap)."""
    free = np.zeros((60, 60), bool)
    free[1:-1, 1:-1] = True
    for i in range(60):
        free[i, 59 - i if anti else i] = False
    return FloorPlan(free=free, resolution=0.05, name="diag")


@pytest.mark.parametrize("anti", [False, True])
def test_no_leak_through_one_pixel_diagonal_walls(anti):
    plan = diagonal_plan(anti)
    r, c = np.mgrid[0:60, 0:60]
    side = (r + c < 59) if anti else (r > c)  # the side the robot starts on
    cfg = WorldConfig(sensor=RangeSensorConfig(fov_deg=360.0, range_m=4.0, beams=720),
                      local_map=LocalMapConfig(enabled=False))
    world = ExploreWorld(cfg, seed=0)
    rng = np.random.default_rng(0)
    tried = 0
    while tried < 25:
        y, x = rng.uniform(0.2, 2.8, 2)
        if not side[int(y / 0.05), int(x / 0.05)]:
            continue
        try:
            world.reset(plan=plan, start=(x, y, rng.uniform(-3, 3)))
        except ValueError:
            continue  # too close to a wall
        tried += 1
        for a in (1, 1, 1, 1, 1, 1, 1, 1, 1):  # look around, 90 degrees in steps of 10
            if world.step(a)[2]:
                break  # this half is fully seen
        seen_other = world.explored & plan.free & ~side
        assert not seen_other.any(), f"leak from {(x, y)}: {np.argwhere(seen_other)[:3]}"
        am = world.agent_map.code
        assert (am != 1).sum() > 0


def test_ranges_match_geometry_in_a_box():
    plan = box_plan(60, 80)  # inner walls at x = 0.05 and 3.95 m, y = 0.05 and 2.95 m
    cfg = WorldConfig(sensor=RangeSensorConfig(fov_deg=90.0, range_m=5.0, beams=91))
    world = ExploreWorld(cfg)
    world.reset(plan=plan, start=(1.0, 1.5, 0.0))
    scan = world._observe()["scan"]
    # straight ahead (+x) the wall face is at x = 3.95 m; rays start from the cell centre, so allow a cell
    assert scan[45] == pytest.approx(2.95, abs=0.05)
    # at +45 degrees (towards +y) the ray meets the bottom wall face y = 2.95 m first
    assert scan[-1] == pytest.approx(1.45 * math.sqrt(2), abs=0.08)
    world.reset(plan=plan, start=(1.0, 1.5, math.pi))
    assert world._observe()["scan"][45] == pytest.approx(0.95, abs=0.05)


def test_no_hit_reads_max_range():
    plan = box_plan(200, 200)
    cfg = WorldConfig(sensor=RangeSensorConfig(range_m=1.0, beams=8))
    world = ExploreWorld(cfg)
    obs = world.reset(plan=plan, start=(5.0, 5.0, 0.3))
    assert np.all(obs["scan"] == 1.0)


def camera_world(**kw) -> ExploreWorld:
    cam = CameraConfig(rgb=True, depth=True, **kw)
    return ExploreWorld(WorldConfig(camera=cam))


def test_depth_and_rgb_render_in_a_box():
    plan = box_plan(60, 80)
    world = camera_world(width=64, height=48)
    obs = world.reset(plan=plan, start=(1.0, 1.5, 0.0))
    rgb, depth = obs["rgb"], obs["depth"]
    assert rgb.shape == (48, 64, 3) and rgb.dtype == np.uint8
    assert depth.shape == (48, 64) and depth.dtype == np.float32
    # the wall ahead is 2.95 m away: the horizon rows of the centre columns see it at that planar depth
    assert depth[24, 31] == pytest.approx(2.95, abs=0.06)
    # planar depth is the same along a flat wall seen head-on
    assert depth[24, 20] == pytest.approx(2.95, abs=0.08)
    # the bottom row sees the floor: depth = f * h / v
    f = 32 / math.tan(math.radians(45))
    assert depth[47, 31] == pytest.approx(f * 1.25 / 23.5, rel=1e-4)
    # walls are not floor or ceiling colour
    assert not np.array_equal(rgb[24, 31], rgb[47, 31]) and not np.array_equal(rgb[24, 31], rgb[0, 31])


def test_views_of_different_rooms_differ():
    free = np.zeros((60, 120), bool)
    free[1:-1, 1:59] = True
    free[1:-1, 61:-1] = True
    free[25:35, 59:61] = True  # a door
    rooms = np.full(free.shape, -1, np.int16)
    rooms[:, :60] = 0
    rooms[:, 60:] = 1
    plan = FloorPlan(free=free, resolution=0.05, name="two", rooms=rooms)
    world = camera_world(width=64, height=64, textures=False)
    a = world.reset(plan=plan, start=(1.5, 1.5, math.pi))["rgb"]  # looking at room 0's west wall
    b = world.reset(plan=plan, start=(4.5, 1.5, 0.0))["rgb"]  # room 1's east wall
    assert np.abs(a[32].astype(int) - b[32].astype(int)).sum() > 64 * 30


def test_local_map_is_egocentric_heading_up():
    plan = box_plan(60, 80)
    cfg = WorldConfig(sensor=RangeSensorConfig(range_m=3.2), local_map=LocalMapConfig(size=64, stack=3))
    world = ExploreWorld(cfg)
    obs = world.reset(plan=plan, start=(2.0, 1.5, math.pi / 2))  # facing +y (down the image)
    lm = obs["local_map"]
    assert lm.shape == (3, 64, 64) and lm.dtype == np.uint8
    assert set(np.unique(lm)) <= {0, 1, 2}
    frame = lm[-1]
    # ahead (up in the local map) is free floor up to the wall 1.45 m away = 29 cells
    assert (frame[32 - 25 : 30, 31:33] == 0).all()
    assert (frame[32 - 31 : 32 - 28, 31:33] == 2).any()
    # behind the robot nothing has been seen yet
    assert (frame[40:, 32] == 1).all()
    for _ in range(3):
        obs, *_ = world.step(2)
    assert not np.array_equal(obs["local_map"][0], obs["local_map"][-1])


def test_true_map_downscales():
    world = ExploreWorld(WorldConfig(map=MapConfig(size=480)))
    world.reset(seed=0)
    for _ in range(30):
        world.step(0)
    full, small = world.true_map(), world.true_map(64)
    assert full.shape == (2, 480, 480) and small.shape == (2, 64, 64)
    assert full.dtype == small.dtype == np.uint8 and set(np.unique(small)) <= {0, 1}
    assert abs(small[1].mean() - full[1].mean()) < 0.01
    assert (full[0] <= full[1]).all()  # obstacles only inside the explored area
