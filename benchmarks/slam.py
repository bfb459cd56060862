"""The SLAM mapper's costs against the classical-map input it replaces, measured in the same run.

    python -m benchmarks.slam [--config configs/local.yaml] [--quick] [--threads 1]

Plays one noisy goal-mode episode of the config's world (random goals) and builds every decision's
observation twice from the same frames: in the config's sensing mode (``scan``: per-frame patches and the
mapper) and in the old ``map`` mode (the world's classical map). Then, for both, with the config's network
sizes: one batched initial inference for ``--envs`` envs whose intervals have the full 25 frames, the agent's
carry update for them (scan), one learner step at the config's batch on K-step windows of those segments,
and the bytes of a 16-step segment (raw and lz4 Arrow IPC). The two modes' calls are timed in turn (medians
of interleaved rounds). Prints one JSON object with both and the ratios.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]


def play(cfg, specs: dict, decisions: int, seed: int) -> dict[str, list]:
    """Per mode, the rows (obs, aux, true_map, true_pose, action, reward) of one episode with random goals."""
    from actors.slam_carry import env_rows, next_carry
    from deploy.algorithms import get_algorithm
    from shared.networks import build_model, root_inference
    from shared.networks.observation import build_observation, frame_targets
    from shared.world.sources import open_plans

    # the algorithm's env: it observes what the config's h reads (the gain estimate with model.gain_input)
    env = get_algorithm(cfg.algorithm).make_env(cfg, open_plans("procedural:train"), seed)
    world = env.world
    models = {k: build_model(dataclasses.replace(cfg.model, observation=s[1])).eval() for k, s in specs.items()}
    rng = np.random.default_rng(seed)
    env_obs, frames, truth, prev_true = env.reset(seed=seed), None, None, world.true_pose.copy()
    carry: dict = {k: None for k in specs}
    rows: dict[str, list] = {k: [] for k in specs}
    m = cfg.model.observation.map_size
    for _ in range(decisions):
        for k, (spec, _) in specs.items():
            o = build_observation(frames, env_obs, carry[k], spec)
            root = root_inference(models[k], [o])
            carry[k] = next_carry(o, env_rows(root, 0), spec, carry[k])
            rows[k].append([o, frame_targets(truth, prev_true, spec, frames, env_obs), world.true_map(m),
                            world.true_pose.astype(np.float32)])
        prev_true = world.true_pose.copy()
        goal = int(rng.integers(env.num_actions))
        env_obs, reward, term, trunc, info = env.step(goal)
        frames, truth = info["frames"], info["truth"]["frames"]
        for k in specs:
            rows[k][-1] += [goal, float(reward)]
        if term or trunc:
            break
    return rows


def segments(rows: list, layout) -> list[dict]:
    specs = layout.array_specs()
    out = []
    for start in range(0, len(rows), layout.length):
        seg = {k: np.zeros(s, d) for k, (s, d) in specs.items()}
        for i in range(min(layout.total, len(rows) - start)):
            o, aux, tm, tp, goal, reward = rows[start + i]
            if i < layout.length:
                for k, v in o.items():
                    seg[f"obs/{k}"][i] = v
                for k, v in aux.items():
                    seg[k][i] = v
            seg["true_map"][i], seg["true_pose"][i], seg["action"][i], seg["reward"][i] = tm, tp, goal, reward
            seg["policy"][i], seg["valid"][i] = 1.0 / layout.num_actions, True
        seg["policy"][~seg["valid"]] = 1.0 / layout.num_actions
        out.append(seg)
    return out


def median_times(fns: dict, reps: int) -> dict:
    """Interleaved timing (one call of each in turn, ``reps`` rounds, after a warm-up): the median seconds of each.
    Interleaving keeps a shared machine's load swings out of the ratio."""
    for fn in fns.values():
        fn()
    times: dict = {k: [] for k in fns}
    for _ in range(reps):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def prepare(cfg, mode_cfg, spec, rows, envs: int) -> dict:
    """The model, trainer, batch and timed calls of one mode."""
    from actors.slam_carry import env_rows, next_carry
    from learner.targets import make_windows
    from learner.trainer import Trainer
    from shared.networks import build_model, collate, root_inference
    from shared.segment import encode_segment, segment_nbytes
    from shared.types import SegmentLayout

    model_cfg = dataclasses.replace(cfg.model, observation=mode_cfg)
    torch.manual_seed(0)
    model = build_model(model_cfg).eval()
    full = [r for r in rows if "frame_mask" in r[0] and r[0]["frame_mask"].all()]
    picked = [r[0] for r in (full if len(full) >= envs else rows)[-envs:]]
    obs = collate(picked, spec)
    info: dict = {"frames_per_env": int(picked[0]["frame_mask"].sum()) if "frame_mask" in picked[0] else 0}
    calls: dict = {}

    def initial():
        with torch.no_grad():
            model.initial_inference(obs)

    calls["initial_ms"] = initial
    if spec.registers:
        root = root_inference(model, picked)
        calls["carry_ms"] = lambda: [next_carry(picked[b], env_rows(root, b), spec, None) for b in range(envs)]
    lc = cfg.learner
    layout = SegmentLayout(16, lc.unroll_steps + lc.td_steps, model_cfg.num_actions, spec.map_size,
                           spec.obs_shapes(), core_shapes=spec.core_shapes())
    segs = segments(rows, layout)
    pairs = [(s, t) for s in segs for t in range(layout.length) if s["valid"][t]]
    rng = np.random.default_rng(0)
    pick = rng.choice(len(pairs), lc.batch_size, replace=len(pairs) < lc.batch_size)
    batch = make_windows([pairs[i][0] for i in pick], [pairs[i][1] for i in pick], lc.unroll_steps, lc.td_steps,
                         lc.discount)
    trainer = Trainer(model_cfg, lc)
    calls["learner_step_ms"] = lambda: trainer.train_step(batch)
    info["learner_batch"] = lc.batch_size
    if "frame_mask" in batch.obs:
        info["learner_frames_per_window"] = float(batch.obs["frame_mask"].sum(1).mean())
    full_segs = [s for s in segs if s["valid"][: layout.length].all()] or segs
    info["segment_bytes_raw"] = int(segment_nbytes(full_segs[0]))
    info["segment_bytes_lz4"] = int(np.mean([len(encode_segment(s, compression="lz4")) for s in full_segs]))
    return {"info": info, "calls": calls}


