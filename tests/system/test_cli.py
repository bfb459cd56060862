"""`slamuzero train/eval/plot` end to end, in process (no Ray), on the smoke config."""

import json

import pytest

from deploy.cli import main

from .conftest import REPO


def test_bad_override_rejected_before_anything_starts(tmp_path, capsys):
    rc = main(
        [
            "train",
            "--config",
            str(REPO / "configs" / "smoke.yaml"),
            "--run-dir",
            str(tmp_path / "r"),
            "actors.num_wrokers=2",
        ]
    )
    assert rc == 2 and "actors.num_wrokers" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    rc = main(["train", "--config", str(REPO / "configs" / "smoke.yaml"), "replay.num_shards=-1"])
    assert rc == 2 and "replay.num_shards" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path / "nope")]) == 2


def test_train_plot_eval_in_process(tmp_path, capsys, smoke_overrides):
    run_dir = tmp_path / "run"
    rc = main(
        [
            "train",
            "--config",
            str(REPO / "configs" / "smoke.yaml"),
            "--in-process",
            "--run-dir",
            str(run_dir),
            *smoke_overrides,
            "run.max_learner_steps=5",
            "actors.num_workers=1",
            "run.eval_every_steps=5",
            "run.eval_episodes=1",
            "run.eval_steps=30",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0, out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["learner_step"] == 5 and summary["checkpoint"].endswith("ckpt-000000005.pt")
    assert "run dir:" in out and "frames" in out and (run_dir / "config.yaml").exists()

    assert main(["plot", str(run_dir)]) == 0
    for name in ("curves.png", "losses.png", "slam.png", "evaluation.png"):  # slam: episodes vs dead reckoning
        assert (run_dir / "plots" / name).stat().st_size > 1000

    rc = main(
        [
            "eval",
            "--checkpoint",
            str(run_dir),
            "--plans",
            "procedural:test",
            "--episodes",
            "1",
            "--steps",
            "60",
            "--json",
            str(tmp_path / "eval.json"),
            "search.num_simulations=2",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0 and "learned" in out and "coverage" in out
    assert "; overrides: search.num_simulations=2" in out  # the header names the search it was measured with
    result = json.loads((tmp_path / "eval.json").read_text())
    cov = result["tables"]["learned"]["final_coverage"]["mean"]
    assert 0.0 < cov <= 1.0 and result["learner_step"] == 5
    assert (tmp_path / "eval.png").stat().st_size > 1000


def test_eval_rejects_a_damaged_checkpoint(tmp_path, capsys):
    from learner.checkpoint import save_checkpoint

    path = save_checkpoint(tmp_path, {"trainer": {}, "learner_step": 0, "version": 0, "config": {}}, 0)
    path.write_bytes(path.read_bytes()[:50])
    assert main(["eval", "--checkpoint", str(path), "--plans", "procedural:test"]) == 2
    assert "truncated checkpoint" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["plot", "/nonexistent/run"]])
def test_plot_missing_run_dir(argv, capsys):
    assert main(argv) == 2 and "no run log" in capsys.readouterr().err


def test_ctrl_c_stops_with_a_final_checkpoint(tmp_path, smoke_overrides):
    """SIGINT to the process group (what Ctrl-C does) -> exit 130 and a checkpoint at the last step."""
    import os
    import signal
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "deploy", "train", "--config", str(REPO / "configs" / "smoke.yaml"),
           "--in-process", "--run-dir", str(run_dir), *smoke_overrides, "run.max_learner_steps=0",
           "run.learner.checkpoint_every=100000", "actors.num_workers=1"]
    # A shell's background job (`pytest ... &`) inherits SIGINT ignored, and a Python started with SIGINT
    # ignored installs no KeyboardInterrupt handler: give the child the default disposition, as a terminal would.
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
                         start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        for line in p.stdout:
            if " learner " in line and " learner 0 " not in line:  # it has trained
                break
        os.killpg(p.pid, signal.SIGINT)
        rest = p.stdout.read()
        assert p.wait(timeout=60) == 130, rest
    finally:
        if p.poll() is None:
            p.kill()
    summary = json.loads(rest.strip().splitlines()[-1])
    assert summary["interrupted"] and summary["learner_step"] > 0
    assert summary["checkpoint"].endswith(f"ckpt-{summary['learner_step']:09d}.pt")


def test_report_rows_become_metrics():
    from deploy.commands.train import _DriverMetrics
    from deploy.metrics import Metrics

    m = Metrics("driver", "driver", use_ray=False)
    dm = _DriverMetrics(m)
    row = {"frames": 100, "episodes": 2, "segments": 3, "learner_step": 5, "frames_per_s": 50.0,
           "coverage": 0.4, "version_lag": 1.5, "replay_size": 7, "loss_total": 1.25, "loss_map": 0.5,
           "weight_version": 1, "covered_m2": float("nan")}
    dm.record(row)
    dm.record({**row, "frames": 250, "learner_step": 9})
    snap = m.snapshot()
    assert snap["frames"] == 250 and snap["learner_steps"] == 9  # counters get the deltas
    assert snap["coverage"] == 0.4 and snap["weight_version_lag"] == 1.5 and snap["replay_size"] == 7
    assert snap["loss{term=map}"] == 0.5 and snap["loss{term=total}"] == 1.25
    assert "covered_area_m2" not in snap  # NaN (no episode ended) is not exported
