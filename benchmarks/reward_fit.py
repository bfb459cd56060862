"""Can the network learn to rank goals at all? An offline, supervised test of r(s, a). Prints one JSON object.

    python -m benchmarks.reward_fit RUN_DIR                      # 8 episodes, 2 held out, 4 variants
    python -m benchmarks.reward_fit RUN_DIR --episodes 10 --fit-steps 600 --true-heldout

The training runs' reward heads do not rank goals (``benchmarks.value_probe``: Spearman rho ~0, predictions
spread a seventh of the true gains'), with or without the dense per-goal target (``GoalGainLoss``). This
separates the two possible reasons: the RL loop (targets, replay, weights) or the network and its loss (the
hidden state lacks what matters, or the categorical support hides it).

1. Collect: greedy episodes of RUN_DIR's agent on ``--plans``; at every ``--every``-th decision it keeps the
   observation the agent read and the goal-gain proxy of all goals (shared/world/goal_gain.py, the target
   GoalGainLoss trains on) and, with ``--true-heldout``, the true one-step gains of the held-out episodes' roots
   (env copies, as the value probe); and the proxy computed from the agent's own map alone (``truth: false``), a
   hand-made predictor that reads only what the agent knows: the reference for what its map allows.
2. Fit: from the checkpoint's weights, each variant trains r(s, a) of every goal of the training episodes'
   roots towards the proxy with the reward term's KL (Adam, the run's learning rate), either with h frozen
   (``frozen``: does the hidden state hold it?) or end to end (``full``), on the run's reward support or one
   with ``max_value`` ``--narrow`` (``narrow``: does the support's resolution matter?).
3. Report, on the held-out episodes' roots (other houses): rho of r(s, .) against the proxy (and the true
   gains), the regret of r's pick, r's spread across goals against the target's, before and after fitting.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.reward_fit_heads import (  # noqa: F401  (re-exported: tests and callers import them from here)
    evaluate,
    evaluate_map_head,
    fit,
    fit_map_head,
    map_goal_reward,
    rank_figures,
    root_maps,
)


class CollectingAgent:
    """One env's agent that records (observation, proxy gains[, true gains]) every ``every``-th decision."""

    num_envs = 1

    def __init__(self, inner: Any, env_of: list, every: int, gain_cfg: Any, roots: list, true_from: int) -> None:
        self.inner, self.env_of, self.every, self.gain_cfg = inner, env_of, every, gain_cfg
        self.roots, self.true_from = roots, true_from
        self.num_actions, self.n, self.episode = inner.num_actions, 0, -1

    def set_weights(self, weights: Any) -> None:
        self.inner.set_weights(weights)

    def begin_episode(self, e: int, env_obs: dict) -> None:
        self.inner.begin_episode(e, env_obs)
        self.n, self.episode = 0, self.episode + 1

    def act(self, greedy: bool = True, temperature: float = 1.0) -> Any:
        from actors.value_probe import true_outcomes
        from shared.world.goal_gain import goal_gains

        row = None
        if self.n % self.every == 0:
            env = self.env_of[-1]
            row = {"episode": self.episode, "obs": copy.deepcopy(self.inner.current_observation(0)),
                   "proxy": goal_gains(env, self.gain_cfg).astype(np.float32),
                   # the same proxy from the agent's own map only: what the agent's information allows by hand
                   "own_map": goal_gains(env, dataclasses.replace(self.gain_cfg, truth=False)).astype(np.float32),
                   "valid": np.asarray(self.inner.valid_actions(0), bool)}
        step = self.inner.act(greedy=True)
        if row is not None:
            if self.episode >= self.true_from:  # the copies step as the real step will: its map, its believed pose
                row["true"] = true_outcomes(env, step.env_kwargs[0], np.arange(self.num_actions), 0, 0.0)
            self.roots.append(row)
        self.n += 1
        return step

    def observe(self, e: int, env_obs: dict, reward: float, done: bool, info: dict) -> None:
        self.inner.observe(e, env_obs, reward, done, info)

    def episode_summary(self, e: int) -> dict:
        return self.inner.episode_summary(e)


