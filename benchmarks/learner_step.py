"""A config's learner step and its rollout worker's inference, against variants, in the same run.

    python -m benchmarks.learner_step                                   # configs/local.yaml alone
    python -m benchmarks.learner_step --variant model.decoder_channels=16 --variant model.decoder_channels=8
    python -m benchmarks.learner_step --config configs/smoke.yaml --rounds 1 --reps 1   # plumbing check

Each variant is the base config plus its ``key=value`` overrides (comma-separated for several). Every round
times every variant once, in turn (so slow phases of a shared machine hit them alike): one
``Trainer.train_step`` on a batch of the config's size, one ``initial_inference`` and ``recurrent_inference``
at the worker's batch (its envs per worker), repeated ``--reps`` times. Prints one JSON object: per variant
the median over rounds (ms; ``--clock cpu``: the process's CPU time, steadier on a shared machine), the
parameter count, and each figure's ratio variant / base from the same rounds. One torch thread, as in a CPU
actor.

The batch is synthetic (random maps, patches and targets of the config's segment layout, every step real), so
it costs what a real one costs: the shapes, not the values, set a step's price.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from deploy.config import TrainConfig, load_train_config
from learner.targets import make_windows
from learner.trainer import Trainer
from shared.networks import collate, parameter_count


def synthetic_segments(cfg: TrainConfig, count: int, rng: np.random.Generator) -> list[dict[str, np.ndarray]]:
    """Random segments of the config's layout: every step valid, no episode end, policies normalised."""
    segs = []
    for _ in range(count):
        seg: dict[str, np.ndarray] = {}
        for name, (shape, dtype) in cfg.layout().array_specs().items():
            dt = np.dtype(dtype)
            if dt == np.bool_:
                seg[name] = np.ones(shape, bool)
            elif dt.kind in "ui":
                seg[name] = rng.integers(0, 2, shape).astype(dt)
            else:
                seg[name] = (rng.random(shape) * 0.1).astype(dt)
        seg["episode_end"][:] = False
        seg["action"] = rng.integers(0, cfg.model.num_actions, seg["action"].shape).astype(seg["action"].dtype)
        seg["policy"] /= seg["policy"].sum(1, keepdims=True)
        segs.append(seg)
    return segs


class Variant:
    """One config's trainer, batch and worker-sized observation, built once and timed per round."""

    def __init__(self, cfg: TrainConfig, seed: int) -> None:
        rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        lc = cfg.learner
        b = lc.batch_size
        self.trainer = Trainer(cfg.model, lc)
        starts = rng.integers(0, cfg.layout().length, b)
        self.batch = make_windows(synthetic_segments(cfg, b, rng), starts, lc.unroll_steps, lc.td_steps, lc.discount)
        e = cfg.actors.envs_per_worker
        one = synthetic_segments(cfg, 1, rng)[0]
        spec = self.trainer.model.spec
        self.obs = collate({n: one[f"obs/{n}"][:e] for n, _, _ in spec.obs_shapes()}, spec)
        self.actions = torch.as_tensor(rng.integers(0, cfg.model.num_actions, e))
        self.parameters = parameter_count(self.trainer.model)

    def time_once(self, reps: int, clock=time.perf_counter) -> dict[str, float]:
        model = self.trainer.model
        t0 = clock()
        for _ in range(reps):
            self.trainer.train_step(self.batch)
        t1 = clock()
        model.eval()
        with torch.no_grad():
            for _ in range(reps):
                hidden = model.initial_inference(self.obs).hidden
            t2 = clock()
            for _ in range(reps):
                model.recurrent_inference(hidden, self.actions)
            t3 = clock()
        return {"learner_step_ms": 1e3 * (t1 - t0) / reps, "initial_ms": 1e3 * (t2 - t1) / reps,
                "recurrent_ms": 1e3 * (t3 - t2) / reps}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/local.yaml")
    p.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE]",
                   help="overrides on top of --config (repeatable); the base config is always measured first")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--reps", type=int, default=3, help="repeats of each figure per round")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                   help="cpu: this process's CPU time (steadier on a shared machine; one torch thread)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    names = ["base", *args.variant]
    variants = {}
    for name in names:
        overrides = [] if name == "base" else [o for o in name.split(",") if o]
        variants[name] = Variant(load_train_config(args.config, overrides), args.seed)
        variants[name].time_once(1)  # warm-up: allocations, mkldnn primitives
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    rounds: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    for _ in range(args.rounds):
        for name in names:
            rounds[name].append(variants[name].time_once(args.reps, clock))
    keys = ("learner_step_ms", "initial_ms", "recurrent_ms")
    out: dict = {"benchmark": "learner_step", "config": args.config, "clock": args.clock, "rounds": args.rounds,
                 "reps": args.reps,
                 "torch_threads": torch.get_num_threads(), "variants": {}}
    for name in names:
        med = {k: float(np.median([r[k] for r in rounds[name]])) for k in keys}
        entry = {"parameters": variants[name].parameters, **med}
        if name != "base":
            # ratio per round (same phase of the machine), then the median of those
            entry["ratio_over_base"] = {
                k: float(np.median([a[k] / b[k] for a, b in zip(rounds[name], rounds["base"])])) for k in keys
            }
        out["variants"][name] = entry
    out["wall_s"] = time.perf_counter() - t_start
    print(json.dumps(out))


if __name__ == "__main__":
    main()
