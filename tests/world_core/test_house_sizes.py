"""Every seed builds at every supported house size and map resolution (a property test over the grid).

The generator's feasibility checks were in metres while its cuts are whole pixels: at 1/16 m a 6.5 m side
passed the corridor check (2 x 2.6 + 1.3 m) but needed 105 px of the 104 it has, and `rng.integers`
raised "low >= high" (40 m houses, seeds 2 and 3). The default suite runs a small grid; `-m slow` a big one.
Every house style of HOUSE_STYLES is checked on the same grid (its size draw clipped to the grid's size).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from shared.world import HouseConfig, generate_house
from shared.world.geometry import free_components, navigable
from shared.world.procedural import HOUSE_STYLES

SIZES_M = (8.0, 12.0, 20.0, 30.0, 40.0)
RESOLUTIONS_M = (0.025, 0.04, 0.05, 1 / 16, 0.08, 0.1, 0.2)


def _check(seed: int, size_m: float, res: float, style: str = "classic") -> None:
    cfg = dataclasses.replace(HOUSE_STYLES[style], min_extent_m=size_m, max_extent_m=size_m)
    plan = generate_house(seed, cfg, resolution=res)
    where = f"seed {seed}, {size_m} m, {res} m/px, style {style}"
    assert plan.resolution == res, where
    assert all(abs(e - size_m) <= 0.5 + 4 * res for e in plan.extent_m), (where, plan.extent_m)
    assert free_components(plan.free)[0] == 1, where
    assert free_components(navigable(plan.free, res, cfg.robot_radius_m))[0] == 1, where
    rooms = np.unique(plan.rooms[plan.free])
    assert len(rooms[rooms >= 0]) >= (2 if size_m >= 12 else 1), where
    again = generate_house(seed, cfg, resolution=res)
    assert np.array_equal(plan.free, again.free), where


@pytest.mark.parametrize("seed", [2, 3])
def test_the_reported_failures_build(seed):
    _check(seed, 40.0, 1 / 16)  # "low >= high" at procedural.py:67 before the fix


@pytest.mark.parametrize(("size_m", "res"), list(itertools.product((8.0, 20.0, 40.0), (0.05, 1 / 16, 0.1))))
def test_a_few_seeds_build_at_each_size_and_resolution(size_m, res):
    for seed in range(4):
        _check(seed, size_m, res)


@pytest.mark.parametrize(("size_m", "res"), list(itertools.product((3.5, 8.0, 24.0), (0.05, 1 / 16, 0.2))))
def test_real_style_builds_at_each_size_and_resolution(size_m, res):
    for seed in range(4):
        _check(seed, size_m, res, "real")


def test_real_style_builds_across_its_own_size_draw():
    # Unclipped, the style's log-normal sizes span its whole range (3.5-24 m sides); every seed builds.
    cfg = HOUSE_STYLES["real"]
    sides = []
    for seed in range(30):
        plan = generate_house(seed, cfg)
        assert free_components(plan.free)[0] == 1, seed
        assert free_components(navigable(plan.free, plan.resolution, cfg.robot_radius_m))[0] == 1, seed
        sides += plan.extent_m
    assert min(sides) < 6.0 and max(sides) > 14.0


@pytest.mark.slow
@pytest.mark.parametrize("style", sorted(HOUSE_STYLES))
@pytest.mark.parametrize(("size_m", "res"), list(itertools.product(SIZES_M, RESOLUTIONS_M)))
def test_every_seed_builds_at_every_size_and_resolution(size_m, res, style):
    for seed in range(40 if res >= 0.04 else 10):
        _check(seed, size_m, res, style)


def test_houses_where_the_old_checks_could_cut_are_unchanged():
    # The pixel checks agree with the old metre checks wherever both can cut (0.05 m: 2.6 m = 52 px
    # exactly), so existing houses stay as they were: these numbers come from the generator before the fix.
    for seed, cfg, res, shape, free in [
        (7, HouseConfig(), 0.05, (302, 347), 94478),
        (11, HouseConfig(), 0.05, (295, 260), 69364),
        (4, HouseConfig(min_extent_m=40, max_extent_m=40), 0.1, (405, 405), 149614),
    ]:
        plan = generate_house(seed, cfg, resolution=res)
        assert (plan.free.shape, int(plan.free.sum())) == (shape, free), seed
