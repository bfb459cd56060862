"""The layout statistics of benchmarks/houses.py on plans whose answers are known, and its distances."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from benchmarks import houses
from benchmarks.house_stats import clearance_px, explorable, plan_stats, segment_rooms
from shared.world import HouseConfig, generate_house

RES = 0.05


def _px(m: float) -> int:
    return int(round(m / RES))


def two_rooms(door_m: float = 0.9, wall_m: float = 0.1) -> np.ndarray:
    """Two 4 x 4 m rooms side by side (outer walls outside the raster), a door in the shared wall."""
    w = _px(wall_m)
    free = np.ones((_px(4.0), 2 * _px(4.0) + w), bool)
    free[:, _px(4.0):_px(4.0) + w] = False
    d0 = _px(2.0) - _px(door_m) // 2
    free[d0:d0 + _px(door_m), _px(4.0):_px(4.0) + w] = True
    return np.pad(free, 3)


def rooms_and_corridor() -> np.ndarray:
    """Three 4 x 4 m rooms along an 11.2 m x 1.2 m corridor, each with a 0.9 m door into it."""
    free = np.zeros((_px(6.0), _px(12.4)), bool)
    for k in range(3):
        c0 = _px(0.1) + k * _px(4.1)
        free[_px(0.1):_px(4.1), c0:c0 + _px(4.0)] = True
        free[_px(4.1):_px(4.2), c0 + _px(1.5):c0 + _px(2.4)] = True  # door
    free[_px(4.2):_px(5.4), _px(0.6):_px(11.8)] = True  # corridor
    return free


def test_two_rooms_and_a_door_are_measured():
    s = plan_stats(two_rooms(0.9), RES)
    assert s["rooms"] == 2
    assert s["room_m2"] == pytest.approx([16.0, 16.0], abs=0.6)  # the door's pixels join a room
    assert s["door_m"] == pytest.approx([0.9], abs=RES)
    assert s["wall_median_m"] == pytest.approx(0.1)
    assert s["aspect"] == pytest.approx(8.1 / 4.0, rel=0.01)
    assert s["fill"] > 0.99 and s["reachable_frac"] == 1.0
    assert s["corridor_frac"] == 0.0
    wide = plan_stats(two_rooms(1.5, wall_m=0.15), RES)
    assert wide["door_m"] == pytest.approx([1.5], abs=RES) and wide["wall_median_m"] == pytest.approx(0.15)


def test_an_open_wall_joins_two_rooms():
    free = two_rooms(3.9)  # all but a stub of the shared wall gone
    assert plan_stats(free, RES)["rooms"] == 1


def test_a_corridor_is_found_and_its_width_measured():
    s = plan_stats(rooms_and_corridor(), RES)
    assert s["rooms"] == 4  # three rooms and the corridor
    assert s["corridor_width_m"] == pytest.approx([1.2], abs=0.1)
    assert s["corridor_frac"] == pytest.approx(11.2 * 1.2 / s["explorable_m2"], abs=0.03)
    assert sorted(s["door_m"]) == pytest.approx([0.9] * 3, abs=RES)


def test_explorable_space_is_the_largest_component():
    free = np.pad(two_rooms(0.9), ((0, 40), (0, 0)))
    free[-30:-5, 10:50] = True  # 2.5 m2 apart from the rest: free, but not explorable from the house
    s = plan_stats(free, RES)
    assert s["explorable_m2"] == pytest.approx(32.0 + 0.09, abs=0.05)
    assert s["free_m2"] == pytest.approx(s["explorable_m2"] + 2.5)


def test_reach_counts_what_the_robot_disc_cannot_enter():
    free = np.zeros((90, 110), bool)
    free[5:85, 5:85] = True  # a 4 x 4 m room
    free[30:50, 87:107] = True  # a 1 x 1 m closet behind a 0.1 m wall
    free[38:43, 85:87] = True  # reached through a 0.25 m slot: narrower than the 0.36 m robot
    s = plan_stats(free, RES)
    assert s["explorable_m2"] == pytest.approx(16.0 + 1.0 + 0.025)
    assert s["reachable_frac"] == pytest.approx(16.0 / 17.0, abs=0.01)
    free[35:46, 85:87] = True  # a 0.55 m door: the robot gets in
    assert plan_stats(free, RES)["reachable_frac"] == 1.0


def test_segmentation_finds_the_generators_rooms():
    # Classic houses without clutter: rooms and corridors are rectangles joined by doors, so the
    # segmentation should see the generator's own room count (corridors are rooms of the generator).
    found, true = [], []
    for seed in range(8):
        plan = generate_house(seed, HouseConfig(clutter_max=0))
        main = explorable(plan.free)
        found.append(int(segment_rooms(main, clearance_px(main), RES).max()))
        true.append(len(np.unique(plan.rooms[main & (plan.rooms >= 0)])))
    assert sum(f == t for f, t in zip(found, true)) >= 7 and max(true) >= 12, (found, true)


def test_distances_between_samples():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    assert houses.wasserstein(a, a) == 0.0 and houses.ks(a, a) == 0.0
    assert houses.wasserstein(a, a + 0.5) == pytest.approx(0.5)
    assert houses.ks(a, a + 10) == 1.0
    assert houses.ks([0.0, 1.0], [0.0]) == pytest.approx(0.5)
    assert houses.wasserstein([0.0, 1.0], [0.0]) == pytest.approx(0.5)


def test_the_tool_prints_one_json_object_comparing_sources(tmp_path, capsys):
    for k, door in enumerate((0.9, 1.2)):
        cv2.imwrite(str(tmp_path / f"plan{k}.png"), two_rooms(door).astype(np.uint8) * 255)
    assert houses.main(["--real", str(tmp_path), "--houses", "2",
                        "--sources", "procedural:val,procedural:val?style=real"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["real_plans"] == 2
    assert out["summary"]["real"]["rooms"]["median"] == 2
    assert set(out["distance_to_real"]) == {"procedural:val", "procedural:val?style=real"}
    d = out["distance_to_real"]["procedural:val"]
    assert 0 < d["mean_ks"] <= 1 and d["per_stat"]["rooms"]["ks"] > 0
