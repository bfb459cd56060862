"""The benchmark's JSON contract (short run, numpy side only)."""

from __future__ import annotations

import json

from benchmarks.search import SETTINGS, main


def test_quick_benchmark_prints_the_four_settings(capsys, monkeypatch):
    monkeypatch.setattr("benchmarks.search.SETTINGS", [(p, 8, a, s // 5) for p, _, a, s in SETTINGS])
    assert main(["--quick", "--no-mctx"]) == 0
    result = json.loads(capsys.readouterr().out)
    for policy, _, a, s in SETTINGS:
        assert result[f"{policy}_B8_A{a}_S{s // 5}_sims_per_s"] > 0
    assert result["mctx"] == "not measured"


def test_profile_reports_top_functions(capsys):
    assert main(["profile", "--policy", "gumbel", "--batch", "4", "--sims", "8", "--calls", "2", "--top", "3"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["setting"] == "gumbel_B4_A64_S8" and len(result["top"]) == 3
