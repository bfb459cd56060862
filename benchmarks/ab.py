"""A config change against the runs it changes, seed by seed, from two benchmarks.ablation outputs.

    python -m benchmarks.ablation --seeds 3 --frames 60000 --eval-episodes 30 --real-episodes 10 \\
        --runs-dir out/base > base.json                                       # once: the base runs
    python -m benchmarks.ablation --kinds slamuzero --no-baselines --seeds 3 --frames 60000 \\
        --eval-episodes 30 --real-episodes 10 --runs-dir out/dec16 model.decoder_channels=16 > dec16.json
    python -m benchmarks.ab --base base.json --variant dec16.json [--kind slamuzero]
    python -m benchmarks.ab --base base_val.json --base base_real.json --variant dec16.json
        # base evaluations split over outputs: merged per plan set and run, the larger evaluation wins

Both outputs must hold the same seeds; episodes are paired by index (the ablation's evaluation is deterministic
given the checkpoint, and episode i is the same house and seed in every evaluation of a plan set), on the first
episodes both have. Prints one JSON object per plan set and
metric (final coverage, AUC): each seed's paired comparison variant - base on the same episodes (mean
difference, paired t, wins), the per-seed means and their spread for both, and the per-house comparison
with the seeds averaged; plus the variant against every other agent the base outputs evaluated (frontier, random,
gain-greedy, --extra runs).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from benchmarks.stats import finite, paired, seed_summary

METRICS = ("coverage", "auc")


def _load(path: Path) -> dict:
    try:
        out = json.loads(path.read_text())
        out["eval"], out["runs"]  # noqa: B018 (the two sections this script reads)
        return out
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f"{path}: not a benchmarks.ablation output ({exc})") from exc


def _merge(outputs: list[dict]) -> dict:
    """Several outputs of the same base runs (e.g. one plan set each): their eval entries and runs, merged; where
    two evaluated the same run on the same plan set, the one with more episodes is kept."""
    def size(entry: dict) -> int:
        return len(entry.get("per_episode", {}).get("coverage", []))

    merged: dict = {"eval": {}, "runs": {}}
    for out in outputs:
        for set_name, labels in out["eval"].items():
            into = merged["eval"].setdefault(set_name, {})
            for label, entry in labels.items():
                if label not in into or size(entry) > size(into[label]):
                    into[label] = entry
        for kind, runs in out["runs"].items():
            seeds = {r["seed"] for r in merged["runs"].get(kind, [])}
            merged["runs"].setdefault(kind, []).extend(r for r in runs if r["seed"] not in seeds)
    return merged


def _episodes(out: dict, set_name: str, label: str, metric: str, path: Path) -> list[float]:
    try:
        return out["eval"][set_name][label]["per_episode"][metric]
    except KeyError as exc:
        raise SystemExit(f"{path}: no {label} on {set_name} ({exc})") from exc


def compare(base: dict, variant: dict, kind: str, base_path: Path, variant_path: Path) -> dict:
    seeds = sorted({r["seed"] for r in variant["runs"].get(kind, [])})
    base_seeds = {r["seed"] for r in base["runs"].get(kind, [])}
    if not seeds or not set(seeds) <= base_seeds:
        raise SystemExit(f"{variant_path}: seeds {seeds} of {kind!r} are not all in {base_path} ({sorted(base_seeds)})")
    out: dict = {"kind": kind, "seeds": seeds, "plan_sets": {}}
    runs = {f"{k}_s{r['seed']}" for k, rs in base["runs"].items() for r in rs}  # the rest are baselines
    for set_name in variant["eval"]:
        if set_name not in base["eval"]:
            continue
        per_metric = {}
        baselines = sorted(set(base["eval"][set_name]) - runs)  # frontier, random, gain-greedy, extras
        for metric in METRICS:
            a = {s: _episodes(variant, set_name, f"{kind}_s{s}", metric, variant_path) for s in seeds}
            b = {s: _episodes(base, set_name, f"{kind}_s{s}", metric, base_path) for s in seeds}
            # episode i is the same house and seed in every evaluation of a plan set, so a shorter evaluation is
            # the longer one's first episodes: pair on what both have
            n = min(len(v) for v in (*a.values(), *b.values()))
            if n < 2:
                raise SystemExit(f"{set_name}: fewer than 2 episodes in common ({base_path}, {variant_path})")
            a, b = {s: v[:n] for s, v in a.items()}, {s: v[:n] for s, v in b.items()}
            per_seed = [paired(a[s], b[s]) for s in seeds]
            mean_a = np.mean([a[s] for s in seeds], 0)  # per house, seeds averaged
            mean_b = np.mean([b[s] for s in seeds], 0)
            row = {
                "episodes": n,
                "variant": seed_summary([float(np.mean(a[s])) for s in seeds]),
                "base": seed_summary([float(np.mean(b[s])) for s in seeds]),
                "per_seed": per_seed,
                "seeds_better_t_ge_2": sum(1 for c in per_seed if (c["paired_t"] or 0) >= 2),
                "seeds_worse_t_le_minus_2": sum(1 for c in per_seed if (c["paired_t"] or 0) <= -2),
                "per_house": paired(mean_a, mean_b),
            }
            for baseline in baselines:
                ref = _episodes(base, set_name, baseline, metric, base_path)
                if len(ref) >= n:
                    row[f"per_house_vs_{baseline}"] = paired(mean_a, ref[:n])
            per_metric[metric] = row
        out["plan_sets"][set_name] = per_metric
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--base", type=Path, action="append", required=True,
                   help="benchmarks.ablation output of the base runs (repeatable: merged per plan set)")
    p.add_argument("--variant", type=Path, required=True, help="benchmarks.ablation output of the variant's runs")
    p.add_argument("--kind", default="slamuzero", help="which agent's runs to pair (default slamuzero)")
    args = p.parse_args(argv)
    bases = [_load(b) for b in args.base]
    base, variant = _merge(bases), _load(args.variant)
    names = Path(" + ".join(str(b) for b in args.base))
    out = compare(base, variant, args.kind, names, args.variant)
    out.update(base=[str(b) for b in args.base], variant=str(args.variant), variant_overrides=variant.get("overrides"),
               frames_per_run={"base": bases[0].get("frames_per_run"), "variant": variant.get("frames_per_run")})
    print(json.dumps(finite(out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
