"""Training and evaluating runs for the benchmarks (learn, ablation): one place for the driver set-up.

    summary, rows = train(config, overrides, run_dir)               # a local Ray cluster, or in process
    results = evaluate_run(run_dir, plans, episodes=20, steps=1000)  # greedy, paired houses and seeds
    outs = evaluate_runs([(run_dir, "procedural:val", 20, 1000), ...], jobs=2)   # the same, in 2 processes
    base = evaluate_baseline("frontier", cfg, plans, 20, 1000)
"""

from __future__ import annotations

import csv
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def train(config: Path, overrides: list[str], run_dir: Path, in_process: bool = False,
          quiet: bool = False) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """Trains ``config`` + ``overrides`` into ``run_dir``; returns the driver's summary and the run-log rows."""
    from deploy.builder import build_system
    from deploy.config import load_train_config
    from deploy.driver import run_training

    cfg = load_train_config(config, [*overrides, f"run.run_dir={run_dir}", "run.dashboard=false"])
    info = None
    if not in_process:
        from deploy.ray_init import connect

        info = connect(num_cpus=cfg.run.ray_num_cpus or None, include_dashboard=False)

    def report(r: dict) -> None:
        if not quiet:
            print(f"[{r['time_s']:.0f}s] frames {r['frames']} learner {r['learner_step']} "
                  f"map {r.get('loss_map', float('nan')):.3f} cov {r['coverage']:.3f}", file=sys.stderr)

    t0 = time.perf_counter()
    try:
        summary = run_training(build_system(cfg, run_dir, "local" if in_process else "ray"), cfg, on_report=report)
    finally:
        if info is not None:
            from deploy.ray_init import shutdown

            shutdown()
    summary["wall_s"] = time.perf_counter() - t0
    with open(Path(run_dir) / "log.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return summary, rows


def mean_column(rows: list[dict], key: str) -> float:
    vals = []
    for r in rows:
        try:
            v = float(r.get(key) or "nan")
        except ValueError:
            continue
        if np.isfinite(v):
            vals.append(v)
    return float(np.mean(vals)) if vals else float("nan")


def evaluate_run(run_dir: Path, plans: Any, episodes: int, steps: int, overrides: tuple[str, ...] = (),
                 num_envs: int = 4) -> tuple[Any, list]:
    """(the run's config, greedy EpisodeResults) of a run's newest checkpoint on ``plans`` (episode i: plan i,
    seed i)."""
    from deploy.commands.eval import evaluate_checkpoint, load_agent

    cfg, make_agent, _ = load_agent(run_dir, overrides=overrides)
    return cfg, evaluate_checkpoint(cfg, make_agent, plans, episodes, steps, 0, num_envs)


def _evaluate_job(job: tuple[str, str, int, int, tuple[str, ...]]) -> tuple[Any, list]:
    """evaluate_run in a pool process: one torch thread (two evaluations side by side would fight over the
    cores), the plans opened from their source (plan sets do not travel between processes)."""
    import torch

    from shared.world.sources import open_plans

    torch.set_num_threads(1)
    run_dir, source, episodes, steps, overrides = job
    return evaluate_run(Path(run_dir), open_plans(source), episodes, steps, overrides)


def evaluate_runs(jobs: list[tuple[Path, str, int, int]], processes: int = 1,
                  overrides: tuple[str, ...] = ()) -> list[tuple[Any, list]]:
    """evaluate_run of each (run_dir, plan source, episodes, steps) job, in job order. With ``processes`` > 1
    the jobs run in that many spawned processes at one torch thread each (an evaluation is one env loop and a
    small batched network: it keeps one core busy, not two). Each episode's house and seed are fixed by its
    index either way; one thread against two can round a convolution differently, which may flip a rare
    greedy tie."""
    items = [(str(r), src, n, steps, tuple(overrides)) for r, src, n, steps in jobs]
    if processes <= 1 or len(items) <= 1:
        return [evaluate_run(Path(r), _open(src), n, steps, ov) for r, src, n, steps, ov in items]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(min(processes, len(items)), mp_context=mp.get_context("spawn")) as pool:
        return list(pool.map(_evaluate_job, items))


def _open(source: str) -> Any:
    from shared.world.sources import open_plans

    return open_plans(source)


def evaluate_baseline(name: str, cfg: Any, plans: Any, episodes: int, steps: int) -> list:
    """A no-learning explorer (shared.world.baselines: random, frontier, gain-greedy) in the run's world (noise as
    configured) on the same houses and seeds; they plan on the classical map (range readings at the odometry pose)."""
    from shared.world.baselines import make_baseline
    from shared.world.evaluate import run_episodes

    def make():
        return make_baseline(name, seed=0)

    wcfg = dataclasses.replace(cfg.world, max_steps=steps)
    return run_episodes(make, plans, episodes, steps, 0, wcfg, cfg.goal, name=name)


def pose_priors_of(cfg: Any) -> dict[str, bool]:
    """Which priors the mapper's pose used (every result says so): the least-squares motion prior and the
    Manhattan heading fix (a building's walls at right angles)."""
    m = cfg.model
    registers = m.observation.mode != "map" and m.has_slam
    return {"motion_prior": bool(registers and m.mapper.motion_prior),
            "manhattan": bool(registers and m.mapper.manhattan)}


def noise_of(cfg: Any) -> dict[str, bool]:
    """Which noise a result was measured with (every result says so)."""
    n = cfg.world.noise
    return {"actuation": bool(n.actuation), "odometry": bool(n.odometry)}
