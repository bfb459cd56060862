"""Greedy evaluation episodes of any :class:`shared.core.Agent`, batched over its envs, with the coverage
metrics of ``shared/world/evaluate.py`` (the same as the baselines')::

    results = evaluate_agent(agent, make_env, plans, episodes=20, steps=1000, seed=0, name="learned")
    coverage_table(results)                                 # shared/world/evaluate.py

Episode ``i`` plays ``plans.get(i % len(plans))`` with seed ``seed + i`` (as ``run_episodes`` does for the
baselines), so learned agents and baselines are paired on the same houses and start poses. The agent's N
envs play episodes i, i + N, ... side by side, one batched decision for all of them; an env with no episode
left idles. Coverage comes from ``info["truth"]`` (scoring reads ground truth); the agent gets the info
without it. ``agent.episode_summary`` (e.g. SLAM figures) lands in ``EpisodeResult.extra``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from shared.core import Agent
from shared.world.evaluate import EpisodeResult, curve_metrics

from .rollout import without_truth


class _Episode:
    """Trace of one running episode."""

    def __init__(self, index: int, world: Any) -> None:
        self.index, self.t0 = index, time.perf_counter()
        self.cov, self.m2 = [float(world.coverage)], [float(world.covered_m2)]
        self.outcomes: dict[str, int] = {}
        self.decisions = self.retargets = self.escapes = 0
        self.ret = 0.0
        self.then = (np.asarray(world.true_pose).copy(), np.asarray(world.odom_pose).copy())  # at the decision


def evaluate_agent(
    agent: Agent,
    make_env: Callable[[], Any],
    plans: Any,
    episodes: int,
    steps: int,
    seed: int = 0,
    name: str = "learned",
    on_episode: Callable[[EpisodeResult], None] | None = None,
    on_step: Callable[[int, Any, dict], None] | None = None,
) -> list[EpisodeResult]:
    """Plays ``episodes`` greedy episodes of at most ``steps`` low-level steps; results in episode order.

    ``make_env()`` builds one env whose episodes last ``steps`` low-level steps (the world's max_steps);
    ``on_episode`` is called as each episode ends (progress bars), ``on_step(i, env, info)`` after each
    env step of episode ``i`` (videos)."""
    if episodes <= 0 or steps <= 0:
        raise ValueError(f"evaluate_agent: episodes and steps must be > 0, got {episodes}, {steps}")
    n = min(agent.num_envs, episodes) if hasattr(agent, "num_envs") else 1
    envs = [make_env() for _ in range(n)]
    running: list[_Episode | None] = [None] * n
    results: dict[int, EpisodeResult] = {}
    next_index = 0

    def start(k: int) -> None:
        nonlocal next_index
        if next_index >= episodes:
            running[k] = None
            return
        i, next_index = next_index, next_index + 1
        plan = plans.get(i % len(plans)) if plans is not None else None
        obs = envs[k].reset(seed=seed + i, plan=plan)
        running[k] = _Episode(i, envs[k].world)
        agent.begin_episode(k, obs)

    for k in range(n):
        start(k)
    while any(r is not None for r in running):
        step = agent.act(greedy=True)
        for k, env in enumerate(envs):
            ep = running[k]
            if ep is None:
                continue
            ep.then = (np.asarray(env.world.true_pose).copy(), np.asarray(env.world.odom_pose).copy())
            obs, reward, term, trunc, info = env.step(int(step.actions[k]), **step.env_kwargs[k])
            ep.decisions += 1
            ep.ret += float(reward)
            truth = info.get("truth", {}).get("frames", {})
            ep.cov.extend(float(v) for v in truth.get("coverage", [env.world.coverage]))
            ep.m2.extend(float(v) for v in truth.get("covered_m2", [env.world.covered_m2]))
            if "planner" in info:
                ep.outcomes[info["planner"]] = ep.outcomes.get(info["planner"], 0) + 1
            ep.retargets += int(info.get("retargeted", False))
            ep.escapes += int(info.get("stuck_escapes", 0))
            if on_step is not None:
                on_step(ep.index, env, info)
            done = bool(term or trunc) or env.world.steps >= steps
            agent.observe(k, obs, float(reward), done, without_truth(info))
            if done:
                res = _result(ep, env.world, steps, name, seed, agent.episode_summary(k))
                results[ep.index] = res
                if on_episode is not None:
                    on_episode(res)
                start(k)
    return [results[i] for i in range(episodes)]


def _result(ep: _Episode, world: Any, steps: int, name: str, seed: int, summary: dict) -> EpisodeResult:
    from shared.world.slam_metrics import episode_figures

    metrics = curve_metrics(np.array(ep.cov[: steps + 1]), np.array(ep.m2[: steps + 1]), steps)
    summary = summary or {}
    extra = {k: v for k, v in summary.items() if np.ndim(v) == 0}
    if hasattr(world, "odom_pose"):  # SLAM figures (scoring reads ground truth), dead reckoning's beside them
        then, odom = ep.then
        odom = summary.get("odom_at_decision", odom)
        extra.update(episode_figures(summary.get("map_estimate"), summary.get("pose_estimate"), world, then, odom))
    extra["return"] = ep.ret
    return EpisodeResult(
        agent=name, plan=world.plan.name, seed=seed + ep.index, steps=int(world.steps), decisions=ep.decisions,
        collisions=int(world.collisions), path_length=float(world.path_length), planner=ep.outcomes,
        retargets=ep.retargets, stuck_escapes=ep.escapes, wall_s=time.perf_counter() - ep.t0, extra=extra,
        **metrics,
    )


def summarize_results(results: list[EpisodeResult]) -> dict[str, Any]:
    """Mean/std of coverage, AUC, steps to 90 % and of every numeric agent-side figure over the episodes."""
    cov = np.array([r.final_coverage for r in results])
    auc = np.array([r.auc for r in results])
    reached = [r.steps_to_90 for r in results if r.steps_to_90 is not None]
    out: dict[str, Any] = {
        "episodes": len(results),
        "coverage": float(cov.mean()), "coverage_std": float(cov.std()),
        "auc": float(auc.mean()), "auc_std": float(auc.std()),
        "covered_m2": float(np.mean([r.final_m2 for r in results])),
        "steps_to_90": float(np.mean(reached)) if reached else None,
        "reached_90": len(reached),
        "collisions": float(np.mean([r.collisions for r in results])),
        "per_episode": [round(float(c), 4) for c in cov],
    }
    keys = sorted({k for r in results for k in r.extra})
    for k in keys:
        vals = [float(r.extra[k]) for r in results if isinstance(r.extra.get(k), (int, float))]
        if vals:
            out[k] = float(np.mean(vals))
    return out


class Evaluator:
    """Greedy held-out episodes of the newest published weights, off the training path (Ray wraps it as the
    ``evaluator`` actor; in process it runs between learner steps)::

        ev = Evaluator(agent, make_env, plans, variables, episodes=4, steps=1000, probe=value_probe)
        row = ev.evaluate()        # {"weight_version", "coverage", "auc", ..., SLAM figures}
        row = ev.probe()           # {"weight_version", "probe_rho_q", "probe_regret_q", ...} (actors/value_probe.py)
    """

    def __init__(self, agent: Agent, make_env: Callable[[], Any], plans: Any, variables: Any, episodes: int,
                 steps: int, seed: int = 0, probe: Any = None) -> None:
        self.agent, self.make_env, self.plans, self.variables = agent, make_env, plans, variables
        self.episodes, self.steps, self.seed = episodes, steps, seed
        self.version = -1
        self.value_probe = probe  # actors.value_probe.ValueProbe over its own one-env agent, or None

    def probe(self) -> dict[str, Any]:
        """The value probe of the newest weights: its figures prefixed ``probe_`` (run log and eval.csv)."""
        if self.value_probe is None:
            raise RuntimeError("Evaluator: no value probe configured (run.probe_every_steps is 0)")
        version, weights = self.variables.get_variables()
        self.value_probe.agent.set_weights(weights)
        figures = self.value_probe.run()
        return {"weight_version": int(version), **{f"probe_{k}": v for k, v in figures.items()}}

    def evaluate(self) -> dict[str, Any]:
        t0 = time.perf_counter()
        version, weights = self.variables.get_variables()
        if version != self.version:
            self.agent.set_weights(weights)
            self.version = int(version)
        results = evaluate_agent(self.agent, self.make_env, self.plans, self.episodes, self.steps, self.seed)
        return {"weight_version": self.version, **summarize_results(results), "seconds": time.perf_counter() - t0}
