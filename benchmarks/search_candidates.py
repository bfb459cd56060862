"""What each "make the search earn its cost" candidate costs, on configs/local.yaml. Prints one JSON object.

    python -m benchmarks.search_candidates [--quick] [--rounds 3]

Measured in one process, alternating the variants over ``--rounds`` rounds (a shared machine's load hits all
alike), with fresh (untrained) weights, one torch thread:
  * ``decision_ms``: one batched decision of a rollout worker's agent over ``actors.envs_per_worker`` envs
    (initial inference + search), for the baseline search (``search.num_simulations``, parent_and_siblings),
    fixed Q bounds (``qtransform: min_max`` over [0, 1]) and the early phase of a simulations schedule (4);
  * ``goal_gain_ms``: the aux/goal_gain target of one env decision (shared/world/goal_gain.py);
  * ``branch_ms``: the counterfactual branches of one sampled env decision (actors/branch_value.py, 4 goals,
    horizon 2; a worker pays it at 1 / ``branch_value.every`` of its decisions);
  * ``reanalyse_ms_per_window``: reanalysing one K-step window (a fresh search at each of its K + 1 positions,
    the target network's value at its bootstrap positions), for a batch of round(0.25 * B) windows;
  * ``learner_step_ms``: one training step of batch B, without and with GoalGainLoss (8 goals per window), and
    with GoalGainLoss and BranchValueLoss at every window (an upper bound: a run samples 1 / every of them).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np


def _timeit(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return 1000 * (time.perf_counter() - t0) / n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--quick", action="store_true", help="1 round, fewer repetitions")
    args = p.parse_args(argv)
    reps = 2 if args.quick else 5
    rounds = 1 if args.quick else args.rounds

    import torch

    torch.set_num_threads(1)
    from actors.branch_value import BranchValueConfig, branch_fields
    from deploy.algorithms import get_algorithm
    from deploy.builder import make_agent
    from deploy.config import load_train_config
    from learner.reanalyse import Reanalyser
    from learner.reanalyse_config import ReanalyseConfig
    from learner.reanalyse_cutter import ReanalyseCutter
    from learner.targets import make_windows
    from learner.trainer import Trainer
    from shared.world.goal_gain import GoalGainConfig, goal_gains
    from shared.world.sources import open_plans

    base = load_train_config("configs/local.yaml")
    algo = get_algorithm("muzero")
    plans = open_plans("procedural:train")
    n_env = base.actors.envs_per_worker
    variants = {
        "baseline": base.search,
        "min_max_0_1": dataclasses.replace(base.search, qtransform="min_max", qtransform_min_value=0.0,
                                           qtransform_max_value=1.0),
        "sims_4": dataclasses.replace(base.search, num_simulations=4),
    }
    agents = {}
    torch.manual_seed(0)
    for name, search in variants.items():
        cfg = dataclasses.replace(base, search=search)
        agent = make_agent(cfg, n_env, np.random.default_rng(0))
        envs = [algo.make_env(cfg, plans, e) for e in range(n_env)]
        for e, env in enumerate(envs):
            agent.begin_episode(e, env.reset(seed=e, plan=plans.get(e)))
        agents[name] = agent
    weights = {k: v.numpy() for k, v in agents["baseline"].model.net.state_dict().items()}
    for agent in agents.values():
        agent.set_weights(weights)
    gg_env = algo.make_env(base, plans, 0)
    gg_env.reset(seed=0, plan=plans.get(0))
    rng = np.random.default_rng(0)
    for _ in range(5):
        gg_env.step(int(rng.integers(64)))

    # reanalysis and learner steps on synthetic windows of the run's layout (their values do not matter for cost)
    c = base.learner
    branches = BranchValueConfig(goals=4, every=1, horizon=2)
    rcfg = ReanalyseConfig(fraction=0.25)
    layout = synthetic_layout(base, rcfg, branches)
    segs = [_segment(layout, rng) for _ in range(8)]
    n_rean = rcfg.windows_per_batch(c.batch_size)
    starts = rng.integers(0, layout.length, n_rean)
    cut = ReanalyseCutter(c.unroll_steps, c.td_steps, c.discount)([segs[i % 8] for i in range(n_rean)], starts, rng)
    reanalyser = Reanalyser(base.model, base.search, rcfg, c.unroll_steps, c.td_steps, c.discount)
    reanalyser.set_target(0, weights)
    starts_b = rng.integers(0, layout.length, c.batch_size)
    batch = make_windows([segs[i % 8] for i in range(c.batch_size)], starts_b, c.unroll_steps, c.td_steps, c.discount)
    trainers = {"plain": Trainer(base.model, c),
                "goal_gain_loss": Trainer(base.model, dataclasses.replace(
                    c, extra_losses={"learner.aux_losses:GoalGainLoss": 1.0})),
                "goal_gain_and_branch_value_loss": Trainer(base.model, dataclasses.replace(
                    c, extra_losses={"learner.aux_losses:GoalGainLoss": 1.0,
                                     "learner.aux_losses:BranchValueLoss": 1.0}))}

    out: dict[str, dict[str, list[float]]] = {"decision_ms": {k: [] for k in agents}, "goal_gain_ms": {"all": []},
                                              "branch_ms": {"all": []},
                                              "reanalyse_ms_per_window": {"all": []},
                                              "learner_step_ms": {k: [] for k in trainers}}
    for _ in range(rounds):
        for name, agent in agents.items():
            out["decision_ms"][name].append(_timeit(lambda a=agent: a.act(greedy=False), reps))
        out["goal_gain_ms"]["all"].append(_timeit(lambda: goal_gains(gg_env, GoalGainConfig(enabled=True)), reps))
        out["branch_ms"]["all"].append(_timeit(lambda: branch_fields(gg_env, branches, c.discount, rng), reps))
        out["reanalyse_ms_per_window"]["all"].append(_timeit(lambda: reanalyser.reanalyse(cut), 1) / n_rean)
        for name, trainer in trainers.items():
            out["learner_step_ms"][name].append(_timeit(lambda t=trainer: t.train_step(batch), 2))
    summary = {part: {k: round(float(np.median(v)), 2) for k, v in d.items()} for part, d in out.items()}
    print(json.dumps({
        "benchmark": "search_candidates", "rounds": rounds, "envs_per_decision": n_env,
        "num_simulations": base.search.num_simulations, "reanalysed_windows_per_batch": n_rean,
        "batch_size": c.batch_size, "median_ms": summary,
        "note": "shared 2-core machine: compare variants within this run only",
    }))
    return 0


def synthetic_layout(base, rcfg, branches):  # noqa: ANN001, ANN201 - TrainConfig, ReanalyseConfig, BranchValueConfig
    """The run's layout with the goal-gain and branch targets added to its own core fields (a registering
    model's loss needs aux/frame_true_pose: without it the learner step raised KeyError)."""
    layout = dataclasses.replace(base, reanalyse=rcfg).layout()
    extra = (("aux/goal_gain", (base.model.num_actions,), "float32"), *branches.core_shapes())
    return dataclasses.replace(layout, core_shapes=(*extra, *layout.core_shapes))


def _segment(layout, rng) -> dict:
    seg = {}
    for name, (shape, dtype) in layout.array_specs().items():
        if dtype == np.float32:  # e.g. true poses: all-zero ones are refused as never stored
            seg[name] = rng.random(shape).astype(dtype)
        else:
            seg[name] = (rng.random(shape) < 0.5).astype(dtype) if dtype != np.bool_ else np.zeros(shape, bool)
    n = layout.total
    seg["valid"][:] = True
    seg["action"] = rng.integers(0, layout.num_actions, n).astype(np.int32)
    seg["policy"] = np.full((n, layout.num_actions), 1.0 / layout.num_actions, np.float32)
    seg["weight_version"] = 0
    return seg


if __name__ == "__main__":
    sys.exit(main())
