"""AgentMap.take_seen: the cells the readings hit, walls seen again included (GoalEnv's ``union_seen: last``)."""

from __future__ import annotations

import math

import numpy as np

from shared.world import AgentMap, MapGrid
from shared.world.maps import OBSTACLE
from shared.world.raycast import prefix_mask, ray_table


def test_seen_cells_are_the_hit_walls_and_repeat_when_seen_again():
    rng = np.random.default_rng(4)
    grid = MapGrid(120, 0.05)
    t = ray_table(grid.resolution, 2.0)
    offsets = t.bins(np.linspace(-math.pi / 4, math.pi / 4, 90))
    am = AgentMap(grid, t.pad + 1)
    assert am.take_seen().size == 0  # not recording
    am.record_seen()
    n = len(offsets)
    pose = np.array([3.01, 2.97, 0.3])
    hit = rng.random(n) < 0.7
    ranges = rng.uniform(0.3, 1.9, n)
    am.place_scans(t, prefix_mask(t.length), [pose], offsets, ranges, hit)
    seen = am.take_seen()
    assert am.take_seen().size == 0  # taken
    walls = am.code == OBSTACLE  # every wall on the fresh map comes from this scan
    r, c = np.divmod(seen, grid.size)
    assert len(seen) == hit.sum()
    assert (walls[r, c]).mean() > 0.9  # the walk's own cell, but for readings on a cell edge
    near = np.zeros_like(walls)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near[r + dr, c + dc] = True
    assert walls[~near].sum() == 0 and near[walls].all()
    # the same scan again changes nothing on the map, yet its walls are seen again
    before = am.code.copy()
    am.place_scans(t, prefix_mask(t.length), [pose], offsets, ranges, hit)
    np.testing.assert_array_equal(am.code, before)
    np.testing.assert_array_equal(am.take_seen(), seen)
    am.place_scans(t, prefix_mask(t.length), [np.array([-1.0, 2.0, 0.0])], offsets, ranges, hit)  # off the grid
    assert am.take_seen().size == 0
    am.record_seen(False)
    am.place_scans(t, prefix_mask(t.length), [pose], offsets, ranges, hit)
    assert am.take_seen().size == 0
