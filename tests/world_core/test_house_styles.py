"""House styles: selecting one in a plan source, what it may change, and that `real` is closer to real plans."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks import houses
from shared.config import ConfigError
from shared.world import HouseConfig, PlanError, generate_house, open_plans
from shared.world.procedural import HOUSE_STYLES
from shared.world.sources import SPLITS


def test_classic_is_the_default_generator_unchanged():
    assert HOUSE_STYLES["classic"] == HouseConfig()
    plain, named = open_plans("procedural:val"), open_plans("procedural:val?style=classic")
    for i in range(3):
        assert np.array_equal(plain.get(i).free, named.get(i).free)
        assert np.array_equal(plain.get(i).rooms, named.get(i).rooms)
    assert plain.get(0).name == f"procedural:{SPLITS['val'][0]}"
    assert named.get(0).name == f"procedural:{SPLITS['val'][0]}?style=classic"


def test_a_style_is_selected_in_the_source_string():
    src = open_plans("procedural:train?style=real")
    assert len(src) == SPLITS["train"][1]
    plan = src.get(3)
    assert plan.name == "procedural:3?style=real"
    assert np.array_equal(plan.free, generate_house(3, HOUSE_STYLES["real"]).free)
    assert not np.array_equal(plan.free, open_plans("procedural:train").get(3).free)
    # HouseConfig fields on top of the style, values parsed as YAML
    tuned = open_plans("procedural:7?style=real&clutter_max=2&open_prob=0.0").get(0)
    want = dataclasses.replace(HOUSE_STYLES["real"], clutter_max=2, open_prob=0.0)
    assert np.array_equal(tuned.free, generate_house(7, want).free)
    assert tuned.name == "procedural:7?style=real&clutter_max=2&open_prob=0.0"


def test_style_splits_use_the_disjoint_seed_ranges():
    names = {split: open_plans(f"procedural:{split}?style=real").get(0).name for split in SPLITS}
    assert names == {s: f"procedural:{first}?style=real" for s, (first, _) in SPLITS.items()}
    a = open_plans("procedural:val?style=real").get(0).free
    b = open_plans("procedural:test?style=real").get(0).free
    assert a.shape != b.shape or not np.array_equal(a, b)


@pytest.mark.parametrize(("source", "message"), [
    ("procedural:val?style=fancy", "unknown house style 'fancy' (known: classic, real)"),
    ("procedural:val?clutter=2", "unknown config key 'plans.clutter'"),
    ("procedural:val?clutter_max=lots", "plans.clutter_max: expected an integer, got 'lots'"),
    ("procedural:val?style", "option 'style' is not of the form key=value"),
    ("procedural:val?=3", "option '=3' is not of the form key=value"),
    ("procedural:val?style=real&style=classic", "option 'style' is given twice"),
    ("procedural:valid?style=real", "expected procedural:train|val|test or procedural:<seed>, got 'valid'"),
    ("procedural:val?style=real&open_prob=1.5", "open_prob: must be in [0, 1], got 1.5"),
])
def test_bad_sources_name_the_problem(source, message):
    with pytest.raises(PlanError) as err:
        open_plans(source)
    assert source in str(err.value) and message in str(err.value)


def test_keyword_options_may_not_repeat_source_options():
    assert len(open_plans("procedural:val?style=real", clutter_max=1)) == SPLITS["val"][1]
    with pytest.raises(PlanError, match="clutter_max"):
        open_plans("procedural:val?clutter_max=2", clutter_max=1)


@pytest.mark.parametrize(("kw", "field"), [
    ({"area_median_m2": -1.0}, "area_median_m2"),
    ({"corridor_max_m": 1.0}, "corridor_max_m"),
    ({"wall_max_m": 0.05}, "wall_max_m"),
    ({"wall_max_m": 0.6}, "min_room_m"),
    ({"cut_rooms_max": -1}, "cut_rooms_max"),
    ({"cut_min_rooms": 1}, "cut_min_rooms"),
    ({"leaf_prob": -0.1}, "leaf_prob"),
])
def test_house_config_rejects_bad_values(kw, field):
    with pytest.raises(ConfigError, match=field):
        HouseConfig(**kw)


def test_real_style_changes_what_it_says():
    real = HOUSE_STYLES["real"]
    plans = [generate_house(s, real) for s in range(20)]
    assert all(p.free_m2 < 0.9 * 24 * 24 for p in plans)
    walls = {int(round(real.wall_m / 0.05)), int(round(real.wall_max_m / 0.05))}
    assert walls == {2, 3}
    outlines = [p.free.sum() / p.free.size for p in plans]
    assert min(outlines) < 0.7  # cut-out outlines, not only rectangles


def test_real_style_is_closer_to_the_real_plans_than_classic(data_dir):
    # The headline of docs/world.md on fresh seeds (the fit used procedural:train): the mean KS statistic
    # over the layout statistics, against the 30 real plans.
    real = houses.samples(houses.measure(open_plans(str(data_dir / "floorplans"), 0.05), 30))
    ks = {}
    for style in ("classic", "real"):
        values = houses.samples(houses.measure(open_plans(f"procedural:test?style={style}"), 12))
        ks[style] = houses.distances(values, real)["mean_ks"]
    assert ks["real"] < 0.7 * ks["classic"], ks
