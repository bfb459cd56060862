"""Which goals does each ranking overrate, and could re-weighting the prior pick better? Reads a value probe's rows.

    python -m benchmarks.value_probe RUN --draws 2 --rows rows.jsonl --per-goal    # the rows, with every goal
    python -m benchmarks.probe_goals rows.jsonl [--betas 0.3,1,3,10,30]

Two tables, printed as one JSON object:

``bins``: the valid goals of all probed roots, pooled and grouped by a feature (the copy's planner status, the
goal's distance, how much of its grid block the agent's map has explored, how much of it is explorable and still
unexplored in truth). Per group: the mean true gain and the mean within-root rank (0 = the root's worst goal,
1 = its best) of the true gain and of each ranking (reward, Q, prior, the observed estimate). A ranking whose
mean rank in a group sits above the truth's overrates that group's goals.

``mix``: the one-step pick of ``log prior + beta * z(x)`` for each other ranking x (z: standardised across the
root's valid goals), against the prior's own pick: the mean true gain of the pick above the root's mean goal
(``top1``), its paired difference to the prior's pick over the roots (mean, paired t) and ``lift5``. This is what
any search could add to the prior at depth one if its Q were that ranking; ground truth only scores.

``blend``: how ``z(x) + beta * z(y)`` ranks the true gains (the per-root Spearman rho, averaged over the roots, as
the probe's own figures are), for x the estimate or r and y discount * v(s') or the log prior, beta 0 included:
the best a Q built from those parts could rank, whatever their weights. Every blend is scored on the same roots (those
whose true gains differ), a constant score as rho 0, so its beta-0 row can differ a little from the probe's own rho
(which leaves out the roots where that ranking is constant).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from actors.value_probe import ranks

RANKINGS = ("reward", "q", "prior", "estimate")
BINS = {
    "dist_m": (0, 2, 4, 6, 9, 12, 1e9),
    "known_frac": (0, 0.01, 0.3, 0.7, 1.01),
    "true_inside_frac": (0, 0.01, 0.3, 0.7, 1.01),
    "true_unexplored_frac": (0, 0.01, 0.1, 0.3, 1.01),
}


def load_rows(path: Path) -> list[dict]:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if not rows or "per_goal" not in rows[0]:
        raise SystemExit(f"{path}: no per-goal rows (run benchmarks.value_probe with --rows FILE --per-goal)")
    return rows


def _rank01(x: np.ndarray) -> np.ndarray:
    return ranks(x) / max(len(x) - 1, 1)


def bins_table(rows: list[dict]) -> dict:
    """Mean true gain and mean within-root ranks per feature group (module docstring)."""
    keys = [k for k in RANKINGS if k in rows[0]["per_goal"]]
    pool: dict[str, list] = {k: [] for k in ("gain", "truth", *keys, "planner", *BINS)}
    for r in rows:
        p = r["per_goal"]
        v = np.array(p["valid"], bool)
        g = np.array(p["gain"], float)[v]
        pool["gain"] += g.tolist()
        pool["truth"] += _rank01(g).tolist()
        for k in keys:
            pool[k] += _rank01(np.array(p[k], float)[v]).tolist()
        for f in ("planner", *BINS):
            pool[f] += np.array(p[f])[v].tolist()
    a = {k: np.array(v) for k, v in pool.items()}

    def group(mask: np.ndarray) -> dict:
        out = {"n": int(mask.sum()), "gain": float(a["gain"][mask].mean()), "truth": float(a["truth"][mask].mean())}
        out.update({k: float(a[k][mask].mean()) for k in keys})
        return out

    table: dict[str, dict] = {"planner": {s: group(a["planner"] == s) for s in sorted(set(a["planner"]))}}
    for f, edges in BINS.items():
        table[f] = {f"[{lo:g}, {hi:g})": group((a[f] >= lo) & (a[f] < hi))
                    for lo, hi in zip(edges, edges[1:], strict=False) if ((a[f] >= lo) & (a[f] < hi)).any()}
    return table


def mix_table(rows: list[dict], betas: list[float]) -> dict:
    """The prior's one-step pick re-weighted by each other ranking (module docstring)."""

    def picks(score) -> tuple[np.ndarray, np.ndarray]:
        top1, lift5 = [], []
        for r in rows:
            p = r["per_goal"]
            v = np.array(p["valid"], bool)
            g = np.array(p["gain"], float)[v]
            order = np.argsort(-score(p)[v], kind="stable")
            top1.append(g[order[0]] - g.mean())
            lift5.append(g[order[:5]].mean() - g.mean())
        return np.array(top1), np.array(lift5)

    def log_prior(p: dict) -> np.ndarray:
        return np.log(np.maximum(np.array(p["prior"], float), 1e-12))

    base, base5 = picks(log_prior)
    out: dict = {"prior": {"top1": float(base.mean()), "lift5": float(base5.mean())}}
    for k in (k for k in RANKINGS if k != "prior" and k in rows[0]["per_goal"]):
        for beta in betas:
            def score(p: dict, k: str = k, beta: float = beta) -> np.ndarray:
                x = np.array(p[k], float)
                v = np.array(p["valid"], bool)
                z = (x - x[v].mean()) / (x[v].std() + 1e-12)
                return log_prior(p) + beta * z

            top1, lift5 = picks(score)
            d = top1 - base
            sd = d.std(ddof=1) if len(d) > 1 else 0.0
            out[f"prior+{beta:g}*z({k})"] = {
                "top1": float(top1.mean()), "lift5": float(lift5.mean()), "vs_prior": float(d.mean()),
                "paired_t": float(d.mean() / (sd / np.sqrt(len(d)))) if sd > 0 else 0.0,
                "wins": int((d > 0).sum()), "losses": int((d < 0).sum()),
            }
    return out


