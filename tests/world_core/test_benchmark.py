"""The world benchmark runs and reports every key the issue names (slow: about 10 s of CPU)."""

from __future__ import annotations

import pytest


@pytest.mark.slow
def test_world_benchmark_quick(capsys):
    from benchmarks.world import main

    out = main(["--quick"])
    keys = ("pseudoslam_equiv_steps_per_s", "step_time_ratio_40m_over_10m", "rgb64_steps_per_s",
            "rgb128_steps_per_s", "rgb256_steps_per_s", "reset_ms_20m",
            "baseline_pseudoslam_style_steps_per_s")
    for key in keys:
        assert out[key] > 0, key
    assert 1.5 < out["pseudoslam_equiv_scans_per_step"] < 3.5
    assert out["reset_ms_20m"] < 20
    assert capsys.readouterr().out.strip().startswith("{")
