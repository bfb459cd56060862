"""The world benchmarks run and report every key the issue names (slow: about 10 s of CPU each); the plan source."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest


@pytest.mark.slow
def test_world_benchmark_quick(capsys):
    from benchmarks.world import main

    out = main(["--quick"])
    keys = ("pseudoslam_equiv_steps_per_s", "step_time_ratio_40m_over_10m", "rgb64_steps_per_s",
            "rgb128_steps_per_s", "rgb256_steps_per_s", "reset_ms_20m",
            "baseline_pseudoslam_style_steps_per_s", "pseudoslam_equiv_odometry_noise_steps_per_s",
            "goal_decisions_per_s", "goal_map_grid_field_decisions_per_s", "goal_odometry_noise_decisions_per_s",
            "goal_supplied_map_decisions_per_s", "goal_union_recent_decisions_per_s", "goal_union_recent_cost_ratio")
    for key in keys:
        assert out[key] > 0, key
    assert 1.5 < out["pseudoslam_equiv_scans_per_step"] < 3.5
    assert out["reset_ms_20m"] < 20
    assert isinstance(out["pseudoslam_plans_fallback"], bool) and out["pseudoslam_plans_source"]
    assert 0 < out["goal_plan_fraction"] < 1
    assert out["world_kernels"].startswith("numba ")  # numba is a dependency: the compiled sensing path
    assert capsys.readouterr().out.strip().startswith("{")


@pytest.mark.slow
def test_world_kernels_benchmark_quick(capsys):
    from benchmarks.world_kernels import main

    out = main(["--quick"])
    for key in ("pseudoslam_odometry_noise", "pseudoslam_exact", "default_odometry_noise"):
        assert out[f"{key}_numpy_steps_per_s"] > 0 and out[f"{key}_numba_steps_per_s"] > 0, key
        assert out[f"{key}_speedup"] > 0, key
    assert out["first_call_cpu_s_cold"] > 0 and isinstance(out["first_call_cpu_s_warm"], float)
    assert capsys.readouterr().out.strip().startswith("{")


def test_plans_must_exist_and_the_fallback_is_reported(monkeypatch, tmp_path, capsys):
    import benchmarks.world as bw

    ap = argparse.ArgumentParser()
    with pytest.raises(SystemExit):
        bw.plan_source(str(tmp_path / "missing"), ap)
    err = capsys.readouterr().err
    assert "--plans" in err and "missing does not exist" in err
    assert bw.plan_source(str(tmp_path), ap) == (str(tmp_path), False)
    assert bw.plan_source("procedural:val", ap) == ("procedural:val", False)
    monkeypatch.setattr(bw, "HOUSEEXPO", tmp_path / "absent")
    assert bw.plan_source(None, ap) == ("procedural:test", True)
    monkeypatch.setattr(bw, "HOUSEEXPO", Path(tmp_path))
    assert bw.plan_source(None, ap) == (str(tmp_path.resolve()), False)
