"""How good and how dear is the goal-gain target (shared/world/goal_gain.py)? Prints one JSON object.

    python -m benchmarks.goal_gain [--quick] [--episodes 3] [--every 5] [--agent frontier]

Random-goal (or ``--agent frontier``: nearest-frontier) episodes on ``procedural:val`` with configs/local.yaml's
world and goal grid. At every ``--every``-th
decision it computes the proxy (both variants: ``truth`` on and off) and the true one-step gain of every goal
from env copies (actors/value_probe.py ``true_outcomes``, the value probe's reference), and reports per variant
the mean Spearman rho and Pearson r with the true gains over those roots, the regret of the proxy's best goal,
``lift5`` (the true gain of its top five goals above the mean goal's),
the mean proxy and mean true gain (its scale), and the milliseconds per call (the cost added to each decision of a
rollout worker that records the target). Same process, same roots: the variants' times are comparable. It also
times ``gain_estimate`` (the observation of ``model.gain_input``) with the compiled kernels and with the numpy path
on the same roots (``estimate_ms``, their ratio, and whether they agree bit for bit).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--decisions", type=int, default=40, help="Decisions per episode.")
    p.add_argument("--every", type=int, default=5)
    p.add_argument("--agent", choices=("random", "frontier"), default="random",
                   help="Who plays the episodes whose decisions are scored (default random goals).")
    p.add_argument("--quick", action="store_true", help="1 episode of 15 decisions")
    args = p.parse_args(argv)
    if args.quick:
        args.episodes, args.decisions = 1, 15

    from actors.value_probe import spearman, true_outcomes
    from deploy.algorithms import get_algorithm
    from deploy.config import load_train_config
    from shared.world import kernels
    from shared.world.baselines import FrontierAgent
    from shared.world.goal_gain import GoalGainConfig, gain_estimate, goal_gains
    from shared.world.sources import open_plans

    cfg = load_train_config("configs/local.yaml")
    env = get_algorithm("muzero").make_env(cfg, open_plans("procedural:val"), 0)
    plans = open_plans("procedural:val")
    base = GoalGainConfig(enabled=True)
    variants = {"truth": base, "agent_map": dataclasses.replace(base, truth=False),
                "agent_map_fade_0.25m": dataclasses.replace(base, truth=False, unknown_fade_m=0.25),
                "truth_plan_0.1m": dataclasses.replace(base, plan_cell_m=0.1),
                "truth_9_rays": dataclasses.replace(base, rays=9)}
    stats: dict[str, dict[str, list[float]]] = {k: {"rho": [], "r": [], "regret": [], "lift5": [], "proxy_mean": [],
                                                    "true_mean": [], "constant": [], "ms": []}
                                                for k in variants}
    regret_random, true_ms = [], []
    estimate_ms: dict[str, list[float]] = {"numpy": [], **({"numba": []} if kernels.active() is not None else {})}
    est: dict[str, np.ndarray] = {}
    same: list[bool] = []
    rng = np.random.default_rng(0)
    np.seterr(invalid="ignore")  # Spearman of a constant row is NaN (left out of the means)
    env.reset(seed=0, plan=plans.get(0))
    gain_estimate(env)  # the compiled kernels' first call loads them from numba's cache
    for ep in range(args.episodes):
        env.reset(seed=ep, plan=plans.get(ep))
        frontier = FrontierAgent(seed=ep)
        frontier.reset(env)
        for d in range(args.decisions):
            if d % args.every == 0:
                t0 = time.perf_counter()
                true = true_outcomes(env, None, np.arange(env.num_actions), 0, cfg.learner.discount)
                true_ms.append(1000 * (time.perf_counter() - t0))
                regret_random.append(float(true.max() - true.mean()))
                for name, gcfg in variants.items():
                    t0 = time.perf_counter()
                    g = goal_gains(env, gcfg)
                    s = stats[name]
                    s["ms"].append(1000 * (time.perf_counter() - t0))
                    s["rho"].append(spearman(g, true))
                    s["r"].append(float(np.corrcoef(g, true)[0, 1]) if g.std() > 0 and true.std() > 0 else np.nan)
                    s["regret"].append(float(true.max() - true[int(np.argmax(g))]))
                    s["lift5"].append(float(true[np.argsort(-g, kind="stable")[:5]].mean() - true.mean()))
                    s["proxy_mean"].append(float(g.mean()))
                    s["constant"].append(float(g.std() == 0))  # a root where every goal gets the same value
                    s["true_mean"].append(float(true.mean()))
                for choice in estimate_ms:  # the input of model.gain_input, compiled kernels against numpy
                    # (forced() builds new dispatchers, whose first call loads them: the compiled side uses the
                    # process's kernels, warmed up before the loop)
                    with kernels.forced("numpy") if choice == "numpy" else contextlib.nullcontext():
                        t0 = time.perf_counter()
                        est[choice] = gain_estimate(env)
                        estimate_ms[choice].append(1000 * (time.perf_counter() - t0))
                same.append(bool(np.array_equal(est["numba"], est["numpy"])) if "numba" in est else True)
            goal = frontier.act({}, env) if args.agent == "frontier" else int(rng.integers(env.num_actions))
            _, _, term, trunc, _ = env.step(goal)
            if term or trunc:
                break

    def summary(v: list[float]) -> dict[str, float]:
        a = np.asarray(v, float)
        a = a[np.isfinite(a)]
        return {"mean": float(a.mean()), "std": float(a.std())} if a.size else {"mean": None, "std": None}

    out = {
        "benchmark": "goal_gain",
        "roots": len(regret_random),
        "agent": args.agent,
        "configs": {name: dataclasses.asdict(v) for name, v in variants.items()},
        "regret_random_goal": summary(regret_random),
        "true_outcomes_ms": summary(true_ms),
        "variants": {name: {k: summary(v) for k, v in s.items()} for name, s in stats.items()},
        # gain_estimate (model.gain_input's observation) per decision: compiled kernels vs the numpy path, same roots
        "estimate_ms": {k: summary(v) for k, v in estimate_ms.items()},
        "estimate_numpy_over_compiled": (float(np.mean(estimate_ms["numpy"]) / np.mean(estimate_ms["numba"]))
                                         if estimate_ms.get("numba") else None),
        "estimate_bit_exact": all(same),
        "note": "2-core machine shared with other jobs: ms are noisy; compare the variants' ms within this run",
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
