"""End-to-end frames/s of this checkout against an older revision, run back to back on the same machine.

    python -m benchmarks.e2e --baseline e80ad0e                      # 2 rounds of 3-minute runs each
    python -m benchmarks.e2e --baseline e80ad0e --minutes 1 --rounds 1 --config configs/local.yaml

Each round trains ``slamuzero train --config CONFIG run.max_minutes=M`` once with the baseline revision (a
``git worktree`` of it, imported ahead of this checkout through PYTHONPATH, which Ray's workers inherit) and once
with this checkout, alternating so that a drift in the machine's load hits both. Each side uses its own
revision's CONFIG (the baseline's ``configs/local.yaml`` is what "today's default" meant then). Prints one JSON
object: per run frames, seconds, frames/s, learner steps, the learner's mean data wait and the rates of the run
log's second half (after the replay's start-up slack: what a long run keeps); per side the means; and the
ratios this / baseline. The machine should be otherwise idle: the numbers are whole-process wall times.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_once(checkout: Path, config: str, minutes: float, run_dir: Path, overrides: list[str]) -> dict:
    """One training run of ``checkout``'s code and config; its summary and mean data wait."""
    env = {**os.environ, "PYTHONPATH": f"{checkout}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    cmd = [sys.executable, "-m", "deploy", "train", "--config", config, f"run.max_minutes={minutes}",
           f"run.run_dir={run_dir}", "run.dashboard=false", *overrides]
    proc = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True,
                          timeout=minutes * 60 + 300)
    if proc.returncode != 0:
        raise SystemExit(f"e2e: {checkout}: train exited {proc.returncode}:\n{proc.stderr[-2000:]}")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    with open(run_dir / "log.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    waits = [float(r["data_wait_fraction"]) for r in rows if r.get("data_wait_fraction")]
    waits = [w for w in waits if math.isfinite(w)]
    return {"frames": summary["frames"], "seconds": round(summary["seconds"], 2),
            "frames_per_s": summary["frames"] / max(summary["seconds"], 1e-9),
            "learner_steps": summary["learner_step"],
            "data_wait_fraction": statistics.mean(waits) if waits else None,
            **second_half(rows)}


def second_half(rows: list[dict]) -> dict:
    """Frames/s and learner steps/s over the run log's second half: once the replay's start-up slack (its
    minimum size and error buffer let workers run ahead of the learner) is spent, the rate limiter holds the
    workers to the learner, so this is the rate a long run keeps."""
    pts = [(float(r["time_s"]), float(r["frames"]), float(r["learner_step"])) for r in rows
           if r.get("time_s") and r.get("frames") and r.get("learner_step")]
    if len(pts) < 3:
        return {"frames_per_s_second_half": None, "learner_steps_per_s_second_half": None}
    end = pts[-1]
    start = min(pts, key=lambda p: abs(p[0] - end[0] / 2))
    dt = max(end[0] - start[0], 1e-9)
    return {"frames_per_s_second_half": (end[1] - start[1]) / dt,
            "learner_steps_per_s_second_half": (end[2] - start[2]) / dt}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--baseline", required=True, help="Git revision to compare with (e.g. e80ad0e).")
    p.add_argument("--config", default="configs/local.yaml", help="Config path inside each checkout.")
    p.add_argument("--minutes", type=float, default=3.0, help="Wall minutes of each run (default 3).")
    p.add_argument("--rounds", type=int, default=2, help="Alternating baseline/this pairs (default 2).")
    p.add_argument("--out", type=Path, help="Keep the run directories here (default: a temporary folder).")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="Applied to both sides.")
    args = p.parse_args(argv)
    if args.minutes <= 0 or args.rounds < 1:
        p.error("--minutes must be > 0 and --rounds >= 1")
    rev = subprocess.run(["git", "rev-parse", "--verify", f"{args.baseline}^{{commit}}"], cwd=REPO,
                         capture_output=True, text=True)
    if rev.returncode != 0:
        p.error(f"--baseline {args.baseline!r}: not a commit of {REPO}")
    out = args.out or Path(tempfile.mkdtemp(prefix="slamuzero-e2e-"))
    out.mkdir(parents=True, exist_ok=True)
    worktree = Path(tempfile.mkdtemp(prefix="slamuzero-e2e-base-")) / "baseline"
    subprocess.run(["git", "worktree", "add", "--detach", "-f", str(worktree), rev.stdout.strip()], cwd=REPO,
                   check=True, capture_output=True)
    runs: dict[str, list[dict]] = {"baseline": [], "this": []}
    try:
        for r in range(args.rounds):
            for side, checkout in (("baseline", worktree), ("this", REPO)):
                runs[side].append(run_once(checkout, args.config, args.minutes, out / f"{side}-{r}", args.overrides))
                print(f"e2e: {side} round {r}: {runs[side][-1]['frames_per_s']:.1f} frames/s", file=sys.stderr)
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(worktree)], cwd=REPO, capture_output=True)
    means = {side: statistics.mean(x["frames_per_s"] for x in v) for side, v in runs.items()}
    halves = {side: [x["frames_per_s_second_half"] for x in v] for side, v in runs.items()}
    halves = {side: statistics.mean(v) if None not in v else None for side, v in halves.items()}
    print(json.dumps({
        "baseline": rev.stdout.strip(), "config": args.config, "minutes": args.minutes, "rounds": args.rounds,
        "runs": runs, "frames_per_s": means, "ratio_this_over_baseline": means["this"] / means["baseline"],
        "frames_per_s_second_half": halves,
        "ratio_second_half": (halves["this"] / halves["baseline"]) if None not in halves.values() else None,
        "note": "whole-process wall times; run on an otherwise idle machine",
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
