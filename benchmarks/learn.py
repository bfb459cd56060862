"""Does it learn? Train configs/local.yaml for N minutes, then evaluate greedily against the baselines.

    python -m benchmarks.learn                      # the 30-minute run of the issue
    python -m benchmarks.learn --minutes 5 --eval-episodes 5
    python -m benchmarks.learn --quick              # 2 minutes, 3 short eval episodes (plumbing check)
    python -m benchmarks.learn --eval-only RUN_DIR [search.num_simulations=1]   # evaluate a run again

Prints one JSON object: end-to-end frames/s, the learner's data-wait fraction, the map-loss curve and
its drop (first vs last report), and greedy coverage at T steps on held-out procedural houses
(``procedural:val``) next to the random-goal and nearest-frontier baselines on the same houses and
seeds, with the ratio learned / random.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _mean(rows: list[dict], key: str) -> float:
    vals = [float(r[key]) for r in rows if r.get(key) not in (None, "") and math.isfinite(float(r[key]))]
    return float(np.mean(vals)) if vals else math.nan


def _real_plans(run_dir, args) -> dict | None:
    """The run and the baselines on ``--real-plans`` (``--real-episodes`` episodes), or None without it."""
    if not args.real_plans:
        return None
    n0 = args.eval_episodes
    args.eval_episodes = args.real_episodes
    try:
        return {"plans": args.real_plans, "episodes": args.real_episodes,
                **_comparison(_evaluate(run_dir, args, plans_source=args.real_plans))}
    finally:
        args.eval_episodes = n0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, default=REPO / "configs" / "local.yaml")
    p.add_argument("--minutes", type=float, default=30.0, help="Training wall time (default 30).")
    p.add_argument("--eval-episodes", type=int, default=20, help="Held-out houses (default 20).")
    p.add_argument(
        "--eval-steps", type=int, default=1000, help="T of the evaluation episodes (default 1000)."
    )
    p.add_argument("--plans", default="procedural:val", help="Held-out plan source (default procedural:val).")
    p.add_argument("--run-dir", type=Path, help="Keep the run here (default: a temporary folder).")
    p.add_argument("--in-process", action="store_true", help="No Ray: one process (for debugging).")
    p.add_argument(
        "--quick", action="store_true", help="2 minutes of training, 3 eval episodes of 300 steps."
    )
    p.add_argument("--eval-only", type=Path, metavar="RUN_DIR", help="No training: evaluate this run again.")
    p.add_argument(
        "--profile", action="store_true",
        help="Train --minutes (default 1 with --profile), skip the evaluation, and print where each actor's time "
        "went (the run's profile.json: env stepping, planning, observation, inference, search, segments, "
        "inserts; the learner's data wait, train step, priorities, publishing; sampling and window building).",
    )
    p.add_argument(
        "--baselines-from", type=Path, metavar="JSON",
        help="With --eval-only: take the baselines' results from this earlier output (same plans, episodes, "
        "steps and goal config; the baselines are deterministic) and evaluate only the learned agent.",
    )
    p.add_argument("--real-plans", metavar="SOURCE",
                   help="Also evaluate on this plan source (e.g. ../shared/data/floorplans), with --real-episodes.")
    p.add_argument("--real-episodes", type=int, default=30, help="Episodes on --real-plans (default 30).")
    p.add_argument("--compare", action="append", default=[], metavar="NAME=RUN_DIR",
                   help="Evaluate another trained run (any algorithm) on the same houses, e.g. slamuzero=runs/local.")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE")
    args = p.parse_args(argv)
    if args.baselines_from and not args.eval_only:
        p.error("--baselines-from needs --eval-only")
    if args.eval_only:
        reuse = _load_baselines(args.baselines_from, args) if args.baselines_from else {}
        coverage = _evaluate(args.eval_only, args, reuse)
        out = {
            "run_dir": str(args.eval_only), "overrides": args.overrides, "eval_plans": args.plans,
            "eval_episodes": args.eval_episodes, "eval_steps": args.eval_steps,
            "baselines_from": str(args.baselines_from) if args.baselines_from else None, **_comparison(coverage),
            "real_plans": _real_plans(args.eval_only, args),
        }
        print(json.dumps(_finite(out)))
        return 0
    if args.quick:
        args.minutes, args.eval_episodes, args.eval_steps = min(args.minutes, 2.0), 3, 300
    if args.profile and "--minutes" not in (argv if argv is not None else sys.argv):
        args.minutes = 1.0

    from benchmarks.runs import pose_priors_of
    from deploy.builder import build_system
    from deploy.config import load_train_config
    from deploy.driver import run_training

    run_dir = args.run_dir or Path(tempfile.mkdtemp(prefix="slamuzero-learn-"))
    cfg = load_train_config(
        args.config,
        [*args.overrides, f"run.max_minutes={args.minutes}", f"run.run_dir={run_dir}", "run.dashboard=false"],
    )
    info = None
    if not args.in_process:
        from deploy.ray_init import connect

        info = connect(num_cpus=cfg.run.ray_num_cpus or None, include_dashboard=False)
    rows: list[dict] = []
    t0 = time.perf_counter()
    try:
        system = build_system(cfg, run_dir, "local" if args.in_process else "ray")
        summary = run_training(
            system,
            cfg,
            on_report=lambda r: (
                rows.append(r),
                print(
                    f"[{r['time_s']:.0f}s] frames {r['frames']} learner {r['learner_step']} "
                    f"map {r.get('loss_map', float('nan')):.3f} cov {r['coverage']:.3f}",
                    file=sys.stderr,
                ),
            ),
        )
    finally:
        if info is not None:
            from deploy.ray_init import shutdown

            shutdown()
    train_s = time.perf_counter() - t0
    with open(run_dir / "log.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    curve = [(int(r["learner_step"]), float(r["loss_map"])) for r in rows if r.get("loss_map")]
    first, last = (
        (_mean([{"v": v} for _, v in curve[:3]], "v"), _mean([{"v": v} for _, v in curve[-3:]], "v"))
        if curve
        else (math.nan, math.nan)
    )

    if args.profile:
        prof = json.loads((run_dir / "profile.json").read_text())
        out = {
            "config": str(args.config), "minutes": args.minutes, "frames": summary["frames"],
            "frames_per_s": summary["frames"] / max(summary["seconds"], 1e-9),
            "learner_steps": summary["learner_step"],
            "learner_data_wait_fraction": _mean(rows, "data_wait_fraction"),
            "replay": {k: float(rows[-1][k]) for k in ("replay_size", "replay_inserts") if rows and k in rows[-1]},
            "profile": prof,
            "table": profile_table(prof),
        }
        print(json.dumps(_finite(out)))
        return 0
    coverage = _evaluate(run_dir, args)
    real = _real_plans(run_dir, args)
    diagnostics = {k: {"first": _mean(rows[:3], k), "last": _mean(rows[-3:], k)}
                   for k in ("approx_kl", "clip_fraction", "explained_variance", "entropy", "loss_total",
                             "loss_policy", "loss_value", "loss_map", "episode_return", "coverage")
                   if any(r.get(k) not in (None, "") for r in rows)}
    learning_curve = [{"frames": int(float(r["frames"])), "episode_return": r.get("episode_return"),
                       "coverage": r.get("coverage")} for r in rows[:: max(1, len(rows) // 20)]]
    out = {
        "config": str(args.config),
        "pose_priors": pose_priors_of(cfg),
        "eval_overrides": list(cfg.run.eval_overrides),  # how the learned agent was evaluated (not trained)
        "minutes": args.minutes,
        "train_seconds": round(train_s, 1),
        "frames": summary["frames"],
        "episodes": summary["episodes"],
        "learner_steps": summary["learner_step"],
        "frames_per_s": summary["frames"] / max(summary["seconds"], 1e-9),
        "learner_data_wait_fraction": _mean(rows, "data_wait_fraction"),
        "map_loss_first": first,
        "map_loss_last": last,
        "map_loss_ratio_last_over_first": last / first if first else math.nan,
        "map_loss_curve": curve[:: max(1, len(curve) // 20)],
        "eval_plans": args.plans,
        "eval_episodes": args.eval_episodes,
        "eval_steps": args.eval_steps,
        **_comparison(coverage),
        "real_plans": real,
        "diagnostics": diagnostics,
        "learning_curve": learning_curve,
        "algorithm": cfg.algorithm,
        "note": "2 shared cores: timings are inflated by the other engineers' jobs",
    }
    print(json.dumps(_finite(out)))
    return 0


def profile_table(prof: dict) -> str:
    """A markdown table: each actor's parts as fractions of its busy time, and its busy share of the wall."""
    lines = ["| actor | busy / wall | part: fraction of busy |", "|---|---:|---|"]
    for actor, a in prof.get("actors", {}).items():
        parts = sorted(a.get("fraction_of_busy", {}).items(), key=lambda kv: -kv[1])
        text = ", ".join(f"{k[:-2] if k.endswith('_s') else k} {v:.2f}" for k, v in parts if v >= 0.005)
        lines.append(f"| {actor} | {a.get('busy_fraction_of_wall', float('nan')):.2f} | {text} |")
    return "\n".join(lines)


