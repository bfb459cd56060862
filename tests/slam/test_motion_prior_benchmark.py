"""benchmarks.motion_prior end to end on short episodes: the prior fitted on training houses corrects held-out
odometry, and the JSON says which noise and policy it measured."""

import json

from benchmarks import motion_prior


def test_the_benchmark_fits_on_train_houses_and_scores_held_out_ones(capsys):
    assert motion_prior.main(["--train-episodes", "3", "--val-episodes", "2", "--steps", "250"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["noise"] == {"actuation": True, "odometry": True} and out["T"] == 250
    val = out["val"]
    assert val["episodes"] == 2 and val["frames"] > 100
    assert val["frame_nmse"]["x"] < 0.9 and val["frame_nmse"]["y"] < 0.95  # position: the commands help
    assert set(val["end_pose_m"]) == {"prior", "dead_reckoning", "paired_gain"}
