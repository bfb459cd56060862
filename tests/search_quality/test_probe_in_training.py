"""The value probe during training: the evaluator's probe, probe_* rows in eval.csv and columns in the run log;
and the whole in-process system with every candidate switched on (Reanalyse, goal gain, Q bounds, schedule)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from actors.value_probe import PROBE_FIGURES
from deploy.builder import LocalSystem, make_evaluator
from deploy.config import load_train_config
from deploy.driver import run_training
from shared.config import ConfigError

REPO = Path(__file__).resolve().parents[2]
SMALL = ["world.max_steps=60", "actors.decisions_per_call=2", "run.report_every_s=0.5", "actors.num_workers=1"]


@pytest.mark.parametrize("draws", [1, 2])
def test_evaluator_probe_reports_the_figures_of_the_newest_weights(tmp_path, draws):
    cfg = load_train_config(REPO / "configs" / "smoke.yaml", [
        f"run.run_dir={tmp_path}", "run.probe_every_steps=5", "run.probe_steps=40", "run.probe_every_decision=2",
        f"run.probe_draws={draws}"])

    class Variables:
        def __init__(self):
            import torch

            from shared.networks.model import build_model

            torch.manual_seed(0)
            self.weights = {k: v.numpy() for k, v in build_model(cfg.model).state_dict().items()}

        def get_variables(self):
            return 4, self.weights

    row = make_evaluator(cfg, Variables()).probe()
    assert row["weight_version"] == 4 and row["probe_roots"] >= 1
    assert {f"probe_{k}" for k in PROBE_FIGURES} <= set(row)
    for k in ("probe_regret_q", "probe_regret_search", "probe_regret_random"):
        assert row[k] is not None and row[k] >= -1e-9
    assert row["probe_rho_q"] is None or -1 <= row["probe_rho_q"] <= 1
    # run.probe_draws >= 2: each goal's copy is stepped with other noise streams too, and the retest rank is logged
    assert (row["probe_rho_retest"] is None) == (draws == 1)
    if draws == 2:
        assert -1 <= row["probe_rho_retest"] <= 1


def test_probe_settings_are_checked():
    with pytest.raises(ConfigError, match="run.probe_every_steps"):
        load_train_config(REPO / "configs" / "smoke.yaml", ["run.probe_every_steps=-1"])
    with pytest.raises(ConfigError, match="run.probe_every_decision"):
        load_train_config(REPO / "configs" / "smoke.yaml", ["run.probe_every_decision=0"])
    with pytest.raises(ConfigError, match="run.probe_draws"):
        load_train_config(REPO / "configs" / "smoke.yaml", ["run.probe_draws=0"])


def test_inprocess_run_with_every_candidate_on(tmp_path):
    cfg = load_train_config(REPO / "configs" / "smoke.yaml", [
        *SMALL, f"run.run_dir={tmp_path / 'run'}", "run.max_learner_steps=10",
        "run.probe_every_steps=5", "run.probe_steps=40",
        "reanalyse.fraction=0.25", "goal_gain.enabled=true",
        'learner.extra_losses={"learner.aux_losses:GoalGainLoss": 1.0}',
        "search.qtransform=min_max", "search.qtransform_min_value=0",
        "search.simulations_schedule=[[0, 2], [5, 4]]",
    ])
    system = LocalSystem(cfg, cfg.run.resolved_run_dir())
    summary = run_training(system, cfg)
    assert summary["learner_step"] == 10
    run_dir = cfg.run.resolved_run_dir()
    with open(run_dir / "log.csv") as f:
        rows = list(csv.DictReader(f))
    last = rows[-1]
    assert float(last["reanalyse_fraction"]) == pytest.approx(4 / 16)
    assert float(last["loss_goal_gain"]) > 0 and math.isfinite(float(last["lag_target"]))
    assert any(r.get("probe_roots") for r in rows)  # the probe's figures reach the run log
    with open(run_dir / "eval.csv") as f:
        probes = [r for r in csv.DictReader(f) if r.get("probe_roots")]
    assert [int(r["learner_step"]) for r in probes] == [5, 10]
    seg = system.client.sample(2).segments[0]
    assert seg["aux/goal_gain"].shape == (8, 16) and np.isfinite(seg["aux/goal_gain"]).all()
    assert seg["tail_obs/pose"].shape[0] == cfg.layout().tail
    worker = system.workers[0]
    worker.update()  # the newest weights: version 2, published at learner step 10 >= 5
    assert worker.version == 2 and worker.agent.search_agent.search.cfg.num_simulations == 4
