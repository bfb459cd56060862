"""The paper's ablation: SLAMuZero against MuZero without the SLAM module, trained for the same frames.

    python -m benchmarks.ablation --seeds 3 --frames 150000         # the issue's comparison (hours)
    python -m benchmarks.ablation --quick                            # plumbing: tiny runs, 2 short episodes
    python -m benchmarks.ablation --runs-dir out/ablation --seeds 3  # keeps runs; finished ones are reused
    python -m benchmarks.ablation --extra ppo=runs/ppo               # add any trained run (e.g. PPO) to the table
    python -m benchmarks.ablation --kinds slamuzero --no-baselines --runs-dir out/dec16 model.decoder_channels=16
                                                                     # a variant, to pair with an earlier output

For each seed it trains ``--config`` (configs/local.yaml: SLAMuZero in its default sensing) and the same
config with ``model.kind=muzero`` (the same sensing, no q, no map or pose loss, f on the hidden state; it
plans on the classical map) until ``--frames`` low-level frames, then evaluates every run greedily with
nearest frontier and random goals on held-out houses: ``procedural:val`` and the real plans in
``../shared/data/floorplans``, T = 1000, the config's noise. Prints one JSON object: per agent and plan set
coverage, AUC, T90 and the agent's SLAM figures (decoded map IoU, pose error, next to dead reckoning's);
paired comparisons (mean difference, paired t, wins) of every pair on the same episodes; and, over seeds,
each agent's spread and how many seeds SLAMuZero won against MuZero with paired t >= 2. The runs' evaluations
go side by side in ``--eval-jobs`` processes (default 2, one torch thread each; benchmarks/runs.evaluate_runs).
"""

from __future__ import annotations

import argparse
import json
import sys
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.runs import evaluate_baseline, evaluate_runs, mean_column, noise_of, pose_priors_of, train
from benchmarks.stats import finite, paired, seed_summary

REPO = Path(__file__).resolve().parents[1]
FLOORPLANS = REPO.parent / "shared" / "data" / "floorplans"
KINDS = {
    "slamuzero": [],
    "muzero": ["model.kind=muzero", "actors.planning_map=agent", "model.mapper.manhattan=false"],
}
METRICS = ("final_coverage", "auc")


def _trained(run_dir: Path, frames: int) -> bool:
    from learner.checkpoint import list_checkpoints, load_checkpoint

    ckpts = list_checkpoints(run_dir) if run_dir.exists() else []
    return bool(ckpts) and int(load_checkpoint(ckpts[-1])["extra"].get("frames", 0)) >= frames


