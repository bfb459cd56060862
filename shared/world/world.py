"""ExploreWorld: the plain (non-gym) low-level exploration world.

    world = ExploreWorld(WorldConfig(), open_plans("procedural:train"), seed=0)
    obs = world.reset(seed=1)
    while True:
        obs, reward, terminated, truncated, info = world.step(action)   # 0 forward, 1 left, 2 right
        if terminated or truncated:
            break
    world.metrics()          # coverage curve every 25 steps, AUC, steps to 90 %, collisions, path length

Every scan marks the true explored mask (plan frame, from the true pose) and the agent's own map (map
frame, readings placed at the odometry estimate: ``AgentMap.place_scans``). Both updates touch only the
cells the rays walked, so a step costs the same in a 10 m and a 40 m house. The scans along one step's motion
(``robot.sense_every_m/deg``) are cast and placed together once the motion is done: both updates are unions
(obstacles sticky), so the maps equal those of scanning one pose after the other. Both run in compiled kernels
where numba loads (``shared/world/kernels.py``), else in numpy: the same bits either way.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import cv2
import numpy as np

from shared.world import kernels
from shared.world.config import WorldConfig
from shared.world.floorplan import FloorPlan
from shared.world.localmap import FrameStack, egocentric
from shared.world.maps import AgentMap, MapGrid, downscale, plan_to_map_affine, resample_to_map
from shared.world.metrics import CoverageTracker
from shared.world.plancache import PlanCache, plan_cache
from shared.world.raycast import Cast, RayTable, cast_rows, prefix_mask, ray_table, visible
from shared.world.robot import FORWARD, commanded_motion, to_robot, to_world, wrap
from shared.world.scanpatch import scan_patcher
from shared.world.sources import PlanSource, open_plans
from shared.world.walls import WallCompass


class ExploreWorld:
    """Plain (non-gym) low-level world. Actions: 0 forward, 1 turn left, 2 turn right."""

    def __init__(self, cfg: WorldConfig | None = None, plans: PlanSource | None = None, seed: int = 0):
        self.cfg = cfg = cfg or WorldConfig()
        self.plans = plans if plans is not None else open_plans("procedural:train")
        self.grid = MapGrid(cfg.map.size, cfg.map.resolution)
        self._rng = np.random.default_rng(seed)
        self._caches: OrderedDict[int, PlanCache] = OrderedDict()
        s = cfg.sensor
        self._map_table = ray_table(cfg.map.resolution, s.range_m)
        self._camera = None
        if cfg.camera.rgb or cfg.camera.depth:
            from shared.world.render import Camera

            self._camera = Camera(cfg.camera)
        self.plan: FloorPlan | None = None
        self.steps = 0
        self.last_gain = 0.0  # the last step's reward before any collision penalty (cfg.reward)

    # ------------------------------------------------------------------ set-up
    def _rays(self, res: float) -> None:
        """Sensor rays: dense enough that neighbours are <= 1 cell apart at full range, >= ``beams``."""
        s = self.cfg.sensor
        fov = math.radians(s.fov_deg)
        n = max(s.beams, int(math.ceil(fov * s.range_m / min(res, self.cfg.map.resolution))) + 1)
        full = s.fov_deg >= 360
        self._offsets = (np.arange(n) * (fov / n) - math.pi if full
                         else np.linspace(-fov / 2, fov / 2, n))
        self._offset_bins = self._table.bins(self._offsets)  # beams relative to the heading, in bins
        self._obs_pick = np.rint(np.linspace(0, n - 1, s.beams)).astype(np.int64) if n != s.beams else None
        sp = self.cfg.scan_patch
        self._patcher = scan_patcher(sp, self._offsets, s.range_m) if sp.enabled else None
        # the compass reads the fan's ``beams`` (the 'scan' observation's), not the denser mapping rays
        self._compass_pick = slice(None) if self._obs_pick is None else self._obs_pick
        self._compass = WallCompass(self._offsets[self._compass_pick]) if self.cfg.wall_compass else None

    def _cache_for(self, plan: FloorPlan) -> PlanCache:
        key = id(plan)
        cache = self._caches.get(key)
        if cache is None or cache.plan is not plan:
            pad = ray_table(plan.resolution, self.cfg.sensor.range_m).pad
            if self._camera is not None:
                pad = max(pad, self._camera.table(plan.resolution).pad)
            cache = plan_cache(plan, pad, self.cfg.robot.radius_m)
            self._caches[key] = cache
            if len(self._caches) > 32:
                self._caches.popitem(last=False)
        self._caches.move_to_end(key)
        return cache

    def reseed_noise(self, seed: int | list[int]) -> None:
        """A new random stream for the actuation and odometry noise from here on (a copy's other future)."""
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None, plan: FloorPlan | None = None,
              start: tuple[float, float, float] | None = None) -> dict[str, np.ndarray]:
        """New episode: ``plan`` (else sampled), ``start`` = plan-frame (x, y, theta) (else sampled)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        rng = self._rng
        if plan is None:
            plan = self.plans.sample(rng)
        self.plan = plan
        self._pc = pc = self._cache_for(plan)
        self._table: RayTable = ray_table(plan.resolution, self.cfg.sensor.range_m)
        self._rays(plan.resolution)
        res = plan.resolution
        if start is None:
            cell = int(pc.start_cells[rng.integers(len(pc.start_cells))])
            r, c = divmod(cell, plan.free.shape[1])
            self._x, self._y = (c + 0.5) * res, (r + 0.5) * res
            self._theta = float(rng.uniform(-math.pi, math.pi))
        else:
            x, y, th = (float(v) for v in start)
            if pc.body.margin(x, y) < 0:
                raise ValueError(f"{plan.name}: start {start} is not free with clearance >= the robot radius")
            self._x, self._y, self._theta = x, y, wrap(th)
        self._explorable_padded, self._explorable_cells = pc.explorable(self._x, self._y)
        # Map origin (plan metres) snapped to the map grid, so the start sits in the centre cell and, at equal
        # resolutions, map cells coincide with plan cells.
        mres = self.grid.resolution
        self.map_origin_m = np.floor((self._xy - self.grid.centre_m) / mres + 1e-9) * mres
        self._ox, self._oy = float(self.map_origin_m[0]), float(self.map_origin_m[1])
        self.odom_pose = np.array([*(self._xy - self.map_origin_m), self._theta])
        # Without odometry noise on a map grid that coincides with the plan grid, the agent's walks are the
        # true scan's walks: reuse them.
        self._exact_odometry = (not self.cfg.noise.odometry and self._map_table is self._table
                                and np.allclose(self.map_origin_m / res, np.rint(self.map_origin_m / res)))
        self._explored_padded = np.zeros(pc.wall_padded.shape, bool)
        self._explored_flat = self._explored_padded.reshape(-1)
        self._stamp = np.empty(self._explored_flat.size, np.intp)
        self._new = np.empty(self._explored_flat.size, np.intp)  # the kernel's newly explored cells
        self._prefix = prefix_mask(self._table.length)
        self._map_prefix = prefix_mask(self._map_table.length)
        self.agent_map = AgentMap(self.grid, self._map_table.pad + 1)
        origin_cells = np.rint(self.map_origin_m / res).astype(np.int64)  # used only when exact
        d = self.agent_map.pad - pc.pad
        self._shift = (d - origin_cells[1], d - origin_cells[0])
        self._wall_map: np.ndarray | None = None
        self._covered = 0
        self.steps = 0
        self.last_gain = 0.0
        self.scans = 0  # range scans cast this episode (more than steps when sensing along motions)
        self.collisions = 0
        self.path_length = 0.0
        self._done = False
        self._sense_at([(self._x, self._y, self._theta)], [self.odom_pose])
        self._tracker = CoverageTracker(self.explorable_m2, 25, self.cfg.max_steps)
        self._tracker.update(0, self.coverage, self.covered_m2)
        self._stack = FrameStack(self.cfg.local_map.stack)
        return self._observe(reset=True)

    # ------------------------------------------------------------------ sensing
    def _sense_at(self, poses: list[tuple[float, float, float]], odom_poses: list[np.ndarray]) -> None:
        """Scans from true plan-frame ``poses`` (x, y, theta), the agent placing each at its odometry pose."""
        self.scans += len(poses)
        pc, t, res = self._pc, self._table, self.plan.resolution
        ob = self._offset_bins
        bases, bins, corr = [], [], []
        for x, y, th in poses:
            c, r = int(x / res), int(y / res)
            bases.append((r + pc.pad) * pc.width + c + pc.pad)
            b = t.fan(th, ob)
            bins.append(b)
            corr.append(t.cs.take(b, axis=0) @ (x - (c + 0.5) * res, y - (r + 0.5) * res))
        k = kernels.active()
        hits = self._explore(bases, bins, corr) if k is None else self._explore_compiled(k, bases, bins, corr)
        self._last = hits if len(poses) == 1 else hits.tail(len(ob))
        if not self._exact_odometry:
            self.agent_map.place_scans(self._map_table, self._map_prefix, odom_poses, ob, hits.ranges, hits.hit)

    def _explore(self, bases: list, bins: list, corr: list) -> Cast:
        """Casts the true scans (flat origin cell, fan bins and range corrections per scan) and marks what
        they saw: the explored mask, the coverage, and the agent's map where odometry is exact."""
        pc, t = self._pc, self._table
        if len(bases) == 1:
            hits = cast_rows(t, pc.wall_flat, pc.width, bases[0], corr[0], bins[0])
        else:
            hits = cast_rows(t, pc.wall_flat, pc.width, np.repeat(np.asarray(bases, np.intp), len(bins[0])),
                             np.concatenate(corr), np.concatenate(bins))
        vis = visible(hits, self._prefix)
        new = vis[~self._explored_flat.take(vis)]
        if new.size:
            self._explored_flat[new] = True
            order = np.arange(new.size)
            self._stamp[new] = order
            uniq = new[self._stamp[new] == order]  # one survivor per distinct cell, whatever the write order
            self._covered += int(np.count_nonzero(self._explorable_padded.reshape(-1).take(uniq)))
            if self._exact_odometry:
                self.agent_map.copy_cells(new, pc.wall_flat, pc.width, self._shift)
        return hits

    def _explore_compiled(self, k, bases: list, bins: list, corr: list) -> Cast:
        """:meth:`_explore` in one pass of the compiled kernel (shared/world/kernels.py), the same bits."""
        pc, t, n = self._pc, self._table, len(bins[0])
        m = len(bases) * n
        hits = Cast(np.empty(m, np.int64), np.empty(m, bool), np.empty(m), None)
        one = len(bases) == 1
        n_new, covered = k.cast_explore(
            pc.wall_flat, t.flat(pc.width, np.int32), t.dist, bins[0] if one else np.concatenate(bins),
            np.repeat(np.asarray(bases, np.int64), n), corr[0] if one else np.concatenate(corr), t.max_range,
            self._explored_flat, self._explorable_padded.reshape(-1), hits.first, hits.hit, hits.ranges, self._new)
        self._covered += covered
        if n_new and self._exact_odometry:
            self.agent_map.copy_cells(self._new[:n_new], pc.wall_flat, pc.width, self._shift)
        return hits

    def _observe(self, reset: bool = False) -> dict[str, np.ndarray]:
        cfg = self.cfg
        obs: dict[str, np.ndarray] = {}
        if cfg.sensor.enabled:
            rng = self._last.ranges
            obs["scan"] = (rng if self._obs_pick is None else rng[self._obs_pick]).astype(np.float32)
        if cfg.odometry_obs:
            obs["odometry"] = self.odom_pose.astype(np.float32)
        if self._patcher is not None:  # the current scan alone, robot frame: no pose, no map
            obs["scan_patch"] = self._patcher.patch(self._last.ranges, self._last.hit)
        if self._compass is not None:  # the scan's wall direction mod 90 deg, robot frame (walls.py)
            pick = self._compass_pick
            obs["scan_walls"] = self._compass(self._last.ranges[pick], self._last.hit[pick])
        if cfg.local_map.enabled:
            am = self.agent_map
            frame = egocentric(am.code_padded, self.odom_pose, self.grid.resolution, am.pad, cfg.local_map)
            obs["local_map"] = self._stack.reset(frame) if reset else self._stack.push(frame)
        if self._camera is not None:
            pc = self._pc
            rgb, depth = self._camera.render(pc, self._xy, self._theta, self.plan.resolution)
            if cfg.camera.rgb:
                obs["rgb"] = rgb
            if cfg.camera.depth:
                obs["depth"] = depth
        return obs

    # ------------------------------------------------------------------ motion
    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        if self.plan is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over (terminated or truncated): call reset()")
        action = int(action)
        cfg, noise = self.cfg, self.cfg.noise
        fwd, right, dth = commanded_motion(action, cfg.robot, noise if noise.actuation else None, self._rng)
        every_m, every_deg = cfg.robot.sense_every_m, cfg.robot.sense_every_deg
        if action == FORWARD:
            k = math.ceil(abs(fwd) / every_m) if every_m > 0 else 1
        else:
            k = math.ceil(abs(math.degrees(dth)) / every_deg) if every_deg > 0 else 1
        k = max(k, 1)
        before = self.coverage
        collided = False
        dx, dy = to_world(self._theta, fwd / k, right / k)
        body = self._pc.body
        poses, odom_poses = [], []
        for _ in range(k):
            x, y = self._x, self._y
            nx, ny, blocked = body.sweep(x, y, dx, dy)
            self.path_length += math.hypot(nx - x, ny - y)
            delta = to_robot(self._theta, nx - x, ny - y)
            self._x, self._y = nx, ny
            self._theta = wrap(self._theta + dth / k)
            self._odometry(*delta, dth / k, k)
            poses.append((self._x, self._y, self._theta))
            odom_poses.append(self.odom_pose)
            if blocked:
                collided = action == FORWARD  # a turn's drift may be blocked; it still turns in place
                break
        self._sense_at(poses, odom_poses)
        self.steps += 1
        self.collisions += int(collided)
        cov = self.coverage
        gain = cov - before
        if cfg.reward == "coverage_auc":  # this step's share of the AUC: cov_t counts for the T - t rest
            gain *= (cfg.max_steps - (self.steps - 1) - 0.5) / cfg.max_steps
        self.last_gain = gain
        reward = gain - (cfg.collision_penalty if collided else 0.0)
        terminated = cov >= cfg.goal_coverage - 1e-12
        truncated = self.steps >= cfg.max_steps
        self._done = terminated or truncated
        self._tracker.update(self.steps, cov, self.covered_m2)
        info = {"collision": collided, "coverage": cov, "covered_m2": self.covered_m2, "steps": self.steps}
        return self._observe(), float(reward), bool(terminated), bool(truncated), info

    def _odometry(self, fwd: float, right: float, dth: float, k: int) -> None:
        """Integrates the measured motion (true motion + Gaussian noise, std split over ``k`` sub-steps)."""
        noise = self.cfg.noise
        if noise.odometry:
            s = 1.0 / math.sqrt(k)
            fwd += self._rng.normal(0.0, noise.odom_trans_std_m * s)
            right += self._rng.normal(0.0, noise.odom_trans_std_m * s)
            dth += math.radians(self._rng.normal(0.0, noise.odom_rot_std_deg * s))
            ox, oy, oth = self.odom_pose.tolist()
            mx, my = to_world(oth, fwd, right)
            self.odom_pose = np.array([ox + mx, oy + my, wrap(oth + dth)])
        else:  # exact: the caller has already moved the robot; mirror the true pose
            self.odom_pose = np.array([self._x - self._ox, self._y - self._oy, self._theta])

    # ------------------------------------------------------------------ read-only state
    @property
    def _xy(self) -> np.ndarray:
        return np.array([self._x, self._y])

    @property
    def done(self) -> bool:
        """The episode is over (terminated or truncated): step() raises until reset()."""
        return self._done

    @property
    def true_pose(self) -> np.ndarray:
        """(x, y, theta) in the map frame (metres, radians)."""
        return np.array([self._x - self._ox, self._y - self._oy, self._theta])

    @property
    def plan_pose(self) -> np.ndarray:
        """(x, y, theta) in the plan frame (metres), for renderers that draw on the plan."""
        return np.array([self._xy[0], self._xy[1], self._theta])

    @property
    def explored(self) -> np.ndarray:
        """bool [H, W] plan-frame mask of every cell the sensor has seen (walls included)."""
        p = self._pc.pad
        return self._explored_padded[p:-p, p:-p]

    @property
    def explorable(self) -> np.ndarray:
        p = self._pc.pad
        return self._explorable_padded[p:-p, p:-p]

    @property
    def explorable_m2(self) -> float:
        return self._explorable_cells * self.plan.resolution**2

    @property
    def coverage(self) -> float:
        return self._covered / self._explorable_cells

    @property
    def covered_m2(self) -> float:
        return self._covered * self.plan.resolution**2

    @property
    def last_scan(self) -> np.ndarray:
        """Ranges (m) of every mapping ray of the latest scan, left to right."""
        return self._last.ranges

    def true_map(self, size: int | None = None) -> np.ndarray:
        """uint8 [2, S, S] {0, 1}: obstacles inside the explored area, explored mask; on the map grid."""
        pc = self._pc
        res, mres = self.plan.resolution, self.grid.resolution
        affine = plan_to_map_affine(res, mres, self.map_origin_m + pc.pad * res)
        expl = resample_to_map(self._explored_padded.view(np.uint8), affine, self.grid.size)
        if mres > res * 1.01:
            # Coarser map: a cell holds an obstacle (and is explored) if any seen wall pixel lies in it;
            # sampling cell centres alone would miss thin walls.
            k = int(math.ceil(mres / res))
            seen = (pc.wall_padded & self._explored_padded).view(np.uint8)
            obst = resample_to_map(cv2.dilate(seen, np.ones((k, k), np.uint8)), affine, self.grid.size)
            expl |= obst
        else:
            if self._wall_map is None:
                self._wall_map = resample_to_map(pc.wall_padded.view(np.uint8), affine, self.grid.size)
            obst = self._wall_map & expl
        return downscale(np.stack([obst, expl]), size or self.grid.size)

    def metrics(self) -> dict:
        return self._tracker.summary(self.collisions, self.path_length)
