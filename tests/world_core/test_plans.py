"""Floor plans: the procedural generator, the HouseExpo and image loaders, plan sources and their errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from shared.world import HouseConfig, PlanError, generate_house, load_houseexpo, load_image, open_plans
from shared.world.geometry import free_components, navigable
from shared.world.sources import SPLITS


def test_generator_is_deterministic_and_seeds_differ():
    a, b, c = generate_house(5), generate_house(5), generate_house(6)
    assert np.array_equal(a.free, b.free) and np.array_equal(a.rooms, b.rooms)
    assert a.free.shape != c.free.shape or not np.array_equal(a.free, c.free)
    assert a.name == "procedural:5"


@pytest.mark.parametrize("clutter", [0, 3])
def test_generated_houses_are_connected_multi_room(clutter):
    cfg = HouseConfig(clutter_max=clutter)
    for seed in range(40):
        plan = generate_house(seed, cfg)
        assert free_components(plan.free)[0] == 1, seed
        # every room is reachable by the robot, not only by a ray
        assert free_components(navigable(plan.free, plan.resolution, 0.18))[0] == 1, seed
        rooms = np.unique(plan.rooms[plan.free])
        assert len(rooms[rooms >= 0]) >= 2, seed
        w, h = plan.extent_m
        assert 8.0 <= w <= 20.6 and 8.0 <= h <= 20.6


def test_house_extent_and_resolution_follow_config():
    plan = generate_house(1, HouseConfig(min_extent_m=30, max_extent_m=30), resolution=0.1)
    assert plan.resolution == 0.1
    assert all(abs(e - 30.5) < 0.6 for e in plan.extent_m)


def test_splits_are_disjoint():
    ranges = [range(first, first + n) for first, n in SPLITS.values()]
    for i, a in enumerate(ranges):
        for b in ranges[i + 1:]:
            assert a.stop <= b.start or b.stop <= a.start
    train, val = open_plans("procedural:train"), open_plans("procedural:val")
    assert train.get(0).name == "procedural:0"
    assert val.get(0).name == f"procedural:{SPLITS['val'][0]}"
    assert len(open_plans("procedural:42")) == 1


def test_plan_source_caches_and_samples():
    src = open_plans("procedural:test", clutter_max=0)
    assert src.get(3) is src.get(3)
    rng = np.random.default_rng(0)
    assert src.sample(rng).name.startswith("procedural:2000")
    with pytest.raises(IndexError):
        src.get(len(src))


def test_houseexpo_loader_on_real_plans(data_dir):
    files = sorted((data_dir / "houseexpo").glob("*.json"))
    assert len(files) == 5
    for f in files:
        plan = load_houseexpo(f, 0.05)
        data = json.loads(f.read_text())
        verts = np.asarray(data["verts"])
        x, y = verts[:, 0], verts[:, 1]
        polygon_m2 = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
        # the outline itself becomes 1-px walls, so the raster is a bit smaller than the polygon
        assert 0.8 * polygon_m2 < plan.free_m2 <= polygon_m2 * 1.02, f.name
        assert free_components(plan.free)[0] >= 1
        assert (plan.rooms[plan.free] >= 0).all()  # boxes, then one room per leftover component
        assert len(np.unique(plan.rooms[plan.free])) >= min(data["room_num"], 2)
    src = open_plans(str(data_dir / "houseexpo"), 1 / 16)
    assert len(src) == 5 and src.get(0).resolution == 1 / 16


def test_houseexpo_interior_slit_walls_survive_rasterisation(tmp_path):
    # a square with a 1 cm slit from the bottom edge up to 70 %: the slit must stay a wall
    verts = [[0, 0], [2.0, 0], [2.0, 2.0], [1.005, 2.0], [1.005, 0.6], [0.995, 0.6], [0.995, 2.0], [0, 2.0]]
    f = tmp_path / "slit.json"
    f.write_text(json.dumps({"verts": verts, "id": "slit"}))
    plan = load_houseexpo(f, 0.05)
    col = int(round((1.0 - 0.0) / 0.05)) + 2  # x = 1.0 m plus the 2-px margin
    rows = slice(int(0.8 / 0.05) + 2, int(1.9 / 0.05) + 2)
    assert not plan.free[rows, col - 1 : col + 1].all(axis=1).any()  # a wall pixel in every row
    assert free_components(plan.free)[0] == 1  # connected below the slit's end


def test_image_loader_matches_index(data_dir):
    index = json.loads((data_dir / "floorplans" / "index.json").read_text())
    for entry in index[:10]:
        plan = load_image(data_dir / "floorplans" / f"{entry['id']}.png", 0.05)
        assert plan.free.shape == (entry["h"], entry["w"])
        assert plan.free_m2 == pytest.approx(entry["free_m2"], rel=1e-9)
        assert free_components(plan.free)[0] == entry["comps"]
        assert plan.rooms.max() >= 1  # split at doors into several rooms
    src = open_plans(str(data_dir / "floorplans"))  # index.json in the folder is not a plan
    assert len(src) == 30


def test_malformed_files_name_file_and_problem(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(PlanError, match=r"bad\.json: invalid JSON"):
        load_houseexpo(bad)
    missing = tmp_path / "missing.json"
    missing.write_text(json.dumps({"id": "x"}))
    with pytest.raises(PlanError, match=r"missing\.json: missing field 'verts'"):
        load_houseexpo(missing)
    flat = tmp_path / "flat.json"
    flat.write_text(json.dumps({"verts": [[0, 0], [1, 0], [2, 0]]}))
    with pytest.raises(PlanError, match=r"flat\.json: .*no free space"):
        load_houseexpo(flat)
    shape = tmp_path / "shape.json"
    shape.write_text(json.dumps({"verts": [[0, 0, 1], [1, 0, 2]]}))
    with pytest.raises(PlanError, match=r"shape\.json: field 'verts'"):
        load_houseexpo(shape)
    black = tmp_path / "black.png"
    cv2.imwrite(str(black), np.zeros((10, 10), np.uint8))
    with pytest.raises(PlanError, match=r"black\.png: .*no free"):
        load_image(black, 0.05)
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not a png at all")
    with pytest.raises(PlanError, match=r"junk\.png: unreadable image"):
        load_image(junk, 0.05)
    with pytest.raises(PlanError, match=r"nowhere: no such file"):
        open_plans(str(tmp_path / "nowhere"))
    with pytest.raises(PlanError, match=r"procedural:banana"):
        open_plans("procedural:banana")
    with pytest.raises(PlanError, match=r"unknown config key 'plans.colour'"):
        open_plans("procedural:train", colour=1)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(PlanError, match=r"empty: folder holds no"):
        open_plans(str(empty))


def test_clutter_only_removes_free_space_and_corners_vary_the_outline():
    smaller, l_shaped = 0, 0
    for seed in range(20):
        plain = generate_house(seed, HouseConfig(clutter_max=0))
        cluttered = generate_house(seed, HouseConfig(clutter_max=3))
        assert plain.free.shape == cluttered.free.shape
        assert not (cluttered.free & ~plain.free).any()
        smaller += int(cluttered.free.sum() < plain.free.sum())
        h, w = plain.free.shape
        corners = [plain.free[3:h // 4, 3:w // 4], plain.free[3:h // 4, -w // 4:-3],
                   plain.free[-h // 4:-3, 3:w // 4], plain.free[-h // 4:-3, -w // 4:-3]]
        l_shaped += int(any(not c.any() for c in corners))
    assert smaller >= 10
    assert 2 <= l_shaped <= 16
