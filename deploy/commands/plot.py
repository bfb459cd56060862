"""``slamuzero plot RUN_DIR``: learning curves and a sheet of predicted vs true maps.

::

    slamuzero plot runs/local            # writes runs/local/plots/{curves,losses,slam,evaluation,maps}.png

Reads the run log (``log.csv``, one row per report interval), the held-out evaluations made during training
(``eval.csv``, with ``run.eval_every_steps``) and the map samples (``maps/*.npz``) that ``slamuzero train``
writes.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np


def add_parser(sub) -> None:
    p = sub.add_parser(
        "plot",
        help="Learning-curve PNGs and predicted-vs-true maps of a run directory.",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run_dir", type=Path, help="The run directory (holds log.csv and maps/).")
    p.add_argument("--out", type=Path, help="Output folder (default RUN_DIR/plots).")
    p.set_defaults(func=run)


def read_log(path: Path) -> dict[str, np.ndarray]:
    """Columns of the run log as float arrays (empty cells are NaN)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: the run log has no rows yet")
    cols: dict[str, np.ndarray] = {}
    for key in rows[0]:
        vals = []
        for r in rows:
            try:
                vals.append(float(r.get(key) or "nan"))
            except ValueError:
                vals.append(math.nan)
        cols[key] = np.asarray(vals)
    return cols


def _figure(rows: int, cols: int, size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=100)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def plot_curves(cols: dict[str, np.ndarray], out: Path) -> list[Path]:
    x = cols.get("frames", np.arange(len(next(iter(cols.values())))))
    panels = [
        ("coverage", "episode coverage"),
        ("episode_return", "episode return"),
        ("frames_per_s", "frames / s"),
        ("learner_steps_per_s", "learner steps / s"),
        ("version_lag", "weight-version lag"),
        ("replay_size", "replay size (segments)"),
        ("data_wait_fraction", "learner data-wait fraction"),
        ("eval_coverage", "held-out coverage (evaluator)"),
    ]
    fig, axes = _figure(2, 4, (16, 6))
    for ax, (key, title) in zip(axes.flat, panels):
        y = cols.get(key)
        if y is not None and np.isfinite(y).any():
            ok = np.isfinite(y)
            ax.plot(x[ok], y[ok], marker=".", lw=1)
        ax.set_title(title)
        ax.set_xlabel("frames")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    paths = [out / "curves.png"]
    fig.savefig(paths[0])
    losses = sorted(k for k in cols if k.startswith("loss_"))
    if losses:
        fig, axes = _figure(1, 1, (7, 4.5))
        ax = axes[0, 0]
        steps = cols.get("learner_step", x)
        for k in losses:
            ok = np.isfinite(cols[k])
            if ok.any():
                ax.plot(steps[ok], cols[k][ok], label=k[5:])
        ax.set_yscale("log")
        ax.set_xlabel("learner step")
        ax.set_title("losses")
        ax.legend(fontsize=8, ncol=2)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(out / "losses.png")
        fig.savefig(paths[-1])
    return paths


SLAM_FIGURES = (("iou_explored", "explored IoU"), ("iou_obstacle", "obstacle IoU"),
                ("pose_err_m", "pose error (m)"), ("pose_err_deg", "pose error (deg)"))


def plot_slam(cols: dict[str, np.ndarray], out: Path) -> Path | None:
    """Training-time SLAM figures by frames: the episodes' network map/belief (``episode_slam_*``) next to dead
    reckoning (``episode_dr_*``), and the learner's belief against the odometry (``slam_pose_err_m``,
    ``slam_odometry_err_m``). None when the run has none (PPO, or no finished episode yet)."""
    x = cols.get("frames", np.arange(len(next(iter(cols.values())))))
    series = {key: [(f"episode_{src}_{key}", label) for src, label in (("slam", "network"), ("dr", "dead reckoning"))]
              for key, _ in SLAM_FIGURES}
    series["pose_err_m"] += [("slam_pose_err_m", "network (learner batches)"),
                             ("slam_odometry_err_m", "odometry (learner batches)")]
    if not any(np.isfinite(cols[c]).any() for lines in series.values() for c, _ in lines if c in cols):
        return None
    fig, axes = _figure(1, len(SLAM_FIGURES), (4 * len(SLAM_FIGURES), 3.6))
    for ax, (key, title) in zip(axes.flat, SLAM_FIGURES):
        for col, label in series[key]:
            y = cols.get(col)
            if y is not None and np.isfinite(y).any():
                ok = np.isfinite(y)
                ax.plot(x[ok], y[ok], marker=".", lw=1, label=label)
        ax.set_title(title)
        ax.set_xlabel("frames")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "slam.png"
    fig.savefig(path)
    return path


def plot_evaluations(cols: dict[str, np.ndarray], out: Path) -> Path:
    """Held-out evaluations during training (eval.csv): coverage, AUC and every SLAM figure, by frames."""
    x = cols.get("frames", np.arange(len(next(iter(cols.values())))))
    keys = ["coverage", "auc"] + sorted(k for k in cols if "iou" in k or "pose_err" in k or "accuracy" in k)
    keys = [k for k in keys if k in cols and np.isfinite(cols[k]).any()]
    n = max(len(keys), 1)
    fig, axes = _figure(1, n, (4 * n, 3.5))
    for ax, key in zip(axes.flat, keys):
        ok = np.isfinite(cols[key])
        ax.plot(x[ok], cols[key][ok], marker="o", lw=1)
        ax.set_title(f"held-out {key}")
        ax.set_xlabel("frames")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "evaluation.png"
    fig.savefig(path)
    return path


def plot_maps(map_dir: Path, out: Path, limit: int = 6) -> Path | None:
    files = sorted(map_dir.glob("map-*.npz"))[-limit:]
    if not files:
        return None
    fig, axes = _figure(len(files), 4, (10, 2.5 * len(files)))
    titles = ("predicted obstacles", "true obstacles", "predicted explored", "true explored")
    for row, f in zip(axes, files):
        with np.load(f, allow_pickle=False) as z:
            pred, true, step = z["predicted"].astype(np.float32), z["true"], int(z["learner_step"])
        for ax, img, title in zip(row, (pred[0], true[0], pred[1], true[1]), titles):
            ax.imshow(img, vmin=0, vmax=1, cmap="gray_r")
            ax.set_title(f"{title} @ {step}", fontsize=8)
            ax.axis("off")
    fig.tight_layout()
    path = out / "maps.png"
    fig.savefig(path)
    return path


def run(args: argparse.Namespace) -> int:
    log_path = args.run_dir / "log.csv"
    if not log_path.exists():
        print(f"slamuzero plot: {log_path}: no run log (is {args.run_dir} a run directory?)", file=sys.stderr)
        return 2
    out = args.out or args.run_dir / "plots"
    out.mkdir(parents=True, exist_ok=True)
    try:
        cols = read_log(log_path)
        paths = [*plot_curves(cols, out), plot_slam(cols, out)]
    except ValueError as exc:
        print(f"slamuzero plot: {exc}", file=sys.stderr)
        return 2
    eval_path = args.run_dir / "eval.csv"
    if eval_path.exists() and eval_path.stat().st_size > 0:
        try:
            paths.append(plot_evaluations(read_log(eval_path), out))
        except ValueError:
            pass  # header only: no evaluation finished yet
    maps = plot_maps(args.run_dir / "maps", out)
    for p in [*paths, maps]:
        if p is not None:
            print(p)
    return 0
