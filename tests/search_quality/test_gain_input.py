"""model.gain_input: the agent's own-map gain estimate of every goal, observed by the env and read by h."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from shared.config import ConfigError
from shared.networks.blocks import min_max
from shared.networks.config import ModelConfig, ObservationConfig
from shared.networks.model import build_model
from shared.networks.observation import ObservationSpec, build_observation
from shared.networks.support import Support
from shared.world.goal import GoalConfig, GoalEnv
from shared.world.goal_gain import ESTIMATE, gain_estimate, goal_gains
from tests.search_quality.test_goal_gain import CFG, TruthWorld
from tests.world_goal.test_evaluate import two_rooms

FINE = dataclasses.replace(ESTIMATE, cell_m=0.1, plan_cell_m=0.1)  # the fake house is 4 m wide


def _env(gain_estimate=True):
    world = TruthWorld(two_rooms(), start_rc=(20, 10), range_m=1.0, max_steps=400)
    env = GoalEnv(world, GoalConfig(grid=4, gain_estimate=gain_estimate))
    return env, env.reset(seed=0)


def test_the_estimate_is_the_agent_map_proxy_in_square_metres_and_reads_no_truth():
    env, _ = _env(False)
    own = goal_gains(env, dataclasses.replace(CFG, truth=False))
    m2 = goal_gains(env, dataclasses.replace(CFG, truth=False), unit="m2")
    np.testing.assert_allclose(m2, own * env.world.explorable_m2, rtol=1e-5)
    env.world.explored[:] = True  # ground truth changes: the estimate does not
    env.world.explorable_m2 = 1.0
    env.world.explorable = np.zeros_like(env.world.explorable)
    np.testing.assert_array_equal(goal_gains(env, dataclasses.replace(CFG, truth=False), unit="m2"), m2)
    with pytest.raises(ValueError, match="unit"):
        goal_gains(env, CFG, unit="percent")


def test_the_env_observes_the_estimate_on_the_map_it_planned_on():
    env, obs = _env(True)
    assert obs["goal_gains"].shape == (16,) and obs["goal_gains"].dtype == np.float32
    assert obs["goal_gains"].max() > 0  # at the start nearly everything is unknown
    np.testing.assert_array_equal(obs["goal_gains"], gain_estimate(env))
    size = env.world.grid.size
    known = np.stack([np.zeros((size, size)), np.ones((size, size))]).astype(np.float32)  # all known, no walls
    obs, *_ = env.step(5, planning_map=known)
    assert obs["goal_gains"].max() == 0  # a map with nothing unknown: no goal gains anything
    obs, *_ = env.step(5)  # back to the agent's own map
    np.testing.assert_array_equal(obs["goal_gains"], gain_estimate(env))
    assert "goal_gains" not in _env(False)[1]


def _spec_cfg(**kw):
    """A small map-mode SLAMuZero on a 4 x 4 goal grid (the hidden state is 4 x 4 too)."""
    return ModelConfig(**{"num_actions": 16, "hidden_size": 4, "hidden_channels": 8, "encoder_channels": 8,
                          "head_channels": 4, "fc_hidden": 16, "gain_input": True, **kw},
                       observation=ObservationConfig(mode="map", map_size=16))


def test_the_observation_carries_the_gains_and_names_what_is_missing():
    cfg = _spec_cfg()
    spec = ObservationSpec.from_config(cfg)
    assert ("goal_gains", (16,), "float32") in spec.obs_shapes()
    env_obs = {"agent_map": np.zeros((2, 16, 16), np.uint8), "pose": np.zeros(3, np.float32)}
    with pytest.raises(KeyError, match="goal_gains"):
        build_observation(None, env_obs, None, spec)
    with pytest.raises(ValueError, match=r"goal_gains.*\[16\]"):
        build_observation(None, {**env_obs, "goal_gains": np.zeros(9)}, None, spec)
    o = build_observation(None, {**env_obs, "goal_gains": np.arange(16.0)}, None, spec)
    np.testing.assert_array_equal(o["goal_gains"], np.arange(16, dtype=np.float32))
    assert "goal_gains" not in ObservationSpec.from_config(_spec_cfg(gain_input=False)).names


def test_h_reads_the_plane_and_g_sees_it_at_the_goal_cell():
    torch.manual_seed(0)
    model = build_model(_spec_cfg()).eval()
    base = {"occ_map": np.zeros((2, 16, 16), np.uint8), "prev_map": np.zeros((2, 16, 16), np.float16),
            "pose": np.zeros(3, np.float32), "goal_gains": np.zeros(16, np.float32)}
    bump = dict(base, goal_gains=np.eye(16, dtype=np.float32)[6] * 30.0)  # goal 6 = row 1, column 2
    x0, x1 = model._as_tensors([base]), model._as_tensors([bump])
    with torch.no_grad():
        raw = model.representation(x0)  # the plane is not an input of h's encoder: the same raw state
        torch.testing.assert_close(model.representation(x1), raw)
        # the fuse is 1x1: only the goal's cell of the hidden state changes
        d = (model._with_gains(raw, x1) - model._with_gains(raw, x0)).abs().sum(1)[0]
        assert d[1, 2] > 0 and (d.flatten()[torch.arange(16) != 6] == 0).all()
        out0, out1 = model.initial_inference([base]), model.initial_inference([bump])
        assert not torch.allclose(out0.hidden, out1.hidden)
        # f reads the decoded map and, through its 1x1 read-out of the hidden state, the plane: the prior moves
        assert not torch.allclose(out0.policy_logits, out1.policy_logits)
        # g reads the goal's cell through its spatial action plane: the reward of goal 6 moves
        r0 = model.recurrent_inference(out0.hidden, np.array([6])).reward
        r1 = model.recurrent_inference(out1.hidden, np.array([6])).reward
        assert not torch.allclose(r0, r1)


def test_gain_channel_is_the_plane_itself_in_the_last_hidden_channel():
    torch.manual_seed(0)
    model = build_model(_spec_cfg(gain_channel=True)).eval()
    assert model.gain_fuse is None
    gains = np.zeros(16, np.float32)
    gains[6], gains[9] = 4.0, 25.0  # m2: 0.4 and (clipped) 1.0 of the channel's [0, 1]
    obs = {"occ_map": np.zeros((2, 16, 16), np.uint8), "prev_map": np.zeros((2, 16, 16), np.float16),
           "pose": np.zeros(3, np.float32), "goal_gains": gains}
    with torch.no_grad():
        hidden = model.initial_inference([obs]).hidden
        raw = model.representation(model._as_tensors([obs]))
        ref = min_max(getattr(raw, "hidden", raw))  # h's state without the plane
    # the 4 x 4 goal grid on the 4 x 4 hidden state (hidden_size 4): goal 6 = row 1, column 2
    want = np.zeros((4, 4), np.float32)
    want[1, 2], want[2, 1] = 0.4, 1.0
    np.testing.assert_allclose(hidden[0, -1].numpy(), want, atol=1e-6)
    torch.testing.assert_close(hidden[:, :-1], ref[:, :-1])  # the other channels: h's rescaled state, untouched
    with pytest.raises(ConfigError, match="model.gain_channel"):
        _spec_cfg(gain_input=False, gain_channel=True)


def test_gain_read_gives_g_the_channel_at_the_goal_cell():
    torch.manual_seed(0)
    model = build_model(_spec_cfg(gain_channel=True, gain_read=True)).eval()
    read = model.dynamics.gain_read
    assert read is not None and not read.weight.any() and not read.bias.any()  # no effect at the start
    gains = np.random.default_rng(0).permutation(16).astype(np.float32) * 0.5  # m2: distinct, below 10 (no clip)
    obs = {"occ_map": np.zeros((2, 16, 16), np.uint8), "prev_map": np.zeros((2, 16, 16), np.float16),
           "pose": np.zeros(3, np.float32), "goal_gains": gains}
    with torch.no_grad():
        model.dynamics.reward[-1][-1].weight.zero_()  # the MLP's logits: the same for every goal
        model.dynamics.reward[-1][-1].bias.zero_()
        read.weight.copy_(torch.linspace(-1.0, 1.0, read.weight.shape[0])[:, None] * 5.0)  # more v: higher bins
        root = model.initial_inference([obs])
        r = model.recurrent_inference(root.hidden.expand(16, -1, -1, -1), np.arange(16)).reward.numpy()
    assert (np.argsort(r) == np.argsort(gains)).all()  # the reward ranks the goals as the estimate does
    with pytest.raises(ConfigError, match="model.gain_read"):
        _spec_cfg(gain_read=True)


def _rewards_of_a_two_hot_head(model, gains, sharp=0.9999):
    """r(s, a) of all 16 goals when the MLP's logits are the same two-hot of 0.01 for every goal with ``1 -
    sharp`` of the mass spread over every bin (near 0: as a trained head's are)."""
    obs = {"occ_map": np.zeros((2, 16, 16), np.uint8), "prev_map": np.zeros((2, 16, 16), np.float16),
           "pose": np.zeros(3, np.float32), "goal_gains": gains}
    sup = Support(model.cfg.reward_support)
    with torch.no_grad():
        last = model.dynamics.reward[-1][-1]
        last.weight.zero_()
        last.bias.copy_((sup.scalar_to_probs(torch.tensor([0.01]))[0] * sharp + (1 - sharp) / sup.bins).log())
        root = model.initial_inference([obs])
        return model.recurrent_inference(root.hidden.expand(16, -1, -1, -1), np.arange(16)).reward.numpy()


def test_gain_read_slope_starts_the_reward_rising_with_the_estimate():
    torch.manual_seed(0)
    model = build_model(_spec_cfg(gain_channel=True, gain_read=True, gain_read_slope=3.0)).eval()
    read = model.dynamics.gain_read
    torch.testing.assert_close(read.weight[:, 0], 3.0 * torch.linspace(-1.0, 1.0, read.weight.shape[0]))
    assert not read.bias.any()
    gains = np.random.default_rng(1).permutation(16).astype(np.float32) * 0.5  # m2: distinct, below 10
    r = _rewards_of_a_two_hot_head(model, gains, sharp=0.97)  # the MLP's two-hot of 0.01, 3 % blurred
    assert (np.argsort(r) == np.argsort(gains)).all()  # ranked as the estimate from the first step
    # the calibration the field documents: 7.5 m2 better (channel 0 -> 0.75) is a few hundredths of coverage
    assert 0.02 < r[np.argmax(gains)] - r[np.argmin(gains)] < 0.08
    with pytest.raises(ConfigError, match="model.gain_read_slope"):
        _spec_cfg(gain_channel=True, gain_read_slope=3.0)
    with pytest.raises(ConfigError, match="model.gain_read_slope"):
        _spec_cfg(gain_channel=True, gain_read=True, gain_read_slope=-1.0)


def test_the_tilt_barely_moves_a_sharp_reward_and_the_shift_moves_it_by_its_weight():
    gains = np.random.default_rng(1).permutation(16).astype(np.float32) * 0.5  # m2: 0 ... 7.5
    torch.manual_seed(0)
    tilt = build_model(_spec_cfg(gain_channel=True, gain_read=True, gain_read_slope=3.0)).eval()
    r = _rewards_of_a_two_hot_head(tilt, gains)
    assert r.max() - r.min() < 0.005  # the slope's documented "few hundredths" needs the blurred tails
    torch.manual_seed(0)
    shift = build_model(_spec_cfg(gain_channel=True, gain_read=True, gain_read_shift=0.01)).eval()
    assert shift.dynamics.gain_shift_u is not None and float(shift.dynamics.gain_shift_u.detach()) == 0.0
    r = _rewards_of_a_two_hot_head(shift, gains)
    assert (np.argsort(r) == np.argsort(gains)).all()
    # the mean moves by 0.01 * 0.75 = 0.0075 in transformed units: ~2x that in reward near 0.01
    from shared.networks.support import transform

    y = transform(torch.tensor(r, dtype=torch.float64), shift.cfg.reward_support.eps).numpy()
    np.testing.assert_allclose(y - y[np.argmin(gains)], 0.01 * (gains - gains.min()) / 10.0, atol=1e-6)
    assert 0.012 < r.max() - r.min() < 0.02
    with pytest.raises(ConfigError, match="model.gain_read_shift"):
        _spec_cfg(gain_channel=True, gain_read_shift=0.01)
    with pytest.raises(ConfigError, match="model.gain_read_shift"):
        _spec_cfg(gain_channel=True, gain_read=True, gain_read_shift=-0.01)


def test_translate_logits_moves_the_mean_exactly_and_passes_gradients():
    sup = Support(ModelConfig(num_actions=4, action_encoding="scalar").reward_support)
    logits = torch.randn(5, sup.bins) * 0.3
    delta = torch.tensor([0.0, 0.013, -0.02, 0.5 * sup.step, 3.25 * sup.step], requires_grad=True)
    moved = sup.translate_logits(logits, delta)
    pts = sup.points().double()
    # mass near the ends is clipped there, so compare on a distribution with its mass in the middle
    mid = torch.full((5, sup.bins), -30.0)
    mid[:, sup.bins // 2 - 3: sup.bins // 2 + 4] = logits[:, :7]
    before = (torch.softmax(mid, -1).double() * pts).sum(-1)
    after = (torch.softmax(sup.translate_logits(mid, delta), -1).double() * pts).sum(-1)
    torch.testing.assert_close(after - before, delta.double().detach(), atol=1e-6, rtol=0)
    torch.testing.assert_close(torch.softmax(moved, -1).sum(-1), torch.ones(5))  # still a distribution
    torch.testing.assert_close(sup.translate_logits(logits, torch.zeros(5)).softmax(-1), logits.softmax(-1))
    (torch.softmax(moved, -1) * sup.points()).sum().backward()
    assert torch.isfinite(delta.grad).all() and (delta.grad > 0).all()


def test_the_gain_read_benchmark_times_each_read_out_against_none(capsys):
    from benchmarks import gain_read

    assert gain_read.main(["--batch", "4", "--repeats", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["ms_per_call"]) == {"channel", "tilt", "shift"} and min(out["ms_per_call"].values()) > 0
    assert out["ratio_to_channel"]["channel"] == 1.0
    with pytest.raises(SystemExit):
        gain_read.main(["--batch", "0"])


def test_config_errors_name_the_field():
    from deploy.config import load_train_config

    with pytest.raises(ConfigError, match="model.gain_input"):
        ModelConfig(num_actions=12, action_encoding="scalar", gain_input=True)
    with pytest.raises(ConfigError, match="model.gain_input"):
        load_train_config("configs/ppo.yaml", ["model.gain_input=true"])


def test_the_builder_gives_the_env_the_estimate_the_model_reads():
    from deploy.algorithms import get_algorithm
    from deploy.config import load_train_config
    from shared.world.sources import open_plans

    algo, plans = get_algorithm("muzero"), open_plans("procedural:val")
    on = load_train_config("configs/local.yaml")  # model.gain_input: true
    env = algo.make_env(on, plans, 0, max_steps=50)
    assert env.cfg.gain_estimate
    obs = env.reset(seed=0, plan=plans.get(0))
    assert obs["goal_gains"].shape == (64,) and np.isfinite(obs["goal_gains"]).all()
    off = load_train_config("configs/local.yaml", ["model.gain_prior=0", "model.gain_input=false"])
    assert not algo.make_env(off, plans, 0).cfg.gain_estimate


def test_the_compiled_rays_equal_the_numpy_rays_bit_for_bit():
    from deploy.algorithms import get_algorithm
    from deploy.config import load_train_config
    from shared.world import kernels
    from shared.world.goal_gain import GoalGainConfig
    from shared.world.sources import open_plans

    pytest.importorskip("numba")
    from tests.world_core.conftest import DATA

    cfg = load_train_config("configs/local.yaml")
    rng = np.random.default_rng(0)
    real = [str(DATA / "floorplans")] if (DATA / "floorplans").is_dir() else []
    for source in ["procedural:val", *real]:
        plans = open_plans(source)
        env = get_algorithm("muzero").make_env(cfg, plans, 0, max_steps=300)
        env.reset(seed=1, plan=plans.get(1))
        for _ in range(3):
            env.step(int(rng.integers(64)))
            for gcfg in (GoalGainConfig(enabled=True), GoalGainConfig(enabled=True, truth=False),
                         GoalGainConfig(enabled=True, truth=False, unknown_fade_m=0.5)):
                with kernels.forced("numpy"):
                    slow = goal_gains(env, gcfg)
                with kernels.forced("numba"):
                    fast = goal_gains(env, gcfg)
                np.testing.assert_array_equal(fast, slow)
                assert slow.max() > 0


def test_the_compiled_paths_equal_the_numpy_paths_bit_for_bit():
    from shared.world import kernels
    from shared.world.goal_gain import _descend
    from shared.world.planner import geodesic_distance

    pytest.importorskip("numba")
    rng = np.random.default_rng(3)
    for trial in range(6):
        free = rng.random((40, 50)) > 0.25  # islands and walls: unreachable cells are inf
        free[18:22, :] = True
        dist = geodesic_distance(free, (20, 25))
        if trial % 2:  # equal slopes everywhere: ties go to the first neighbour in both
            dist = np.where(np.isfinite(dist), np.round(dist), np.inf)
        starts = np.argwhere(np.ones_like(free))[rng.choice(free.size, 64, replace=False)]
        with kernels.forced("numpy"):
            slow = _descend(dist, starts, 90)
        with kernels.forced("numba"):
            fast = _descend(dist, starts, 90)
        np.testing.assert_array_equal(fast, slow)
        assert (slow[:, -1] == (20, 25)).all(1).sum() > 10  # many reach the robot


def test_the_compiled_coarse_grids_equal_numpy_s():
    from shared.world import kernels
    from shared.world.goal_gain import _coarse

    pytest.importorskip("numba")
    rng = np.random.default_rng(4)
    for size, f in ((480, 5), (481, 4), (100, 3), (64, 1)):
        mask = rng.random((size, size)) > rng.random()
        for how in ("any", "mean"):
            with kernels.forced("numpy"):
                slow = _coarse(mask, f, how)
            with kernels.forced("numba"):
                fast = _coarse(mask, f, how)
            assert fast.dtype == slow.dtype and fast.shape == slow.shape
            np.testing.assert_array_equal(fast, slow)


def test_the_goal_gain_benchmark_times_the_estimate_both_ways(capsys):
    import json

    from benchmarks.goal_gain import main

    assert main(["--episodes", "1", "--decisions", "2", "--every", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["roots"] == 1 and out["estimate_bit_exact"] is True
    assert out["estimate_ms"]["numpy"]["mean"] > 0
    assert "agent_map" in out["variants"] and out["variants"]["agent_map"]["rho"]["mean"] is not None
    fade = out["variants"]["agent_map_fade_0.25m"]
    assert fade["proxy_mean"]["mean"] < out["variants"]["agent_map"]["proxy_mean"]["mean"]  # rays fade: less area
    assert main(["--episodes", "1", "--decisions", "2", "--every", "5", "--agent", "frontier"]) == 0
    assert json.loads(capsys.readouterr().out)["agent"] == "frontier"


def test_the_gain_prior_adds_the_weighted_estimate_to_the_root_logits_and_learns_its_weight():
    torch.manual_seed(0)
    plain, weighted = build_model(_spec_cfg()), build_model(_spec_cfg(gain_prior=3.0))
    weighted.load_state_dict({**plain.state_dict(), "gain_prior": torch.tensor(3.0)})
    gains = np.zeros(16, np.float32)
    gains[[2, 9]] = (20.0, 5.0)
    obs = {"occ_map": np.zeros((2, 16, 16), np.uint8), "prev_map": np.zeros((2, 16, 16), np.float16),
           "pose": np.zeros(3, np.float32), "goal_gains": gains}
    with torch.no_grad():
        a, b = plain.initial_inference([obs]), weighted.initial_inference([obs])
        torch.testing.assert_close(b.policy_logits - a.policy_logits, torch.as_tensor(3.0 * gains / 10.0)[None])
        torch.testing.assert_close(a.value, b.value)  # only the prior moves
        # unrolled states do not see the estimate: the same heads as without the prior
        r_a = plain.recurrent_inference(a.hidden, np.array([2]))
        r_b = weighted.recurrent_inference(b.hidden, np.array([2]))
        torch.testing.assert_close(r_a.policy_logits, r_b.policy_logits)
    root = weighted.root([obs])
    torch.log_softmax(root.heads.policy_logits, -1)[0, 9].backward()  # a target on goal 9: w moves
    assert weighted.gain_prior.grad is not None and weighted.gain_prior.grad.abs() > 0
    with pytest.raises(ConfigError, match="model.gain_prior"):
        ModelConfig(num_actions=16, gain_prior=1.0)
    with pytest.raises(ConfigError, match="model.gain_prior"):
        _spec_cfg(gain_prior=-1.0)


def test_the_classical_estimate_ignores_the_planning_map_and_the_pose_belief():
    world = TruthWorld(two_rooms(), start_rc=(20, 10), range_m=1.0, max_steps=400)
    env = GoalEnv(world, GoalConfig(grid=4, gain_estimate=True, gain_estimate_map="classical"))
    env.reset(seed=0)
    size = env.world.grid.size
    known = np.stack([np.zeros((size, size)), np.ones((size, size))]).astype(np.float32)
    obs, *_ = env.step(5, planning_map=known, pose_correction=(0.3, -0.2, 0.05))
    assert obs["goal_gains"].max() > 0  # the classical map still has unknown cells, unlike the supplied one
    corr = env.pose_correction
    env.pose_correction = None
    np.testing.assert_array_equal(obs["goal_gains"], gain_estimate(env, None))  # at the odometry pose
    env.pose_correction = corr
    assert env.pose_correction is not None and env.believed_pose()[2] != env.world.odom_pose[2]  # restored
    with pytest.raises(ConfigError, match="goal.gain_estimate_map"):
        GoalConfig(gain_estimate_map="truth")


@pytest.mark.parametrize("which", ["planned", "classical"])
def test_env_gain_estimate_is_what_the_observation_and_gain_greedy_read(which):
    from shared.world.baselines import GainGreedyAgent

    world = TruthWorld(two_rooms(), start_rc=(20, 10), range_m=1.0, max_steps=400)
    env = GoalEnv(world, GoalConfig(grid=4, gain_estimate=True, gain_estimate_map=which))
    env.reset(seed=0)
    size = env.world.grid.size
    known = np.stack([np.zeros((size, size)), np.ones((size, size))]).astype(np.float32)
    obs, *_ = env.step(5, planning_map=known, pose_correction=(0.3, -0.2, 0.05))
    np.testing.assert_array_equal(env.gain_estimate(), obs["goal_gains"])
    planned = gain_estimate(env, known)  # the supplied map is fully known: nothing left to gain on it
    if which == "planned":
        assert planned.max() == 0 and obs["goal_gains"].max() == 0
    else:
        assert obs["goal_gains"].max() > 0
    # without the observed estimate gain-greedy asks the env, and picks its largest goal
    plain = GoalEnv(world, GoalConfig(grid=4, gain_estimate_map="classical"))
    first = plain.reset(seed=0)
    agent = GainGreedyAgent()
    agent.reset(plain)
    gains = plain.gain_estimate()
    assert "goal_gains" not in first and gains.max() > 0
    assert gains[agent.act(first, plain)] == gains.max()