def _finite(x):
    """NaN (no data yet, e.g. no map loss before the learner's first step) becomes null: valid JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


BASELINES = ("random", "frontier", "random_cooldown")


def _load_baselines(path: Path, args: argparse.Namespace) -> dict:
    """The baselines' coverage entries of an earlier output, checked against this evaluation's settings."""
    try:
        old = json.loads(path.read_text())
        cov = {k: old["coverage"][k] for k in BASELINES}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f"--baselines-from {path}: not a benchmarks.learn output with baselines ({exc})") from exc
    for key, want in (("eval_plans", args.plans), ("eval_steps", args.eval_steps)):
        if key in old and old[key] != want:
            raise SystemExit(f"--baselines-from {path}: {key} is {old[key]!r}, this evaluation uses {want!r}")
    for k, v in cov.items():
        if len(v.get("per_episode", [])) != args.eval_episodes:
            raise SystemExit(
                f"--baselines-from {path}: {k} has {len(v.get('per_episode', []))} episodes, "
                f"--eval-episodes is {args.eval_episodes}"
            )
    return cov


def _evaluate(run_dir: Path, args: argparse.Namespace, reuse: dict | None = None, plans_source: str | None = None
              ) -> dict:
    """Greedy coverage of the run and of the baselines fit for its algorithm, on the same houses and seeds:
    goal-mode agents (MuZero/SLAMuZero) against random goals, random goals under the learned agent's cooldown
    and nearest frontier; low-level agents (PPO) against random moves, forward-until-blocked, and the goal-mode
    random and frontier agents in the same world. ``--compare NAME=RUN_DIR`` adds other trained runs."""
    import dataclasses

    from deploy.commands.eval import evaluate_checkpoint, load_agent
    from shared.world.baselines import FrontierAgent, RandomGoalAgent
    from shared.world.evaluate import coverage_table, run_episodes
    from shared.world.sources import open_plans

    cfg, make_agent, _ = load_agent(run_dir, overrides=tuple(args.overrides) if args.eval_only else ())
    plans = open_plans(plans_source or args.plans)
    wcfg = dataclasses.replace(cfg.world, max_steps=args.eval_steps)
    holder: dict = {}
    n, t = args.eval_episodes, args.eval_steps
    reuse = reuse or {}
    goal_cfg = cfg.goal

    def make_rc() -> CooldownRandomAgent:
        holder["agent"] = CooldownRandomAgent(goal_cfg.grid**2, cfg.actors, seed=0)
        return holder["agent"]

    def on_step(i, env, info) -> None:
        holder["agent"].on_step(info)

    runs = {"learned": lambda: evaluate_checkpoint(cfg, make_agent, plans, n, t, 0)}
    if cfg.algorithm == "ppo":
        from shared.world.lowlevel_baselines import ForwardPolicy, RandomMovePolicy
        from shared.world.lowlevel_eval import run_lowlevel_episodes

        runs["random_lowlevel"] = lambda: run_lowlevel_episodes(
            lambda: RandomMovePolicy(seed=0), plans, n, t, 0, wcfg, cfg.ppo.env, name="random_lowlevel")
        runs["forward"] = lambda: run_lowlevel_episodes(
            lambda: ForwardPolicy(seed=0), plans, n, t, 0, wcfg, cfg.ppo.env, name="forward")
    runs["random"] = lambda: run_episodes(lambda: RandomGoalAgent(seed=0), plans, n, t, 0, wcfg, goal_cfg,
                                          name="random")
    runs["frontier"] = lambda: run_episodes(lambda: FrontierAgent(seed=0), plans, n, t, 0, wcfg, goal_cfg,
                                            name="frontier")
    if cfg.algorithm != "ppo":
        # the fair control for the learned agent's goal cooldown: random goals under the same mask
        runs["random_cooldown"] = lambda: run_episodes(make_rc, plans, n, t, 0, wcfg, goal_cfg,
                                                       name="random_cooldown", on_step=on_step)
    for item in getattr(args, "compare", None) or []:
        name, _, path = item.partition("=")
        other_cfg, other_make, _ = load_agent(Path(path))
        runs[name] = lambda c=other_cfg, m=other_make: evaluate_checkpoint(c, m, plans, n, t, 0)
    out = {}
    for name, play in runs.items():
        if name in reuse:
            out[name] = reuse[name]
            continue
        results = play()
        table = coverage_table(results)
        out[name] = {
            **table["final_coverage"],
            "auc": table["auc"]["mean"],
            "per_episode": [round(r.final_coverage, 4) for r in results],
            "per_episode_auc": [round(r.auc, 4) for r in results],
        }
        extras = sorted({k for r in results for k in r.extra if k != "return"})
        per_episode: dict[str, list[float]] = {}
        for k in extras:  # the agent's own figures (SLAM quality) next to its coverage
            vals = [float(r.extra[k]) for r in results if isinstance(r.extra.get(k), (int, float))]
            if vals:
                out[name][k] = float(np.mean(vals))
                per_episode[k] = [round(v, 4) for v in vals]
        if per_episode:
            out[name]["per_episode_slam"] = per_episode
            out[name]["slam_vs_dr"] = slam_vs_dead_reckoning(per_episode)
    out["_noise"] = {"actuation": bool(cfg.world.noise.actuation), "odometry": bool(cfg.world.noise.odometry)}
    return out


def slam_vs_dead_reckoning(per_episode: dict[str, list[float]]) -> dict:
    """Each SLAM figure against dead reckoning's on the same episodes: network minus dead reckoning (mean
    difference, paired t, episodes where the network's figure is larger / smaller)."""
    from benchmarks.stats import paired as paired_stats

    out = {}
    for k, vals in per_episode.items():
        other = per_episode.get("dr_" + k[len("slam_"):]) if k.startswith("slam_") else None
        if other is not None and len(other) == len(vals):
            out[k[len("slam_"):]] = paired_stats(vals, other)
    return out


