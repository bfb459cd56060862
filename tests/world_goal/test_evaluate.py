"""Episode metrics, tables and plots; the baselines on a fake two-room world."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shared.world.baselines import FrontierAgent, RandomGoalAgent, make_baseline
from shared.world.evaluate import (
    EpisodeResult,
    coverage_table,
    curve_metrics,
    format_table,
    plot_coverage,
    run_episodes,
)
from shared.world.goal import GoalConfig, GoalEnv

from .fakes import FakeWorld


def test_curve_metrics_numbers():
    # Coverage rises linearly from 0 to 1 over 100 steps, then stays.
    per_step = np.minimum(np.arange(201) / 100.0, 1.0)
    m = curve_metrics(per_step, per_step * 20.0, horizon=200)
    assert m["curve_steps"] == list(range(0, 201, 25))
    assert m["coverage"][:5] == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert m["final_coverage"] == 1.0 and m["final_m2"] == 20.0
    assert m["steps_to_90"] == 90
    assert m["auc"] == pytest.approx((0.5 * 100 + 100) / 200)
    # An episode that stopped early keeps its last value; one that never reaches 90 % has None.
    m = curve_metrics(np.array([0.1, 0.2, 0.3]), np.zeros(3), horizon=50)
    assert m["coverage"] == [0.1, 0.3, 0.3] and m["steps_to_90"] is None


def _result(final: float, s90: int | None) -> EpisodeResult:
    return EpisodeResult(agent="a", plan="p", seed=0, steps=50, decisions=3, curve_steps=[0, 25, 50],
                         coverage=[0.0, final / 2, final], covered_m2=[0, 1, 2], final_coverage=final,
                         final_m2=2.0 * final, auc=final / 2, steps_to_90=s90, planner={"reached": 2})


def test_coverage_table_and_plot(tmp_path):
    t = coverage_table([_result(0.8, None), _result(1.0, 40)])
    assert t["final_coverage"]["mean"] == pytest.approx(0.9) and t["final_coverage"]["std"] == pytest.approx(0.1)
    assert t["steps_to_90"] == {"mean": 40.0, "std": 0.0, "reached": 1}
    assert t["planner"] == {"reached": 4}
    text = format_table({"frontier": t})
    assert "frontier" in text and "0.900 ± 0.100" in text and "(1/2)" in text
    json.dumps(coverage_table([_result(0.5, None)]), allow_nan=False)  # no NaN when nothing reached 90 %
    out = plot_coverage({"a": [_result(0.8, None)], "b": [_result(0.4, None)]}, tmp_path / "c.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def two_rooms() -> np.ndarray:
    free = np.zeros((80, 80), bool)
    free[4:40, 4:76] = True
    free[44:76, 4:76] = True
    free[40:44, 60:70] = True  # the door
    return free


def test_frontier_beats_random_on_a_fake_house():
    def make_env():
        return GoalEnv(FakeWorld(two_rooms(), start_rc=(20, 10), range_m=1.0, max_steps=250), GoalConfig(grid=4))

    finals = {}
    for name, agent in (("frontier", FrontierAgent), ("random", RandomGoalAgent)):
        res = run_episodes(lambda a=agent: a(seed=1), None, episodes=2, steps=250, seed=3, name=name,
                           make_env=make_env)
        assert [r.steps for r in res] == [250, 250]
        finals[name] = np.mean([r.final_coverage for r in res])
    assert finals["frontier"] >= 0.9
    assert finals["frontier"] > finals["random"]


def test_make_baseline():
    assert isinstance(make_baseline("frontier"), FrontierAgent)
    with pytest.raises(ValueError, match="unknown baseline 'greedy'"):
        make_baseline("greedy")
