"""Model costs per preset: parameter counts, inference latency per batch, learner steps/s.

    python -m benchmarks.model [--quick] [--presets cpu paper] [--threads 1]

Prints one JSON object: for each preset, initial and recurrent inference (ms per call) at batch 1, 16
and 64, the learner's steps/s at batch 64 and K = 5, and derived simulations/s; plus the paper/cpu
cost ratios measured in the same run. --quick does one timed repeat and a batch-16 learner step.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
import torch

from learner.config import load_preset
from learner.targets import make_windows
from learner.trainer import Trainer
from shared.networks import ModelConfig, ObservationSpec, build_model, collate, parameter_count
from shared.types import SegmentLayout


def random_obs(spec: ObservationSpec, b: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    out = {}
    for name, shape, dtype in spec.obs_shapes():
        if np.dtype(dtype) == np.uint8:
            hi = 256 if name == "rgb" else 2
            out[name] = rng.integers(0, hi, (b, *shape)).astype(np.uint8)
        else:
            out[name] = rng.random((b, *shape)).astype(dtype)
    return out


def random_segments(cfg: ModelConfig, k: int, n: int, count: int, rng: np.random.Generator) -> list[dict]:
    spec = ObservationSpec.from_config(cfg)
    # core_shapes: a registering model's loss needs each frame's true pose (aux/frame_true_pose); without it
    # the learner step raised KeyError for the scan presets
    layout = SegmentLayout(16, k + n, cfg.num_actions, spec.map_size, spec.obs_shapes(),
                           core_shapes=spec.core_shapes())
    segs = []
    for _ in range(count):
        seg = {}
        for name, (shape, dtype) in layout.array_specs().items():
            if name.startswith("obs/"):
                continue
            seg[name] = (
                (rng.random(shape) < 0.5).astype(dtype) if dtype != np.float32 else rng.random(shape).astype(dtype)
            )
        for name, arr in random_obs(spec, layout.length, rng).items():
            seg[f"obs/{name}"] = arr
        seg["valid"][:] = True
        seg["episode_end"][:] = False
        seg["action"] = rng.integers(0, cfg.num_actions, layout.total).astype(np.int32)
        seg["policy"] /= seg["policy"].sum(1, keepdims=True)
        segs.append(seg)
    return segs


def timed(fn, reps: int) -> float:
    fn()  # warm-up (allocations, first-call overheads)
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


def bench_preset(name: str, reps: int, learner_batch: int, learner_steps: int, seed: int = 0) -> dict:
    model_cfg, learner_cfg = load_preset(name)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    model = build_model(model_cfg).eval()
    res: dict = {"parameters": parameter_count(model), "initial_ms": {}, "recurrent_ms": {}}
    with torch.no_grad():
        for b in (1, 16, 64):
            obs = collate(random_obs(model.spec, b, rng), model.spec)
            res["initial_ms"][str(b)] = 1e3 * timed(lambda o=obs: model.initial_inference(o), reps)
            hidden = model.initial_inference(obs).hidden
            act = torch.as_tensor(rng.integers(0, model_cfg.num_actions, b))
            res["recurrent_ms"][str(b)] = 1e3 * timed(lambda h=hidden, a=act: model.recurrent_inference(h, a), reps)
    res["simulations_per_s"] = {b: int(b) * 1e3 / ms for b, ms in res["recurrent_ms"].items()}
    k, n = 5, learner_cfg.td_steps
    cfg = dataclasses.replace(learner_cfg, unroll_steps=k, batch_size=learner_batch)
    trainer = Trainer(model_cfg, cfg)
    segs = random_segments(model_cfg, k, n, learner_batch, rng)
    batch = make_windows(segs, rng.integers(0, 16, learner_batch), k, n, cfg.discount)
    step_s = timed(lambda: trainer.train_step(batch), learner_steps)
    res["learner"] = {"batch": learner_batch, "unroll_steps": k, "steps_per_s": 1.0 / step_s}
    return res


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="one repeat; learner at batch 16")
    p.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    p.add_argument("--threads", type=int, default=1, help="torch threads (1: one per CPU actor; 0 = torch default)")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    reps, lb, ls = (1, 16, 1) if args.quick else (5, 64, 3)
    t0 = time.perf_counter()
    out: dict = {"benchmark": "model", "quick": args.quick, "torch_threads": torch.get_num_threads(), "presets": {}}
    for name in args.presets:
        out["presets"][name] = bench_preset(name, reps, lb, ls)
    if {"cpu", "paper"} <= set(out["presets"]):
        c, q = out["presets"]["cpu"], out["presets"]["paper"]
        out["ratio_paper_over_cpu"] = {
            "parameters": q["parameters"] / c["parameters"],
            "initial_ms_b16": q["initial_ms"]["16"] / c["initial_ms"]["16"],
            "recurrent_ms_b16": q["recurrent_ms"]["16"] / c["recurrent_ms"]["16"],
            "learner_step_time": c["learner"]["steps_per_s"] / q["learner"]["steps_per_s"],
        }
    out["wall_s"] = time.perf_counter() - t0
    print(json.dumps(out, indent=None, sort_keys=False, default=float))


if __name__ == "__main__":
    main()
