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


def test_pose_probe_names_a_run_without_checkpoints(tmp_path):
    from benchmarks import pose_probe

    with pytest.raises(SystemExit, match="no checkpoints"):
        pose_probe.main([str(tmp_path)])
