"""The scan patch: the current scan alone, egocentric, computed from the scan's hits (no pose, no map)."""

import math

import numpy as np
import pytest

from shared.world import FloorPlan
from shared.world.config import ScanPatchConfig
from shared.world.maps import FREE, OBSTACLE, UNKNOWN
from shared.world.scanpatch import ScanPatcher, patch_channels, scan_patcher
from shared.world.world import ExploreWorld

from .helpers import goal_env, world_cfg

CFG = ScanPatchConfig(enabled=True, rows=18, cols=24, resolution_m=0.1875)


def box_world():
    free = np.zeros((60, 80), bool)  # 3 m x 4 m at 0.05 m, one-pixel walls all round
    free[1:-1, 1:-1] = True
    return ExploreWorld(world_cfg(), plans=None), FloorPlan(free=free, resolution=0.05, name="box")


def test_a_wall_ahead_lands_on_its_row_with_free_cells_before_and_unknown_behind():
    world, plan = box_world()
    obs = world.reset(plan=plan, start=(1.0, 1.5, 0.0))  # facing +x, the far wall's face at x = 3.95 m
    p = obs["scan_patch"]
    assert p.shape == (18, 24) and p.dtype == np.uint8
    row = 17 - int(2.95 // 0.1875)  # forward 2.95 m
    assert p[row, 11] == OBSTACLE and p[row, 12] == OBSTACLE
    assert (p[row + 1 :, 11:13] == FREE).all() and (p[:row, 11:13] == UNKNOWN).all()
    # the side walls at 1.45 m to either side bound the free area; beyond them nothing is seen
    assert (p[:, :4] == UNKNOWN).all() and (p[:, 20:] == UNKNOWN).all()
    assert p[row:, 4].max() == OBSTACLE and p[row:, 19].max() == OBSTACLE


def test_turning_changes_the_view_not_the_frame():
    world, plan = box_world()
    obs = world.reset(plan=plan, start=(1.0, 1.5, math.pi / 2))  # facing +y: the wall 1.45 m ahead
    p = obs["scan_patch"]
    row = 17 - int(1.45 // 0.1875)
    assert p[row, 12] == OBSTACLE and (p[row + 1 :, 12] == FREE).all() and (p[:row, 12] == UNKNOWN).all()


def test_the_patch_is_a_function_of_the_ranges_alone():
    offsets = np.linspace(-math.pi / 4, math.pi / 4, 65)
    patcher = ScanPatcher(CFG, offsets, 3.2)
    hit_all = patcher.patch(np.full(65, 1.0), np.ones(65, bool))  # an arc of obstacles at 1 m
    fwd = 17 - int(1.0 // 0.1875)
    assert hit_all[fwd, 11] == OBSTACLE and (hit_all[fwd + 1 :, 11] == FREE).all()
    assert (hit_all[:fwd, :] == UNKNOWN).all()
    none = patcher.patch(np.full(65, 3.2), np.zeros(65, bool))  # nothing in range: a free fan, no obstacle
    assert not (none == OBSTACLE).any() and (none[1:, 11:13] == FREE).all()
    assert (none[:4, 0] == UNKNOWN).all() and (none[12:, 0] == UNKNOWN).all()  # outside the 90 degree fan
    assert np.array_equal(patcher.patch(np.full(65, 1.0), np.ones(65, bool)), hit_all)
    with pytest.raises(ValueError, match="65 ranges"):
        patcher.patch(np.zeros(3), np.zeros(3, bool))


def test_patchers_are_cached_per_beam_fan_and_channels_decode_the_codes():
    offsets = np.linspace(-0.5, 0.5, 11)
    assert scan_patcher(CFG, offsets, 3.2) is scan_patcher(CFG, offsets.copy(), 3.2)
    ch = patch_channels(np.array([[FREE, UNKNOWN, OBSTACLE]], np.uint8))
    assert ch.shape == (2, 1, 3) and ch[0].tolist() == [[0, 0, 1]] and ch[1].tolist() == [[1, 0, 1]]


def test_the_world_emits_it_when_enabled_and_goal_mode_records_it_per_frame():
    env = goal_env(seed=0)
    obs = env.reset(seed=0)
    assert obs["scan_patch"].shape == (18, 24)
    _, _, _, _, info = env.step(27)
    n = info["low_level_steps"]
    assert info["frames"]["scan_patch"].shape == (n, 18, 24)
    assert "scan_patch" not in info["truth"]["frames"]  # sensing, not ground truth
    off = ExploreWorld(world_cfg(scan_patch={"enabled": False}), seed=0).reset(seed=0)
    assert "scan_patch" not in off
