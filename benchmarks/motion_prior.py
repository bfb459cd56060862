"""What the pose head's motion prior alone does to the pose at T: fitted on training houses, scored on held-out ones.

    python -m benchmarks.motion_prior [--config configs/local.yaml] [--train-episodes 24] [--val-episodes 30]
        [--real-plans ../shared/data/floorplans --real-episodes 30]

Plays noisy goal-mode episodes with random goals (the config's world, T = world.max_steps) and builds every
decision's observation as the agent does (build_observation: the frames' odometry, commanded moves and bumps)
with each frame's true correction as the target (frame_targets + learner.slam_targets.correction_targets).
Fits shared.networks.motion_prior.MotionPrior on the training episodes (the learner's own observe call), then,
on each held-out episode: the per-frame normalised MSE of (dx, dy, dtheta) (1.0 = trusting the odometry), and
the pose at the episode's end when the frames' corrected motions are composed from the start (what the
belief does with this prior and no view-based correction) against dead reckoning, paired per episode (mean
difference, t, wins). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]


def _interval_rows(o: dict, truth, prev_true: np.ndarray, spec) -> dict[str, torch.Tensor]:
    """One decision's real frames as the learner sees them: motion, moves, bumps and true corrections."""
    from learner.slam_targets import correction_targets
    from shared.networks.geometry import relative
    from shared.networks.observation import collate, frame_targets

    t = collate([o], spec)
    aux = {k[4:]: torch.as_tensor(v)[None] for k, v in frame_targets(truth, prev_true, spec).items()}
    mask, odom = t["frame_mask"], t["frame_odom"]
    motion = relative(torch.cat([t["prev_odom"][:, None], odom[:, :-1]], 1), odom)[mask]
    target = correction_targets(aux["frame_true_pose"], t["prev_odom"], odom, mask)
    return {"motion": motion.double(), "moves": t["frame_moves"][mask].double(),
            "bumps": t["frame_bumps"][mask].double(), "target": target.double()}


