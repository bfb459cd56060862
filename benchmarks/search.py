"""Batched search: throughput against mctx, the mctx reference checker, and a profile.

    python -m benchmarks.search [--quick] [--no-mctx]  # sims/s, the issue's 4 settings, mctx alongside
    python -m benchmarks.search check FILE.npz         # compare with mctx's outputs; exit 1 unless equal
    python -m benchmarks.search profile --policy muzero --actions 64 --sims 30  # cProfile top functions

Every mode prints one JSON object. sims/s = batch * simulations / seconds per search call (the best of
calls interleaved with mctx's), on the toy model of ``shared/search/toy_model.py``; mctx (jitted, same
model) runs in the same process when ``jax`` and ``mctx`` import (the ``bench`` extra).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from shared.search import MinMax, RootFnOutput, gumbel_muzero_policy, muzero_policy
from shared.search.toy_model import ToyModel

SETTINGS = [
    ("muzero", 64, 64, 30),
    ("gumbel", 64, 64, 30),
    ("muzero", 64, 256, 100),
    ("gumbel", 64, 256, 100),
]
EMB_DIM = 16

# The reference cases of ../shared/mcts/README.md: name -> (policy, keyword arguments).
CASES: dict[str, tuple[str, dict]] = {
    "muzero": ("muzero", {"dirichlet_fraction": 0.0}),
    "muzero_pbc25": ("muzero", {"dirichlet_fraction": 0.0, "pb_c_init": 25.0}),
    "muzero_minmax": ("muzero", {"dirichlet_fraction": 0.0, "qtransform": MinMax(-1.0, 1.0)}),
    "gumbel": ("gumbel", {"gumbel_scale": 0.0, "max_num_considered_actions": 16}),
}
ROOT_KEYS = ("root_embedding", "root_prior_logits", "root_value", "invalid_actions")


def _time_interleaved(
    calls: list[Callable[[], object]], budget_s: float, min_rounds: int
) -> tuple[list[float], list[float]]:
    """Best (minimum) wall and CPU seconds per call of each callable, calling them in turn so that all
    see the same machine load; the minimum is the least disturbed run on a shared machine. CPU time
    (all threads of the process) is much less sensitive to other processes' load."""
    wall = [float("inf")] * len(calls)
    cpu = [float("inf")] * len(calls)
    start, rounds = time.perf_counter(), 0
    while rounds < min_rounds or time.perf_counter() - start < budget_s:
        for i, fn in enumerate(calls):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[i] = min(wall[i], time.perf_counter() - t0)
            cpu[i] = min(cpu[i], time.process_time() - c0)
        rounds += 1
    return wall, cpu


def _numpy_call(policy: str, model: ToyModel, root: RootFnOutput, sims: int) -> Callable[[], object]:
    rng = np.random.default_rng(0)
    if policy == "muzero":
        return lambda: muzero_policy(root, model, sims, rng)
    return lambda: gumbel_muzero_policy(root, model, sims, rng)


def _mctx_call(policy: str, model: ToyModel, emb: np.ndarray, sims: int) -> Callable[[], object] | None:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    try:
        import jax
        import jax.numpy as jnp
        import mctx
    except ImportError:
        return None
    params = {
        k: jnp.asarray(getattr(model, k)) for k in ("W_emb", "A_emb", "W_logits", "w_value", "w_reward")
    }

    def recurrent(p, key, action, e):
        nxt = jnp.tanh(e @ p["W_emb"] + p["A_emb"][action])
        out = mctx.RecurrentFnOutput(
            reward=jnp.tanh(nxt @ p["w_reward"]),
            discount=jnp.full(action.shape, model.discount, jnp.float32),
            prior_logits=nxt @ p["W_logits"],
            value=jnp.tanh(nxt @ p["w_value"]),
        )
        return out, nxt

    e = jnp.asarray(emb)
    root = mctx.RootFnOutput(
        prior_logits=e @ params["W_logits"], value=jnp.tanh(e @ params["w_value"]), embedding=e
    )
    fn = mctx.muzero_policy if policy == "muzero" else mctx.gumbel_muzero_policy
    jitted = jax.jit(lambda p, k, r: fn(p, k, r, recurrent, sims).action_weights)
    key = jax.random.PRNGKey(0)
    jitted(params, key, root).block_until_ready()  # compile outside the timing
    return lambda: jitted(params, key, root).block_until_ready()


def run_benchmark(quick: bool, use_mctx: bool) -> dict:
    budget = 0.5 if quick else 3.0
    result: dict = {
        "timing": f"best of interleaved calls, >= {budget} s per setting; *_cpu_*: process CPU time"
    }
    for policy, B, A, S in SETTINGS:
        name = f"{policy}_B{B}_A{A}_S{S}"
        model = ToyModel.random(A, EMB_DIM, seed=0)
        emb = np.random.default_rng(1).standard_normal((B, EMB_DIM)).astype(np.float32)
        calls = [_numpy_call(policy, model, model.root(emb), S)]
        calls[0]()  # warm-up (allocator, caches)
        mctx_call = _mctx_call(policy, model, emb, S) if use_mctx else None
        if mctx_call is not None:
            calls.append(mctx_call)
        wall, cpu = _time_interleaved(calls, budget, min_rounds=2 if quick else 3)
        result[f"{name}_sims_per_s"] = round(B * S / wall[0])
        result[f"{name}_cpu_sims_per_s"] = round(B * S / max(cpu[0], 1e-9))
        if mctx_call is not None:
            result[f"{name}_mctx_sims_per_s"] = round(B * S / wall[1])
            result[f"{name}_vs_mctx"] = round(wall[1] / wall[0], 2)
            result[f"{name}_mctx_cpu_sims_per_s"] = round(B * S / max(cpu[1], 1e-9))
            result[f"{name}_cpu_vs_mctx"] = round(cpu[1] / max(cpu[0], 1e-9), 2)
    result["mctx"] = "measured" if any(k.endswith("_vs_mctx") for k in result) else "not measured"
    return result


