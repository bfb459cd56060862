"""An in-process (no Ray) run of the smoke config with the real world, networks, search and replay."""

import csv
import json

import numpy as np
import pytest

from deploy.builder import LocalSystem
from deploy.config import load_train_config
from deploy.driver import run_training
from learner.checkpoint import list_checkpoints, load_checkpoint

from .conftest import REPO


def test_inprocess_smoke_run_and_resume(smoke_overrides, tmp_path, capsys):
    cfg = load_train_config(
        REPO / "configs" / "smoke.yaml",
        [*smoke_overrides, "run.max_learner_steps=10", "actors.num_workers=1"],
    )
    run_dir = cfg.run.resolved_run_dir()
    system = LocalSystem(cfg, run_dir)
    summary = run_training(system, cfg)
    assert summary["learner_step"] == 10 and summary["weight_version"] == 2  # publish_every = 5
    assert summary["frames"] > 0 and summary["segments"] > 0
    ckpts = list_checkpoints(run_dir)
    assert ckpts[-1].name == "ckpt-000000010.pt"
    state = load_checkpoint(ckpts[-1])
    assert state["learner_step"] == 10 and state["version"] == 2
    assert state["extra"]["frames"] == summary["frames"]
    assert state["config"]["actors"]["num_workers"] == 1
    # the worker uses the learner's weights: same tensors after a pull
    worker = system.workers[0]
    worker.update()
    ref = system.learner.trainer.get_weights()
    got = {k: v.numpy() for k, v in worker.agent.model.net.state_dict().items()}
    assert all(np.array_equal(ref[k], got[k]) for k in ref)
    # segments carry the run's layout and provenance
    seg = system.client.sample(4).segments[0]
    layout = cfg.layout()
    for name, (shape, dtype) in layout.array_specs().items():
        assert seg[name].shape == shape and seg[name].dtype == dtype, name
    assert seg["worker_id"] == 0 and seg["weight_version"] <= 2
    with open(run_dir / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and rows[-1]["learner_step"] == "10" and float(rows[-1]["loss_total"]) > 0

    # resume: same step, version, optimizer state and counters; training continues from there
    cfg2 = load_train_config(
        REPO / "configs" / "smoke.yaml",
        [*smoke_overrides, "run.max_learner_steps=15", "actors.num_workers=1"],
    )
    system2 = LocalSystem(cfg2, run_dir)
    extra = system2.start(resume=True)
    assert (system2.learner.step_count, system2.learner.version) == (10, 2)
    assert system2.learner.trainer.step == 10 and extra["frames"] == summary["frames"]
    opt_a = system.learner.trainer.optimizer.state_dict()["state"]
    opt_b = system2.learner.trainer.optimizer.state_dict()["state"]
    assert all(np.array_equal(opt_a[k]["exp_avg"].numpy(), opt_b[k]["exp_avg"].numpy()) for k in opt_a)
    system2.close({})
    summary2 = run_training(LocalSystem(cfg2, run_dir), cfg2, resume=True)
    assert summary2["learner_step"] == 15 and summary2["frames"] > summary["frames"]

    # the learn benchmark re-evaluates a finished run: learned vs each baseline on the same houses
    import json

    from benchmarks import learn

    plans = str(REPO.parent / "shared" / "data" / "floorplans")
    learn.main(["--eval-only", str(run_dir), "--eval-episodes", "2", "--eval-steps", "30", "search.num_simulations=1",
                "--real-plans", plans, "--real-episodes", "1"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["overrides"] == ["search.num_simulations=1"]
    # --real-plans is honoured by --eval-only too (it was silently dropped)
    assert out["real_plans"]["plans"] == plans and len(out["real_plans"]["coverage"]["learned"]["per_episode"]) == 1
    cov = out["coverage"]
    assert set(cov) == {"learned", "random", "frontier", "random_cooldown"}
    assert all(len(v["per_episode"]) == 2 and 0 <= min(v["per_episode"]) <= 1 for v in cov.values())
    diff = np.mean(cov["learned"]["per_episode"]) - np.mean(cov["random"]["per_episode"])
    assert out["learned_vs"]["random"]["mean_diff"] == pytest.approx(diff, abs=1e-3)
    # again with the baselines reused from that output: only the learned agent plays, same numbers
    first = tmp_path / "first.json"
    first.write_text(json.dumps(out))
    args = ["--eval-only", str(run_dir), "--eval-episodes", "2", "--eval-steps", "30"]
    learn.main([*args, "--baselines-from", str(first), "search.num_simulations=1"])
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["coverage"] == out["coverage"] and again["learned_vs"] == out["learned_vs"]
    with pytest.raises(SystemExit, match="eval_steps is 30"):
        learn.main([*args[:-1], "40", "--baselines-from", str(first)])

    # the value probe: every decision of a 60-step episode probed, each of the 16 goals stepped in a copy
    from benchmarks import value_probe

    rows_file = tmp_path / "rows.jsonl"
    value_probe.main([str(run_dir), "--episodes", "1", "--steps", "60", "--every", "1", "--horizon", "1",
                      "--rows", str(rows_file), "--per-goal", "search.num_simulations=2"])
    probe = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = [json.loads(line) for line in rows_file.read_text().splitlines()]
    assert probe["roots"] == len(rows) >= 3 and probe["learner_step"] == 15
    for r in rows:  # regrets are against the best valid goal, so never negative
        assert min(r["regret_reward"], r["regret_q"], r["regret_prior"], r["regret_search"]) >= -1e-9
        assert r["true_best"] >= r["true_mean"] >= 0 and 1 <= r["valid"] <= 16
        per = r["per_goal"]  # --per-goal: every goal's numbers, the true gains' best valid one as in the row
        assert len(per["gain"]) == len(per["reward"]) == len(per["dist_m"]) == len(per["planner"]) == 16
        best = max(g for g, v in zip(per["gain"], per["valid"], strict=True) if v)
        assert best == pytest.approx(r["true_best"], abs=1e-6)
    with pytest.raises(SystemExit):  # the per-goal arrays go into the rows: nowhere to put them without --rows
        value_probe.main([str(run_dir), "--per-goal"])


def test_eval_overrides_change_the_search_but_not_the_network(tmp_path):
    from deploy.commands.eval import load_agent
    from learner.checkpoint import save_checkpoint
    from learner.trainer import Trainer
    from shared.config import ConfigError

    cfg = load_train_config(REPO / "configs" / "smoke.yaml", [f"run.run_dir={tmp_path}"])
    trainer = Trainer(cfg.model, cfg.learner)
    state = {"trainer": trainer.state_dict(), "learner_step": 0, "version": 0, "config": cfg.to_dict(), "extra": {}}
    save_checkpoint(tmp_path, state, 0)
    got, _, _ = load_agent(tmp_path, overrides=("search.num_simulations=3", "actors.goal_cooldown=2"))
    assert (got.search.num_simulations, got.actors.goal_cooldown) == (3, 2)
    got, _, _ = load_agent(tmp_path, overrides=("goal.gain_estimate_map=classical", "goal.stop_when_explored=true",
                                                "goal.planner.speck_cells=6", "goal.planner.gap_field=map_grid"))
    goal = got.goal
    assert (goal.gain_estimate_map, goal.stop_when_explored, goal.planner.speck_cells) == ("classical", True, 6)
    assert goal.planner.gap_field == "map_grid"
    with pytest.raises(ConfigError, match="gap_field"):
        load_agent(tmp_path, overrides=("goal.planner.gap_field=sideways",))
    with pytest.raises(ConfigError, match="goal.grid"):
        load_agent(tmp_path, overrides=("goal.grid=4",))
    with pytest.raises(ConfigError, match="model.hidden_size"):
        load_agent(tmp_path, overrides=("model.hidden_size=4",))
    with pytest.raises(ConfigError, match="num_simulatoins"):
        load_agent(tmp_path, overrides=("search.num_simulatoins=3",))


def test_the_runs_eval_overrides_apply_to_every_evaluation_and_not_to_training(tmp_path):
    """run.eval_overrides (the recent own walls of configs/local.yaml, say) reach load_agent (slamuzero eval and
    the benchmarks) and the evaluator during training; command-line overrides win; training keeps its own."""
    from deploy.builder import make_evaluator
    from deploy.commands.eval import load_agent
    from learner.checkpoint import save_checkpoint
    from learner.trainer import Trainer
    from shared.config import ConfigError

    walls = "run.eval_overrides=[goal.union_own_obstacles=true, goal.union_memory=3, search.num_simulations=3]"
    cfg = load_train_config(REPO / "configs" / "smoke.yaml",
                            [f"run.run_dir={tmp_path}", "goal.union_own_obstacles=false", walls])
    assert (cfg.goal.union_own_obstacles, cfg.search.num_simulations) == (False, 4)  # training: unchanged
    trainer = Trainer(cfg.model, cfg.learner)
    state = {"trainer": trainer.state_dict(), "learner_step": 0, "version": 0, "config": cfg.to_dict(), "extra": {}}
    save_checkpoint(tmp_path, state, 0)
    got, _, _ = load_agent(tmp_path)
    assert (got.goal.union_own_obstacles, got.goal.union_memory, got.search.num_simulations) == (True, 3, 3)
    got, _, _ = load_agent(tmp_path, overrides=("search.num_simulations=1", "goal.union_own_obstacles=false"))
    assert (got.goal.union_own_obstacles, got.goal.union_memory, got.search.num_simulations) == (False, 3, 1)
    ev = make_evaluator(cfg, None)
    env = ev.make_env()
    assert env.cfg.union_own_obstacles and env.cfg.union_memory == 3
    for bad, match in (("[model.hidden_size=4]", "run.eval_overrides: model.hidden_size"),
                       ("[search.num_simulations]", "run.eval_overrides: 'search.num_simulations' is not")):
        with pytest.raises(ConfigError, match=match):
            load_train_config(REPO / "configs" / "smoke.yaml", [f"run.eval_overrides={bad}"])


def test_paired_comparison_numbers():
    from benchmarks.learn import paired

    p = paired([0.5, 0.7, 0.9], [0.4, 0.7, 0.6])  # differences 0.1, 0, 0.3
    assert p["mean_diff"] == pytest.approx(0.4 / 3) and (p["wins"], p["losses"]) == (2, 0)
    assert p["paired_t"] == pytest.approx((0.4 / 3) / (np.std([0.1, 0, 0.3], ddof=1) / np.sqrt(3)))


def test_evaluation_while_training_writes_held_out_rows(smoke_overrides, tmp_path):
    """run.eval_every_steps: greedy held-out episodes of the newest weights land in eval.csv and the run log."""
    cfg = load_train_config(
        REPO / "configs" / "smoke.yaml",
        [*smoke_overrides, "run.max_learner_steps=10", "actors.num_workers=1", "run.eval_every_steps=5",
         "run.eval_episodes=2", "run.eval_steps=40", "run.eval_plans=procedural:val"],
    )
    run_dir = cfg.run.resolved_run_dir()
    run_training(LocalSystem(cfg, run_dir), cfg)
    with open(run_dir / "eval.csv") as f:
        evals = list(csv.DictReader(f))
    assert [int(r["learner_step"]) for r in evals] == [5, 10]
    for r in evals:
        assert 0 < float(r["coverage"]) <= 1 and 0 < float(r["auc"]) <= 1 and r["episodes"] == "2"
        assert int(r["weight_version"]) == int(r["learner_step"]) // 5  # the newest weights at that step
    with open(run_dir / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert any(r.get("eval_coverage") not in (None, "") for r in rows)


def test_evaluations_in_a_process_pool_equal_the_sequential_ones(tmp_path):
    import torch

    from benchmarks.runs import evaluate_runs
    from learner.checkpoint import save_checkpoint
    from learner.trainer import Trainer

    cfg = load_train_config(REPO / "configs" / "smoke.yaml", [f"run.run_dir={tmp_path}"])
    torch.manual_seed(0)
    trainer = Trainer(cfg.model, cfg.learner)
    state = {"trainer": trainer.state_dict(), "learner_step": 0, "version": 0, "config": cfg.to_dict(), "extra": {}}
    save_checkpoint(tmp_path, state, 0)
    jobs = [(tmp_path, "procedural:val", 2, 40), (tmp_path, "procedural:test", 1, 40)]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in the pool's processes: the same rounding
    try:
        sequential = evaluate_runs(jobs, processes=1)
    finally:
        torch.set_num_threads(threads)
    pooled = evaluate_runs(jobs, processes=2)
    assert [len(r) for _, r in pooled] == [2, 1]
    for (_, a), (cfg_b, b) in zip(sequential, pooled):
        assert cfg_b.model == cfg.model
        assert [(r.final_coverage, r.auc) for r in a] == [(r.final_coverage, r.auc) for r in b]


def test_ablation_eval_set_reaches_the_evaluation_and_bad_keys_fail_first(tmp_path, capsys):
    from benchmarks.ablation import main as ablation
    from benchmarks.runs import evaluate_runs
    from learner.checkpoint import save_checkpoint
    from learner.trainer import Trainer

    with pytest.raises(SystemExit):
        ablation(["--quick", "--eval-set", "search.no_such_field=1", "--runs-dir", str(tmp_path / "x")])
    assert "search.no_such_field" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing trained
    cfg = load_train_config(REPO / "configs" / "smoke.yaml", [f"run.run_dir={tmp_path}"])
    trainer = Trainer(cfg.model, cfg.learner)
    state = {"trainer": trainer.state_dict(), "learner_step": 0, "version": 0, "config": cfg.to_dict(), "extra": {}}
    save_checkpoint(tmp_path, state, 0)
    [(got, results)] = evaluate_runs([(tmp_path, "procedural:val", 1, 30)], 1, ("search.num_simulations=1",))
    assert got.search.num_simulations == 1 and cfg.search.num_simulations != 1 and len(results) == 1


def test_ablation_baselines_alone_and_unknown_baselines_fail_first(tmp_path, capsys):
    from benchmarks.ablation import main as ablation

    with pytest.raises(SystemExit):
        ablation(["--quick", "--baselines", "frontier,greedy", "--runs-dir", str(tmp_path / "x")])
    assert "greedy" in capsys.readouterr().err and not (tmp_path / "x").exists()
    # no agents trained: the baselines alone, to pair with an earlier output on the same episodes
    assert ablation(["--quick", "--kinds", "none", "--baselines", "gain-greedy", "--runs-dir", str(tmp_path / "y"),
                     "--real-plans", str(tmp_path / "none")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == {} and list(out["eval"]["procedural:val"]) == ["gain-greedy"]
    assert len(out["eval"]["procedural:val"]["gain-greedy"]["per_episode"]["coverage"]) == 2


def test_ablation_evaluates_the_baselines_with_the_eval_set_too(tmp_path, capsys, monkeypatch):
    """Outside-the-issue bug of 2026-12-24: `--eval-set goal.planner.X=Y` reached the learned runs only, so a
    planner A/B of the baselines needed `--kinds none` with the key as a training override."""
    import benchmarks.ablation as ablation_module

    seen = []

    def fake_baseline(name, cfg, plans, episodes, steps):
        from types import SimpleNamespace

        seen.append((name, cfg.goal.planner.speck_cells, cfg.world.noise.odometry))
        # one episode's figures, so that the summary's means have something to average (no empty-mean warning)
        return [SimpleNamespace(final_coverage=0.5, auc=0.4, steps_to_90=None, extra={})]

    monkeypatch.setattr(ablation_module, "evaluate_baseline", fake_baseline)
    assert ablation_module.main(["--quick", "--kinds", "none", "--baselines", "frontier", "--runs-dir",
                                 str(tmp_path / "y"), "--real-plans", str(tmp_path / "none"),
                                 "--eval-set", "goal.planner.speck_cells=9",
                                 "--eval-set", "world.noise.odometry=false"]) == 0
    assert seen == [("frontier", 9, False)]
    out = json.loads(capsys.readouterr().out)
    assert out["noise"]["odometry"] is False  # the noise the results were measured with
    assert out["eval"]["procedural:val"]["frontier"]["coverage"] == 0.5
