"""The noisy-odometry sensing path (batched casts and placements) equals the scan-by-scan definition,
on the numpy path and with the compiled kernels (shared/world/kernels.py).

``reference_place`` is the placement as it was written before the batching and the float32 comparison
(commit e80ad0e): one scan at a time, the threshold compared in float64. The world below records every
scan's true and odometry pose; replaying them one by one through the reference must give the very same
agent map, explored mask and coverage, on fixed inputs (seeded plans, starts, actions and noise).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.world import (
    ExploreWorld,
    LocalMapConfig,
    MapConfig,
    NoiseConfig,
    RangeSensorConfig,
    RobotConfig,
    WorldConfig,
    open_plans,
)
from shared.world.maps import AgentMap
from shared.world.raycast import cast, prefix_mask, visible

# The benchmark's PseudoSLAM-equivalent config (several scans per step), and the default one (one scan).
PSEUDOSLAM = WorldConfig(
    robot=RobotConfig(forward_m=1.0, turn_deg=30.0, sense_every_m=0.25, sense_every_deg=10.0),
    sensor=RangeSensorConfig(fov_deg=180.0, range_m=2.0, beams=180),
    map=MapConfig(size=480, resolution=1 / 16),
    local_map=LocalMapConfig(size=64),
    noise=NoiseConfig(actuation=True, odometry=True),
)
DEFAULT_NOISY = WorldConfig(noise=NoiseConfig(actuation=True, odometry=True))
COARSE_MAP = WorldConfig(noise=NoiseConfig(odometry=True), map=MapConfig(size=240, resolution=0.1))


def reference_place(am: AgentMap, table, prefix, pose, offset_bins, ranges, hit) -> None:
    mres = am.grid.resolution
    ox, oy, oth = (float(v) for v in pose)
    c, r = math.floor(ox / mres), math.floor(oy / mres)
    if not am.grid.inside(r, c):
        return
    bins = table.fan(oth, offset_bins)
    idx = table.flat(am.width).take(bins, axis=0)
    idx += (r + am.pad) * am.width + c + am.pad
    corr = table.cs.take(bins, axis=0) @ (ox - (c + 0.5) * mres, oy - (r + 0.5) * mres)
    n_free = (table.exit.take(bins, axis=0) > (ranges + corr + 1e-5)[:, None]).argmax(1)
    n_free += ~hit
    ends = idx.reshape(-1).take((table.row_start(len(bins)) + n_free)[hit])
    am.mark(idx[prefix.take(n_free, axis=0)], ends)


def record(world: ExploreWorld) -> list:
    scans = []
    original = world._sense_at

    def recording(poses, odom_poses):
        scans.extend(zip(poses, [p.copy() for p in odom_poses]))
        original(poses, odom_poses)

    world._sense_at = recording
    return scans


@pytest.mark.parametrize("cfg", [PSEUDOSLAM, DEFAULT_NOISY, COARSE_MAP], ids=["pseudoslam", "default", "coarse"])
def test_batched_noisy_sensing_equals_scan_by_scan(cfg, kernel):
    # ``kernel``: the world senses on the numpy path, then with the compiled kernels; the replay below is the
    # numpy reference either way.
    plans = open_plans("procedural:train", cfg.map.resolution if cfg is PSEUDOSLAM else 0.05)
    world = ExploreWorld(cfg, plans, seed=0)
    scans = record(world)
    rng = np.random.default_rng(1)
    for episode in range(2):
        scans.clear()
        world.reset(seed=episode)
        for a in rng.choice(3, 120, p=[0.6, 0.2, 0.2]):
            world.step(int(a))
        assert world.scans == len(scans) >= (180 if cfg is PSEUDOSLAM else 120)
        pc, t, res = world._pc, world._table, world.plan.resolution
        explored = np.zeros(pc.wall_padded.size, bool)
        am = AgentMap(world.grid, world.agent_map.pad)
        prefix, map_prefix = prefix_mask(t.length), prefix_mask(world._map_table.length)
        for (x, y, th), odom in scans:
            c, r = int(x / res), int(y / res)
            base = (r + pc.pad) * pc.width + c + pc.pad
            hits = cast(t, pc.wall_flat, pc.width, base, x - (c + 0.5) * res, y - (r + 0.5) * res,
                        t.fan(th, world._offset_bins))
            explored[visible(hits, prefix)] = True
            reference_place(am, world._map_table, map_prefix, odom, world._offset_bins, hits.ranges, hits.hit)
        assert np.array_equal(am.code_padded, world.agent_map.code_padded)
        assert np.array_equal(explored.reshape(pc.wall_padded.shape), world._explored_padded)
        covered = np.count_nonzero(explored & world._explorable_padded.reshape(-1))
        assert world.coverage == covered / world._explorable_cells
        np.testing.assert_array_equal(world.last_scan, hits.ranges)  # the last scan's readings


def test_float32_threshold_matches_float64_comparison():
    # The placement compares float32 exits with the float32 just below a float64 threshold; on values at and
    # around float32 neighbours this is exactly the float64 comparison.
    rng = np.random.default_rng(0)
    ex = rng.uniform(0, 3, 20000).astype(np.float32)
    thr = np.concatenate([ex.astype(np.float64) + d for d in (0.0, 1e-9, -1e-9, 1e-7, -1e-7)])
    thr = np.concatenate([thr, rng.uniform(0, 3, 20000)])
    ex = np.resize(ex, thr.size)
    t32 = thr.astype(np.float32)
    t32 = np.where(t32 > thr, np.nextafter(t32, np.float32(-np.inf)), t32)
    np.testing.assert_array_equal(ex > t32, ex > thr)