def save_roots(path: Path, roots: list[dict]) -> None:
    """Roots as flat arrays in one .npz ('i/obs/NAME', 'i/proxy', ...): read back without pickle."""
    flat: dict[str, np.ndarray] = {}
    for i, r in enumerate(roots):
        for k, v in r.items():
            if k == "obs":
                flat.update({f"{i}/obs/{n}": np.asarray(x) for n, x in v.items()})
            else:
                flat[f"{i}/{k}"] = np.asarray(v)
    np.savez_compressed(path, **flat)


def load_roots(path: Path) -> list[dict]:
    with np.load(path, allow_pickle=False) as z:
        roots: dict[int, dict] = {}
        for key in z.files:
            i, _, rest = key.partition("/")
            r = roots.setdefault(int(i), {"obs": {}})
            if rest.startswith("obs/"):
                r["obs"][rest[4:]] = z[key]
            else:
                r[rest] = int(z[key]) if rest == "episode" else z[key]
    return [roots[i] for i in sorted(roots)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path, help="Run directory or checkpoint file.")
    p.add_argument("--plans", default="procedural:val")
    p.add_argument("--episodes", type=int, default=8, help="Episodes collected (default 8).")
    p.add_argument("--heldout", type=int, default=2, help="The last N episodes are held out (default 2).")
    p.add_argument("--steps", type=int, default=1000, help="T of each episode.")
    p.add_argument("--every", type=int, default=1, help="Keep every k-th decision as a root (default 1).")
    p.add_argument("--fit-steps", type=int, default=400)
    p.add_argument("--batch-roots", type=int, default=8, help="Roots per fitting step (x all goals).")
    p.add_argument("--narrow", type=float, default=0.1, help="max_value of the narrow support (default 0.1).")
    p.add_argument("--variants", default="frozen,frozen_narrow,full,full_narrow")
    p.add_argument("--true-heldout", action="store_true", help="Also the true gains of the held-out roots.")
    p.add_argument("--save-roots", type=Path, help="Keep the collected roots here (.npz, no pickle) ...")
    p.add_argument("--load-roots", type=Path, help="... and fit on them again without playing (the same RUN_DIR, "
                   "--episodes and --heldout).")
    p.add_argument("--quick", action="store_true", help="3 episodes of 200 steps, 30 fitting steps")
    args = p.parse_args(argv)
    if args.quick:
        args.episodes, args.heldout, args.steps, args.fit_steps = 3, 1, 200, 30
    if not 1 <= args.heldout < args.episodes or args.every < 1 or args.fit_steps < 1:
        p.error("need 1 <= --heldout < --episodes, --every >= 1, --fit-steps >= 1")
    known = {"frozen", "frozen_narrow", "full", "full_narrow", "map_head", "map_head_narrow", "map_head_mse"}
    variants = [v for v in args.variants.split(",") if v]
    if bad := [v for v in variants if v not in known]:
        p.error(f"--variants: unknown {bad} (known: {sorted(known)})")

    import torch

    from actors.evaluation import evaluate_agent
    from deploy.algorithms import get_algorithm
    from deploy.commands.eval import load_agent
    from shared.networks.config import SupportConfig
    from shared.networks.support import Support
    from shared.world.goal_gain import GoalGainConfig
    from shared.world.sources import open_plans

    torch.set_num_threads(1)
    np.seterr(invalid="ignore")  # Spearman of a constant row is NaN (left out of the means)
    cfg, make_agent, state = load_agent(args.run_dir)
    plans = open_plans(args.plans)
    algo = get_algorithm(cfg.algorithm)
    env_of: list[Any] = []

    def make_env() -> Any:
        env_of.append(algo.make_env(cfg, plans, 0, max_steps=args.steps))
        return env_of[-1]

    roots: list[dict] = []
    inner = make_agent(1)
    true_from = args.episodes - args.heldout if args.true_heldout else args.episodes
    t0 = time.perf_counter()
    if args.load_roots:
        roots = load_roots(args.load_roots)
        args.true_heldout = all("true" in r for r in roots if r["episode"] >= args.episodes - args.heldout)
    else:
        agent = CollectingAgent(inner, env_of, args.every, GoalGainConfig(enabled=True), roots, true_from)
        evaluate_agent(agent, make_env, plans, args.episodes, args.steps, 0)
        if args.save_roots:
            save_roots(args.save_roots, roots)
    collect_s = time.perf_counter() - t0
    split = args.episodes - args.heldout
    train = [r for r in roots if r["episode"] < split]
    held = [r for r in roots if r["episode"] >= split]
    base_net = inner.model.net
    wide = base_net.reward_support
    narrow = Support(dataclasses.replace(SupportConfig(), max_value=args.narrow, bins=wide.bins, eps=wide.eps))
    keys = ["proxy"] + (["true"] if args.true_heldout else [])
    out: dict[str, Any] = {
        "benchmark": "reward_fit", "run_dir": str(args.run_dir), "learner_step": int(state.get("step", -1)),
        "plans": args.plans, "episodes": args.episodes, "train_roots": len(train), "heldout_roots": len(held),
        "collect_s": round(collect_s, 1), "fit_steps": args.fit_steps, "batch_roots": args.batch_roots,
        "supports": {"wide": repr(wide), "narrow": repr(narrow)},
        "proxy_scale": {"mean": float(np.mean([r["proxy"].mean() for r in roots])),
                        "max": float(np.max([r["proxy"].max() for r in roots]))},
        "before": {k: evaluate(base_net, wide, held, k) for k in keys},
        "before_train_roots": evaluate(base_net, wide, train, "proxy"),
        "variants": {},
    }
    # a hand-made predictor from the agent's own map (no learning): a reference for the fitted heads
    out["own_map_proxy_heldout"] = {k: float(np.nanmean([rank_figures(r["own_map"], np.asarray(r[k], float),
                                                                      r["valid"])["rho"] for r in held]))
                                    for k in keys if all("own_map" in r for r in held)}
    if args.true_heldout:
        from actors.value_probe import spearman

        out["proxy_vs_true"] = float(np.nanmean([spearman(r["proxy"][r["valid"]], r["true"][r["valid"]])
                                                 for r in held]))
    for v in variants:
        if v.startswith("map_head"):
            import torch

            support = narrow if v.endswith("narrow") else wide
            torch.manual_seed(0)
            head = map_goal_reward(base_net.cfg)
            tm, tp = root_maps(base_net, train)
            hm, hp = root_maps(base_net, held)
            t1 = time.perf_counter()
            targets = torch.as_tensor(np.stack([r["proxy"] for r in train]), dtype=torch.float32)
            losses = fit_map_head(head, support, tm, tp, targets, args.fit_steps, args.batch_roots, cfg.learner.lr,
                                  0, mse=v.endswith("mse"))
            head.eval()
            tail = max(1, len(losses) // 10)
            out["variants"][v] = {
                "loss_first": float(np.mean(losses[:tail])), "loss_last": float(np.mean(losses[-tail:])),
                "fit_s": round(time.perf_counter() - t1, 1),
                "train_roots": evaluate_map_head(head, support, tm, tp, train, "proxy"),
                "heldout": {k: evaluate_map_head(head, support, hm, hp, held, k) for k in keys},
            }
            print(json.dumps({"variant": v, **out["variants"][v]}), file=sys.stderr, flush=True)
            continue
        net = copy.deepcopy(base_net)
        support = narrow if v.endswith("narrow") else wide
        t1 = time.perf_counter()
        losses = fit(net, support, train, args.fit_steps, args.batch_roots, cfg.learner.lr, v.startswith("frozen"), 0)
        tail = max(1, len(losses) // 10)
        out["variants"][v] = {
            "loss_first": float(np.mean(losses[:tail])), "loss_last": float(np.mean(losses[-tail:])),
            "fit_s": round(time.perf_counter() - t1, 1),
            "train_roots": evaluate(net, support, train, "proxy"),
            "heldout": {k: evaluate(net, support, held, k) for k in keys},
        }
        print(json.dumps({"variant": v, **out["variants"][v]}), file=sys.stderr, flush=True)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
