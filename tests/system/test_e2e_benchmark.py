"""benchmarks.e2e and benchmarks.pose_probe: bad arguments name themselves; a real (tiny) e2e comparison is -m slow."""

from __future__ import annotations

import json

import pytest

from benchmarks import e2e


def test_an_unknown_baseline_revision_is_named():
    with pytest.raises(SystemExit):
        e2e.main(["--baseline", "no-such-rev-0000"])


def test_minutes_and_rounds_are_checked(capsys):
    with pytest.raises(SystemExit):
        e2e.main(["--baseline", "HEAD", "--minutes", "0"])
    assert "--minutes must be > 0" in capsys.readouterr().err


@pytest.mark.slow
def test_head_against_itself_on_the_smoke_config(tmp_path, capsys):
    """Both sides really train (smoke config, 0.3 minutes each): frames, learner steps and a finite ratio."""
    assert e2e.main(["--baseline", "HEAD", "--config", "configs/smoke.yaml", "--minutes", "0.3", "--rounds", "1",
                     "--out", str(tmp_path), "run.max_learner_steps=0"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for side in ("baseline", "this"):
        assert out["runs"][side][0]["frames"] > 0 and out["runs"][side][0]["learner_steps"] > 0
    assert 0.2 < out["ratio_this_over_baseline"] < 5


def test_the_second_half_rate_is_taken_from_the_run_log_s_midpoint_to_its_end():
    rows = [{"time_s": str(t), "frames": str(f), "learner_step": str(s)}
            for t, f, s in [(10, 5000, 0), (20, 9000, 10), (30, 11000, 20), (40, 13000, 30), (50, 15000, 40)]]
    half = e2e.second_half(rows)  # from t = 30 (nearest to 25) to 50: the start-up burst is left out
    assert half["frames_per_s_second_half"] == pytest.approx(200.0)
    assert half["learner_steps_per_s_second_half"] == pytest.approx(1.0)
    assert e2e.second_half(rows[:2])["frames_per_s_second_half"] is None


def test_pose_probe_names_a_run_without_checkpoints(tmp_path):
    from benchmarks import pose_probe

    with pytest.raises(SystemExit, match="no checkpoints"):
        pose_probe.main([str(tmp_path)])


def test_learner_step_benchmark_times_the_base_and_a_variant_with_its_ratio(capsys):
    from benchmarks import learner_step

    learner_step.main(["--config", "configs/smoke.yaml", "--rounds", "1", "--reps", "1", "--clock", "cpu",
                       "--variant", "model.decoder_channels=4"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    base, narrow = out["variants"]["base"], out["variants"]["model.decoder_channels=4"]
    assert base["learner_step_ms"] > 0 and base["recurrent_ms"] > 0 and "ratio_over_base" not in base
    assert narrow["parameters"] < base["parameters"]
    assert narrow["ratio_over_base"]["learner_step_ms"] > 0