BLENDS = (("estimate", "next_value"), ("reward", "next_value"), ("estimate", "prior"))


def blend_table(rows: list[dict], betas: list[float]) -> dict:
    """The mean per-root rho of z(x) + beta * z(y) against the true gain (module docstring)."""
    from actors.value_probe import spearman

    def z(p: dict, k: str, v: np.ndarray) -> np.ndarray:
        x = np.array(p[k], float)[v]
        x = np.log(np.maximum(x, 1e-12)) if k == "prior" else x
        return (x - x.mean()) / (x.std() + 1e-12)

    roots = []  # (goals, valid, true gains) of the roots with something to rank: the same for every blend
    for r in rows:
        p = r["per_goal"]
        v = np.array(p["valid"], bool)
        g = np.array(p["gain"], float)[v]
        if v.sum() >= 3 and g.std() > 0:
            roots.append((p, v, g))
    out: dict = {}
    for x, y in (b for b in BLENDS if all(k in rows[0]["per_goal"] for k in b)):
        parts = [(z(p, x, v), z(p, y, v), g) for p, v, g in roots]
        for beta in [0.0, *betas]:
            rhos = [spearman(zx + beta * zy, g) for zx, zy, g in parts]
            rhos = [rho if np.isfinite(rho) else 0.0 for rho in rhos]  # a constant score ranks nothing
            out[f"z({x})+{beta:g}*z({y})"] = {"rho": float(np.mean(rhos)) if rhos else None, "roots": len(rhos)}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rows", type=Path, help="A value probe's --rows file written with --per-goal.")
    p.add_argument("--betas", default="0.3,1,3,10,30", help="Weights of z(x) against log prior (comma list).")
    p.add_argument("--blend-betas", default="0.25,0.5,1,2", help="The blend table's weights of z(y) (comma list).")
    args = p.parse_args(argv)
    def numbers(option: str, text: str) -> list[float]:
        try:
            return [float(b) for b in text.split(",") if b.strip()]
        except ValueError:
            p.error(f"{option}: expected numbers separated by commas, got {text!r}")

    betas, blend_betas = numbers("--betas", args.betas), numbers("--blend-betas", args.blend_betas)
    rows = load_rows(args.rows)
    print(json.dumps({"rows": str(args.rows), "roots": len(rows), "bins": bins_table(rows),
                      "mix": mix_table(rows, betas), "blend": blend_table(rows, blend_betas)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
