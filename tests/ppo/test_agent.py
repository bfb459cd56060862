"""PPOAgent: the LSTM state is carried across segment borders, reset at episode ends, and stored so the learner's
re-run over a segment reproduces what the actor computed."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from actors.ppo_agent import PPOAgent, build_ppo_net, load_trainer_weights, ppo_layout, ppo_truth
from actors.segments import SegmentBuilder, StepRecord
from shared.core import Agent
from shared.segment import decode_segment, encode_segment
from tests.ppo.fakes import TINY_ENV, TINY_NET, TINY_WORLD, FakeLowLevelEnv
from tests.support.torch_threads import one_torch_thread  # noqa: F401  (autouse fixture)

LENGTH = 4


def _play(episode_lengths=(7, 9), steps=40, seed=0):
    """Two fake envs with different episode lengths through the agent and the segment builder.

    Returns (agent, segments, states): ``states[(e, episode_id, i)]`` = the agent's state of env e before the
    i-th step of that episode."""
    torch.manual_seed(seed)
    envs = [FakeLowLevelEnv(n, seed=seed + k) for k, n in enumerate(episode_lengths)]
    agent = PPOAgent(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET), len(envs), seed=seed)
    layout = ppo_layout(TINY_WORLD, TINY_ENV, TINY_NET, LENGTH)
    builders = [SegmentBuilder(layout, 0, e) for e in range(len(envs))]
    episode = [0] * len(envs)
    t_in_ep = [0] * len(envs)
    segments, states, finals = [], {}, []
    for e, env in enumerate(envs):
        episode[e] = 100 * e
        builders[e].start_episode(episode[e])
        agent.begin_episode(e, env.reset())
    truth = [ppo_truth(env) for env in envs]
    for _ in range(steps):
        for e in range(len(envs)):
            states[(e, episode[e], t_in_ep[e])] = agent.state(e)
        step = agent.act()
        for e, env in enumerate(envs):
            obs, r, term, trunc, info = env.step(int(step.actions[e]), **step.env_kwargs[e])
            done = term or trunc
            seen = {**{k: v for k, v in info.items() if k != "truth"}, "time_limit": trunc and not term}
            extra = agent.observe(e, obs, r, done, seen) or {}  # as the rollout worker merges it
            rec = StepRecord(step.obs[e], {**step.fields[e], **extra, "reward": r, **truth[e]}, done, 0)
            segments += builders[e].add(rec)
            if done:
                finals.append((obs, extra))
            t_in_ep[e] += 1
            if done:
                segments += builders[e].end_episode()
                assert np.all(agent.state(e)[0] == 0)  # reset at the episode end
                episode[e] += 1
                t_in_ep[e] = 0
                builders[e].start_episode(episode[e])
                agent.begin_episode(e, env.reset())
            truth[e] = ppo_truth(env)
    _play.finals = finals  # (last observation, what observe returned) of every episode the clock ended
    return agent, layout, segments, states


def test_agent_follows_the_core_protocol():
    agent = PPOAgent(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET), 2)
    assert isinstance(agent, Agent)
    assert agent.num_actions == 3


def test_stored_start_state_is_the_agents_state_at_that_step():
    _, _, segments, states = _play()
    assert len(segments) > 10
    carried = 0
    for seg in segments:
        h, c = states[(seg["env_id"], seg["episode_id"], seg["start_decision"])]
        np.testing.assert_array_equal(seg["start/lstm_h"], h)
        np.testing.assert_array_equal(seg["start/lstm_c"], c)
        if seg["episode_start"]:
            assert not seg["start/lstm_h"].any() and not seg["start/lstm_c"].any()  # reset at the episode start
        else:
            assert np.abs(seg["start/lstm_h"]).sum() > 0  # carried across the segment border
            carried += 1
    assert carried >= 5


def test_segments_hold_the_tail_value_and_pad_after_the_episode_end():
    _, layout, segments, _ = _play()
    assert layout.tail == 1 and layout.length == LENGTH
    seg = next(s for s in segments if s["episode_start"] and s["env_id"] == 0)
    assert seg["valid"].all() and not seg["episode_end"].any()  # 7-step episode: core 0..3 + tail 4
    last = next(s for s in segments if s["env_id"] == 0 and s["start_decision"] == 4)
    np.testing.assert_array_equal(last["valid"], [True, True, True, False, False])
    np.testing.assert_array_equal(last["episode_end"], [False, False, True, False, False])
    # the tail step of the first segment is the second segment's first step, value and all
    assert seg["value"][LENGTH] == last["value"][0]
    np.testing.assert_allclose(last["true_pose"][:3, 0], [0.4, 0.5, 0.6], atol=1e-6)  # pose at obs[i]


def test_learner_rerun_from_the_stored_state_reproduces_the_actor():
    agent, layout, segments, _ = _play()
    net = agent.net
    for seg in segments[:8]:
        seg = decode_segment(encode_segment(seg, compression="lz4"), layout=layout)  # as the replay returns it
        t = int(seg["valid"][:LENGTH].sum())
        maps = torch.from_numpy(np.array(seg["obs/local_map"][None, :t]))
        state = tuple(torch.from_numpy(np.array(seg[f"start/lstm_{k}"][None])) for k in "hc")
        with torch.no_grad():
            logits, values = net.unroll(maps, state, torch.zeros(1, t, dtype=torch.bool))
        logp = torch.log_softmax(logits, -1)[0, torch.arange(t), torch.from_numpy(np.array(seg["action"][:t])).long()]
        np.testing.assert_allclose(logp.numpy(), seg["log_prob"][:t], atol=1e-5)
        np.testing.assert_allclose(values[0].numpy(), seg["value"][:t], atol=1e-5)


def test_unroll_resets_the_state_at_episode_starts_inside_a_sequence():
    torch.manual_seed(0)
    net = build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET)
    maps = torch.randint(0, 3, (1, 6, 2, 16, 16), dtype=torch.uint8)
    starts = torch.tensor([[False, False, False, True, False, False]])
    state = net.initial_state(1)
    state = (torch.randn_like(state[0]), torch.randn_like(state[1]))
    with torch.no_grad():
        logits, values = net.unroll(maps, state, starts)
        s = state
        for i in range(6):
            if starts[0, i]:
                s = net.initial_state(1)
            lg, v, s = net.step(maps[:, i], s)
            torch.testing.assert_close(lg, logits[:, i])
            torch.testing.assert_close(v, values[:, i])


def test_sampling_follows_the_policy_and_greedy_takes_the_argmax():
    net = build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET)
    with torch.no_grad():
        net.policy.weight.zero_()
        net.policy.bias.copy_(torch.tensor([1.0, 0.0, -1.0]))
    n = 500
    agent = PPOAgent(net, n, seed=1)
    obs = {"local_map": np.zeros((2, 16, 16), np.uint8)}
    for e in range(n):
        agent.begin_episode(e, obs)
    step = agent.act()
    probs = np.exp([1.0, 0.0, -1.0]) / np.exp([1.0, 0.0, -1.0]).sum()
    freq = np.bincount(step.actions, minlength=3) / n
    assert np.abs(freq - probs).max() < 0.06
    np.testing.assert_allclose([f["log_prob"] for f in step.fields], np.log(probs[step.actions]), atol=1e-5)
    assert (agent.act(greedy=True).actions == 0).all()
    assert step.env_kwargs == [{}] * n


def test_bad_observation_names_the_shape():
    agent = PPOAgent(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET), 1)
    with pytest.raises(ValueError, match="local_map"):
        agent.begin_episode(0, {"local_map": np.zeros((4, 16, 16), np.uint8)})
    with pytest.raises(RuntimeError, match="begin_episode"):
        agent.act()


def test_seeded_network_is_reproducible_and_leaves_the_global_generator_alone():
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a = build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET, seed=3).get_weights()
    b = build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET, seed=3).get_weights()
    assert torch.equal(torch.random.get_rng_state(), before)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    c = build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET, seed=4).get_weights()
    assert not np.array_equal(a["fc.0.weight"], c["fc.0.weight"])


def test_checkpoint_weights_load_into_an_agent(tmp_path):
    from learner.checkpoint import load_latest, save_checkpoint
    from learner.ppo import PPOTrainConfig, PPOTrainer

    trainer = PPOTrainer(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET, seed=1), PPOTrainConfig())
    save_checkpoint(tmp_path, {"trainer": trainer.state_dict(), "learner_step": 0, "version": 0}, 0, keep=1)
    state, _ = load_latest(tmp_path)
    agent = PPOAgent(build_ppo_net(TINY_WORLD, TINY_ENV, TINY_NET, seed=2), 1)
    load_trainer_weights(agent, state["trainer"])
    for k, v in trainer.get_weights().items():
        np.testing.assert_array_equal(agent.net.get_weights()[k], v)
    with pytest.raises(KeyError, match="model"):
        load_trainer_weights(agent, {})


def test_a_time_limit_end_stores_the_value_of_the_state_after_it():
    """The fake envs are truncated by the clock: the step that ends each episode carries V(last observation)
    under the state after the step (the bootstrap GAE uses); every other step stores 0."""
    agent, layout, segments, _ = _play()
    finals = _play.finals
    assert len(finals) >= 4 and all("bootstrap_value" in extra for _, extra in finals)
    assert any(abs(float(extra["bootstrap_value"])) > 0 for _, extra in finals)
    decoded = [decode_segment(encode_segment(seg)) for seg in segments]
    ends = [(seg["bootstrap_value"], seg["episode_end"], seg["valid"]) for seg in decoded]
    for boot, end, valid in ends:
        assert np.all(boot[~(end & valid)] == 0)
        assert np.all(boot[end & valid] != 0)
