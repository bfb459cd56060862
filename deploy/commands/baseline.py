"""``slamuzero baseline {random,frontier,gain-greedy,random-lowlevel,forward}``: run a no-learning explorer.

::

    slamuzero baseline frontier --plans procedural:val --episodes 2 --steps 300 --json out/frontier.json
    slamuzero baseline random --plans ../shared/data/houseexpo --episodes 5 --png out/random.png --video out/r.gif
    slamuzero baseline frontier --plans procedural:val --set goal.grid=10 --set world.noise.odometry=true
    slamuzero baseline gain-greedy --plans ../shared/data/floorplans --episodes 30 --json out/greedy.json
    slamuzero baseline forward --plans procedural:val --episodes 20 --json out/forward.json   # low-level moves

Prints a coverage table (mean ± std of the final ratio, m², AUC, steps to 90 %), writes the JSON (config,
table, per-episode curves) and a coverage-vs-steps PNG (next to the JSON unless ``--png`` names one), and
optionally a top-down video of the first episode (.gif, .mp4 or .avi).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from shared.config import ConfigError, field_doc, load_yaml, to_dict
from shared.world.baselines import AGENTS, FrontierAgent, FrontierConfig
from shared.world.config import WorldConfig
from shared.world.goal import GoalConfig
from shared.world.lowlevel import LowLevelConfig
from shared.world.lowlevel_baselines import LOWLEVEL_POLICIES, ForwardConfig, ForwardPolicy, RandomMovePolicy


@dataclass(frozen=True)
class BaselineConfig:
    """World, goal-mode, frontier and low-level settings of a baseline run (YAML sections of the same names)."""

    world: WorldConfig = field_doc(WorldConfig(), "The low-level world.")
    goal: GoalConfig = field_doc(GoalConfig(), "Goal mode and the planner.")
    frontier: FrontierConfig = field_doc(FrontierConfig(), "The nearest-frontier agent.")
    lowlevel: LowLevelConfig = field_doc(LowLevelConfig(), "Low-level mode (random-lowlevel, forward).")
    forward: ForwardConfig = field_doc(ForwardConfig(), "The forward-until-blocked agent.")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _video_path(text: str) -> Path:
    path = Path(text)
    if path.suffix.lower() not in (".gif", ".mp4", ".avi"):
        raise argparse.ArgumentTypeError(f"{text!r}: use a .gif, .mp4 or .avi file name")
    return path


def add_parser(sub) -> None:
    p = sub.add_parser("baseline", help="Run a no-learning explorer (random, frontier, ...); report coverage.",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("agent", choices=sorted(AGENTS) + sorted(LOWLEVEL_POLICIES),
                   help="Which baseline (goal mode: random, frontier, gain-greedy; low-level moves: random-lowlevel, "
                        "forward).")
    p.add_argument("--plans", required=True, metavar="SOURCE",
                   help="procedural:train|val|test|<seed>, a HouseExpo json folder, an image folder or a file.")
    p.add_argument("--episodes", type=_positive_int, default=5, help="Episodes (default 5).")
    p.add_argument("--steps", type=_positive_int, default=1000, help="Low-level steps per episode (default 1000).")
    p.add_argument("--seed", type=int, default=0, help="Episode i uses seed + i (default 0).")
    p.add_argument("--json", type=Path, metavar="OUT", help="Write the results JSON here.")
    p.add_argument("--png", type=Path, help="Coverage plot (default: the --json path with .png).")
    p.add_argument("--video", type=_video_path, help="Top-down video of the first episode (.gif/.mp4/.avi).")
    p.add_argument("--resolution", type=float, default=0.05, help="Image plans' scale in m/px (default 0.05).")
    p.add_argument("--config", type=Path, help="YAML with sections world:, goal:, frontier:, lowlevel:, forward:.")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="Config override, e.g. goal.grid=10 (repeatable).")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shared.world.evaluate import coverage_table, format_table, plot_coverage, run_episodes
    from shared.world.floorplan import PlanError
    from shared.world.sources import open_plans

    def fail(msg: str) -> int:
        print(f"slamuzero baseline: {msg}", file=sys.stderr)
        return 2

    if args.resolution <= 0:
        return fail(f"--resolution: must be > 0, got {args.resolution}")
    try:
        cfg = load_yaml(BaselineConfig, args.config, args.overrides)
    except ConfigError as exc:
        return fail(f"--config/--set: {exc}")
    try:
        plans = open_plans(args.plans, resolution=args.resolution)
        plans.get(0)  # fail now, naming the file, rather than mid-run
    except PlanError as exc:
        return fail(f"--plans: {exc}")
    png = args.png or (args.json.with_suffix(".png") if args.json else None)

    frames: list = []
    on_step = None
    if args.video is not None:
        import numpy as np

        from shared.world.topdown import render_env

        trail: list = []

        def on_step(episode: int, env, info: dict) -> None:
            if episode != 0:
                return
            trail.extend(info["truth"]["frames"]["true_pose"] if info else [env.world.true_pose])
            frames.append(render_env(env, trajectory=np.asarray(trail), scale=2.0))

    if args.agent == "frontier":
        def make_agent():
            return FrontierAgent(cfg.frontier, seed=args.seed)
    elif args.agent == "forward":
        def make_agent():
            return ForwardPolicy(cfg.forward, seed=args.seed)
    elif args.agent == "random-lowlevel":
        def make_agent():
            return RandomMovePolicy(seed=args.seed)
    else:  # random, gain-greedy
        def make_agent():
            return AGENTS[args.agent](seed=args.seed)

    from ._progress import EpisodeProgress

    t0 = time.perf_counter()
    bar = EpisodeProgress(args.agent, args.episodes, args.steps)
    try:
        if args.agent in LOWLEVEL_POLICIES:
            from shared.world.lowlevel_eval import run_lowlevel_episodes

            results = run_lowlevel_episodes(make_agent, plans, args.episodes, args.steps, args.seed, cfg.world,
                                            cfg.lowlevel, name=args.agent, on_step=bar.chain(on_step))
        else:
            results = run_episodes(make_agent, plans, args.episodes, args.steps, args.seed, cfg.world, cfg.goal,
                                   name=args.agent, on_step=bar.chain(on_step))
    except PlanError as exc:
        return fail(f"--plans: {exc}")
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    table = coverage_table(results)
    print(f"{args.agent} on {args.plans} (noise: {cfg.world.noise.label}): {args.episodes} episodes x {args.steps} "
          f"steps in {wall:.1f} s")
    print(format_table({args.agent: table}))

    if args.json is not None:
        out = {
            "agent": args.agent, "plans": args.plans, "noise": cfg.world.noise.label,
            "episodes": args.episodes, "steps": args.steps,
            "seed": args.seed, "wall_s": round(wall, 3), "table": table, "config": to_dict(cfg),
            "results": [r.to_dict() for r in results],
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1, allow_nan=False, default=_json_default))
        print(f"wrote {args.json}")
    if png is not None:
        plot_coverage({args.agent: results}, png, title=f"{args.agent} on {args.plans}")
        print(f"wrote {png}")
    if args.video is not None:
        from shared.world.topdown import write_video

        write_video(frames, args.video, fps=5)
        print(f"wrote {args.video} ({len(frames)} frames)")
    return 0


def _json_default(obj):
    if hasattr(obj, "item"):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
