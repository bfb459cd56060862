"""House layout statistics, real plans against procedural styles, and what they do to the baselines.

    python -m benchmarks.houses                       # statistics + distances, prints one JSON object
    python -m benchmarks.houses --quick               # 8 houses per source, a few seconds
    python -m benchmarks.houses --baselines --episodes 20 --steps 1000   # + frontier / random coverage
    python -m benchmarks.houses --sources procedural:val,procedural:val?style=real

Statistics (``benchmarks/house_stats.py``) are measured the same way on every source, from the free-space
raster alone: free and explorable area, the share the robot's disc can reach, bounding-box sides, aspect,
fill and compactness, room count, room areas, door (opening) widths, corridor share and widths, local
free-space width and interior wall thickness. Per source the output holds each statistic's median and
10-90 % range; per procedural source its distance to the real plans: the 1-D Wasserstein distance (in the
statistic's unit, and divided by the pooled standard deviation of both samples) and the Kolmogorov-Smirnov statistic,
with their means over statistics as one summary (``mean_ks``, ``mean_w1_std``).

``--baselines`` runs nearest-frontier and random goals (goal mode, the default planner, actuation and
odometry noise on unless ``--no-noise``) on the first ``--episodes`` plans of every source with
episode seeds ``seed + i``, so procedural styles on the same seeds are paired house by house
(``paired_new_vs_classic``: the same seeds, different houses), and reports nearest-frontier's lead over
random goals on the same houses and seeds per source (``frontier_minus_random``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.house_stats import plan_stats
from benchmarks.stats import finite, paired

REAL = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "floorplans"
SCALARS = (
    "explorable_m2", "reachable_frac", "bbox_long_m", "bbox_short_m", "aspect", "fill", "compactness",
    "rooms", "room_median_m2", "rooms_per_100m2", "door_median_m", "corridor_frac", "width_median_m",
    "wall_median_m",
)
POOLED = ("room_m2", "door_m", "corridor_width_m")
DEFAULT_SOURCES = (
    "procedural:train", "procedural:val", "procedural:test",
    "procedural:train?style=real", "procedural:val?style=real", "procedural:test?style=real",
)


def wasserstein(a, b) -> float:
    """1-D Wasserstein-1 distance between two samples: the area between their empirical CDFs."""
    a, b = np.sort(np.asarray(a, float)), np.sort(np.asarray(b, float))
    grid = np.sort(np.concatenate([a, b]))
    fa = np.searchsorted(a, grid[:-1], side="right") / a.size
    fb = np.searchsorted(b, grid[:-1], side="right") / b.size
    return float(np.sum(np.abs(fa - fb) * np.diff(grid)))


def ks(a, b) -> float:
    """Two-sample Kolmogorov-Smirnov statistic: the largest gap between the empirical CDFs."""
    a, b = np.sort(np.asarray(a, float)), np.sort(np.asarray(b, float))
    grid = np.concatenate([a, b])
    fa = np.searchsorted(a, grid, side="right") / a.size
    fb = np.searchsorted(b, grid, side="right") / b.size
    return float(np.max(np.abs(fa - fb)))


def measure(plans, count: int) -> list[dict]:
    return [plan_stats(p.free, p.resolution) for p in (plans.get(i) for i in range(min(count, len(plans))))]


def samples(stats: list[dict]) -> dict[str, np.ndarray]:
    """One value per plan for the scalars; all items of all plans for the pooled lists (NaN dropped)."""
    out = {k: np.array([s[k] for s in stats], float) for k in SCALARS}
    out.update({k: np.array([v for s in stats for v in s[k]], float) for k in POOLED})
    return {k: v[np.isfinite(v)] for k, v in out.items()}


def summary(values: dict[str, np.ndarray]) -> dict:
    return {k: {"median": float(np.median(v)), "p10": float(np.percentile(v, 10)),
                "p90": float(np.percentile(v, 90)), "n": int(v.size)} if v.size else {"n": 0}
            for k, v in values.items()}


def distances(values: dict[str, np.ndarray], real: dict[str, np.ndarray]) -> dict:
    per = {}
    for k, ref in real.items():
        v = values[k]
        if not (v.size and ref.size):
            continue
        w1 = wasserstein(v, ref)
        sd = math.sqrt((float(v.var()) + float(ref.var())) / 2)  # pooled: a constant real value stays finite
        per[k] = {"w1": w1, "w1_std": w1 / sd if sd > 0 else math.nan, "ks": ks(v, ref)}
    return {
        "per_stat": per,
        "mean_ks": float(np.mean([d["ks"] for d in per.values()])),
        "mean_w1_std": float(np.nanmean([d["w1_std"] for d in per.values()])),
    }


def run_baselines(sources: dict, episodes: int, steps: int, seed: int, noise: bool = True) -> dict:
    from shared.world.baselines import FrontierAgent, RandomGoalAgent
    from shared.world.config import NoiseConfig, WorldConfig
    from shared.world.evaluate import coverage_table, run_episodes

    world = WorldConfig(noise=dataclasses.replace(NoiseConfig(), actuation=noise, odometry=noise))
    agents = {"frontier": lambda: FrontierAgent(seed=seed), "random": lambda: RandomGoalAgent(seed=seed)}
    out: dict = {}
    for agent, make in agents.items():
        per: dict = {}
        for name, plans in sources.items():
            t0 = time.process_time()
            res = run_episodes(make, plans, episodes=min(episodes, len(plans)), steps=steps, seed=seed,
                               world_cfg=world, name=agent)
            table = coverage_table(res)
            per[name] = {
                "episodes": len(res), "coverage": table["final_coverage"], "auc": table["auc"],
                "collisions": table["collisions"]["mean"], "cpu_s": time.process_time() - t0,
                "per_episode": {"coverage": [r.final_coverage for r in res], "auc": [r.auc for r in res]},
            }
            print(f"houses: {agent} on {name}: coverage {table['final_coverage']['mean']:.3f}",
                  file=sys.stderr)
        out[agent] = per
    return out


def pair_styles(baselines: dict) -> dict:
    """New style minus classic on the same seeds, for every split measured in both."""
    out: dict = {}
    for agent, per in baselines.items():
        for name in per:
            if "?" not in name or name.split("?")[0] not in per:
                continue
            base = per[name.split("?")[0]]["per_episode"]
            new = per[name]["per_episode"]
            n = min(len(base["auc"]), len(new["auc"]))
            out[f"{agent}: {name} - {name.split('?')[0]}"] = {
                m: paired(new[m][:n], base[m][:n]) for m in ("coverage", "auc")
            }
    return out


def frontier_minus_random(baselines: dict) -> dict:
    """Per source, nearest-frontier minus random goals on the same houses and seeds."""
    if not {"frontier", "random"} <= set(baselines):
        return {}
    return {name: {m: paired(baselines["frontier"][name]["per_episode"][m],
                             baselines["random"][name]["per_episode"][m]) for m in ("coverage", "auc")}
            for name in baselines["frontier"]}


def main(argv: list[str] | None = None) -> int:
    from shared.world.sources import open_plans

    ap = argparse.ArgumentParser(prog="python -m benchmarks.houses", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real", type=Path, default=REAL, help="Folder of real occupancy images (0.05 m/px).")
    ap.add_argument("--sources", default=",".join(DEFAULT_SOURCES), help="Comma-separated plan sources.")
    ap.add_argument("--houses", type=int, default=60, help="Procedural houses measured per source.")
    ap.add_argument("--quick", action="store_true", help="8 houses per source.")
    ap.add_argument("--baselines", action="store_true", help="Also run frontier and random goals.")
    ap.add_argument("--episodes", type=int, default=20, help="Baseline episodes (plans) per source.")
    ap.add_argument("--steps", type=int, default=1000, help="Baseline episode length T.")
    ap.add_argument("--seed", type=int, default=0, help="Episode i uses seed + i.")
    ap.add_argument("--no-noise", action="store_true",
                    help="Baselines without actuation and odometry noise (exact odometry; reported as noise: false).")
    args = ap.parse_args(argv)
    if not args.real.is_dir():
        ap.error(f"--real: {args.real} is not a folder of occupancy images")
    houses = 8 if args.quick else args.houses
    if houses <= 0 or args.episodes <= 0 or args.steps <= 0:
        ap.error("--houses, --episodes and --steps must be > 0")

    sources = {"real": open_plans(str(args.real), 0.05)}
    sources.update({s: open_plans(s) for s in args.sources.split(",") if s})
    t0 = time.process_time()
    stats = {name: measure(plans, len(plans) if name == "real" else houses) for name, plans in sources.items()}
    values = {name: samples(s) for name, s in stats.items()}
    out: dict = {"houses_per_source": houses, "real_plans": len(stats["real"]),
                 "summary": {name: summary(v) for name, v in values.items()},
                 "distance_to_real": {name: distances(v, values["real"]) for name, v in values.items()
                                      if name != "real"},
                 "stats_cpu_s": time.process_time() - t0}
    out["distance_to_real_summary"] = {n: {"mean_ks": d["mean_ks"], "mean_w1_std": d["mean_w1_std"]}
                                       for n, d in out["distance_to_real"].items()}
    if args.baselines:
        out["baselines_noise"] = not args.no_noise
        out["baselines"] = run_baselines(sources, args.episodes, args.steps, args.seed, noise=not args.no_noise)
        out["paired_new_vs_classic"] = pair_styles(out["baselines"])
        out["frontier_minus_random"] = frontier_minus_random(out["baselines"])
    print(json.dumps(finite(out), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
