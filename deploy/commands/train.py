"""``slamuzero train``: train SLAMuZero on a local Ray cluster (or one you join), with checkpoints.

::

    slamuzero train --config configs/local.yaml
    slamuzero train --config configs/smoke.yaml --run-dir runs/smoke run.max_learner_steps=20
    slamuzero train --config configs/local.yaml --address 10.0.0.5:6379 actors.num_workers=8
    slamuzero train --resume runs/local                      # same step, version and optimizer state
    slamuzero train --config configs/smoke.yaml --in-process # no Ray: one process, for debugging

Overrides are ``key.sub=value`` (YAML values); an unknown key or a bad value stops the command before
anything starts, naming the key. Ctrl-C stops cleanly after writing a final checkpoint. The run
directory holds ``config.yaml``, ``checkpoints/``, ``log.csv`` (one row per report) and ``maps/``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any


def add_parser(sub) -> None:
    p = sub.add_parser(
        "train",
        help="Train on a local Ray cluster (or join one with --address).",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--config", type=Path, help="Run config YAML (configs/local.yaml, smoke.yaml, paper.yaml)."
    )
    p.add_argument("--address", help="Join this Ray cluster (host:port or auto) instead of starting one.")
    p.add_argument(
        "--run-dir", type=Path, help="Where checkpoints and logs go (default: run.run_dir or runs/<name>)."
    )
    p.add_argument(
        "--resume",
        type=Path,
        metavar="RUN_DIR",
        help="Continue the run in RUN_DIR from its newest checkpoint (its config.yaml unless --config).",
    )
    p.add_argument("--in-process", action="store_true", help="Run without Ray in this process (debugging).")
    p.add_argument(
        "overrides", nargs="*", metavar="KEY=VALUE", help="Config overrides, e.g. actors.num_workers=8."
    )
    p.set_defaults(func=run)


def format_progress(row: dict[str, Any]) -> str:
    def f(key: str, fmt: str) -> str:
        v = row.get(key)
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

    return (
        f"[{row['time_s']:7.0f}s] frames {row['frames']} ({f('frames_per_s', '.0f')}/s) "
        f"episodes {row['episodes']} coverage {f('coverage', '.3f')} "
        f"loss {f('loss_total', '.3f')} map {f('loss_map', '.3f')} "
        f"replay {row['replay_size']} learner {row['learner_step']} ({f('learner_steps_per_s', '.1f')}/s) "
        f"v{row['weight_version']} lag {f('version_lag', '.1f')}"
    )


def where_lines(info: Any, run_dir: Path) -> list[str]:
    """What ``train`` prints first: the cluster, the dashboard (and how to get in), the run's files."""
    run_dir = run_dir.resolve()
    lines = []
    if info is not None:
        lines.append(f"ray:         {info.address} ({'started locally' if info.started_local else 'joined'})")
        if info.dashboard_url:
            token = "token: `ray get-auth-token`" if info.auth_mode == "token" else "token auth OFF"
            lines.append(f"dashboard:   {info.dashboard_url}  ({token}; Actors tab: learner, rollout_worker_i, "
                         "replay_shard_j)")
        else:
            lines.append("dashboard:   off (run.dashboard: false)")
        if info.metrics_export_port:
            lines.append(f"metrics:     http://{info.node_ip_address or '127.0.0.1'}:{info.metrics_export_port}/metrics"
                         f"  (Prometheus: deploy/cluster/prometheus.yml, SD file {info.prometheus_sd_file})")
    lines += [
        f"run dir:     {run_dir}",
        f"run log:     {run_dir / 'log.csv'}  (one row per report; slamuzero plot {run_dir})",
        f"checkpoints: {run_dir / 'checkpoints'}  (resume: slamuzero train --resume {run_dir})",
    ]
    return lines


