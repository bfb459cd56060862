"""Can the mapper's pose head beat the odometry? A probe over a finished run's own replay.

    python -m benchmarks.pose_probe RUN_DIR [--steps 300] [--segments 2000] [--lr 1e-3]

Loads RUN_DIR's newest checkpoint and its replay snapshot (``checkpoints/replay-*``, written beside the
checkpoints), holds out 20 % of the segments, and reports the pose head's normalised MSE of the per-frame motion
correction on them, per component (x, y, theta; 1.0 = trusting the odometry, 0 = the true motion): first as
trained, then after ``--steps`` more Adam steps on the correction term alone (only the pose head's parameters
move; the rest of h is frozen). Targets are ``learner.slam_targets.correction_targets``, the same as the loss's.
Prints one JSON object. A scan/rgb SLAMuZero run is required (map mode and the MuZero ablation have no pose head).
"""

from __future__ import annotations

import argparse
import copy
import glob
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch


def _segments(run_dir: Path, limit: int) -> list[dict]:
    from replay.snapshot import read_chunk
    from shared.segment import decode_segment

    snaps = sorted(glob.glob(str(run_dir / "checkpoints" / "replay-*")))
    if not snaps:
        raise SystemExit(f"pose_probe: {run_dir}: no replay snapshot (checkpoints/replay-*)")
    segs: list[dict] = []
    for f in sorted(Path(snaps[-1]).glob("*.arrow")):
        for blob in read_chunk(f, f.read_bytes()).values():
            segs.append(decode_segment(blob, validate=False))
            if len(segs) >= limit:
                return segs
    return segs


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path)
    p.add_argument("--steps", type=int, default=300, help="Extra training steps of the pose head alone.")
    p.add_argument("--segments", type=int, default=2000, help="At most this many replay segments.")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    from deploy.config import config_from_dict
    from learner.checkpoint import list_checkpoints, load_checkpoint
    from learner.loss import to_tensors
    from learner.slam_targets import correction_targets
    from learner.targets import make_windows
    from shared.networks import build_model

    torch.set_num_threads(1)
    ckpts = list_checkpoints(args.run_dir) if args.run_dir.exists() else []
    if not ckpts:
        raise SystemExit(f"pose_probe: {args.run_dir}: no checkpoints")
    ck = load_checkpoint(ckpts[-1])
    cfg = config_from_dict(ck["config"])
    if cfg.algorithm != "muzero":
        raise SystemExit(f"pose_probe: {args.run_dir}: algorithm {cfg.algorithm!r} has no pose head "
                         "(needs a scan/rgb SLAMuZero run)")
    model = build_model(cfg.model)
    model.load_state_dict(ck["trainer"]["model"])
    rep = model.representation
    if not hasattr(rep, "pose_head"):
        raise SystemExit(f"pose_probe: {args.run_dir}: model.kind={cfg.model.kind}, observation.mode="
                         f"{cfg.model.observation.mode} has no pose head (needs a scan/rgb SLAMuZero)")
    rng = np.random.default_rng(args.seed)
    length = cfg.actors.segment_length
    segs = [s for s in _segments(args.run_dir, args.segments) if s["valid"][:length].any()]
    if len(segs) < 5:
        raise SystemExit(f"pose_probe: {args.run_dir}: only {len(segs)} usable replay segments")
    rng.shuffle(segs)
    n_test = max(1, len(segs) // 5)
    test, train = segs[:n_test], segs[n_test:]
    lc = cfg.learner

    def batch(pool: list[dict]):
        idx = rng.integers(0, len(pool), args.batch)
        starts = [int(rng.choice(np.flatnonzero(pool[i]["valid"][:length]))) for i in idx]
        return to_tensors(make_windows([pool[i] for i in idx], starts, lc.unroll_steps, lc.td_steps, lc.discount),
                          model.spec)

    def corrections(m, tb):
        fr = m(tb.obs).frames
        target = correction_targets(tb.aux["frame_true_pose"], tb.obs["prev_odom"], tb.obs["frame_odom"], fr.mask)
        return fr.correction, target

    held_out = [batch(test) for _ in range(max(1, min(8, n_test // 4)))]

    def nmse(m) -> list[float]:
        err, base = [], []
        with torch.no_grad():
            for tb in held_out:
                corr, target = corrections(m, tb)
                err.append((corr - target) ** 2)
                base.append(target**2)
        return [round(float(x), 4) for x in torch.cat(err).mean(0) / torch.cat(base).mean(0).clamp_min(1e-12)]

    mp = cfg.model.mapper
    scale = torch.tensor([mp.correction_scale_m, mp.correction_scale_m, math.radians(mp.correction_scale_deg)])
    out = {"run_dir": str(args.run_dir), "checkpoint_step": int(ck["learner_step"]), "segments": len(segs),
           "held_out_segments": n_test, "nmse_xy_theta": {"as_trained": nmse(rep.eval())}}
    m = copy.deepcopy(rep).train()
    opt = torch.optim.Adam(m.pose_head.parameters(), lr=args.lr)
    for _ in range(args.steps):
        corr, target = corrections(m, batch(train))
        loss = (((corr - target) / scale) ** 2).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    out["nmse_xy_theta"][f"pose_head_alone_{args.steps}_steps"] = nmse(m.eval())
    out["note"] = "1.0 = trusting the odometry; held-out replay segments of the run itself"
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