def collect(cfg, source: str, episodes: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Per episode: the real frames' motion, moves, bumps and true corrections [n, ...], start and end poses."""
    from deploy.algorithms import get_algorithm
    from shared.networks import ObservationSpec, build_observation
    from shared.world.sources import open_plans

    spec = ObservationSpec.from_config(cfg.model)
    if not spec.registers:
        raise ValueError(f"{cfg.model.observation.mode!r} mode, kind {cfg.model.kind!r}: no pose head to fit")
    plans = open_plans(source)
    m, (r, c) = spec.map_size, (spec.patch_rows, spec.patch_cols)
    out = []
    for e in range(episodes):
        # the algorithm's env: it observes what the config's h reads (the gain estimate with model.gain_input)
        env = get_algorithm(cfg.algorithm).make_env(cfg, plans, seed + e)
        world = env.world
        rng = np.random.default_rng(seed + e)
        env_obs, frames, truth, carry = env.reset(seed=seed + e), None, None, None
        start = world.true_pose.copy()
        prev_true = start.copy()
        rows: dict[str, list] = {"motion": [], "moves": [], "bumps": [], "target": []}
        done = False
        while True:
            o = build_observation(frames, env_obs, carry, spec)
            if frames is not None:
                for k, v in _interval_rows(o, truth, prev_true, spec).items():
                    rows[k].append(v)
            if done:  # the last interval, observed as the next decision would observe it
                break
            last = o["frame_odom"][int(o["frame_mask"].sum()) - 1]
            carry = {"map": np.zeros((2, m, m), np.float32), "pose": last, "odom": last,
                     "ego": np.zeros((2, r, c), np.float32)}  # the belief = the odometry: no fix, no prior
            prev_true = world.true_pose.copy()
            env_obs, _, term, trunc, info = env.step(int(rng.integers(env.num_actions)))
            frames, truth = info["frames"], info["truth"]["frames"]
            done = term or trunc
        ep = {k: torch.cat(v).numpy() for k, v in rows.items()}
        ep.update(start=start.astype(np.float64), end=world.true_pose.astype(np.float64))
        out.append(ep)
    return out


def fit(episodes: list[dict[str, np.ndarray]], model_cfg):
    from shared.networks.motion_prior import MotionPrior

    mp = model_cfg.mapper
    prior = MotionPrior(decay=1.0, ridge=mp.prior_ridge, min_frames=0)
    cat = {k: torch.as_tensor(np.concatenate([e[k] for e in episodes])) for k in ("motion", "moves", "bumps", "target")}
    prior.observe(cat["motion"], cat["moves"], cat["bumps"], cat["target"])
    return prior


def score(prior, episodes: list[dict[str, np.ndarray]]) -> dict:
    """Per-frame normalised MSE and the paired end-of-episode pose errors (prior vs dead reckoning)."""
    from benchmarks.stats import paired
    from shared.networks.geometry import np_compose, np_wrap

    err, base = np.zeros(3), np.zeros(3)
    end = {"prior_m": [], "dr_m": [], "prior_deg": [], "dr_deg": []}
    for ep in episodes:
        motion = torch.as_tensor(ep["motion"])
        corr = prior(motion, torch.as_tensor(ep["moves"]), torch.as_tensor(ep["bumps"])).numpy()
        t = ep["target"]
        err += ((corr - t) ** 2).sum(0)
        base += (t ** 2).sum(0)
        pe, po = ep["start"].copy(), ep["start"].copy()
        for k in range(len(t)):  # motions compose one frame at a time (as geometry.accumulate)
            pe = np_compose(pe, ep["motion"][k] + corr[k])
            po = np_compose(po, ep["motion"][k])
        true = ep["end"]
        end["prior_m"].append(float(np.hypot(*(pe[:2] - true[:2]))))
        end["dr_m"].append(float(np.hypot(*(po[:2] - true[:2]))))
        end["prior_deg"].append(float(abs(math.degrees(np_wrap(pe[2] - true[2])))))
        end["dr_deg"].append(float(abs(math.degrees(np_wrap(po[2] - true[2])))))
    nmse = err / np.maximum(base, 1e-30)
    return {
        "episodes": len(episodes),
        "frames": int(sum(len(e["target"]) for e in episodes)),
        "frame_nmse": {"x": float(nmse[0]), "y": float(nmse[1]), "theta": float(nmse[2])},
        "end_pose_m": {"prior": float(np.mean(end["prior_m"])), "dead_reckoning": float(np.mean(end["dr_m"])),
                       "paired_gain": paired(end["dr_m"], end["prior_m"])},
        "end_pose_deg": {"prior": float(np.mean(end["prior_deg"])), "dead_reckoning": float(np.mean(end["dr_deg"])),
                         "paired_gain": paired(end["dr_deg"], end["prior_deg"])},
    }


def main(argv: list[str] | None = None) -> int:
    from deploy.config import load_train_config

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=str(REPO / "configs/local.yaml"))
    p.add_argument("--train-episodes", type=int, default=24)
    p.add_argument("--val-episodes", type=int, default=30)
    p.add_argument("--real-plans", metavar="SOURCE", help="Also score on these plans (e.g. ../shared/data/floorplans).")
    p.add_argument("--real-episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--steps", type=int, help="Episode length T (default: the config's world.max_steps).")
    args = p.parse_args(argv)
    cfg = load_train_config(args.config, [f"world.max_steps={args.steps}"] if args.steps else [])
    prior = fit(collect(cfg, "procedural:train", args.train_episodes, args.seed), cfg.model)
    out = {"benchmark": "motion_prior", "config": args.config, "noise": {"actuation": cfg.world.noise.actuation,
           "odometry": cfg.world.noise.odometry}, "T": cfg.world.max_steps, "policy": "random goals",
           "train_episodes": args.train_episodes,
           "val": score(prior, collect(cfg, "procedural:val", args.val_episodes, 5000))}
    if args.real_plans:
        out["real_plans"] = {"plans": args.real_plans,
                             **score(prior, collect(cfg, args.real_plans, args.real_episodes, 9000))}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