def load_config(args: argparse.Namespace) -> tuple[Any, Path, bool]:
    """The config, the run dir and whether to resume; every problem is a ConfigError naming it."""
    from deploy.config import load_train_config
    from shared.config import ConfigError

    resume = args.resume is not None
    cfg_path = args.config
    if resume:
        if not args.resume.is_dir():
            raise ConfigError(f"--resume {args.resume}: no such run directory")
        if cfg_path is None:
            cfg_path = args.resume / "config.yaml"
            if not cfg_path.exists():
                raise ConfigError(f"--resume {args.resume}: no config.yaml there; pass --config")
    elif cfg_path is None:
        raise ConfigError("--config is required (or --resume RUN_DIR)")
    cfg = load_train_config(cfg_path, args.overrides)
    run_dir = args.resume if resume else (args.run_dir or cfg.run.resolved_run_dir())
    return cfg, Path(run_dir), resume


def run(args: argparse.Namespace) -> int:
    import yaml

    from deploy.builder import build_system
    from deploy.driver import run_training
    from deploy.metrics import Metrics
    from learner.checkpoint import CheckpointError, list_checkpoints
    from shared.memory import check_replay_memory

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg, run_dir, resume = load_config(args)
    print(check_replay_memory(cfg.layout(), cfg.replay), flush=True)  # ConfigError: a replay that cannot fit
    if resume and not list_checkpoints(run_dir):
        print(
            f"slamuzero train: --resume {run_dir}: no checkpoints in {run_dir / 'checkpoints'}",
            file=sys.stderr,
        )
        return 2
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))

    info = None
    if not args.in_process:
        from deploy.ray_init import connect

        info = connect(
            args.address,
            num_cpus=(cfg.run.ray_num_cpus or None) if not args.address else None,
            include_dashboard=cfg.run.dashboard,
            dashboard_port=cfg.run.dashboard_port,
        )
    print("\n".join(where_lines(info, run_dir)), flush=True)
    tty = sys.stdout.isatty()

    def on_report(row: dict[str, Any]) -> None:
        line = format_progress(row)
        print(("\r" + line + " " * 4) if tty else line, end="" if tty else "\n", flush=True)

    metrics = _DriverMetrics(Metrics("driver", "driver"))
    try:
        system = build_system(cfg, run_dir, mode="local" if args.in_process else "ray")
        summary = run_training(system, cfg, resume=resume, on_report=on_report, metrics=metrics)
    except CheckpointError as exc:
        print(f"\nslamuzero train: {exc}", file=sys.stderr)
        return 2
    finally:
        if info is not None:
            from deploy.ray_init import shutdown

            shutdown()
    if tty:
        print()
    print(json.dumps({k: v for k, v in summary.items()}, default=str), flush=True)
    return 130 if summary["interrupted"] else 0


class _DriverMetrics:
    """Report rows -> ray.util.metrics gauges and counters (no-ops without Ray)."""

    def __init__(self, m: Any) -> None:
        self.m = m
        self._last: dict[str, float] = {}

    def _delta(self, key: str, value: float) -> float:
        d = value - self._last.get(key, 0.0)
        self._last[key] = value
        return max(d, 0.0)

    def record(self, row: dict[str, Any]) -> None:
        m = self.m
        m.inc("frames", self._delta("frames", row["frames"]))
        m.inc("episodes", self._delta("episodes", row["episodes"]))
        m.inc("segments", self._delta("segments", row["segments"]))
        m.inc("learner_steps", self._delta("learner_step", row["learner_step"]))
        for key, name in (
            ("frames_per_s", "frames_per_second"),
            ("decisions_per_s", "decisions_per_second"),
            ("learner_steps_per_s", "learner_steps_per_second"),
            ("weight_version", "weight_version"),
            ("version_lag", "weight_version_lag"),
            ("replay_size", "replay_size"),
            ("coverage", "coverage"),
            ("covered_m2", "covered_area_m2"),
            ("data_wait_fraction", "data_wait_fraction"),
        ):
            v = row.get(key)
            if v is not None and not (isinstance(v, float) and math.isnan(v)):
                m.set(name, float(v))
        for key, v in row.items():
            if key.startswith("loss_") and v is not None and not math.isnan(v):
                m.set("loss", float(v), term=key[5:])