def _agent_row(results: list, planning_map: str) -> dict[str, Any]:
    cov = [r.final_coverage for r in results]
    auc = [r.auc for r in results]
    t90 = [r.steps_to_90 for r in results if r.steps_to_90 is not None]
    row: dict[str, Any] = {
        "planning_map": planning_map,
        "coverage": float(np.mean(cov)), "coverage_std": float(np.std(cov)),
        "auc": float(np.mean(auc)), "auc_std": float(np.std(auc)),
        "t90": float(np.mean(t90)) if t90 else None, "reached_90": len(t90),
        "per_episode": {"coverage": [round(c, 4) for c in cov], "auc": [round(a, 4) for a in auc]},
    }
    for k in sorted({k for r in results for k in r.extra}):
        vals = [float(r.extra[k]) for r in results if isinstance(r.extra.get(k), (int, float))]
        if vals and k != "return":
            row[k] = float(np.mean(vals))
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, default=REPO / "configs" / "local.yaml")
    p.add_argument("--seeds", type=int, default=3, help="Training seeds per agent (default 3).")
    p.add_argument("--frames", type=int, default=150_000, help="Low-level frames each run trains for.")
    p.add_argument("--max-minutes", type=float, default=60.0, help="Wall-time cap of each run (default 60).")
    p.add_argument("--eval-episodes", type=int, default=20, help="procedural:val houses (default 20).")
    p.add_argument("--real-episodes", type=int, default=30, help="Episodes on the real plans (default 30).")
    p.add_argument("--eval-steps", type=int, default=1000, help="T (default 1000).")
    p.add_argument("--real-plans", type=Path, default=FLOORPLANS, help="Folder of real occupancy-image plans.")
    p.add_argument("--runs-dir", type=Path, help="Keep the runs here; runs already trained are reused.")
    p.add_argument("--kinds", default="slamuzero,muzero", help="Which agents to train (default both).")
    p.add_argument("--extra", action="append", default=[], metavar="NAME=RUN_DIR",
                   help="Also evaluate an already trained run (any algorithm) in the same tables.")
    p.add_argument("--in-process", action="store_true", help="No Ray (debugging).")
    p.add_argument("--eval-jobs", type=int, default=2,
                   help="Evaluations run side by side in this many processes, one torch thread each (default 2).")
    p.add_argument("--no-baselines", action="store_true",
                   help="Skip the baselines (deterministic: an earlier output on the same episodes has them).")
    p.add_argument("--baselines", default="frontier,random",
                   help="No-learning explorers to evaluate alongside (shared.world.baselines; default frontier,random;"
                        " gain-greedy acts on the own-map gain estimate).")
    p.add_argument("--quick", action="store_true", help="Tiny runs and 2 short episodes per plan set.")
    p.add_argument("--eval-set", action="append", default=[], metavar="KEY=VALUE",
                   help="Applied at evaluation only (e.g. search.num_simulations=1 to score reused runs by their "
                        "prior), to the trained runs' configs and to the baselines' world and planner; the output "
                        "names them.")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="Applied to every run's config.")
    args = p.parse_args(argv)
    if args.eval_jobs < 1:
        p.error(f"--eval-jobs: must be >= 1, got {args.eval_jobs}")
    if args.quick:
        args.frames, args.eval_episodes, args.real_episodes, args.eval_steps = 2000, 2, 2, 150
        args.seeds = min(args.seeds, 1)
    import tempfile

    from deploy.config import load_train_config
    from shared.config import ConfigError
    from shared.world.sources import open_plans

    try:  # a bad key fails now, not after hours of training
        load_train_config(args.config, [*args.overrides, *args.eval_set])
    except ConfigError as exc:
        p.error(f"overrides / --eval-set: {exc}")
    runs_dir = args.runs_dir or Path(tempfile.mkdtemp(prefix="slamuzero-ablation-"))
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip() and k.strip() != "none"]
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        p.error(f"--kinds: unknown {unknown} (known: {sorted(KINDS)}, or none: baselines and --extra only)")
    from shared.world.baselines import AGENTS

    baselines = [] if args.no_baselines else [b.strip() for b in args.baselines.split(",") if b.strip()]
    if [b for b in baselines if b not in AGENTS]:
        p.error(f"--baselines: unknown {[b for b in baselines if b not in AGENTS]} (known: {sorted(AGENTS)})")
    plan_sets = {"procedural:val": (open_plans("procedural:val"), args.eval_episodes)}
    sources = {"procedural:val": "procedural:val", "floorplans": str(args.real_plans)}
    if args.real_plans.is_dir():
        plan_sets["floorplans"] = (open_plans(str(args.real_plans)), args.real_episodes)
    else:
        print(f"ablation: {args.real_plans} not found: evaluating on procedural:val only", file=sys.stderr)

    runs: dict[str, list[dict]] = {}
    trained: dict[str, Path] = {}
    for kind in kinds:
        for seed in range(args.seeds):
            label, run_dir = f"{kind}_s{seed}", runs_dir / f"{kind}_s{seed}"
            over = [*args.overrides, *KINDS[kind], f"run.seed={seed}", f"actors.seed={1000 * seed}",
                    f"run.max_frames={args.frames}", f"run.max_minutes={args.max_minutes}", f"run.name={label}"]
            if _trained(run_dir, args.frames):
                print(f"ablation: {label}: reusing {run_dir}", file=sys.stderr)
                info = {"reused": True}
            else:
                summary, rows = train(args.config, over, run_dir, args.in_process)
                info = {"frames": summary["frames"], "learner_steps": summary["learner_step"],
                        "frames_per_s": summary["frames"] / max(summary["seconds"], 1e-9),
                        "data_wait_fraction": mean_column(rows, "data_wait_fraction"),
                        "map_loss_last": mean_column(rows[-3:], "loss_map")}
            runs.setdefault(kind, []).append({"seed": seed, "run_dir": str(run_dir), **info})
            trained[label] = run_dir
    for item in args.extra:
        name, _, path = item.partition("=")
        if not name or not path:
            p.error(f"--extra: expected NAME=RUN_DIR, got {item!r}")
        trained[name] = Path(path)

    evals: dict[str, dict[str, dict]] = {}
    per_episode: dict[str, dict[str, dict[str, list[float]]]] = {}
    # the baselines run in the world the learned runs are evaluated in: the evaluation settings too (they ignore
    # the search and agent keys); before, `--eval-set goal.planner.X=Y` changed the learned agents alone
    cfg0 = load_train_config(args.config, [*args.overrides, *args.eval_set])
    jobs = [(run_dir, sources[s], n, args.eval_steps) for s, (_, n) in plan_sets.items()
            for run_dir in trained.values()]
    done = iter(evaluate_runs(jobs, args.eval_jobs, tuple(args.eval_set)))
    for set_name, (plans, n) in plan_sets.items():
        evals[set_name], per_episode[set_name] = {}, {}
        for label in trained:
            cfg, results = next(done)
            pm = "slam" if getattr(cfg.actors, "planning_map", "agent") == "slam" else "agent (classical, odometry)"
            if cfg.algorithm != "muzero":
                pm = "none (low-level policy)"
            evals[set_name][label] = {**_agent_row(results, pm), "eval_overrides": list(cfg.run.eval_overrides)}
            per_episode[set_name][label] = {m: [getattr(r, m) for r in results] for m in METRICS}
        for base in baselines:
            results = evaluate_baseline(base, cfg0, plans, n, args.eval_steps)
            evals[set_name][base] = _agent_row(results, "agent (classical, odometry)")
            per_episode[set_name][base] = {m: [getattr(r, m) for r in results] for m in METRICS}

    comparisons: dict[str, dict[str, dict]] = {}
    summary: dict[str, dict[str, Any]] = {}
    for set_name, agents in per_episode.items():
        comparisons[set_name] = {
            f"{a} vs {b}": {m: paired(agents[a][m], agents[b][m]) for m in METRICS}
            for a, b in combinations(agents, 2)
        }
        s: dict[str, Any] = {}
        for kind in kinds:
            labels = [f"{kind}_s{i}" for i in range(args.seeds)]
            s[kind] = {m: seed_summary([float(np.mean(agents[lb][m])) for lb in labels]) for m in METRICS}
        if {"slamuzero", "muzero"} <= set(kinds):
            pairs = [comparisons[set_name][f"slamuzero_s{i} vs muzero_s{i}"]["final_coverage"]
                     for i in range(args.seeds)]
            s["slamuzero_vs_muzero"] = {
                "per_seed_paired_t": [c["paired_t"] for c in pairs],
                "per_seed_mean_diff": [c["mean_diff"] for c in pairs],
                "seeds_won_t_ge_2": sum(1 for c in pairs if (c["paired_t"] or 0) >= 2),
            }
        summary[set_name] = s
    out = {
        "config": str(args.config), "overrides": args.overrides, "eval_set": args.eval_set,
        "frames_per_run": args.frames,
        "seeds": args.seeds, "eval_steps": args.eval_steps, "noise": noise_of(cfg0),
        "pose_priors": pose_priors_of(cfg0),
        "plan_sets": {k: n for k, (_, n) in plan_sets.items()}, "runs": runs, "eval": evals,
        "paired": comparisons, "summary": summary,
        "note": "greedy evaluation; coverage scored on ground truth; paired on the same houses and seeds",
    }
    print(json.dumps(finite(out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
