"""benchmarks/probe_goals.py: per-goal tables from a value probe's rows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.probe_goals import bins_table, blend_table, main, mix_table


def _rows(n_roots: int = 6, n: int = 8) -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(n_roots):
        gain = np.arange(n, dtype=float) / 100  # goal i gains i / 100: goal n-1 is always the best
        prior = rng.dirichlet(np.ones(n))
        valid = np.ones(n, int)
        valid[0] = 0  # never scored
        rows.append({"per_goal": {
            "valid": valid.tolist(), "gain": gain.tolist(), "prior": prior.tolist(),
            "estimate": gain.tolist(),  # a perfect ranking
            "reward": (-gain).tolist(),  # the reverse
            "planner": ["reached"] * 2 + ["max_steps"] * (n - 2),
            "dist_m": np.linspace(1, 15, n).tolist(), "known_frac": np.linspace(1, 0, n).tolist(),
            "true_inside_frac": np.ones(n).tolist(), "true_unexplored_frac": np.linspace(0, 0.5, n).tolist(),
        }})
    return rows


def test_bins_give_each_groups_mean_ranks_over_valid_goals():
    table = bins_table(_rows())
    reached = table["planner"]["reached"]  # goal 1 only (goal 0 is invalid): the worst valid goal
    assert reached["n"] == 6 and reached["truth"] == 0.0 and reached["estimate"] == 0.0 and reached["reward"] == 1.0
    assert reached["gain"] == pytest.approx(0.01)
    assert sum(g["n"] for g in table["dist_m"].values()) == 6 * 7
    assert "q" not in reached  # only the rankings the rows hold


def test_mixing_the_prior_with_a_perfect_ranking_picks_the_best_goal_and_the_reverse_the_worst():
    rows = _rows()
    mix = mix_table(rows, [1000.0])
    best = 0.07 - np.mean(np.arange(1, 8)) / 100
    assert mix["prior+1000*z(estimate)"]["top1"] == pytest.approx(best)
    assert mix["prior+1000*z(estimate)"]["vs_prior"] == pytest.approx(best - mix["prior"]["top1"])
    assert mix["prior+1000*z(estimate)"]["losses"] == 0
    assert mix["prior+1000*z(reward)"]["top1"] == pytest.approx(0.01 - np.mean(np.arange(1, 8)) / 100)


def test_blend_ranks_like_its_parts_and_a_weighted_sum_of_them():
    rows = _rows()
    for r in rows:  # discount * v(s'): the truth's ranking reversed on the two best goals
        r["per_goal"]["next_value"] = [0, 1, 2, 3, 4, 5, 7, 6]
    table = blend_table(rows, [0.5, 2.0, 1000.0])
    assert table["z(estimate)+0*z(next_value)"] == {"rho": pytest.approx(1.0), "roots": 6}  # the estimate alone
    assert table["z(reward)+0*z(next_value)"]["rho"] == pytest.approx(-1.0)
    # beta large: v's ranking, where 2 of 7 valid goals swap (rho = 1 - 6 * 2 / (7 * 48))
    assert table["z(estimate)+1000*z(next_value)"]["rho"] == pytest.approx(1 - 12 / 336)
    assert table["z(estimate)+0.5*z(next_value)"]["rho"] == pytest.approx(1.0)  # the estimate outweighs v's swap
    assert table["z(estimate)+2*z(next_value)"]["rho"] == pytest.approx(1 - 12 / 336)  # v outweighs the estimate
    prior = table["z(estimate)+2*z(prior)"]["rho"]
    assert -1.0 < prior < 1.0 and table["z(estimate)+2*z(prior)"]["roots"] == 6
    rows[0]["per_goal"]["estimate"] = [0.0] * 8  # a constant score ranks nothing: rho 0 on that root, not left out
    assert blend_table(rows, [])["z(estimate)+0*z(next_value)"] == {"rho": pytest.approx(5 / 6), "roots": 6}


def test_cli_prints_both_tables_and_rejects_rows_without_goals(tmp_path, capsys):
    path = tmp_path / "rows.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in _rows()))
    assert main([str(path), "--betas", "1,10"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["roots"] == 6 and "prior+10*z(estimate)" in out["mix"] and "planner" in out["bins"]
    assert "z(estimate)+1*z(prior)" in out["blend"]
    plain = tmp_path / "plain.jsonl"
    plain.write_text(json.dumps({"rho_q": 0.1}) + "\n")
    with pytest.raises(SystemExit, match="--per-goal"):
        main([str(plain)])
    with pytest.raises(SystemExit):
        main([str(path), "--betas", "one"])
    with pytest.raises(SystemExit):
        main([str(path), "--blend-betas", "1,x"])
