"""actors/branch_value.py and BranchValueLoss: counterfactual branches as targets for v(s') across goals."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch

from actors.branch_value import BranchValueConfig, branch_fields
from actors.value_probe import true_outcomes
from learner.aux_losses import BranchValueKLLoss, BranchValueLoss, _kl
from learner.loss import to_tensors, unroll_model
from learner.targets import make_windows
from learner.trainer import Trainer
from shared.config import ConfigError
from tests.reanalyse.helpers import segment, tiny_setup


@pytest.fixture(scope="module")
def env():
    from deploy.algorithms import get_algorithm
    from deploy.config import load_train_config
    from shared.world.baselines import FrontierAgent
    from shared.world.sources import open_plans

    cfg = load_train_config("configs/local.yaml")
    e = get_algorithm("muzero").make_env(cfg, open_plans("procedural:val"), 0)
    e.reset(seed=3)
    follow = FrontierAgent(seed=0)
    follow.reset(e)
    for _ in range(4):
        e.step(follow.act({}, e))
    return e


def test_branches_are_the_probe_outcomes_split_into_gain_and_future(env):
    before = copy.deepcopy(env.world.true_pose), env.world.coverage
    cfg = BranchValueConfig(goals=3, every=1, horizon=2)
    fields = branch_fields(env, cfg, 0.9, np.random.default_rng(0))
    goals = fields["aux/branch_goal"]
    assert goals.dtype == np.int32 and len(set(goals.tolist())) == 3 and goals.min() >= 0
    total = true_outcomes(env, None, goals, 2, 0.9)
    np.testing.assert_allclose(fields["aux/branch_gain"] + fields["aux/branch_future"], total, rtol=1e-5, atol=1e-7)
    gains = true_outcomes(env, None, goals, 0, 0.9)
    np.testing.assert_allclose(fields["aux/branch_gain"], gains, rtol=1e-5)
    assert (fields["aux/branch_future"] >= 0).all() and fields["aux/branch_future"].max() > 0
    # the env itself is not stepped
    np.testing.assert_array_equal(env.world.true_pose, before[0])
    assert env.world.coverage == before[1]


def test_only_a_fraction_of_decisions_is_sampled(env, monkeypatch):
    import actors.branch_value as bv

    calls = []
    monkeypatch.setattr(bv, "step_branch", lambda e, a, kw, h, d: calls.append(a) or (0.01, 0.02, {}))
    cfg = BranchValueConfig(goals=2, every=5, horizon=1)
    rng = np.random.default_rng(1)
    rows = [branch_fields(env, cfg, 0.99, rng) for _ in range(200)]
    sampled = [r for r in rows if (r["aux/branch_goal"] >= 0).all()]
    assert 25 <= len(sampled) <= 60 and len(calls) == 2 * len(sampled)  # 1 in 5 of 200: 40 expected
    for r in rows:
        if (r["aux/branch_goal"] < 0).any():
            assert (r["aux/branch_goal"] == -1).all() and not r["aux/branch_future"].any()
        else:
            assert r["aux/branch_gain"].tolist() == pytest.approx([0.01, 0.01])


def test_a_finished_episode_gets_no_branches(env):
    """Regression: the rollout worker reads the truth of a finished episode's last state (its final map), and
    stepping copies of a finished env raised "the episode is over"."""
    done = copy.deepcopy(env)
    done.world._done = True
    fields = branch_fields(done, BranchValueConfig(goals=2, every=1, horizon=1), 0.99, np.random.default_rng(0))
    assert (fields["aux/branch_goal"] == -1).all()


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="branch_value.goals"):
        BranchValueConfig(goals=1)
    with pytest.raises(ConfigError, match="branch_value.every"):
        BranchValueConfig(goals=2, every=0)
    with pytest.raises(ConfigError, match="branch_value.horizon"):
        BranchValueConfig(goals=2, horizon=0)
    from deploy.config import load_train_config

    term = 'learner.extra_losses={"learner.aux_losses:BranchValueLoss": 1.0}'
    with pytest.raises(ConfigError, match="branch_value.goals"):
        load_train_config("configs/smoke.yaml", [term])
    with pytest.raises(ConfigError, match="branch_value.goals: 17"):
        load_train_config("configs/smoke.yaml", [term, "branch_value.goals=17"])
    with pytest.raises(ConfigError, match="branch_value.goals: goal branches"):
        load_train_config("configs/ppo.yaml", ["branch_value.goals=4"])
    cfg = load_train_config("configs/smoke.yaml", [term, "branch_value.goals=4"])
    assert ("aux/branch_goal", (4,), "int32") in cfg.layout().core_shapes
    assert ("aux/branch_future", (4,), "float32") in cfg.layout().core_shapes


def test_the_rollout_truth_records_branches_with_the_segment_step(env):
    from actors.truth import muzero_truth

    truth = muzero_truth(32, branches=BranchValueConfig(goals=2, every=1, horizon=1), discount=0.99, seed=0)
    fields = truth(env, None)
    assert (fields["aux/branch_goal"] >= 0).all() and fields["aux/branch_gain"].shape == (2,)
    assert "aux/branch_goal" not in muzero_truth(32)(env, None)


def _batch(seed: int = 0, windows: int = 6, m: int = 3, sampled: float = 0.5):
    model_cfg, lcfg, layout, _ = tiny_setup(tail_obs=False)
    cfg = BranchValueConfig(goals=m)
    layout = dataclasses.replace(layout, core_shapes=(*cfg.core_shapes(), *layout.core_shapes))
    rng = np.random.default_rng(seed)
    segs = []
    for _ in range(windows):
        seg = segment(layout, rng)
        t, a = layout.length, model_cfg.num_actions
        goals = np.stack([rng.choice(a, m, replace=False) for _ in range(t)]).astype(np.int32)
        goals[rng.random(t) >= sampled] = -1
        seg["aux/branch_goal"] = goals
        seg["aux/branch_gain"] = (0.05 * rng.random((t, m))).astype(np.float32)
        seg["aux/branch_future"] = np.where(goals >= 0, 0.1 * rng.random((t, m)), 0).astype(np.float32)
        segs.append(seg)
    starts = rng.integers(0, layout.length, windows)
    return model_cfg, lcfg, segs, starts, make_windows(segs, starts, lcfg.unroll_steps, lcfg.td_steps, lcfg.discount)


@pytest.mark.parametrize("kind", ["squared", "kl"])
def test_loss_equals_a_branch_by_branch_computation_and_is_zero_where_not_sampled(kind):
    model_cfg, lcfg, segs, starts, batch = _batch(windows=8)
    torch.manual_seed(0)
    model = Trainer(model_cfg, lcfg).model
    tb = to_tensors(batch, model.spec)
    unroll = unroll_model(model, tb, lcfg.dynamics_grad_scale)
    term = (BranchValueLoss if kind == "squared" else BranchValueKLLoss)(model_cfg, lcfg)
    loss = term(unroll, tb, model)
    vs, seen = model.value_support, 0
    with torch.no_grad():
        for b, (seg, t) in enumerate(zip(segs, starts)):
            goals, future = seg["aux/branch_goal"][t], seg["aux/branch_future"][t].astype(np.float64)
            if (goals < 0).any():
                assert float(loss[b]) == 0.0
                continue
            seen += 1
            logits = [model.heads(model.step(unroll.hidden[0][b : b + 1], torch.tensor([int(a)]))[0]).value_logits
                      for a in goals]
            v = np.array([float(vs.logits_to_scalar(x)[0]) for x in logits])
            if kind == "squared":
                err = lcfg.discount * (v - v.mean()) - (future - future.mean())
                assert float(loss[b]) == pytest.approx(np.mean((err / 0.01) ** 2), rel=1e-3)
                continue
            target = v.mean() + (future - future.mean()) / lcfg.discount
            kls = [float(_kl(vs.scalar_to_probs(torch.tensor([float(y)])), x)[0]) for y, x in zip(target, logits)]
            assert float(loss[b]) == pytest.approx(np.mean(kls), rel=1e-4)
    assert 0 < seen < len(segs)


@pytest.mark.parametrize("name", ["BranchValueLoss", "BranchValueKLLoss"])
def test_training_spreads_the_branch_values_as_their_futures_spread(name):
    model_cfg, lcfg, segs, starts, batch = _batch(windows=8, sampled=1.0)
    lcfg = dataclasses.replace(lcfg, extra_losses={f"learner.aux_losses:{name}": 1.0}, batch_size=8)
    torch.manual_seed(0)
    trainer = Trainer(model_cfg, lcfg)
    model = trainer.model

    def spread_error() -> float:
        tb = to_tensors(batch, model.spec)
        with torch.no_grad():
            unroll = unroll_model(model, tb, lcfg.dynamics_grad_scale)
            goals, f = tb.aux["branch_goal"].long(), tb.aux["branch_future"]
            b, m = goals.shape
            nxt, _ = model.step(unroll.hidden[0].repeat_interleave(m, 0), goals.reshape(-1))
            v = model.value_support.logits_to_scalar(model.heads(nxt).value_logits).reshape(b, m)
            dv, df = v - v.mean(1, keepdim=True), (f - f.mean(1, keepdim=True)) / lcfg.discount
            return float((dv - df).abs().mean())

    first_loss = trainer.train_step(batch)["loss/branch_value"]
    first = spread_error()
    for _ in range(60):
        last_loss = trainer.train_step(batch)["loss/branch_value"]
    assert last_loss < 0.7 * first_loss, (first_loss, last_loss)
    assert spread_error() < 0.7 * first, (first, spread_error())


def test_a_batch_without_the_branches_names_the_switch():
    model_cfg, lcfg, layout, _ = tiny_setup(tail_obs=False)
    batch = make_windows([segment(layout, np.random.default_rng(0))], [0], lcfg.unroll_steps, lcfg.td_steps,
                         lcfg.discount)
    model = Trainer(model_cfg, lcfg).model
    tb = to_tensors(batch, model.spec)
    with pytest.raises(KeyError, match="branch_value.goals"):
        BranchValueLoss(model_cfg, lcfg)(unroll_model(model, tb, 0.5), tb, model)
