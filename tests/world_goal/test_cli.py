"""``slamuzero baseline``: table, JSON, PNG, video, and clear errors for bad arguments."""

from __future__ import annotations

import json

import pytest

from deploy.cli import main

SMALL = ["--set", "world.map.size=240"]


def test_baseline_writes_json_png_and_video(tmp_path, capsys):
    out = tmp_path / "res" / "frontier.json"
    video = tmp_path / "ep.gif"
    rc = main(["baseline", "frontier", "--plans", "procedural:val", "--episodes", "2", "--steps", "60",
               "--json", str(out), "--video", str(video), "--seed", "3", *SMALL])
    assert rc == 0
    text = capsys.readouterr().out
    assert "coverage" in text and "frontier" in text and "± " in text
    data = json.loads(out.read_text())
    assert data["agent"] == "frontier" and data["episodes"] == 2 and data["steps"] == 60
    assert [r["seed"] for r in data["results"]] == [3, 4]
    for r in data["results"]:
        assert r["curve_steps"] == [0, 25, 50, 60] and len(r["coverage"]) == 4 and r["steps"] == 60
        assert 0 < r["coverage"][0] <= r["coverage"][-1] <= 1
        assert r["coverage"][-1] == pytest.approx(r["final_coverage"], abs=1e-6)
    assert data["table"]["final_coverage"]["mean"] == pytest.approx(
        sum(r["final_coverage"] for r in data["results"]) / 2)
    assert data["config"]["world"]["map"]["size"] == 240
    assert out.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"
    assert video.stat().st_size > 1000


def test_random_baseline_with_explicit_png(tmp_path):
    png = tmp_path / "r.png"
    assert main(["baseline", "random", "--plans", "procedural:7", "--episodes", "1", "--steps", "30",
                 "--png", str(png), *SMALL]) == 0
    assert png.stat().st_size > 0


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--plans", "/no/such/folder"], "--plans: /no/such/folder: no such file or folder"),
        (["--plans", "procedural:nope"], "--plans: procedural:nope"),
        (["--plans", "procedural:val", "--set", "goal.grdi=3"], "unknown config key 'goal.grdi'"),
        (["--plans", "procedural:val", "--set", "goal.grid=0"], "goal.grid"),
    ],
)
def test_bad_arguments_name_the_argument(args, needle, capsys):
    assert main(["baseline", "frontier", "--steps", "5", *args]) == 2
    assert needle in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--episodes", "0"], "argument --episodes: must be a positive integer, got 0"),
        (["--steps", "x"], "argument --steps: expected a positive integer, got 'x'"),
        (["--video", "a.webm"], "argument --video: 'a.webm': use a .gif, .mp4 or .avi file name"),
    ],
)
def test_bad_flags_are_rejected_by_the_parser(args, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["baseline", "random", "--plans", "procedural:val", *args])
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


def test_bad_image_plans_folder(tmp_path, capsys):
    (tmp_path / "broken.png").write_bytes(b"not a png")
    assert main(["baseline", "random", "--plans", str(tmp_path), "--steps", "5"]) == 2
    err = capsys.readouterr().err
    assert "--plans:" in err and "broken.png" in err


def test_every_goal_baseline_runs_its_own_agent(tmp_path, monkeypatch):
    # the CLI once ran random goals for any name but frontier
    from deploy.commands.eval import _run_baseline
    from shared.world import baselines

    acted = []
    original = baselines.GainGreedyAgent.act
    monkeypatch.setattr(baselines.GainGreedyAgent, "act", lambda self, obs, env: acted.append(1) or original(
        self, obs, env))
    assert main(["baseline", "gain-greedy", "--plans", "procedural:7", "--episodes", "1", "--steps", "30",
                 "--json", str(tmp_path / "g.json"), *SMALL]) == 0
    assert acted and json.loads((tmp_path / "g.json").read_text())["agent"] == "gain-greedy"
    acted.clear()
    from argparse import Namespace

    from deploy.commands.baseline import BaselineConfig
    from shared.world.sources import open_plans

    cfg = BaselineConfig()
    _run_baseline("gain-greedy", open_plans("procedural:7"), Namespace(seed=0, episodes=1, steps=20),
                  cfg.world, cfg.goal)
    assert acted
