"""One change over several independent trainings: benchmarks.ab's per-house comparison, pooled over every seed.

    python -m benchmarks.ab_pool --pair prior_A.json search_A.json --pair prior_B.json search_B.json [...]

Each ``--pair BASE VARIANT`` is two benchmarks.ablation outputs of the same runs (e.g. the same trainings evaluated
with 1 simulation and with the search), as for ``benchmarks.ab``. Per plan set and metric (final coverage, AUC) it
prints each pair's per-house comparison (seeds averaged) and the pooled one: on each house, the variant's minus the
base's result averaged over all seeds of all pairs, paired t over the houses, wins and losses. Pooling assumes the
trainings are replicates of one recipe (new seeds or new trajectories), so that more seeds only shrink the noise of
training; episode i must be the same house and seed in every output (the ablation's evaluation is deterministic).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from benchmarks.ab import METRICS, _episodes, _load
from benchmarks.stats import finite, paired


def pooled(pairs: list[tuple[dict, dict, Path, Path]], kind: str) -> dict:
    """{plan set: {metric: {"pairs": [per-house of each pair], "pooled": per-house over all seeds}}}."""
    sets = set.intersection(*(set(b["eval"]) & set(v["eval"]) for b, v, _, _ in pairs))
    out: dict = {}
    for set_name in sorted(sets):
        out[set_name] = {}
        for metric in METRICS:
            diffs, per_pair = [], []
            for base, variant, bp, vp in pairs:
                seeds = sorted({r["seed"] for r in variant["runs"].get(kind, [])})
                if not seeds or not set(seeds) <= {r["seed"] for r in base["runs"].get(kind, [])}:
                    raise SystemExit(f"{vp}: seeds {seeds} of {kind!r} are not all in {bp}")
                a = [np.asarray(_episodes(variant, set_name, f"{kind}_s{s}", metric, vp), float) for s in seeds]
                b = [np.asarray(_episodes(base, set_name, f"{kind}_s{s}", metric, bp), float) for s in seeds]
                diffs.append([x[:len(y)] - y[:len(x)] for x, y in zip(a, b, strict=True)])
                per_pair.append({"base": str(bp), "variant": str(vp), "seeds": seeds,
                                 "per_house": paired(np.mean(a, 0), np.mean(b, 0))})
            n = min(len(d) for pair in diffs for d in pair)
            if n < 2:
                raise SystemExit(f"{set_name}: fewer than 2 episodes in common")
            every_seed = np.array([d[:n] for pair in diffs for d in pair])  # [all seeds, houses]
            out[set_name][metric] = {
                "pairs": per_pair,
                "seeds": int(every_seed.shape[0]),
                "pooled": paired(every_seed.mean(0), np.zeros(n)),
            }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pair", nargs=2, type=Path, action="append", required=True, metavar=("BASE", "VARIANT"),
                   help="two benchmarks.ablation outputs of the same runs (repeatable)")
    p.add_argument("--kind", default="slamuzero", help="which agent's runs to pair (default slamuzero)")
    args = p.parse_args(argv)
    pairs = [(_load(b), _load(v), b, v) for b, v in args.pair]
    print(json.dumps(finite({"kind": args.kind, "pairs": [[str(b), str(v)] for b, v in args.pair],
                             "plan_sets": pooled(pairs, args.kind)})))
    return 0


if __name__ == "__main__":
    sys.exit(main())
