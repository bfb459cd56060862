"""The driver loop: counts frames and episodes, stops the run, writes the run log and progress rows.

    system = build_system(cfg, run_dir, mode="ray")         # deploy/builder.py
    summary = run_training(system, cfg, on_report=print)   # until run.max_* or Ctrl-C; final checkpoint

It only talks to the small :class:`deploy.builder.System` interface, so the in-process and the Ray
system are driven by the same code.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .config import TrainConfig

log = logging.getLogger(__name__)


# -- the driver loop ---------------------------------------------------------------------------------
COUNTERS = ("frames", "decisions", "episodes", "segments")


def run_training(
    system: Any,
    cfg: TrainConfig,
    resume: bool = False,
    on_report: Callable[[dict[str, Any]], None] | None = None,
    metrics: Any = None,
) -> dict[str, Any]:
    """Runs until a ``run.max_*`` limit (or KeyboardInterrupt); always ends with a checkpoint."""
    run = cfg.run
    extra = system.start(resume)
    counters = {k: int(extra.get(k, 0)) for k in COUNTERS}
    runlog = RunLog(system.run_dir / "log.csv")
    if resume:
        runlog.write(_resume_row(runlog, extra, counters))
    evallog = RunLog(system.run_dir / "eval.csv")  # held-out evaluations during training (run.eval_*)
    last_eval: dict[str, Any] = {}
    last_probe: dict[str, Any] = {}  # the value probe's figures (run.probe_every_steps), probe_* columns
    t_start = last = time.perf_counter()
    window: dict[str, Any] = _new_window()
    learner_step, version, final = int(extra.get("learner_step", 0)), 0, None
    worker_versions: dict[int, int] = {}
    profile = Profile()
    interrupted = False
    try:
        while True:
            for ev in system.poll(0.5):
                if ev.kind == "worker":
                    d = ev.data
                    for k in ("frames", "decisions", "segments"):
                        counters[k] += int(d.get(k, 0))
                        window[k] += int(d.get(k, 0))
                    counters["episodes"] += len(d["episodes"])
                    window["episodes"] += d["episodes"]
                    worker_versions[d["worker_id"]] = d["weight_version"]
                    profile.add(f"rollout_worker_{d['worker_id']}", d.get("timings"), d.get("seconds"))
                    if d.get("map_sample") is not None:
                        save_map_sample(system.run_dir, d["map_sample"], learner_step)
                elif ev.kind in ("eval", "probe"):
                    row = {k: v for k, v in ev.data.items() if isinstance(v, (int, float)) or v is None}
                    if ev.kind == "eval":
                        last_eval = row
                    else:
                        last_probe = {k: v for k, v in row.items() if k.startswith("probe_")}
                    evallog.write({"time_s": round(time.perf_counter() - t_start, 2), "frames": counters["frames"],
                                   **row})
                elif ev.kind == "learner":
                    learner_step, version = int(ev.data["learner_step"]), int(ev.data["weight_version"])
                    window["learner"].append(ev.data)
                    lt = dict(ev.data.get("timings") or {})
                    profile.add("learner", lt, lt.pop("seconds", None))
                    window["learner_steps"] += int(ev.data.get("learner_steps", 0))
            now = time.perf_counter()
            minutes = (now - t_start) / 60
            done = (
                (run.max_learner_steps and learner_step >= run.max_learner_steps)
                or (run.max_frames and counters["frames"] >= run.max_frames)
                or (run.max_minutes and minutes >= run.max_minutes)
            )
            if now - last >= run.report_every_s or done:
                row = _report_row(
                    window,
                    now - last,
                    now - t_start,
                    counters,
                    learner_step,
                    version,
                    worker_versions,
                    system.replay_stats(),
                )
                row.update({f"eval_{k}": v for k, v in last_eval.items()})
                row.update(last_probe)
                row["noise"] = cfg.world.noise.label  # every result says which noise was on
                runlog.write(row)
                if metrics is not None:
                    metrics.record(row)
                if on_report is not None:
                    on_report(row)
                window, last = _new_window(), now
            if done:
                break
    except KeyboardInterrupt:
        interrupted = True
        log.warning("interrupted: writing a final checkpoint")
    finally:
        final = system.close(dict(counters))
        runlog.close()
        evallog.close()
        profile.write(system.run_dir / "profile.json", time.perf_counter() - t_start)
    if final:  # the learner may have gone on past the last step the driver saw
        learner_step = max(learner_step, int(Path(final).stem.split("-")[-1]))
    return {
        **counters,
        "learner_step": learner_step,
        "weight_version": version,
        "checkpoint": final,
        "interrupted": interrupted,
        "seconds": time.perf_counter() - t_start,
    }


def _resume_row(runlog: RunLog, extra: dict[str, Any], counters: dict[str, int]) -> dict[str, Any]:
    """The row a resumed run starts with: what the replay snapshot brought back, and how many segments the
    killed run had inserted after it (its last report row's count minus the snapshot's; inserts after that
    report are unknown, so this is a lower bound, off by at most one report interval)."""
    restored = extra.get("restored_replay") or {}
    last = None
    for r in reversed(runlog.rows):
        try:
            last = int(float(r.get("replay_inserts") or "nan"))
            break
        except ValueError:
            continue
    snap = int(restored.get("inserts", 0))
    lost = max(0, last - snap) if last is not None and restored else None
    row = {"event": "resume", "learner_step": int(extra.get("learner_step", 0)), "frames": counters["frames"],
           "resume_replay_segments": int(restored.get("segments", 0)), "resume_replay_inserts": snap,
           "resume_lost_segments_at_least": lost}
    if lost:
        log.warning("resumed: the replay snapshot has %d segments; %d segments inserted after it were lost",
                    row["resume_replay_segments"], lost)
    return row


def _new_window() -> dict[str, Any]:
    return {"frames": 0, "decisions": 0, "segments": 0, "episodes": [], "learner": [], "learner_steps": 0}


def _report_row(
    w: dict[str, Any],
    dt: float,
    elapsed: float,
    counters: dict[str, int],
    learner_step: int,
    version: int,
    worker_versions: dict[int, int],
    replay: dict[str, Any],
) -> dict[str, Any]:
    dt = max(dt, 1e-9)
    eps = w["episodes"]
    row: dict[str, Any] = {
        "time_s": round(elapsed, 2),
        "frames": counters["frames"],
        "frames_per_s": w["frames"] / dt,
        "decisions_per_s": w["decisions"] / dt,
        "episodes": counters["episodes"],
        "coverage": float(np.mean([e["coverage"] for e in eps])) if eps else math.nan,
        "covered_m2": float(np.mean([e["covered_m2"] for e in eps])) if eps else math.nan,
        "collisions": float(np.mean([e["collisions"] for e in eps])) if eps else math.nan,
        "planner_failures": float(np.mean([e["planner_failures"] for e in eps])) if eps else math.nan,
        "learner_step": learner_step,
        "learner_steps_per_s": w["learner_steps"] / dt,
        "weight_version": version,
        "version_lag": float(version - np.mean(list(worker_versions.values()))) if worker_versions else 0.0,
        "replay_size": int(replay.get("size", 0)),
        "replay_inserts": int(replay.get("inserts", 0)),
        "segments": counters["segments"],
    }
    # agent-side episode figures (e.g. the SLAM module's map IoU and pose error): mean per report
    known = {"worker_id", "env_id", "plan", "coverage", "covered_m2", "steps", "collisions", "planner_failures",
             "decisions", "return", "weight_version"}
    extra = sorted({k for e in eps for k, v in e.items() if k not in known and isinstance(v, (int, float))})
    for k in extra:
        row[f"episode_{k}"] = float(np.mean([e[k] for e in eps if isinstance(e.get(k), (int, float))]))
    if eps:
        row["episode_return"] = float(np.mean([e["return"] for e in eps]))
    if w["learner"]:
        skip = ("learner_step", "weight_version", "learner_steps", "step", "learner_steps_per_s", "timings")
        for k in w["learner"][-1]:
            if k not in skip:
                row[k.replace("/", "_")] = float(np.mean([m[k] for m in w["learner"] if k in m]))
    return row


class Profile:
    """Seconds by part per actor over the whole run (rollout workers: env, planning, observation, inference,
    search, segments, inserts; the learner: data wait, train step, priorities, publishing, checkpoints;
    its batch source: replay sampling and window building), written as profile.json with each part's
    fraction of the actor's busy time and of the run's wall time (``benchmarks/learn.py --profile``)."""

    def __init__(self) -> None:
        self.parts: dict[str, dict[str, float]] = {}

    def add(self, actor: str, timings: dict[str, float] | None, seconds: float | None) -> None:
        if not timings:
            return
        acc = self.parts.setdefault(actor, {"busy_s": 0.0})
        for k, v in timings.items():
            acc[k] = acc.get(k, 0.0) + float(v)
        acc["busy_s"] += float(seconds or 0.0)

    def summary(self, wall_s: float) -> dict[str, Any]:
        out: dict[str, Any] = {"wall_s": wall_s, "actors": {}}
        for actor, acc in sorted(self.parts.items()):
            busy = acc.get("busy_s", 0.0)
            out["actors"][actor] = {
                "busy_s": busy,
                "busy_fraction_of_wall": busy / wall_s if wall_s > 0 else math.nan,
                "seconds": {k: v for k, v in acc.items() if k != "busy_s"},
                "fraction_of_busy": {k: v / busy for k, v in acc.items() if k != "busy_s" and busy > 0},
            }
        return out

    def write(self, path: Path, wall_s: float) -> None:
        import json

        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(self.summary(wall_s), indent=1))
            tmp.replace(path)
        except OSError as exc:  # a profile must never cost the run its final checkpoint
            log.warning("could not write %s: %s", path, exc)


# -- the run log and map samples ---------------------------------------------------------------------
class RunLog:
    """CSV, one row per report interval. A row with new columns (the learner's losses appear after
    its first step) rewrites the file with the wider header, so it stays one plain table for
    ``slamuzero plot`` and pandas; a resumed run appends to the same file."""

    def __init__(self, path: Path) -> None:
        import csv

        self.path = path
        self._rows: list[dict[str, Any]] = []
        self._columns: list[str] = []
        if path.exists() and path.stat().st_size > 0:
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                self._rows = list(reader)
                self._columns = list(reader.fieldnames or [])

    @property
    def rows(self) -> list[dict[str, Any]]:
        """The rows so far (a resumed run's earlier rows included)."""
        return self._rows

    def write(self, row: dict[str, Any]) -> None:
        import csv

        self._rows.append(row)
        new = [c for c in row if c not in self._columns]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if new or not self.path.exists():
            self._columns += new
            tmp = self.path.with_suffix(".csv.tmp")
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, self._columns, restval="")
                w.writeheader()
                w.writerows(self._rows)
            tmp.replace(self.path)
        else:
            with open(self.path, "a", newline="") as f:
                csv.DictWriter(f, self._columns, restval="").writerow(row)

    def close(self) -> None:
        pass


def save_map_sample(run_dir: Path, sample: dict[str, Any], learner_step: int, keep: int = 12) -> Path:
    """Predicted vs true map of a finished episode, as .npz (read with allow_pickle=False)."""
    d = Path(run_dir) / "maps"
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"map-{learner_step:09d}-{time.time_ns() % 10**9:09d}.npz"
    np.savez_compressed(
        path,
        predicted=np.asarray(sample["predicted"], np.float16),
        true=np.asarray(sample["true"], np.uint8),
        plan=np.array(str(sample.get("plan", ""))),
        learner_step=np.array(learner_step),
    )
    for old in sorted(d.glob("map-*.npz"))[:-keep]:
        old.unlink(missing_ok=True)
    return path
