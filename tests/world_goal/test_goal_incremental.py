"""GoalEnv updates the planner's map only where the agent's map changed; that equals a full update."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.speck_filter import drop_specks_whole
from shared.config import ConfigError
from shared.world.baselines import RandomGoalAgent
from shared.world.config import MapConfig, NoiseConfig, WorldConfig
from shared.world.goal import GoalConfig, GoalEnv, PoseCorrection
from shared.world.goal_planning import drop_specks
from shared.world.planner import dilate
from shared.world.planner_config import PlannerConfig
from shared.world.sources import open_plans
from shared.world.world import ExploreWorld

SMALL = {"min_extent_m": 6.0, "max_extent_m": 8.0}


@pytest.mark.parametrize(("noise", "supplied", "specks", "correction", "memory", "union"),
                         [(False, False, 0, None, 0, True), (True, True, 0, None, 0, True),
                          (True, False, 6, None, 0, True), (True, True, 6, (0.31, -0.17, 0.12), 0, True),
                          (True, True, 6, (0.31, -0.17, 0.12), 3, True),
                          (True, True, 6, (0.31, -0.17, 0.12), 0, False)],
                         ids=["exact_own_map", "noisy_planning_map", "noisy_own_map_without_specks",
                              "planning_map_with_own_obstacles_moved_by_a_correction",
                              "planning_map_with_recent_own_obstacles_moved",
                              "planning_map_alone_with_a_correction"])
def test_incremental_planner_map_equals_full_updates(noise, supplied, specks, correction, memory, union):
    plans = open_plans("procedural:val", **SMALL)
    wcfg = WorldConfig(map=MapConfig(size=240), noise=NoiseConfig(odometry=noise, actuation=noise))
    envs = []
    for incremental in (True, False):
        env = GoalEnv(ExploreWorld(wcfg, plans), GoalConfig(planner=PlannerConfig(speck_cells=specks),
                                                            union_memory=memory, union_own_obstacles=union))
        env.incremental_map = incremental
        env.reset(seed=5, plan=plans.get(2))
        envs.append(env)
    agent = RandomGoalAgent(seed=1)
    agent.reset(envs[0])
    for _ in range(8 if not specks else 16):
        goal = agent.act({}, envs[0])
        infos = []
        for env in envs:
            planning = env.world.agent_map.as_array()[:, ::2, ::2] if supplied else None  # a coarser "decoded" map
            *_, info = env.step(goal, planning_map=planning, pose_correction=correction)
            infos.append(info)
        a, b = infos
        np.testing.assert_array_equal(a["truth"]["frames"]["true_pose"], b["truth"]["frames"]["true_pose"])
        assert a["planner"] == b["planner"] and a["target_cell"] == b["target_cell"]
        np.testing.assert_array_equal(envs[0].planner.traversable, envs[1].planner.traversable)
    # The incremental map is the dilation of what the agent knows now (plus its collision marks).
    env = envs[0]
    if not supplied:
        env._sync_planner(None, False, full=False)  # take in the interval's last scan
        own = env.world.agent_map.obstacle
        blocked = (drop_specks(own, specks) if specks else own) | env.collision_map
        np.testing.assert_array_equal(env.planner.traversable, ~dilate(blocked, env.planner.radius_cells))


def test_drop_specks_keeps_walls_and_edge_pieces():
    m = np.zeros((20, 20), bool)
    m[5, 2:15] = True  # a wall: 13 cells
    m[10, 10] = m[11, 11] = True  # one 8-connected speck of 2 cells
    m[0, 0] = True  # a single cell at the window's top-left corner
    out = drop_specks(m, 6)
    assert out[5, 2:15].all() and not out[10, 10] and not out[11, 11] and not out[0, 0]
    kept = drop_specks(m, 6, edges=(True, False, False, False))  # the window continues upwards: keep the corner
    assert kept[0, 0] and not kept[10, 10]
    assert drop_specks(m, 1) is m or (drop_specks(m, 1) == m).all()


def test_drop_specks_on_the_bounding_box_equals_labelling_the_whole_mask():
    rng = np.random.default_rng(0)
    for trial in range(300):
        h, w = rng.integers(1, 40, size=2)
        m = np.zeros((h, w), bool)
        r0, c0 = rng.integers(0, h), rng.integers(0, w)  # obstacles in a random sub-box, sometimes at the edges
        r1, c1 = rng.integers(r0, h + 1), rng.integers(c0, w + 1)
        m[r0:r1, c0:c1] = rng.random((r1 - r0, c1 - c0)) < rng.choice([0.05, 0.2, 0.5])
        edges = tuple(bool(e) for e in rng.integers(0, 2, size=4))
        n = int(rng.integers(1, 8))
        got = drop_specks(m, n, edges)
        np.testing.assert_array_equal(got, drop_specks_whole(m, n, edges), err_msg=f"trial {trial}")
        assert got.dtype == bool and (m.any() or got is m)
    assert drop_specks(np.zeros((5, 5), bool), 6).sum() == 0


def test_a_speck_in_a_doorway_no_longer_closes_it():
    from shared.world.fields import geodesic_distance

    wall = np.zeros((40, 40), bool)
    wall[:, 20] = True
    wall[15:25, 20] = False  # a 10-cell doorway
    wall[19, 20] = True  # odometry drift left one obstacle cell in it
    for specks, open_ in ((0, False), (4, True)):
        obstacle = drop_specks(wall, specks) if specks else wall
        free = ~dilate(obstacle, 4.6)
        d = geodesic_distance(free, (20, 5))
        assert bool(np.isfinite(d[20, 35])) == open_


def test_specks_are_dropped_from_the_classical_map_only():
    plans = open_plans("procedural:val", **SMALL)
    wcfg = WorldConfig(map=MapConfig(size=240), noise=NoiseConfig(odometry=False, actuation=False))
    masks = {}
    for specks in (0, 6):
        env = GoalEnv(ExploreWorld(wcfg, plans), GoalConfig(planner=PlannerConfig(speck_cells=specks)))
        env.reset(seed=5, plan=plans.get(2))
        code = env.world.agent_map.code
        rr, cc = np.nonzero(code == 0)  # a free cell far from any obstacle gets a one-cell speck
        far = [(r, c) for r, c in zip(rr, cc) if not (code[r - 3:r + 4, c - 3:c + 4] == 2).any()]
        r, c = far[len(far) // 2]
        code[r, c] = 2
        supplied = np.zeros((2, 240, 240), np.float32)
        supplied[1] = 1.0
        supplied[0, r, c] = 1.0
        masks[specks] = (env.planning_masks()[0][r, c], env.planning_masks(supplied)[0][r, c])
    assert masks[0] == (True, True)
    assert masks[6] == (False, True)  # the network's map is not cleaned


def _env_with_own_map():
    plans = open_plans("procedural:val", **SMALL)
    wcfg = WorldConfig(map=MapConfig(size=240), noise=NoiseConfig(odometry=False, actuation=False))
    env = GoalEnv(ExploreWorld(wcfg, plans), GoalConfig(planner=PlannerConfig(speck_cells=0)))
    env.reset(seed=5, plan=plans.get(2))
    empty = np.zeros((2, 240, 240), np.float32)  # a supplied map with no obstacle: the union shows the own ones
    return env, empty


def test_the_own_obstacles_join_a_supplied_map_in_the_belief_frame():
    env, empty = _env_with_own_map()
    own = env.world.agent_map.obstacle
    assert own.sum() > 50
    env.pose_correction = PoseCorrection(0.5, -0.25, 0.0)  # belief = odometry + 10 columns, - 5 rows (0.05 m)
    moved = env.planning_masks(empty)[0]
    np.testing.assert_array_equal(moved[:-5, 10:], own[5:, :-10])
    assert not moved[:, :10].any() and not moved[-5:].any()
    # A rotation: each own obstacle cell's centre, moved by the correction, lands on (or next to) a moved cell.
    c = PoseCorrection(0.2, -0.4, 0.15)
    env.pose_correction = c
    moved = env.planning_masks(empty)[0]
    rr, cc = np.nonzero(own)
    hits = 0
    for r, col in zip(rr, cc):
        x, y, _ = c.apply(((col + 0.5) * 0.05, (r + 0.5) * 0.05, 0.0))
        br, bc = int(y / 0.05), int(x / 0.05)
        if 1 <= br < 239 and 1 <= bc < 239:
            hits += bool(moved[br - 1:br + 2, bc - 1:bc + 2].any())
        else:
            hits += 1
    assert hits == len(rr)
    assert abs(int(moved.sum()) - int(own.sum())) <= 0.1 * own.sum()  # nearest cells: about as many cells
    env.pose_correction = PoseCorrection()  # the identity: the own obstacles exactly
    np.testing.assert_array_equal(env.planning_masks(empty)[0], own)


def test_union_memory_keeps_only_recently_seen_own_obstacles():
    plans = open_plans("procedural:val", **SMALL)
    wcfg = WorldConfig(map=MapConfig(size=240), noise=NoiseConfig(odometry=False, actuation=False))
    env = GoalEnv(ExploreWorld(wcfg, plans), GoalConfig(planner=PlannerConfig(speck_cells=0), union_memory=2))
    env.reset(seed=5, plan=plans.get(2))
    first = env.world.agent_map.obstacle.copy()  # the first scan's walls (decision 0)
    empty = np.zeros((2, 240, 240), np.float32)
    np.testing.assert_array_equal(env.planning_masks(empty)[0], first)
    agent = RandomGoalAgent(seed=1)
    agent.reset(env)
    for _ in range(4):
        env.step(agent.act({}, env), planning_map=empty)
    env._sync_planner(empty, False, full=False)  # stamp the last scan's walls
    now = env.world.agent_map.obstacle
    union = env.planning_masks(empty)[0]
    assert not (union & first).any()  # seen at decision 0, forgotten after 2 decisions
    assert union.any(), np.bincount(env._obstacle_since[now])
    assert not (union & ~now & ~env.collision_map).any()
    since = env._obstacle_since
    np.testing.assert_array_equal(union, (now & (since > env._decision - 2)) | env.collision_map)
    # the classical planner keeps every wall
    np.testing.assert_array_equal(env.planning_masks()[0], now | env.collision_map)
    with pytest.raises(ConfigError, match="goal.union_memory"):
        GoalConfig(union_memory=-1)


def test_the_union_redoes_only_the_box_of_new_own_walls():
    # Within a decision the supplied map and the correction are fixed, and the own map's obstacles are sticky:
    # a step that adds no own obstacle cell (and no collision mark) leaves the planner's map alone, and one
    # that does redoes only the box of the new walls (grown for the speck filter, moved into the belief frame).
    plans = open_plans("procedural:val", **SMALL)
    wcfg = WorldConfig(map=MapConfig(size=240), noise=NoiseConfig(odometry=True, actuation=True))
    env = GoalEnv(ExploreWorld(wcfg, plans), GoalConfig(planner=PlannerConfig(speck_cells=6), union_memory=3))
    env.reset(seed=5, plan=plans.get(2))
    calls, syncs = [], []
    update, stamp = env.planner.update_map, env._stamp_obstacles

    def spy_update(r0, c0, obstacle, explored=None):
        calls.append((r0, c0, obstacle.shape))
        update(r0, c0, obstacle, explored)

    def spy_stamp(box):
        out = stamp(box)
        syncs.append((box, out, env._marks_box, len(calls)))
        return out

    env.planner.update_map, env._stamp_obstacles = spy_update, spy_stamp
    agent = RandomGoalAgent(seed=1)
    agent.reset(env)
    for _ in range(6):
        env.step(agent.act({}, env), planning_map=np.zeros((2, 120, 120), np.float32),
                 pose_correction=(0.31, -0.17, 0.12))
    quiet = grew = 0
    for i, (walls, stamped, marks, before) in enumerate(syncs):  # walls: the map's box of new obstacle cells
        after = syncs[i + 1][3] if i + 1 < len(syncs) else len(calls)
        if stamped is None and marks is None:
            quiet += 1
            assert after == before, "a step without new walls redid part of the planner's map"
        elif stamped is not None:
            grew += 1
            assert walls is not None and after <= before + 1  # (none at a decision's first step: set_map)
            if after > before:  # the box redone: the stamped cells grown by the speck filter's reach, moved
                h, w = calls[before][2]
                sh, sw = stamped[1] - stamped[0] + 12, stamped[3] - stamped[2] + 12
                assert h * w <= (sh + sw) ** 2, (calls[before], stamped)
    assert quiet > 0 and grew > 0, (quiet, grew)
