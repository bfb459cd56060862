"""What g's gain read-out costs a search: recurrent inference (g, then f) per call, with and without it.

    python -m benchmarks.gain_read [--batch 64] [--repeats 200] [--config configs/local.yaml]

For the config's model with the estimate as a hidden channel (``model.gain_channel``), times one recurrent
inference of a batch of goals from one root (as a 16-simulation search over 4 envs asks for them) in three
variants built from the same weights' shapes: ``channel`` (no read-out), ``tilt`` (``gain_read`` with
``gain_read_slope: 3``) and ``shift`` (``tilt`` plus ``gain_read_shift: 0.01``, the categorical translated
along its support). The variants run interleaved, each repeat in a new order, so that drift of a shared
machine falls on all of them. Prints one JSON object: ms per call (median over repeats) and each variant's
ratio to ``channel`` measured in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.model import random_obs
from shared.networks import build_model

REPO = Path(__file__).resolve().parents[1]
VARIANTS = {
    "channel": {},
    "tilt": {"gain_read": True, "gain_read_slope": 3.0},
    "shift": {"gain_read": True, "gain_read_slope": 3.0, "gain_read_shift": 0.01},
}


def main(argv: list[str] | None = None) -> int:
    from deploy.config import load_train_config

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, default=REPO / "configs" / "local.yaml")
    p.add_argument("--batch", type=int, default=64, help="goals per recurrent call (default 64)")
    p.add_argument("--repeats", type=int, default=200, help="timed calls per variant (default 200)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1, as a rollout worker)")
    args = p.parse_args(argv)
    if args.batch < 1 or args.repeats < 1 or args.threads < 1:
        p.error("--batch, --repeats and --threads must be >= 1")
    torch.set_num_threads(args.threads)
    base = load_train_config(args.config, ["model.gain_input=true", "model.gain_channel=true"]).model
    rng = np.random.default_rng(0)
    calls = {}
    for name, kw in VARIANTS.items():
        torch.manual_seed(0)
        net = build_model(dataclasses.replace(base, **kw)).eval()
        obs = random_obs(net.spec, 1, rng)
        with torch.no_grad():
            hidden = net.root(obs).hidden.expand(args.batch, -1, -1, -1).contiguous()
        actions = torch.arange(args.batch) % base.num_actions
        calls[name] = (net, hidden, actions)
    times: dict[str, list[float]] = {name: [] for name in VARIANTS}
    with torch.no_grad():
        for net, hidden, actions in calls.values():  # warm-up
            net.recurrent_inference(hidden, actions)
        for _ in range(args.repeats):
            for name in rng.permutation(list(VARIANTS)):
                net, hidden, actions = calls[name]
                t0 = time.perf_counter()
                net.recurrent_inference(hidden, actions)
                times[name].append(time.perf_counter() - t0)
    ms = {name: 1e3 * float(np.median(t)) for name, t in times.items()}
    print(json.dumps({"batch": args.batch, "repeats": args.repeats, "threads": args.threads,
                      "ms_per_call": ms, "ratio_to_channel": {k: v / ms["channel"] for k, v in ms.items()}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
