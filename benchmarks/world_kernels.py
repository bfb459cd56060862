"""World sensing kernels: compiled (numba) against the numpy path in the same process, and their start-up cost.

    python -m benchmarks.world_kernels            # prints one JSON object (about a minute)
    python -m benchmarks.world_kernels --quick    # a few seconds

``*_steps_per_s`` alternate the two paths on the same plans and actions (rounds of ``benchmarks.world.run_steps``,
CPU time of this process), on the PseudoSLAM-equivalent config with odometry noise and exact, and on the default
config; ``speedup`` is the median ratio over rounds. ``first_call_cpu_s`` is what the kernels add to a new
process that steps a world once (child CPU time against the same child on the numpy path): ``cold`` compiles
into an empty numba cache, ``warm`` loads what ``cold`` wrote, as every process after the first does (a Ray
worker, a test run after the first).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2

from benchmarks.world import PSEUDOSLAM_CFG, plan_source, run_steps
from shared.world import ExploreWorld, NoiseConfig, WorldConfig, generate_house, kernels, open_plans

ROOT = Path(__file__).resolve().parents[1]
CHILD = ("from shared.world import ExploreWorld, NoiseConfig, WorldConfig, open_plans; "
         "w = ExploreWorld(WorldConfig(noise=NoiseConfig(odometry=True)), open_plans('procedural:train')); "
         "w.reset(seed=0); w.step(0); print(w.coverage)")


def child_cpu_s(env: dict) -> tuple[float, str]:
    """CPU seconds (user + system) of a new interpreter that steps a world once, and what it printed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=ROOT, capture_output=True, text=True,
                         check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime, out.stdout.strip()


def first_call_costs(repeats: int) -> dict:
    base = {**os.environ, "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryDirectory() as cache:
        env = {**base, "NUMBA_CACHE_DIR": cache, kernels.ENV: "numba"}
        cold, cov_numba = child_cpu_s(env)
        warm = [child_cpu_s(env)[0] for _ in range(repeats)]
    numpy_env = {**base, kernels.ENV: "numpy"}
    plain = [child_cpu_s(numpy_env) for _ in range(repeats)]
    ref = min(p[0] for p in plain)
    assert cov_numba == plain[0][1], (cov_numba, plain[0][1])  # the same first step either way
    return {"first_call_cpu_s_cold": round(cold - ref, 3), "first_call_cpu_s_warm": round(min(warm) - ref, 3),
            "child_process_cpu_s_numpy": round(ref, 3)}


def lockstep(configs: dict, rounds: int) -> dict:
    out: dict = {}
    for name, (cfg, plans, steps) in configs.items():
        rates: dict[str, list[float]] = {"numpy": [], "numba": []}
        for _ in range(rounds):
            for path in rates:
                with kernels.forced(path):
                    rates[path].append(run_steps(ExploreWorld(cfg), plans, steps)["steps_per_s"])
        for path, r in rates.items():
            out[f"{name}_{path}_steps_per_s"] = round(statistics.median(r), 1)
        out[f"{name}_speedup"] = round(statistics.median(b / a for a, b in zip(rates["numpy"], rates["numba"])), 2)
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run (a few seconds)")
    ap.add_argument("--plans", default=None, help="plans for the PseudoSLAM config (as benchmarks.world)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    steps, rounds = (300, 2) if args.quick else (3000, 5)
    source, fallback = plan_source(args.plans, ap)
    src = open_plans(source, 1 / 16)
    plans = [src.get(i) for i in range(min(5, len(src)))]
    noisy = dataclasses.replace(PSEUDOSLAM_CFG, noise=NoiseConfig(odometry=True))
    default = WorldConfig(max_steps=10**9, noise=NoiseConfig(odometry=True))
    houses = [generate_house(s) for s in range(3)]
    with kernels.forced("numba") as k:
        out: dict = {"quick": args.quick, "kernels": k.name, "pseudoslam_plans_source": source,
                     "pseudoslam_plans_fallback": fallback}
    out.update(lockstep({"pseudoslam_odometry_noise": (noisy, plans, steps),
                         "pseudoslam_exact": (PSEUDOSLAM_CFG, plans, steps),
                         "default_odometry_noise": (default, houses, steps // 2)}, rounds))
    out.update(first_call_costs(1 if args.quick else 3))
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
