"""The compiled sensing kernels equal the numpy path bit for bit, and the path is chosen as documented.

The world-level replays (test_noisy_sensing.py, test_world.py) run both paths through whole episodes; the tests
here drive the kernels directly on adversarial inputs: random walls, poses off the map grid and at its edge,
thresholds on a cell's exit, beams with no hit, obstacles already on the map.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from shared.world import AgentMap, MapGrid, kernels
from shared.world.maps import OBSTACLE
from shared.world.raycast import cast_rows, prefix_mask, ray_table, visible


def compiled():
    k = kernels._choose("numba")
    assert k is not None
    return k


def random_walls(rng, h: int, w: int, pad: int, density: float) -> np.ndarray:
    wall = rng.random((h, w)) < density
    wall[h // 2 - 2 : h // 2 + 3, w // 2 - 2 : w // 2 + 3] = False  # a free patch around the centre
    return np.pad(wall, pad, constant_values=True)


@pytest.mark.parametrize("res, rng_m, density", [(0.05, 3.2, 0.02), (1 / 16, 2.0, 0.1), (0.05, 2.0, 0.0)])
def test_cast_explore_equals_cast_rows_and_visible(res, rng_m, density):
    k = compiled()
    rng = np.random.default_rng(7)
    t = ray_table(res, rng_m)
    wall = random_walls(rng, 90, 120, t.pad, density)
    width = wall.shape[1]
    explorable = (~wall & (rng.random(wall.shape) < 0.8)).reshape(-1)
    explored = np.zeros(wall.size, bool)
    explored[rng.integers(0, wall.size, 2000)] = True  # cells seen before this step
    seen = np.zeros(3, int)  # beams that hit a wall, saw one just past the range, saw none
    for _ in range(25):
        n_scans = int(rng.integers(1, 5))
        offsets = np.arange(int(rng.integers(90, 400))) * int(rng.integers(1, 5))
        bases, bins, corr = [], [], []
        for _ in range(n_scans):
            r, c = rng.integers(t.pad, wall.shape[0] - t.pad), rng.integers(t.pad, width - t.pad)
            b = t.fan(rng.uniform(-2 * math.pi, 2 * math.pi), offsets)
            bases.append(np.full(len(b), r * width + c))
            bins.append(b)
            corr.append(t.cs.take(b, axis=0) @ rng.uniform(-res / 2, res / 2, 2))
        base, bins, corr = np.concatenate(bases), np.concatenate(bins), np.concatenate(corr)
        # some walls exactly at the range (a float64 ulp either side): corrections made for them
        first = cast_rows(t, wall.reshape(-1), width, base, corr, bins).first
        edge = (first < t.length) & (rng.random(len(bins)) < 0.3)
        at = np.float64(t.dist[bins[edge], first[edge]]) - t.max_range
        corr[edge] = np.nextafter(at, at + rng.choice([-1.0, 0.0, 1.0], len(at)))
        ref = cast_rows(t, wall.reshape(-1), width, base, corr, bins)
        vis = visible(ref, prefix_mask(t.length))
        ref_new = np.unique(vis[~explored[vis]])

        m = len(bins)
        first, hit, ranges = np.empty(m, np.int64), np.empty(m, bool), np.empty(m)
        new, got = np.empty(wall.size, np.intp), explored.copy()
        n_new, covered = k.cast_explore(wall.reshape(-1), t.flat(width, np.int32), t.dist, bins, base, corr,
                                        t.max_range, got, explorable, first, hit, ranges, new)
        np.testing.assert_array_equal(first, ref.first)
        np.testing.assert_array_equal(hit, ref.hit)
        np.testing.assert_array_equal(ranges, ref.ranges)  # bit-identical, not close
        seen += np.bincount(np.where(ref.hit, 0, np.where(ref.first < t.length, 1, 2)), minlength=3)
        explored[vis] = True
        np.testing.assert_array_equal(got, explored)
        np.testing.assert_array_equal(np.sort(new[:n_new]), ref_new)  # each newly explored cell, once
        assert covered == np.count_nonzero(explorable[ref_new])
    assert (seen > 0).all() if density else seen[2] > 0


def test_place_scans_equals_the_numpy_path_on_adversarial_readings():
    rng = np.random.default_rng(3)
    grid = MapGrid(120, 1 / 16)
    t = ray_table(grid.resolution, 2.0)
    offsets = t.bins(np.linspace(-math.pi / 2, math.pi / 2, 180))
    maps = {name: AgentMap(grid, t.pad + 1) for name in ("numpy", "numba")}
    start = rng.choice(3, maps["numpy"].code_padded.shape, p=[0.2, 0.6, 0.2]).astype(np.uint8)
    for am in maps.values():
        am.code_padded[:] = start
    n = len(offsets)
    for _ in range(60):
        k = int(rng.integers(1, 6))
        # positions over and beyond the grid (those off it place nothing), any heading
        poses = [np.array([rng.uniform(-0.5, grid.size * grid.resolution + 0.5),
                           rng.uniform(-0.5, grid.size * grid.resolution + 0.5), rng.uniform(-7, 7)])
                 for _ in range(k)]
        hit = rng.random(k * n) < 0.6
        ranges = rng.uniform(0.05, 2.0, k * n)
        ranges[~hit & (rng.random(k * n) < 0.5)] = 2.0
        # readings whose threshold lands on (or a float64 ulp around) a walked cell's exit, the walk's end
        for j, pose in enumerate(poses):
            mres = grid.resolution
            c, r = math.floor(pose[0] / mres), math.floor(pose[1] / mres)
            b = t.fan(pose[2], offsets)
            corr = t.cs.take(b, axis=0) @ (pose[0] - (c + 0.5) * mres, pose[1] - (r + 0.5) * mres)
            cell = rng.integers(0, 30, n)
            exact = np.float64(t.exit[b, cell]) - corr - 1e-5
            tie = rng.random(n) < 0.3
            nudge = rng.choice([-1, 0, 1], n)
            exact = np.where(nudge == 0, exact, np.nextafter(exact, np.where(nudge > 0, np.inf, -np.inf)))
            ranges[j * n : (j + 1) * n] = np.where(tie, exact, ranges[j * n : (j + 1) * n])
        before = maps["numpy"].code == OBSTACLE
        for name, am in maps.items():
            with kernels.forced(name):
                am.place_scans(t, prefix_mask(t.length), poses, offsets, ranges, hit)
        np.testing.assert_array_equal(maps["numba"].code_padded, maps["numpy"].code_padded)
        assert maps["numba"].take_dirty() == maps["numpy"].take_dirty()
        # the box of new obstacle cells: the same on both paths and holding every new one on the map
        walls = maps["numba"].take_new_walls()
        assert walls == maps["numpy"].take_new_walls()
        new = (maps["numpy"].code == OBSTACLE) & ~before
        if new.any():
            r0, r1, c0, c1 = walls
            assert new[r0:r1, c0:c1].sum() == new.sum()
    counts = np.bincount(maps["numpy"].code_flat, minlength=3)
    assert (counts > 1000).all()  # the test reached free, unknown and obstacle cells alike


def test_selection_env_var_forcing_and_fallback(monkeypatch, caplog):
    caplog.set_level(logging.INFO, logger="shared.world.kernels")
    with pytest.raises(ValueError, match="SLAMUZERO_WORLD_KERNELS='cuda'"):
        kernels._choose("cuda")

    monkeypatch.setattr(kernels, "_active", kernels._UNSET)
    monkeypatch.setenv(kernels.ENV, "numpy")
    assert kernels.active() is None
    assert "world kernels: numpy path (SLAMUZERO_WORLD_KERNELS=numpy)" in caplog.text

    monkeypatch.setattr(kernels, "_active", kernels._UNSET)
    monkeypatch.setenv(kernels.ENV, "auto")
    assert kernels.active() is not None and kernels.active().name.startswith("numba ")
    assert "world kernels: numba" in caplog.text

    def no_numba():
        raise ImportError("No module named 'numba'")

    monkeypatch.setattr(kernels, "_compile", no_numba)
    with pytest.raises(RuntimeError, match="SLAMUZERO_WORLD_KERNELS=numba but numba cannot be imported"):
        kernels._choose("numba")
    caplog.clear()
    with kernels.forced("auto") as k:
        assert k is None and kernels.active() is None
    assert "numpy path (numba unavailable: No module named 'numba')" in caplog.text
    assert [r.levelname for r in caplog.records] == ["WARNING"]
    assert kernels.active() is not None  # forced() restores the choice it found


def test_the_planners_descent_equals_the_numpy_path_on_fields_with_ties_walls_and_edges():
    from shared.world.fields import descend

    rng = np.random.default_rng(5)
    for trial in range(200):
        h, w = (int(v) for v in rng.integers(1, 40, 2))
        f = rng.integers(0, 12, (h, w)).astype(np.float64)  # integer values: many ties and plateaus
        if trial % 2:
            f = np.hypot(*np.mgrid[0:h, 0:w] - rng.integers(0, [h, w])[:, None, None]) * rng.choice([1.0, 0.5])
        f[rng.random((h, w)) < 0.15] = np.inf
        start = (int(rng.integers(h)), int(rng.integers(w)))
        stop = None if trial % 3 else (int(rng.integers(h)), int(rng.integers(w)))
        max_len = int(rng.choice([1, 3, h * w, 10 * h * w]))
        with kernels.forced("numpy"):
            want = descend(f, start, max_len, stop)
        with kernels.forced("numba"):
            got = descend(f, start, max_len, stop)
        np.testing.assert_array_equal(got, want)
