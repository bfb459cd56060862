"""World speed: PseudoSLAM-equivalent steps/s, house-size scaling, RGB render rates, reset time, goal mode.

    python -m benchmarks.world            # full run, prints one JSON object
    python -m benchmarks.world --quick    # a few seconds
    python -m benchmarks.world --plans ../shared/data/houseexpo   # the plans of the PseudoSLAM config

The baseline is measured in the same run: ``pseudoslam_style`` below re-implements PseudoSLAM's approach
(per-step numpy ray casting with points sampled along each beam, whole-map array updates and a whole-map
rotation for the local map) on the same plans and actions. PseudoSLAM itself is not a dependency; the
issue's figure for it on this machine (~480 steps/s) is echoed as ``pseudoslam_reported_steps_per_s``.

The PseudoSLAM config runs on the HouseExpo plans of ``--plans`` (default: ``../shared/data/houseexpo``
beside the repository; a missing ``--plans`` is an error). Without ``--plans`` and without that folder it
falls back to ``procedural:test`` and says so (``pseudoslam_plans_fallback``). It is measured with exact
odometry and with odometry noise (``pseudoslam_equiv_odometry_noise_steps_per_s``; the noisy path places
the readings at the drifting odometry pose). Goal mode is measured with the default planner and, on the same
episodes, with the distance field on the map grid (``planner.field_resolution_m = 0``, the planner before the
coarse field) and with the gaps the coarse blocks close planned on the map grid (``planner.gap_field = map_grid``,
the planner before the loose blocks), exact and with odometry noise; ``goal_plan_fraction`` is the planner's
share of a decision (``info["timing"]``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import cv2
import numpy as np

from shared.world import (
    CameraConfig,
    ExploreWorld,
    HouseConfig,
    LocalMapConfig,
    MapConfig,
    NoiseConfig,
    RangeSensorConfig,
    RobotConfig,
    WorldConfig,
    generate_house,
    kernels,
    open_plans,
)
from shared.world.baselines import RandomGoalAgent
from shared.world.fmm import march
from shared.world.goal import GoalConfig, GoalEnv
from shared.world.planner import PlannerConfig

HOUSEEXPO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "houseexpo"
PSEUDOSLAM_REPORTED = 480.0
# CPU time of this process: the targets are per core, and the shared machine's load inflates wall time.
CLOCK = time.process_time

PSEUDOSLAM_CFG = WorldConfig(
    robot=RobotConfig(forward_m=1.0, turn_deg=30.0, sense_every_m=0.25, sense_every_deg=10.0),
    sensor=RangeSensorConfig(fov_deg=180.0, range_m=2.0, beams=180),
    map=MapConfig(size=480, resolution=1 / 16),
    local_map=LocalMapConfig(size=64),
    max_steps=10**9,
)


def run_steps(world: ExploreWorld, plans: list, steps: int, seed: int = 0) -> dict:
    """Random actions over ``plans`` in turn; resets (untimed) when an episode ends."""
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 3, steps)
    per_plan = max(1, steps // len(plans))
    elapsed, scans, done = 0.0, 0, 0
    for k, plan in enumerate(plans):
        world.reset(seed=seed + k, plan=plan)
        t0 = CLOCK()
        for a in actions[done : done + per_plan]:
            _, _, term, trunc, _ = world.step(a)
            if term or trunc:
                elapsed += CLOCK() - t0
                scans += world.scans
                world.reset(plan=plan)
                t0 = CLOCK()
        elapsed += CLOCK() - t0
        scans += world.scans
        done += per_plan
    return {"steps_per_s": done / elapsed, "scans_per_step": scans / done}


class PseudoSlamStyle:
    """Baseline in PseudoSLAM's manner: sampled beams and whole-map numpy work at every step."""

    def __init__(self, free: np.ndarray, res: float, cfg: WorldConfig):
        self.free, self.res, self.cfg = free, res, cfg
        self.obs = np.full(free.shape, 127, np.uint8)  # observed map: 127 unknown, 255 free, 0 obstacle
        ys, xs = np.nonzero(free)
        self.x, self.y, self.th = (xs[len(xs) // 2] + 0.5) * res, (ys[len(ys) // 2] + 0.5) * res, 0.0
        s = cfg.sensor
        self.angles = np.linspace(-math.radians(s.fov_deg) / 2, math.radians(s.fov_deg) / 2, s.beams)
        self.samples = np.arange(0, s.range_m / res, 0.5)  # half-pixel steps along each beam

    def scan(self) -> None:
        h, w = self.free.shape
        a = self.th + self.angles
        px = self.x / self.res + np.cos(a)[:, None] * self.samples
        py = self.y / self.res + np.sin(a)[:, None] * self.samples
        c = np.clip(px.astype(int), 0, w - 1)
        r = np.clip(py.astype(int), 0, h - 1)
        occ = ~self.free[r, c]
        first = np.where(occ.any(1), occ.argmax(1), len(self.samples) - 1)
        ends = np.stack([px[np.arange(len(a)), first], py[np.arange(len(a)), first]], 1)
        poly = np.vstack([[self.x / self.res, self.y / self.res], ends]).astype(np.int32)
        view = np.zeros_like(self.obs)  # whole-map arrays, redrawn every scan
        cv2.fillPoly(view, [poly], 255)
        self.obs = np.where((view > 0) & self.free, 255, self.obs)
        self.obs = np.where((view > 0) & ~self.free, 0, self.obs)

    def step(self, action: int) -> np.ndarray:
        rc = self.cfg.robot
        n = 3 if action == 0 else 2
        for _ in range(n):
            if action == 0:
                nx = self.x + rc.forward_m / n * math.cos(self.th)
                ny = self.y + rc.forward_m / n * math.sin(self.th)
                r, c = int(ny / self.res), int(nx / self.res)
                if 0 <= r < self.free.shape[0] and 0 <= c < self.free.shape[1] and self.free[r, c]:
                    self.x, self.y = nx, ny
            else:
                self.th += math.radians(rc.turn_deg) / n * (1 if action == 2 else -1)
            self.scan()
        # local map: rotate the whole observed map about the robot, then crop
        m = cv2.getRotationMatrix2D((self.x / self.res, self.y / self.res), math.degrees(self.th) + 90, 1.0)
        rot = cv2.warpAffine(self.obs, m, self.obs.shape[::-1], flags=cv2.INTER_NEAREST, borderValue=127)
        r, c = int(self.y / self.res), int(self.x / self.res)
        return np.pad(rot, 32, constant_values=127)[r : r + 64, c : c + 64]


def baseline_steps(plans: list, steps: int, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 3, steps)
    per_plan = max(1, steps // len(plans))
    elapsed = 0.0
    for k, plan in enumerate(plans):
        sim = PseudoSlamStyle(plan.free, plan.resolution, PSEUDOSLAM_CFG)
        t0 = CLOCK()
        for a in actions[k * per_plan : (k + 1) * per_plan]:
            sim.step(int(a))
        elapsed += CLOCK() - t0
    return per_plan * len(plans) / elapsed


def reset_ms(world: ExploreWorld, plan, n: int) -> float:
    world.reset(seed=0, plan=plan)  # first reset fills the per-plan cache (not timed)
    t0 = CLOCK()
    for i in range(n):
        world.reset(seed=i + 1, plan=plan)
    return (CLOCK() - t0) / n * 1e3


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run (a few seconds)")
    ap.add_argument("--plans", default=None,
                    help=f"plans for the PseudoSLAM config: a HouseExpo folder or any plan source (default: "
                         f"{HOUSEEXPO} if present, else procedural:test)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)  # one core, as the targets are stated
    n = 1500 if args.quick else 10000
    out: dict = {"quick": args.quick, "clock": "process_time (CPU s of one single-threaded process)"}
    k = kernels.active()  # the sensing path every figure below ran on (shared/world/kernels.py)
    out["world_kernels"] = k.name if k is not None else "numpy"

    source, fallback = plan_source(args.plans, ap)
    plans_src = open_plans(source, 1 / 16)
    plans = [plans_src.get(i) for i in range(min(5, len(plans_src)))]
    out["pseudoslam_plans_source"] = source
    out["pseudoslam_plans_fallback"] = fallback
    if fallback:
        out["pseudoslam_plans_note"] = f"{HOUSEEXPO.resolve()} not found: procedural:test instead of HouseExpo"
    out["pseudoslam_plans"] = f"{Path(source).name if not source.startswith('procedural') else source} x{len(plans)}"
    ps = run_steps(ExploreWorld(PSEUDOSLAM_CFG, plans_src), plans, n)
    noisy_cfg = dataclasses.replace(PSEUDOSLAM_CFG, noise=NoiseConfig(odometry=True))
    noisy = run_steps(ExploreWorld(noisy_cfg, plans_src), plans, n)
    out["pseudoslam_equiv_odometry_noise_steps_per_s"] = round(noisy["steps_per_s"], 1)
    base = baseline_steps(plans, max(300, n // 10))
    out["pseudoslam_equiv_steps_per_s"] = round(ps["steps_per_s"], 1)
    out["pseudoslam_equiv_scans_per_step"] = round(ps["scans_per_step"], 2)
    out["baseline_pseudoslam_style_steps_per_s"] = round(base, 1)
    out["speedup_vs_pseudoslam_style"] = round(ps["steps_per_s"] / base, 2)
    out["pseudoslam_reported_steps_per_s"] = PSEUDOSLAM_REPORTED
    out["speedup_vs_pseudoslam_reported"] = round(ps["steps_per_s"] / PSEUDOSLAM_REPORTED, 2)

    default = WorldConfig(max_steps=10**9)
    sizes = {}
    for extent in (10.0, 40.0):
        hc = HouseConfig(min_extent_m=extent, max_extent_m=extent)
        houses = [generate_house(s, hc) for s in range(3)]
        sizes[extent] = run_steps(ExploreWorld(default), houses, n // 2)["steps_per_s"]
    out["steps_per_s_10m"] = round(sizes[10.0], 1)
    out["steps_per_s_40m"] = round(sizes[40.0], 1)
    out["step_time_ratio_40m_over_10m"] = round(sizes[10.0] / sizes[40.0], 3)

    houses = [generate_house(s) for s in range(3)]
    for px in (64, 128, 256):
        cfg = WorldConfig(camera=CameraConfig(rgb=True, width=px, height=px), max_steps=10**9)
        out[f"rgb{px}_steps_per_s"] = round(run_steps(ExploreWorld(cfg), houses, n // 3)["steps_per_s"], 1)

    h20 = generate_house(0, HouseConfig(min_extent_m=20.0, max_extent_m=20.0))
    out["reset_ms_20m"] = round(reset_ms(ExploreWorld(default), h20, 20 if args.quick else 100), 2)
    out["reset_ms_20m_rgb128"] = round(
        reset_ms(ExploreWorld(WorldConfig(camera=CameraConfig(rgb=True))), h20, 20 if args.quick else 100), 2
    )
    cold = ExploreWorld(default)
    t0 = CLOCK()
    cold.reset(seed=0, plan=h20)
    out["first_reset_ms_20m"] = round((CLOCK() - t0) * 1e3, 2)  # per-plan precompute (then cached)

    decisions = 20 if args.quick else 100
    march(np.ones((4, 4), bool), (0, 0))  # the compiled Fast Marching: load (or build) it before the clock runs
    fast = goal_mode(houses, decisions)
    grid = goal_mode(houses, decisions, PlannerConfig(field_resolution_m=0.0))
    out["goal_decisions_per_s"] = fast["decisions_per_s"]
    out["goal_low_level_steps_per_decision"] = fast["low_level_steps_per_decision"]
    out["goal_plan_fraction"] = fast["plan_fraction"]
    out["goal_fmm_calls_per_decision"] = fast["fmm_calls_per_decision"]
    out["goal_map_grid_field_decisions_per_s"] = grid["decisions_per_s"]
    out["goal_speedup_vs_map_grid_field"] = round(fast["decisions_per_s"] / grid["decisions_per_s"], 2)
    # planner.gap_field: a goal behind a gap the conservative blocks close, on loose blocks (the default since
    # 2026-12-24's eighth session) against the map grid (before), on the same episodes
    gap = goal_mode(houses, decisions, PlannerConfig(gap_field="map_grid"))
    out["goal_map_grid_gap_decisions_per_s"] = gap["decisions_per_s"]
    out["goal_loose_gap_speedup"] = round(fast["decisions_per_s"] / gap["decisions_per_s"], 3)
    noisy = WorldConfig(noise=NoiseConfig(odometry=True))
    specks = goal_mode(houses, decisions, PlannerConfig(speck_cells=6), noisy)
    out["goal_odometry_noise_decisions_per_s"] = specks["decisions_per_s"]
    # planner.speck_cells: 6 (the default since 2026-12-24) against 0 (off). Until 2026-12-24 (seventh session) the
    # "off" side was the default config, so after the default changed the ratio compared 6 with 6 (1.04-1.37: noise)
    no_specks = goal_mode(houses, decisions, PlannerConfig(speck_cells=0), noisy)
    out["goal_speck_filter_decisions_per_s"] = specks["decisions_per_s"]
    out["goal_no_speck_filter_decisions_per_s"] = no_specks["decisions_per_s"]
    out["goal_speck_filter_cost_ratio"] = round(no_specks["decisions_per_s"] / specks["decisions_per_s"], 3)
    # A registering agent's planning: its map under a pose correction, with / without its own recent walls
    corr = (0.12, -0.08, 0.05)
    alone = goal_mode(houses, decisions, PlannerConfig(speck_cells=6), noisy,
                      GoalConfig(union_own_obstacles=False), corr)
    union = goal_mode(houses, decisions, PlannerConfig(speck_cells=6), noisy,
                      GoalConfig(union_own_obstacles=True, union_memory=3), corr)
    out["goal_supplied_map_decisions_per_s"] = alone["decisions_per_s"]
    out["goal_union_recent_decisions_per_s"] = union["decisions_per_s"]  # union_memory 3, moved by the correction
    out["goal_union_recent_cost_ratio"] = round(alone["decisions_per_s"] / union["decisions_per_s"], 3)
    print(json.dumps(out))
    return out


def plan_source(arg: str | None, ap: argparse.ArgumentParser) -> tuple[str, bool]:
    """(plan source, fell back): ``--plans`` must exist; without it HouseExpo beside the repo, else procedural."""
    if arg is None:
        return (str(HOUSEEXPO.resolve()), False) if HOUSEEXPO.is_dir() else ("procedural:test", True)
    if not arg.startswith("procedural:") and not Path(arg).exists():
        ap.error(f"--plans: {arg} does not exist (a HouseExpo folder, an image folder or procedural:SPLIT)")
    return arg, False


def goal_mode(houses: list, decisions: int, planner: PlannerConfig | None = None,
              world_cfg: WorldConfig | None = None, goal_cfg: GoalConfig | None = None,
              correction: tuple[float, float, float] | None = None) -> dict:
    """Goal-mode decisions/s with the FMM planner (random goals, the same episodes for every config). With
    ``correction`` each decision plans on a supplied 0.1 m map (the agent's own, halved: a stand-in for the
    network's) with that pose correction, as a registering SLAMuZero agent does."""
    gcfg = goal_cfg or GoalConfig()
    env = GoalEnv(ExploreWorld(world_cfg or WorldConfig()),
                  dataclasses.replace(gcfg, planner=planner or gcfg.planner))
    agent = RandomGoalAgent(seed=0)
    elapsed, low, done, fmm, plan_s, wall_s = 0.0, 0, 0, 0, 0.0, 0.0
    for k, plan in enumerate(houses):
        obs = env.reset(seed=k, plan=plan)
        agent.reset(env)
        steps0 = env.world.steps
        t0 = CLOCK()
        for _ in range(decisions // len(houses)):
            w0 = time.perf_counter()
            kw = {} if correction is None else {
                "planning_map": env.world.agent_map.as_array()[:, ::2, ::2].astype(np.float32),
                "pose_correction": correction}
            obs, _, term, trunc, info = env.step(agent.act(obs, env), **kw)
            wall_s += time.perf_counter() - w0
            plan_s += info["timing"]["plan_s"]
            done += 1
            if term or trunc:
                break
        elapsed += CLOCK() - t0
        low += env.world.steps - steps0
        fmm += env.planner.stats.fmm_calls
    return {"decisions_per_s": round(done / elapsed, 1), "low_level_steps_per_decision": round(low / done, 1),
            "plan_fraction": round(plan_s / wall_s, 3), "fmm_calls_per_decision": round(fmm / done, 2)}


if __name__ == "__main__":
    main()