def main(argv: list[str] | None = None) -> None:
    from deploy.config import load_train_config
    from shared.networks.observation import ObservationSpec

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=REPO / "configs" / "local.yaml")
    p.add_argument("--quick", action="store_true", help="shorter episode, fewer repeats")
    p.add_argument("--envs", type=int, default=4, help="envs of the batched initial inference (default 4)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1, as a rollout worker)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = load_train_config(args.config)
    mode = cfg.model.observation
    old = dataclasses.replace(mode, mode="map")
    specs = {}
    for name, oc in ((mode.mode, mode), ("map", old)):
        spec = ObservationSpec.from_config(dataclasses.replace(cfg.model, observation=oc))
        specs[name] = (spec, oc)
    t0 = time.perf_counter()
    decisions = 24 if args.quick else 48
    rows = play(cfg, specs, decisions, seed=3)
    reps = 3 if args.quick else 10
    prepared = {k: prepare(cfg, oc, spec, rows[k], args.envs) for k, (spec, oc) in specs.items()}
    res = {k: dict(p["info"]) for k, p in prepared.items()}
    for call in ("initial_ms", "learner_step_ms", "carry_ms"):
        fns = {k: p["calls"][call] for k, p in prepared.items() if call in p["calls"]}
        for k, sec in median_times(fns, reps).items():
            res[k][call] = 1e3 * sec
    new, base = res[mode.mode], res["map"]
    out = {
        "benchmark": "slam",
        "config": str(args.config),
        "noise": {"actuation": cfg.world.noise.actuation, "odometry": cfg.world.noise.odometry},
        "torch_threads": torch.get_num_threads(),
        "decisions_played": len(rows["map"]),
        "modes": res,
        "ratio_new_over_map": {
            k: new[k] / base[k] for k in ("initial_ms", "learner_step_ms", "segment_bytes_raw", "segment_bytes_lz4")
        },
        "wall_s": time.perf_counter() - t0,
    }
    print(json.dumps(out, default=float))


if __name__ == "__main__":
    main()
