"""The statistics behind every learning claim (benchmarks/stats.py) and the ablation benchmark's plumbing."""

import math

import numpy as np
import pytest

from benchmarks.stats import finite, paired, seed_summary


def test_paired_t_wins_and_losses_by_hand():
    p = paired([0.5, 0.7, 0.9, 0.2], [0.4, 0.7, 0.6, 0.3])  # differences 0.1, 0, 0.3, -0.1
    d = np.array([0.1, 0.0, 0.3, -0.1])
    assert p["n"] == 4 and p["wins"] == 2 and p["losses"] == 1
    assert p["mean_diff"] == pytest.approx(0.075)
    assert p["paired_t"] == pytest.approx(d.mean() / (d.std(ddof=1) / 2))
    with pytest.raises(ValueError, match="same episodes"):
        paired([1.0], [1.0, 2.0])
    assert math.isnan(paired([1.0], [0.0])["paired_t"])  # one episode: no spread, no t


def test_seed_summary_and_json_safety():
    s = seed_summary([0.8, 0.9, 0.7])
    assert s == pytest.approx({"seeds": 3, "mean": 0.8, "std": 0.1, "min": 0.7, "max": 0.9})
    assert finite({"a": [float("nan"), 1.0], "b": float("inf")}) == {"a": [None, 1.0], "b": None}


@pytest.mark.slow
def test_ablation_quick_runs_both_kinds_and_pairs_them(capsys):
    import json

    from benchmarks.ablation import main

    assert main(["--quick", "--in-process", "--config", "configs/smoke.yaml"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    agents = set(out["eval"]["procedural:val"])
    assert {"slamuzero_s0", "muzero_s0", "frontier", "random"} <= agents
    assert "slamuzero_s0 vs muzero_s0" in out["paired"]["procedural:val"]
    assert out["eval"]["procedural:val"]["muzero_s0"]["planning_map"].startswith("agent")


def test_slam_figures_are_paired_with_dead_reckoning_s_on_the_same_episodes():
    from benchmarks.learn import slam_vs_dead_reckoning

    out = slam_vs_dead_reckoning({"slam_pose_err_m": [0.3, 0.4, 0.5], "dr_pose_err_m": [1.0, 1.5, 2.0],
                                  "slam_iou_explored": [0.9, 0.8], "dr_iou_explored": [0.7, 0.7, 0.8],
                                  "slam_pose_err_deg": [1.0, 2.0, 3.0]})
    assert set(out) == {"pose_err_m"}  # unequal lengths and figures without a dead-reckoning twin are left out
    assert out["pose_err_m"]["mean_diff"] == pytest.approx(-1.1) and out["pose_err_m"]["losses"] == 3
