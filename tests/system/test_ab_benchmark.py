"""benchmarks.ab: a variant's runs paired seed by seed with the base runs of another ablation output."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import ab


def _output(path, runs: dict[int, dict[str, list[float]]], overrides=(), baselines=None):
    ev = {f"slamuzero_s{s}": {"per_episode": v} for s, v in runs.items()}
    ev.update(baselines or {})
    path.write_text(json.dumps({"overrides": list(overrides), "frames_per_run": 100,
                                "runs": {"slamuzero": [{"seed": s} for s in runs]},
                                "eval": {"procedural:val": ev}}))
    return path


def test_pairs_each_seed_on_its_episodes_and_the_houses_over_seeds(tmp_path, capsys):
    rng = np.random.default_rng(0)
    base = {s: {"coverage": list(rng.random(8)), "auc": list(rng.random(8))} for s in range(3)}
    better = {s: {m: [x + 0.1 + 0.01 * i for i, x in enumerate(v)] for m, v in d.items()} for s, d in base.items()}
    frontier = {"frontier": {"per_episode": {"coverage": [0.5] * 8, "auc": [0.4] * 8}}}
    b = _output(tmp_path / "base.json", base, baselines=frontier)
    v = _output(tmp_path / "var.json", better, overrides=["model.decoder_channels=16"])
    assert ab.main(["--base", str(b), "--variant", str(v)]) == 0
    out = json.loads(capsys.readouterr().out)
    row = out["plan_sets"]["procedural:val"]["coverage"]
    assert [c["mean_diff"] for c in row["per_seed"]] == pytest.approx([0.135] * 3)
    assert row["seeds_better_t_ge_2"] == 3 and row["seeds_worse_t_le_minus_2"] == 0
    assert row["per_house"]["mean_diff"] == pytest.approx(0.135) and row["per_house"]["wins"] == 8
    assert row["variant"]["mean"] - row["base"]["mean"] == pytest.approx(0.135)
    assert "per_house_vs_frontier" in row and out["variant_overrides"] == ["model.decoder_channels=16"]


def test_mismatched_seeds_or_episodes_are_named(tmp_path):
    b = _output(tmp_path / "base.json", {0: {"coverage": [0.1, 0.2], "auc": [0.1, 0.2]}})
    v = _output(tmp_path / "var.json", {1: {"coverage": [0.1, 0.2], "auc": [0.1, 0.2]}})
    with pytest.raises(SystemExit, match="seeds"):
        ab.main(["--base", str(b), "--variant", str(v)])
    v = _output(tmp_path / "var.json", {0: {"coverage": [0.1], "auc": [0.1]}})
    with pytest.raises(SystemExit, match="fewer than 2 episodes in common"):
        ab.main(["--base", str(b), "--variant", str(v)])
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(SystemExit, match="not a benchmarks.ablation output"):
        ab.main(["--base", str(tmp_path / "bad.json"), "--variant", str(v)])


def test_base_evaluations_split_over_outputs_are_merged_per_plan_set(tmp_path, capsys):
    runs = {0: {"coverage": [0.5, 0.6, 0.7], "auc": [0.3, 0.4, 0.5]}}
    b1 = _output(tmp_path / "b1.json", runs)
    real = json.loads(b1.read_text())
    real["eval"] = {"floorplans": real["eval"]["procedural:val"]}
    (tmp_path / "b2.json").write_text(json.dumps(real))
    v = _output(tmp_path / "v.json", runs)
    vd = json.loads(v.read_text())
    vd["eval"]["floorplans"] = vd["eval"]["procedural:val"]
    v.write_text(json.dumps(vd))
    assert ab.main(["--base", str(b1), "--base", str(tmp_path / "b2.json"), "--variant", str(v)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["plan_sets"]) == {"procedural:val", "floorplans"}
    assert out["plan_sets"]["floorplans"]["auc"]["per_seed"][0]["mean_diff"] == 0
    # the same run evaluated twice on one plan set: the larger evaluation is used, whichever file comes first
    small = _output(tmp_path / "small.json", {0: {"coverage": [0.5], "auc": [0.3]}})
    for order in ([b1, small], [small, b1]):
        assert ab.main([*sum((["--base", str(p)] for p in order), []), "--variant", str(v)]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["plan_sets"]["procedural:val"]["coverage"]["per_seed"][0]["n"] == 3


def test_a_shorter_evaluation_is_paired_on_the_longer_one_s_first_episodes(tmp_path, capsys):
    b = _output(tmp_path / "b.json", {0: {"coverage": [0.5, 0.6, 0.7, 0.1], "auc": [0.3, 0.4, 0.5, 0.1]}})
    v = _output(tmp_path / "v.json", {0: {"coverage": [0.6, 0.7, 0.8], "auc": [0.3, 0.4, 0.5]}})
    assert ab.main(["--base", str(b), "--variant", str(v)]) == 0
    row = json.loads(capsys.readouterr().out)["plan_sets"]["procedural:val"]["coverage"]
    assert row["episodes"] == 3 and row["per_seed"][0]["mean_diff"] == pytest.approx(0.1)


def test_pooling_pairs_averages_every_seeds_difference_per_house(tmp_path, capsys):
    from benchmarks import ab_pool

    rng = np.random.default_rng(1)
    paths = []
    shifts = (0.1, 0.3)  # the second training's variant gains more: the pool averages the six seeds per house
    for k, shift in enumerate(shifts):
        base = {s: {"coverage": list(rng.random(6)), "auc": list(rng.random(6))} for s in range(3)}
        var = {s: {m: [x + shift + 0.01 * i for i, x in enumerate(v)] for m, v in d.items()} for s, d in base.items()}
        paths += [str(_output(tmp_path / f"b{k}.json", base)), str(_output(tmp_path / f"v{k}.json", var))]
    assert ab_pool.main(["--pair", paths[0], paths[1], "--pair", paths[2], paths[3]]) == 0
    row = json.loads(capsys.readouterr().out)["plan_sets"]["procedural:val"]["coverage"]
    assert row["seeds"] == 6 and row["pooled"]["n"] == 6 and row["pooled"]["wins"] == 6
    assert row["pooled"]["mean_diff"] == pytest.approx(0.2 + 0.025)  # mean shift + mean of 0.01 * i
    assert [p["per_house"]["mean_diff"] for p in row["pairs"]] == pytest.approx([0.125, 0.325])
    other = _output(tmp_path / "other.json", {5: {"coverage": [0.1, 0.2], "auc": [0.1, 0.2]}})
    with pytest.raises(SystemExit, match="seeds"):
        ab_pool.main(["--pair", paths[0], str(other)])
