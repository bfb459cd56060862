"""The speck filter on the classical map (``goal.planner.speck_cells``): labelling only the obstacles' bounding
box against labelling the whole map, on the maps a robot really has. Prints one JSON object.

    python -m benchmarks.speck_filter [--quick] [--episodes 3] [--decisions 40]

Random-goal episodes on ``procedural:val`` with configs/local.yaml's world, goal grid and planner (T as there).
At every decision it takes the agent's classical obstacle mask and times ``drop_specks`` (shared/world/
goal_planning.py) against :func:`drop_specks_whole` (the same filter labelling the whole mask, as it did before
2026-12-24), alternating them ``--repeats`` times on the same mask, and checks they agree cell for cell. The
whole-map filter runs once per decision in the own-map gain estimate (``model.gain_input`` with
``goal.gain_estimate_map: classical``) and in the planner's full sync of every classical-map agent (frontier,
gain-greedy), so it also times ``gain_estimate`` on the same states. ``box_fraction`` is the box's share of
the map's cells.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import cv2
import numpy as np


def drop_specks_whole(obstacle: np.ndarray, min_cells: int,
                      edges: tuple[bool, bool, bool, bool] = (False, False, False, False)) -> np.ndarray:
    """The reference: shared.world.goal_planning.drop_specks labelling every cell of the mask."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(obstacle.astype(np.uint8), connectivity=8)
    left, top = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
    right, bottom = left + stats[1:, cv2.CC_STAT_WIDTH], top + stats[1:, cv2.CC_STAT_HEIGHT]
    h, w = obstacle.shape
    drop = stats[1:, cv2.CC_STAT_AREA] < min_cells
    for flagged, touches in zip(edges, (top == 0, bottom == h, left == 0, right == w)):
        if flagged:
            drop &= ~touches
    keep = np.ones(n, bool)
    keep[1:] = ~drop
    return keep[labels] & obstacle


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--decisions", type=int, default=40, help="Decisions per episode.")
    p.add_argument("--repeats", type=int, default=5, help="Timed calls of each filter per decision.")
    p.add_argument("--quick", action="store_true", help="1 episode of 8 decisions")
    args = p.parse_args(argv)
    if args.quick:
        args.episodes, args.decisions = 1, 8

    from deploy.algorithms import get_algorithm
    from deploy.config import load_train_config
    from shared.world.fields import true_box
    from shared.world.goal_gain import gain_estimate
    from shared.world.goal_planning import drop_specks
    from shared.world.sources import open_plans

    cfg = load_train_config("configs/local.yaml")
    plans = open_plans("procedural:val")
    env = get_algorithm("muzero").make_env(cfg, plans, 0)
    n = cfg.goal.planner.speck_cells
    rng = np.random.default_rng(0)
    ms: dict[str, list[float]] = {"box": [], "whole": [], "estimate": []}
    fractions: list[float] = []
    same = True
    clock = time.perf_counter
    for ep in range(args.episodes):
        env.reset(seed=ep, plan=plans.get(ep))
        for _ in range(args.decisions):
            obstacle = env.world.agent_map.obstacle.copy()
            box = true_box(obstacle)
            fractions.append(0.0 if box is None else (box[1] - box[0]) * (box[3] - box[2]) / obstacle.size)
            for _ in range(args.repeats):  # alternated, so that the machine's load hits both alike
                t0 = clock()
                a = drop_specks(obstacle, n)
                t1 = clock()
                b = drop_specks_whole(obstacle, n)
                t2 = clock()
                ms["box"].append(1000 * (t1 - t0))
                ms["whole"].append(1000 * (t2 - t1))
            same = same and bool(np.array_equal(a, b))
            t0 = clock()
            gain_estimate(env)
            ms["estimate"].append(1000 * (clock() - t0))
            _, _, term, trunc, _ = env.step(int(rng.integers(env.num_actions)))
            if term or trunc:
                break
    mean = {k: float(np.mean(v)) for k, v in ms.items()}
    out = {
        "benchmark": "speck_filter",
        "decisions": len(fractions),
        "speck_cells": n,
        "box_fraction": {"mean": float(np.mean(fractions)), "max": float(np.max(fractions))},
        "filter_ms": {"box": mean["box"], "whole_map": mean["whole"]},
        "speedup_vs_whole_map": mean["whole"] / mean["box"],
        "saved_ms_per_call": mean["whole"] - mean["box"],
        "gain_estimate_ms": mean["estimate"],
        "bit_exact": same,
        "note": "same process, the two filters alternated on the same masks: compare them as a ratio",
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
