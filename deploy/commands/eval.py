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
from pathlib import Path
from typing import Any

import numpy as np

from actors.rollout import block_no_progress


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
    p.add_argument(
        "--baselines", default="", help="Comma-separated baselines to run alongside: random,frontier."
    )
    p.add_argument("--json", type=Path, help="Write config, tables and per-episode results here.")
    p.add_argument("--png", type=Path, help="Coverage plot (default: next to --json, else the run dir).")
    p.add_argument(
        "overrides", nargs="*", metavar="KEY=VALUE", help="Search / goal-rule changes, e.g. search.num_simulations=64."
    )
    p.set_defaults(func=run)


class LearnedAgent:
    """A GoalAgent over the trained networks: greedy search, SLAM estimate carried between decisions.

    ``run_episodes`` calls ``on_step`` with each interval's info, which gives the agent the frames the
    next observation needs; ``planning_map`` is what the env wrapper hands the planner (slam mode).
    """

    def __init__(
        self, agent: Any, observe: Any, use_slam_planning: bool, goal_cooldown: int = 10, min_gain_cells: int = 50
    ) -> None:
        self.agent, self.observe, self.use_slam = agent, observe, use_slam_planning
        self.goal_cooldown, self.min_gain_cells = goal_cooldown, min_gain_cells
        self.frames: Any = None
        self.prev_map: np.ndarray | None = None
        self.planning_map: np.ndarray | None = None
        self.cooldown = np.zeros(agent.num_actions, np.int32)
        self.last_action = -1
        self.last_root_value = float("nan")

    def reset(self, env: Any) -> None:
        self.frames, self.prev_map, self.planning_map = None, None, None
        self.cooldown[:] = 0

    def on_step(self, info: dict) -> None:
        self.frames = info.get("frames") if info else None
        if info and self.last_action >= 0:
            block_no_progress(self.cooldown, self.last_action, info, self.goal_cooldown, self.min_gain_cells)

    def model_input(self, obs: dict) -> dict:
        """The network's observation for this decision: env output, last interval's frames, last SLAM map."""
        m = self.agent.model.spec.map_size
        prev = self.prev_map if self.prev_map is not None else np.zeros((2, m, m), np.float32)
        return self.observe(self.frames, obs, prev)

    def act(self, obs: dict, env: Any) -> int:
        d = self.agent.act([self.model_input(obs)], greedy=True, invalid_actions=self.cooldown[None] > 0)
        if d.map_estimate is not None:
            self.prev_map = d.map_estimate[0]
            self.planning_map = self.prev_map if self.use_slam else None
        self.last_action, self.last_root_value = int(d.actions[0]), float(d.root_value[0])
        return self.last_action


class _PlanningEnv:
    """Passes the current agent's SLAM map to GoalEnv.step (run_episode calls step(goal) only)."""

    def __init__(self, env: Any, holder: dict) -> None:
        self._env, self._holder = env, holder

    def step(self, goal: Any, planning_map: Any = None):
        agent = self._holder.get("agent")
        pm = planning_map if planning_map is not None else getattr(agent, "planning_map", None)
        return self._env.step(goal, planning_map=pm)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._env, name)


EVAL_OVERRIDABLE = ("search.", "actors.goal_cooldown", "actors.min_map_gain_cells", "actors.planning_map")


def load_agent(checkpoint: Path, seed: int = 0, overrides: tuple[str, ...] = ()) -> tuple[Any, Any, dict]:
    """(TrainConfig, make_agent() -> LearnedAgent, checkpoint state) from a checkpoint or run dir.

    ``overrides`` (``search.num_simulations=64``, ...) change how the trained network acts; only the
    search and the actor's goal rules may change (the network's own sizes are fixed by its weights)."""
    from actors.agent import SearchAgent
    from actors.model import ConfiguredSearch, TorchPolicyModel
    from deploy.builder import make_observe
    from deploy.config import config_from_dict
    from learner.checkpoint import load_checkpoint, resolve_checkpoint
    from shared.config import ConfigError, apply_overrides

    for item in overrides:
        key = item.split("=", 1)[0].strip()
        if not key.startswith(EVAL_OVERRIDABLE):
            raise ConfigError(f"{key}: not changeable at evaluation (only {', '.join(EVAL_OVERRIDABLE)})")
    state = load_checkpoint(resolve_checkpoint(checkpoint))
    cfg = config_from_dict(apply_overrides(state["config"], overrides))
    model = TorchPolicyModel(cfg.model, cfg.learner.discount)
    model.net.load_state_dict(state["trainer"]["model"])
    search = ConfiguredSearch(cfg.search)
    observe = make_observe(cfg)
    rng = np.random.default_rng(seed)

    def make_agent() -> LearnedAgent:
        return LearnedAgent(
            SearchAgent(model, search, cfg.model.num_actions, rng),
            observe,
            cfg.actors.planning_map == "slam",
            cfg.actors.goal_cooldown,
            cfg.actors.min_map_gain_cells,
        )

    return cfg, make_agent, state


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from learner.checkpoint import CheckpointError
    from shared.config import ConfigError
    from shared.world.evaluate import coverage_table, format_table, plot_coverage, run_episodes
    from shared.world.floorplan import PlanError
    from shared.world.goal import GoalEnv
    from shared.world.sources import open_plans
    from shared.world.world import ExploreWorld

    def fail(msg: str) -> int:
        print(f"slamuzero eval: {msg}", file=sys.stderr)
        return 2

    if args.episodes < 1 or args.steps < 1:
        return fail("--episodes and --steps must be >= 1")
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
    holder: dict[str, Any] = {}

    def make_env():
        return _PlanningEnv(GoalEnv(ExploreWorld(world_cfg, plans, seed=args.seed), cfg.goal), holder)

    def make_learned() -> LearnedAgent:
        holder["agent"] = make_agent()
        return holder["agent"]

    def on_step(i: int, env: Any, info: dict) -> None:
        holder["agent"].on_step(info)

    t0 = time.perf_counter()
    results = {
        "learned": run_episodes(
            make_learned,
            plans,
            args.episodes,
            args.steps,
            args.seed,
            world_cfg,
            cfg.goal,
            name="learned",
            make_env=make_env,
            on_step=on_step,
        )
    }
    for name in [b.strip() for b in args.baselines.split(",") if b.strip()]:
        results[name] = _run_baseline(name, plans, args, world_cfg, cfg.goal)
    tables = {name: coverage_table(r) for name, r in results.items()}
    print(
        f"checkpoint step {state['learner_step']} (version {state['version']}) on {args.plans}: "
        f"{args.episodes} episodes x {args.steps} steps in {time.perf_counter() - t0:.1f} s"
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
    from shared.world.baselines import AGENTS, FrontierAgent, RandomGoalAgent
    from shared.world.evaluate import run_episodes

    if name not in AGENTS:
        raise SystemExit(f"slamuzero eval: --baselines: unknown baseline {name!r} (known: {sorted(AGENTS)})")
    make = (
        (lambda: FrontierAgent(seed=args.seed))
        if name == "frontier"
        else (lambda: RandomGoalAgent(seed=args.seed))
    )
    return run_episodes(make, plans, args.episodes, args.steps, args.seed, world_cfg, goal_cfg, name=name)
