"""Does the model rank goals the way the world does? Probe a trained checkpoint's reward, value and prior.

    python -m benchmarks.value_probe RUN_DIR                       # 4 held-out houses, every 4th decision
    python -m benchmarks.value_probe RUN_DIR --episodes 8 --every 2 --horizon 3 search.num_simulations=1

The agent plays greedy episodes as ``slamuzero eval`` does. At every ``--every``-th decision the probe
copies the environment once per goal, steps each copy with that goal and records the true coverage gain
(with ``--horizon H``, plus the discounted gains of H more decisions of the nearest-frontier agent, a
stand-in for "what this goal leads to"). Next to it, from one batched recurrent inference over all goals:
the predicted reward r(s, a), the model's Q = r + discount * v(s') and the policy prior
(v(s') shrunk toward v(s) when ``search.leaf_value_weight`` < 1, as the search does). With a horizon it also
reports ``rho_next_value_future``: how discount * v(s') ranks the gains *after* each goal (the frontier
decisions' part), the target of ``learner.aux_losses:BranchValueLoss``, and their spread ``future_std``.

``--draws K`` steps each goal's copy K times with different noise streams (actuation, odometry): the ranks
are scored against the mean gain, and ``rho_retest`` (one draw's ranking of another) says how much of a
one-draw rho the noise alone leaves possible.

``--oracle`` instead plays greedy one-step lookahead on the *true* gains (the goal whose copy gained the
most; ties broken at random): a cheating reference for what a perfect reward model buys with one-step
search, on the same houses and seeds as ``benchmarks.learn``'s evaluation.

Per root it reports the Spearman rank correlation of each prediction with the true gain, and the regret
(true gain of the best goal minus that of the goal each ranking would pick, in coverage fractions). Over
all decisions it also compares the root value with the discounted return the agent really got. With
``model.gain_read`` it also reports the read-out's part of r (``read_std``, its spread across goals, and
``read_slope_per_m2``, its slope against the estimate) and ``rho_reward_noread``, r's rho without it. Prints
one JSON object; ``--rows FILE`` writes one JSON line per probed root (with ``--per-goal``, each goal's true
gain, predictions and features too: which goals does a ranking overrate?).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from actors.value_probe import (  # noqa: F401  (re-exported: the probe's parts live in actors/value_probe.py)
    OneStepOracle,
    ProbingAgent,
    discounted_returns,
    model_predictions,
    probe_root,
    ranks,
    spearman,
    summarize_probe,
    true_outcomes,
)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path, help="Run directory or checkpoint file.")
    p.add_argument("--plans", default="procedural:val", help="Plan source (default procedural:val).")
    p.add_argument("--episodes", type=int, default=4, help="Episodes (houses), default 4.")
    p.add_argument("--steps", type=int, default=1000, help="T of each episode (default 1000).")
    p.add_argument("--every", type=int, default=4, help="Probe every k-th decision (default 4).")
    p.add_argument("--horizon", type=int, default=0, help="Frontier decisions after each probed goal (default 0).")
    p.add_argument("--draws", type=int, default=1,
                   help="Noise draws of each goal's true gain (default 1): with 2 or more the ranks are scored "
                        "against their mean, and rho_retest says how one draw ranks another.")
    p.add_argument("--oracle", action="store_true", help="Play the true-gain one-step oracle instead.")
    p.add_argument("--rows", type=Path, help="Write one JSON line per probed root here.")
    p.add_argument("--per-goal", action="store_true",
                   help="With --rows: each row also holds every goal's true gain, predictions and features "
                        "(distance, own-map explored fraction, true explorable fraction, planner status).")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="Search / goal-rule overrides, as for eval.")
    args = p.parse_intermixed_args(argv)  # RUN_DIR, options, then KEY=VALUE (plain parse_args rejects that)
    if args.episodes < 1 or args.every < 1 or args.horizon < 0 or args.steps < 1 or args.draws < 1:
        p.error("--episodes, --every, --steps and --draws must be >= 1 and --horizon >= 0")
    if args.per_goal and not args.rows:
        p.error("--per-goal needs --rows FILE (the per-goal arrays go into the rows)")

    import torch

    from actors.evaluation import evaluate_agent
    from deploy.algorithms import get_algorithm
    from deploy.commands.eval import load_agent
    from shared.world.evaluate import run_episodes
    from shared.world.sources import open_plans

    torch.set_num_threads(1)
    cfg, make_agent, state = load_agent(args.run_dir, overrides=tuple(args.overrides))
    discount = cfg.learner.discount
    plans = open_plans(args.plans)
    wcfg = dataclasses.replace(cfg.world, max_steps=args.steps)
    rows: list[dict] = []
    episodes: list[dict] = []
    if args.oracle:
        oracle = run_episodes(
            lambda: OneStepOracle(args.horizon, discount, seed=0), plans, args.episodes, args.steps, 0, wcfg,
            cfg.goal, name="oracle",
        )
        per = [round(r.final_coverage, 4) for r in oracle]
        print(json.dumps({"agent": "one_step_oracle", "horizon": args.horizon, "episodes": args.episodes,
                          "coverage": float(np.mean(per)), "per_episode": per}))
        return 0
    inner = make_agent(1)
    env_of: list[Any] = []
    algo = get_algorithm(cfg.algorithm)

    def make_env() -> Any:
        env_of.append(algo.make_env(cfg, plans, 0, max_steps=args.steps))
        return env_of[-1]

    agent = ProbingAgent(inner, env_of, args.every, args.horizon, discount, rows, episodes, args.draws,
                         cfg.search.leaf_value_weight, per_goal=args.per_goal)
    results = evaluate_agent(agent, make_env, plans, args.episodes, args.steps, 0)
    if args.rows:
        args.rows.write_text("".join(json.dumps(r) + "\n" for r in rows))
    print(json.dumps(summarize(rows, episodes, results, discount, args, state)))
    return 0


def summarize(rows: list[dict], episodes: list[dict], results: list, discount: float, args, state: dict) -> dict:
    return {
        "run_dir": str(args.run_dir),
        "learner_step": int(state.get("step", -1)),
        "overrides": args.overrides,
        "horizon": args.horizon,
        "draws": args.draws,
        **summarize_probe(rows, episodes, results, discount),
    }


if __name__ == "__main__":
    sys.exit(main())
