"""``slamuzero eval``: greedy episodes of a trained checkpoint, with the baseline's coverage table.

::

    slamuzero eval --checkpoint runs/local --plans procedural:test --episodes 20
    slamuzero eval --checkpoint runs/local/checkpoints/ckpt-000002000.pt --plans ../shared/data/houseexpo \\
        --episodes 5 --baselines random,frontier --json out/eval.json

The agent runs the configured search with no exploration noise and takes the greedy action (T = 1000
low-level steps by default). ``--checkpoint`` is a checkpoint file or a run directory (its newest
checkpoint). Prints the same table as ``slamuzero baseline`` and writes a coverage-vs-steps PNG.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def add_parser(sub) -> None:
    p = sub.add_parser(
        "eval",
        help="Greedy episodes of a trained checkpoint; coverage table and PNG.",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--checkpoint", required=True, type=Path, help="Checkpoint file or run directory.")
    p.add_argument(
        "--plans", required=True, metavar="SOURCE", help="procedural:test, a HouseExpo folder, ..."
    )
    p.add_argument("--episodes", type=int, default=5, help="Episodes (default 5).")
    p.add_argument("--steps", type=int, default=1000, help="Low-level steps per episode T (default 1000).")
    p.add_argument("--seed", type=int, default=0, help="Episode i uses seed + i (default 0).")
    p.add_argument("--envs", type=int, default=4, help="Episodes played side by side in one batch (default 4).")
    p.add_argument(
        "--baselines", default="", help="Comma-separated baselines to run alongside: random,frontier,gain-greedy."
    )
    p.add_argument("--json", type=Path, help="Write config, tables and per-episode results here.")
    p.add_argument("--png", type=Path, help="Coverage plot (default: next to --json, else the run dir).")
    p.add_argument(
        "overrides", nargs="*", metavar="KEY=VALUE", help="Search / goal-rule changes, e.g. search.num_simulations=64."
    )
    p.set_defaults(func=run)


def load_agent(
    checkpoint: Path, seed: int = 0, overrides: tuple[str, ...] = ()
) -> tuple[Any, Callable[[int], Any], dict]:
    """(TrainConfig, make_agent(num_envs) -> a shared.core.Agent with the checkpoint's weights, checkpoint
    state) from a checkpoint file or run dir, for any algorithm.

    ``overrides`` (``search.num_simulations=64``, ...) change how the trained network acts, after the run's own
    ``run.eval_overrides``; only the search, the actor's goal rules, the planner's walls and specks and the
    world's noise may change (``deploy.config.EVAL_OVERRIDABLE``; the network's own sizes are fixed by its
    weights). Actuation and odometry noise are on at evaluation whatever the run trained with, unless an
    override turns them off (``world.noise.odometry=false``): every result names its noise."""
    from deploy.algorithms import get_algorithm
    from deploy.config import config_from_dict, evaluation_config
    from learner.checkpoint import load_checkpoint, resolve_checkpoint
    from shared.config import apply_overrides

    state = load_checkpoint(resolve_checkpoint(checkpoint))
    noisy = apply_overrides(state["config"], ["world.noise.actuation=true", "world.noise.odometry=true"])
    cfg = evaluation_config(config_from_dict(noisy), overrides)  # the run's eval_overrides, then these (checked)
    algo = get_algorithm(cfg.algorithm)

    def make_agent(num_envs: int = 1) -> Any:
        agent = algo.make_agent(cfg, num_envs, np.random.default_rng(seed))
        algo.load_weights(agent, state["trainer"])
        return agent

    return cfg, make_agent, state


def evaluate_checkpoint(
    cfg: Any, make_agent: Callable[[int], Any], plans: Any, episodes: int, steps: int, seed: int = 0,
    num_envs: int = 4, name: str = "learned", on_episode: Callable | None = None, on_step: Callable | None = None,
) -> list:
    """Greedy episodes of a loaded checkpoint (see :func:`load_agent`), paired with the baselines' houses."""
    from actors.evaluation import evaluate_agent
    from deploy.algorithms import get_algorithm

    algo = get_algorithm(cfg.algorithm)
    agent = make_agent(max(1, min(num_envs, episodes)))
    return evaluate_agent(
        agent, lambda: algo.make_env(cfg, plans, seed, max_steps=steps), plans, episodes, steps, seed, name=name,
        on_episode=on_episode, on_step=on_step,
    )


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from learner.checkpoint import CheckpointError
    from shared.config import ConfigError
    from shared.world.evaluate import coverage_table, format_table, plot_coverage
    from shared.world.floorplan import PlanError
    from shared.world.sources import open_plans

    def fail(msg: str) -> int:
        print(f"slamuzero eval: {msg}", file=sys.stderr)
        return 2

    if args.episodes < 1 or args.steps < 1 or args.envs < 1:
        return fail("--episodes, --steps and --envs must be >= 1")
    try:
        cfg, make_agent, state = load_agent(args.checkpoint, args.seed, tuple(args.overrides))
    except CheckpointError as exc:
        return fail(f"--checkpoint: {exc}")
    except ConfigError as exc:
        return fail(str(exc))
    try:
        plans = open_plans(args.plans)
        plans.get(0)
    except PlanError as exc:
        return fail(f"--plans: {exc}")
    world_cfg = dataclasses.replace(cfg.world, max_steps=args.steps)
    from ._progress import EpisodeProgress

    t0 = time.perf_counter()
    bar = EpisodeProgress("learned", args.episodes, args.steps, sequential=False)
    try:
        results = {
            "learned": evaluate_checkpoint(cfg, make_agent, plans, args.episodes, args.steps, args.seed, args.envs,
                                           on_episode=lambda r: bar.on_episode(r, args.seed), on_step=bar.on_step)
        }
    finally:
        bar.close()
    for name in [b.strip() for b in args.baselines.split(",") if b.strip()]:
        results[name] = _run_baseline(name, plans, args, world_cfg, cfg.goal)
    tables = {name: coverage_table(r) for name, r in results.items()}
    print(
        f"checkpoint step {state['learner_step']} (version {state['version']}) on {args.plans}: "
        f"{args.episodes} episodes x {args.steps} steps in {time.perf_counter() - t0:.1f} s; noise: "
        f"{world_cfg.noise.label}; sensing: {cfg.model.observation.mode}; planner map: {cfg.actors.planning_map}"
        + (f"; eval overrides: {' '.join(cfg.run.eval_overrides)}" if cfg.run.eval_overrides else "")
        + (f"; overrides: {' '.join(args.overrides)}" if args.overrides else "")  # the result names what it ran
    )
    print(format_table(tables))
    png = args.png or (
        args.json.with_suffix(".png")
        if args.json
        else Path(args.checkpoint if Path(args.checkpoint).is_dir() else Path(args.checkpoint).parents[1])
        / "eval_coverage.png"
    )
    plot_coverage(results, png, title=f"step {state['learner_step']} on {args.plans}")
    print(f"coverage plot: {png}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {
                    "checkpoint": str(args.checkpoint),
                    "learner_step": state["learner_step"],
                    "plans": args.plans,
                    "noise": world_cfg.noise.label,
                    "sensing": cfg.model.observation.mode,  # 'map': h was fed the classical map (debugging)
                    "planning_map": cfg.actors.planning_map,
                    "pose_priors": {"motion_prior": cfg.model.mapper.motion_prior,
                                    "manhattan": cfg.model.mapper.manhattan},
                    "eval_overrides": list(cfg.run.eval_overrides),  # the run's, before --overrides
                    "overrides": list(args.overrides),
                    "tables": tables,
                    "episodes": {k: [e.to_dict() for e in v] for k, v in results.items()},
                },
                indent=1,
                default=str,
            )
        )
    return 0


def _run_baseline(name: str, plans: Any, args: argparse.Namespace, world_cfg: Any, goal_cfg: Any) -> list:
    from shared.world.baselines import AGENTS
    from shared.world.evaluate import run_episodes

    if name not in AGENTS:
        raise SystemExit(f"slamuzero eval: --baselines: unknown baseline {name!r} (known: {sorted(AGENTS)})")
    from ._progress import EpisodeProgress

    def make():
        return AGENTS[name](seed=args.seed)

    bar = EpisodeProgress(name, args.episodes, args.steps)
    try:
        return run_episodes(make, plans, args.episodes, args.steps, args.seed, world_cfg, goal_cfg, name=name,
                            on_step=bar.on_step)
    finally:
        bar.close()