def _comparison(coverage: dict) -> dict:
    coverage = dict(coverage)
    noise = coverage.pop("_noise", None)
    learned, random_ = coverage["learned"]["mean"], coverage["random"]["mean"]
    others = [k for k in coverage if k != "learned"]
    vs = {k: paired(coverage["learned"]["per_episode"], coverage[k]["per_episode"]) for k in others}
    vs_auc = {k: paired(coverage["learned"]["per_episode_auc"], coverage[k]["per_episode_auc"])
              for k in others if "per_episode_auc" in coverage[k] and "per_episode_auc" in coverage["learned"]}
    return {
        "coverage": coverage,
        "noise": noise,
        "coverage_learned_over_random": learned / random_ if random_ else math.nan,
        "learned_vs": vs,
        "learned_vs_auc": vs_auc,
    }


def paired(learned: list[float], other: list[float]) -> dict:
    """Same houses, same seeds: mean difference, its paired t statistic and the houses won (benchmarks/stats.py)."""
    from benchmarks.stats import paired as paired_stats

    out = paired_stats(learned, other)
    return {k: out[k] for k in ("mean_diff", "paired_t", "wins", "losses")}


class CooldownRandomAgent:
    """Uniform random goals among those the learned agent's cooldown rule leaves valid."""

    def __init__(self, num_actions: int, actors_cfg, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.cooldown = np.zeros(num_actions, np.int32)
        self.cfg, self.last = actors_cfg, -1

    def reset(self, env) -> None:
        self.cooldown[:] = 0
        self.last = -1

    def on_step(self, info: dict) -> None:
        from actors.muzero_agent import block_no_progress

        if info and self.last >= 0:
            block_no_progress(self.cooldown, self.last, info, self.cfg.goal_cooldown, self.cfg.min_map_gain_cells)

    def act(self, obs, env) -> int:
        self.last = int(self.rng.choice(np.flatnonzero(self.cooldown == 0)))
        return self.last


if __name__ == "__main__":
    sys.exit(main())
