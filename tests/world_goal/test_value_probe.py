"""benchmarks/value_probe.py: its statistics, and that probing a goal never disturbs the real episode."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from benchmarks.value_probe import discounted_returns, probe_root, ranks, spearman, true_outcomes
from shared.world.goal import GoalConfig, GoalEnv
from tests.world_goal.fakes import FakeWorld, small_noisy_goal_env
from tests.world_goal.test_evaluate import two_rooms


def test_ranks_average_ties_and_spearman_matches_known_values():
    assert ranks(np.array([0.0, 0.0, 0.5, 0.2])).tolist() == [0.5, 0.5, 3.0, 2.0]
    a = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert spearman(a, a**3) == pytest.approx(1.0)
    assert spearman(a, -a) == pytest.approx(-1.0)
    assert spearman(a, np.array([2.0, 1.0, 4.0, 3.0, 5.0])) == pytest.approx(0.8)  # 1 - 6*4 / (5*24)
    assert np.isnan(spearman(a, np.ones(5)))  # a constant prediction ranks nothing


def test_probe_root_regrets_over_valid_goals_only():
    gain = np.array([0.5, 0.1, 0.3, 0.0])
    valid = np.array([False, True, True, True])  # goal 0 is on cooldown: the best *valid* gain is 0.3
    pred = {
        "reward": np.array([9.0, 0.2, 0.1, 0.0]),  # ranks the valid goals right except 1 > 2
        "q": np.array([0.0, 0.0, 1.0, 0.5]),  # picks goal 2: no regret
        "prior": np.array([0.1, 0.1, 0.1, 0.7]),  # picks goal 3
        "next_value": np.array([-9.0, -0.2, 0.9, 0.5]),  # discount * v(s') = q - r here
    }
    row = probe_root(pred, gain, valid, chosen=1)
    assert row["true_best"] == 0.3 and row["valid"] == 3
    assert row["regret_reward"] == pytest.approx(0.2) and row["regret_q"] == 0.0
    assert row["regret_prior"] == pytest.approx(0.3) and row["regret_search"] == pytest.approx(0.2)
    assert row["regret_random"] == pytest.approx(0.3 - 0.4 / 3)
    assert row["rho_q"] == pytest.approx(0.5)
    # top 5 of 3 valid goals = all of them: no lift over the mean goal
    assert row["lift5_reward"] == pytest.approx(0.0, abs=1e-12)
    assert row["next_value_std"] == pytest.approx(np.std([-0.2, 0.9, 0.5]))  # over the valid goals
    assert "rho_estimate" not in row
    # model.gain_input: the observed estimate is ranked like the model's predictions
    row = probe_root({**pred, "estimate": np.array([0.0, 0.1, 0.3, 0.2])}, gain, valid, chosen=1)
    assert row["rho_estimate"] == pytest.approx(0.5) and row["regret_estimate"] == 0.0


def test_discounted_returns():
    np.testing.assert_allclose(discounted_returns([1.0, 0.0, 2.0], 0.5), [1.5, 1.0, 2.0])


@pytest.mark.parametrize("horizon", [0, 2])
def test_true_outcomes_step_copies_and_match_the_real_step(horizon):
    env = GoalEnv(FakeWorld(two_rooms(), start_rc=(20, 10), range_m=1.0, max_steps=400), GoalConfig(grid=4))
    env.reset(seed=0)
    env.step(5)
    before = (env.world.steps, env.world.coverage, env.world.agent_map.explored.copy())
    gains = true_outcomes(env, None, np.arange(16), horizon, 0.9)
    assert (env.world.steps, env.world.coverage) == before[:2]  # the real episode is untouched
    np.testing.assert_array_equal(env.world.agent_map.explored, before[2])
    assert gains.shape == (16,) and gains.min() >= 0 and gains.max() > 0
    if horizon == 0:  # a copy's gain is exactly what the real env then gets for that goal
        for goal in (0, 7, 15):
            assert copy.deepcopy(env).step(goal)[1] == pytest.approx(gains[goal])


def test_futures_are_the_outcomes_past_the_goal_and_v_is_ranked_against_them():
    from actors.value_probe import future_figures

    env = GoalEnv(FakeWorld(two_rooms(), start_rc=(20, 10), range_m=1.0, max_steps=400), GoalConfig(grid=4))
    env.reset(seed=0)
    env.step(5)
    futures: list = []
    total = true_outcomes(env, None, np.arange(16), 2, 0.9, futures=futures)
    one = true_outcomes(env, None, np.arange(16), 0, 0.9)
    np.testing.assert_allclose(one + np.array(futures), total, rtol=1e-9)
    assert max(futures) > 0
    zero: list = []
    true_outcomes(env, None, np.arange(16), 0, 0.9, futures=zero)
    assert zero == [0.0] * 16
    valid = np.ones(16, bool)
    valid[0] = False
    fut = np.array(futures)
    figs = future_figures({"next_value": 2 * fut + 1}, fut, valid)
    assert figs["rho_next_value_future"] == pytest.approx(1.0) and figs["future_std"] == pytest.approx(fut[1:].std())
    assert future_figures({"next_value": -fut}, fut, valid)["rho_next_value_future"] == pytest.approx(-1.0)


def test_noise_draws_keep_the_first_draw_and_score_against_the_mean():
    env = small_noisy_goal_env()
    one = true_outcomes(env, None, np.arange(16), 0, 0.9)
    three = true_outcomes(env, None, np.arange(16), 0, 0.9, draws=3)
    assert three.shape == (3, 16)
    np.testing.assert_array_equal(three[0], one)  # draw 0: the copy's own noise, as before
    assert not np.array_equal(three[1], three[0]) and not np.array_equal(three[2], three[1])  # other futures
    valid = np.ones(16, bool)
    row = probe_root({"reward": three.mean(0), "q": three[0], "prior": np.ones(16), "next_value": three[1]}, three,
                     valid, chosen=0)
    assert row["rho_reward"] == pytest.approx(1.0)  # scored against the draws' mean
    assert row["rho_retest"] == pytest.approx(spearman(three[0], three[1]))
    assert "rho_retest" not in probe_root({"reward": one, "q": one, "prior": one, "next_value": one}, one, valid,
                                          chosen=0)


def test_one_step_oracle_takes_the_best_true_gain_and_beats_random_goals():
    from benchmarks.value_probe import OneStepOracle
    from shared.world.baselines import RandomGoalAgent
    from shared.world.evaluate import run_episodes

    def make_env():
        return GoalEnv(FakeWorld(two_rooms(), start_rc=(20, 10), range_m=1.0, max_steps=200), GoalConfig(grid=4))

    env = make_env()
    env.reset(seed=0)
    gains = true_outcomes(env, None, np.arange(16), 0, 0.9)
    assert gains[OneStepOracle(0, 0.9).act({}, env)] == gains.max()
    final = {
        name: np.mean([r.final_coverage for r in run_episodes(make, None, 2, 200, 3, make_env=make_env)])
        for name, make in (("oracle", lambda: OneStepOracle(0, 0.9)), ("random", lambda: RandomGoalAgent(seed=1)))
    }
    assert final["oracle"] > final["random"]


def test_model_predictions_carry_the_observed_estimate():
    from types import SimpleNamespace

    from actors.value_probe import model_predictions

    class Model:
        def initial(self, xs):
            return SimpleNamespace(prior_logits=np.zeros((1, 3)), embedding=np.zeros((1, 2)), map_estimate=None,
                                   value=np.full(1, 0.2))

        def recurrent_fn(self):
            return lambda emb, a: (a * 0.1, None, None, np.array([1.0, 0.0, 0.4])[a], None)

    pred = model_predictions(Model(), {"goal_gains": np.array([1.0, 3.0, 2.0], np.float32)}, 0.5)
    np.testing.assert_allclose(pred["q"], [0.5, 0.1, 0.4])
    np.testing.assert_allclose(pred["next_value"], [0.5, 0.0, 0.2])
    # the search's leaf_value_weight w: v(s') shrinks toward v(s) = 0.2; at w = 0, Q ranks as r does
    np.testing.assert_allclose(model_predictions(Model(), {}, 0.5, 0.5)["q"], [0.3, 0.15, 0.35])
    np.testing.assert_allclose(model_predictions(Model(), {}, 0.5, 0.0)["q"], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(pred["estimate"], [1.0, 3.0, 2.0])
    assert "estimate" not in model_predictions(Model(), {}, 0.5)


def test_the_probe_measures_the_gain_read_outs_part_of_the_reward():
    import torch

    from actors.model import TorchPolicyModel
    from actors.value_probe import model_predictions
    from tests.search_quality.test_gain_input import _spec_cfg

    torch.manual_seed(0)
    model = TorchPolicyModel(_spec_cfg(gain_channel=True, gain_read=True, gain_read_shift=0.01), discount=0.9)
    gains = np.random.default_rng(1).permutation(16).astype(np.float32) * 0.5  # m2: 0 ... 7.5
    x = {"occ_map": np.zeros((2, 16, 16), np.uint8), "prev_map": np.zeros((2, 16, 16), np.float16),
         "pose": np.zeros(3, np.float32), "goal_gains": gains}
    pred = model_predictions(model, x, 0.9)
    part = pred["reward"] - pred["reward_noread"]
    assert np.corrcoef(part, gains)[0, 1] > 0.99  # the shift: ~0.002 of reward per m2, the MLP's part apart
    assert model.net.dynamics._read  # the read-out is back on after the probe's pass without it
    row = probe_root(pred, np.linspace(0.0, 0.01, 16), np.ones(16, bool), 0)
    assert 0.0015 < row["read_slope_per_m2"] < 0.0025 and row["read_std"] > 0
    assert -1.0 <= row["rho_reward_noread"] <= 1.0
    plain = TorchPolicyModel(_spec_cfg(), discount=0.9)  # no read-out: nothing to measure
    assert "reward_noread" not in model_predictions(plain, x, 0.9)
    assert "read_std" not in probe_root(model_predictions(plain, x, 0.9), np.linspace(0, 1, 16), np.ones(16, bool), 0)


def test_lift5_and_drop5_are_the_top_and_bottom_fives_true_gains_against_the_mean_goal():
    gain = np.arange(10, dtype=float)  # goal i gains i
    valid = np.ones(10, bool)
    good, bad = gain.copy(), -gain  # ranks the best five on top / the worst five on top
    row = probe_root({"reward": good, "q": bad, "prior": good, "next_value": gain}, gain, valid, chosen=0)
    assert row["lift5_reward"] == pytest.approx(7.0 - 4.5) and row["lift5_q"] == pytest.approx(2.0 - 4.5)
    assert row["drop5_reward"] == pytest.approx(4.5 - 2.0) and row["drop5_q"] == pytest.approx(4.5 - 7.0)


def test_per_goal_rows_hold_each_goals_gain_predictions_and_features():
    from actors.value_probe import goal_features, per_goal_arrays
    env = small_noisy_goal_env()
    infos: list = []
    gains = true_outcomes(env, None, np.arange(16), 0, 0.9, draws=2, infos=infos)
    assert len(infos) == 16  # draw 0's info of each goal, once
    for goal in (0, 9):  # draw 0 is the copy's own noise: the info is what the real step then reports
        info = copy.deepcopy(env).step(goal)[4]
        assert (infos[goal]["planner"], infos[goal]["low_level_steps"]) == (info["planner"], info["low_level_steps"])
    valid = np.ones(16, bool)
    valid[3] = False
    pred = {"reward": np.arange(16.0), "prior": np.full(16, 1 / 16), "q": -np.arange(16.0)}
    arrays = per_goal_arrays(pred, gains, valid)
    np.testing.assert_allclose(arrays["gain"], gains.mean(0), atol=1e-6)
    assert np.shape(arrays["gain_draws"]) == (2, 16) and arrays["valid"][3] == 0 and arrays["q"][2] == -2.0
    assert "estimate" not in arrays
    feats = goal_features(env, infos)
    assert all(len(v) == 16 for v in feats.values())
    assert all(0.0 <= x <= 1.0 for k in ("known_frac", "true_inside_frac", "true_unexplored_frac") for x in feats[k])
    # the goal whose block holds the robot is the nearest, and its block is the best explored
    r, c = env.robot_rc()
    block = env.world.grid.size // 4
    own = int(r // block) * 4 + int(c // block)
    assert feats["known_frac"][own] > 0 and feats["dist_m"][own] <= np.sqrt(2) * block * env.world.grid.resolution
    # what is unexplored in truth lies inside the house
    assert all(u <= i + 1e-3 for u, i in zip(feats["true_unexplored_frac"], feats["true_inside_frac"], strict=True))


def test_copies_step_with_the_agents_planning_map_and_believed_pose():
    """A slam agent steps with its own map and a pose correction: each copy must too (before 2026-12-25 the
    copies dropped the correction and planned from the odometry pose on a map drawn in the belief frame)."""
    env = small_noisy_goal_env()
    am = env.world.agent_map
    pm = np.stack([am.obstacle, am.explored]).astype(np.float32)  # a supplied [2, S, S] map (obstacle, explored)
    pm = pm[:, ::2, ::2]  # coarser, as a network's map is
    corr = (0.4, -0.3, 0.15)  # odometry -> belief: metres, metres, radians
    kw = {"planning_map": pm, "pose_correction": corr}
    gains = true_outcomes(env, kw, np.arange(16), 0, 0.9)
    for goal in range(16):  # each copy gains what the real step with the same keywords gains
        assert copy.deepcopy(env).step(goal, **kw)[1] == pytest.approx(gains[goal])
    assert not np.allclose(true_outcomes(env, {"planning_map": pm}, np.arange(16), 0, 0.9), gains)  # it matters