def check_file(path: Path) -> tuple[dict, bool]:
    """Runs every case found in an mctx_cases.npz-format file; returns (report, all_ok)."""
    try:
        data = np.load(path)
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: cannot read as .npz: {exc}") from exc
    missing = [k for k in ROOT_KEYS if k not in data.files]
    if missing:
        raise SystemExit(f"{path}: missing arrays {', '.join(missing)}")
    try:
        model = ToyModel.from_arrays(data)
    except KeyError as exc:
        raise SystemExit(f"{path}: {exc.args[0]}") from exc
    root = RootFnOutput(data["root_prior_logits"], data["root_value"], data["root_embedding"])
    report: dict = {"file": str(path), "cases": {}}
    ok = True
    keys = sorted(k[: -len("_visit_counts")] for k in data.files if k.endswith("_visit_counts"))
    for key in keys:
        case, _, sims = key.rpartition("_sims")
        masked = case.endswith("_masked")
        base = case[: -len("_masked")] if masked else case
        if base not in CASES or not sims.isdigit():
            report["cases"][key] = {"error": f"unknown case {base!r} (known: {', '.join(CASES)})"}
            ok = False
            continue
        policy, kwargs = CASES[base]
        fn = muzero_policy if policy == "muzero" else gumbel_muzero_policy
        inv = data["invalid_actions"] if masked else None
        out = fn(root, model, int(sims), np.random.default_rng(0), inv, **kwargs)
        rows_equal = (out.summary.visit_counts == data[f"{key}_visit_counts"]).all(axis=1).mean()
        entry = {
            "rows_equal_fraction": float(rows_equal),
            "max_abs_weight_diff": float(np.abs(out.action_weights - data[f"{key}_action_weights"]).max()),
            "max_abs_value_diff": float(np.abs(out.summary.value - data[f"{key}_root_value"]).max()),
        }
        if f"{key}_qvalues" in data.files:
            entry["max_abs_qvalue_diff"] = float(np.abs(out.summary.qvalues - data[f"{key}_qvalues"]).max())
        if f"{key}_action" in data.files:
            entry["actions_equal_fraction"] = float((out.action == data[f"{key}_action"]).mean())
        entry["ok"] = bool(
            entry["rows_equal_fraction"] == 1.0
            and entry.get("actions_equal_fraction", 1.0) == 1.0
            and entry["max_abs_weight_diff"] <= 1e-5
            and entry["max_abs_value_diff"] <= 1e-4
        )
        ok &= entry["ok"]
        report["cases"][key] = entry
    if not keys:
        report["error"] = "no <case>_sims<N>_visit_counts arrays in the file"
        ok = False
    report["ok"] = ok
    return report, ok


def profile(policy: str, actions: int, sims: int, batch: int, calls: int, top: int) -> dict:
    model = ToyModel.random(actions, EMB_DIM, seed=0)
    root = model.root(np.random.default_rng(1).standard_normal((batch, EMB_DIM)).astype(np.float32))
    call = _numpy_call(policy, model, root, sims)
    call()
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(calls):
        call()
    prof.disable()
    stats = pstats.Stats(prof, stream=io.StringIO())
    total = stats.total_tt  # type: ignore[attr-defined]
    rows = []
    for (file, line, func), (_, ncalls, tottime, cumtime, _) in stats.stats.items():  # type: ignore[attr-defined]
        rows.append(
            {
                "function": f"{Path(file).name}:{line}({func})",
                "calls": ncalls,
                "tottime_frac": round(tottime / total, 3),
                "cumtime_frac": round(cumtime / total, 3),
            }
        )
    rows.sort(key=lambda r: -r["tottime_frac"])
    return {
        "setting": f"{policy}_B{batch}_A{actions}_S{sims}",
        "calls": calls,
        "total_s": round(total, 3),
        "sims_per_s_under_profiler": round(batch * sims * calls / total),
        "top": rows[:top],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.search", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="short timing budget")
    parser.add_argument("--no-mctx", action="store_true", help="skip mctx even if it imports")
    sub = parser.add_subparsers(dest="cmd")
    chk = sub.add_parser("check", help="compare with an mctx_cases.npz-format file")
    chk.add_argument("file", type=Path)
    prof = sub.add_parser("profile", help="cProfile one setting")
    prof.add_argument("--policy", choices=["muzero", "gumbel"], default="muzero")
    prof.add_argument("--actions", type=int, default=64)
    prof.add_argument("--sims", type=int, default=30)
    prof.add_argument("--batch", type=int, default=64)
    prof.add_argument("--calls", type=int, default=20)
    prof.add_argument("--top", type=int, default=12)
    args = parser.parse_args(argv)
    if args.cmd == "check":
        if not args.file.is_file():
            print(f"{args.file}: no such file", file=sys.stderr)
            return 2
        report, ok = check_file(args.file)
        print(json.dumps(report, indent=1))
        return 0 if ok else 1
    if args.cmd == "profile":
        for name in ("actions", "sims", "batch", "calls"):
            if getattr(args, name) < 1:
                parser.error(f"--{name} must be >= 1")
        print(
            json.dumps(
                profile(args.policy, args.actions, args.sims, args.batch, args.calls, args.top), indent=1
            )
        )
        return 0
    print(json.dumps(run_benchmark(args.quick, not args.no_mctx), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
