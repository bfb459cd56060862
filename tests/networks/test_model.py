import numpy as np
import pytest
import torch

from learner.config import load_preset
from shared.config import ConfigError, from_dict
from shared.networks import (
    ModelConfig,
    ObservationConfig,
    build_model,
    build_observation,
    collate,
    make_recurrent_fn,
    parameter_count,
    root_inference,
)

MODES = ["scan", "rgb", "map"]


def small_cfg(kind="slamuzero", mode="scan", **kw):
    obs = ObservationConfig(mode=mode, map_size=16, rgb_size=16, frames=4, patch_rows=8, patch_cols=10,
                            patch_resolution_m=0.25, pose_scale_m=12.0)
    return ModelConfig(
        kind=kind,
        num_actions=16,
        observation=obs,
        hidden_channels=8,
        hidden_size=4,
        encoder_channels=8,
        head_channels=4,
        fc_hidden=16,
        dynamics_blocks=1,
        **kw,
    )


def random_obs(model, b, seed=0):
    """b observations: even ones at an episode start, odd ones after an interval of 1..6 frames with a carry."""
    rng = np.random.default_rng(seed)
    spec = model.spec
    out = []
    for i in range(b):
        pose = np.array([rng.uniform(3, 9), rng.uniform(3, 9), rng.uniform(-3, 3)], np.float32)
        env = {
            "agent_map": rng.integers(0, 2, (2, 32, 32)).astype(np.uint8),
            "pose": pose,
            "rgb": rng.integers(0, 255, (24, 24, 3)).astype(np.uint8),
            "scan_patch": rng.integers(0, 3, (spec.patch_rows, spec.patch_cols)).astype(np.uint8),
        }
        if i % 2 == 0:
            out.append(build_observation(None, env, None, spec))
            continue
        n = int(rng.integers(1, 7))
        frames = {
            "odometry": (pose + np.cumsum(rng.normal(0, 0.1, (n, 3)), 0)).astype(np.float32),
            "scan_patch": rng.integers(0, 3, (n, spec.patch_rows, spec.patch_cols)).astype(np.uint8),
            "rgb": rng.integers(0, 255, (n, 24, 24, 3)).astype(np.uint8),
            "action": rng.integers(0, 3, n).astype(np.int8),
            "collision": np.zeros(n, bool),
        }
        carry = {
            "map": rng.random((2, 16, 16)).astype(np.float32),
            "pose": pose + 0.05,
            "odom": pose,
            "ego": rng.random((2, spec.patch_rows, spec.patch_cols)).astype(np.float32),
        }
        out.append(build_observation(frames, env, carry, spec))
    return out


@pytest.mark.parametrize("kind", ["slamuzero", "muzero"])
@pytest.mark.parametrize("mode", MODES)
def test_inference_shapes_and_hidden_range(kind, mode):
    torch.manual_seed(0)
    model = build_model(small_cfg(kind, mode)).eval()
    torch.set_grad_enabled(False)
    try:
        _check_inference(model, kind)
    finally:
        torch.set_grad_enabled(True)


def _check_inference(model, kind):
    obs = random_obs(model, 5)
    out = model.initial_inference(collate(obs, model.spec))
    value, reward, logits, hidden, slam = out
    assert value.shape == (5,) and logits.shape == (5, 16) and hidden.shape == (5, 8, 4, 4)
    assert torch.equal(reward, torch.zeros(5))
    assert float(hidden.amin()) == 0.0 and float(hidden.flatten(1).amax(1).min()) == pytest.approx(1.0)
    nxt = model.recurrent_inference(hidden, torch.arange(5))
    assert nxt.hidden.shape == hidden.shape and float(nxt.hidden.amax()) <= 1.0 and float(nxt.hidden.amin()) >= 0
    if kind == "slamuzero":
        map_prob, pose = slam
        assert map_prob.shape == (5, 2, 16, 16) and pose.shape == (5, 3)
        if model.spec.registers:  # the root's map is the registered one, fused with the carried map
            prev = torch.as_tensor(np.stack([o["prev_map"] for o in obs])).float()
            assert (map_prob >= prev - 1e-6).all() and float(map_prob.max()) <= 1.0
        else:
            assert torch.allclose(model.decode_map(hidden), map_prob)
        assert nxt.slam is not None
    else:
        assert slam is None and model.slam is None
        with pytest.raises(ValueError):
            model.decode_map(hidden)


@pytest.mark.parametrize("kind, mode", [("slamuzero", "scan"), ("slamuzero", "rgb"), ("muzero", "scan")])
def test_batched_equals_one_by_one(kind, mode):
    torch.manual_seed(0)
    model = build_model(small_cfg(kind, mode)).eval()
    obs = random_obs(model, 4)
    with torch.no_grad():
        batched = model.initial_inference(collate(obs, model.spec))
        rec = model.recurrent_inference(batched.hidden, np.array([0, 3, 7, 15]))
        for i in range(4):
            single = model.initial_inference(collate([obs[i]], model.spec))
            assert torch.allclose(single.policy_logits[0], batched.policy_logits[i], atol=1e-5)
            one = model.recurrent_inference(single.hidden, np.array([[0, 3, 7, 15][i]]))
            assert torch.allclose(one.value[0], rec.value[i], atol=1e-5)
            if kind == "slamuzero":
                assert torch.allclose(single.slam[0][0], batched.slam[0][i], atol=1e-5)  # the registered map
                assert torch.allclose(single.slam[1][0], batched.slam[1][i], atol=1e-5)
                assert torch.allclose(one.slam[0][0], rec.slam[0][i], atol=1e-5)


def test_actions_change_the_dynamics():
    torch.manual_seed(0)
    model = build_model(small_cfg()).eval()
    out = model.initial_inference(collate(random_obs(model, 1), model.spec))
    h = out.hidden.expand(16, -1, -1, -1)
    with torch.no_grad():
        nxt = model.recurrent_inference(h, torch.arange(16)).hidden
    assert len({tuple(np.round(x.flatten().numpy(), 5)) for x in nxt}) == 16


def test_position_plane_puts_the_robot_on_its_cell():
    from shared.networks.blocks import position_plane

    # pose4 = (x / extent, y / extent, sin, cos): x picks the column, y the row
    pose4 = torch.tensor([[0.35, 0.85, 0.0, 1.0], [0.95, 0.05, 1.0, 0.0]])  # cell centres
    planes = position_plane(pose4, 10)
    assert planes.shape == (2, 1, 10, 10)
    assert [divmod(int(p.argmax()), 10) for p in planes] == [(8, 3), (0, 9)]
    assert float(planes.max()) == pytest.approx(1.0)
    assert float(planes[0, 0, 8, 5]) == pytest.approx(np.exp(-0.5 * 4))  # two cells away: sigma is one cell


@pytest.mark.parametrize("kind", ["slamuzero", "muzero"])
@pytest.mark.parametrize("mode", MODES)
def test_position_plane_option(kind, mode):
    torch.manual_seed(0)
    plain = build_model(small_cfg(kind, mode))
    model = build_model(small_cfg(kind, mode, pose_position_plane=True)).eval()
    # one extra input channel in h (and in f for SLAMuZero); the default keeps the old weight shapes
    extra = {k for k, v in model.state_dict().items() if v.shape != plain.state_dict()[k].shape}
    assert extra and all(k.startswith(("representation.", "prediction.")) for k in extra)
    obs = random_obs(model, 2)
    shift = np.float32([3.0, -2.0, 0.0])
    if mode == "map":
        moved = [dict(o, pose=o["pose"] + shift) for o in obs]
    elif kind == "slamuzero":  # the belief moves with everything it was composed from
        moved = [dict(o, prev_pose=o["prev_pose"] + shift, prev_odom=o["prev_odom"] + shift,
                      frame_odom=o["frame_odom"] + shift) for o in obs]
    else:
        moved = [dict(o, frame_odom=o["frame_odom"] + shift) for o in obs]
    with torch.no_grad():
        a = model.initial_inference(collate(obs, model.spec))
        b = model.initial_inference(collate(moved, model.spec))
    assert a.hidden.shape == b.hidden.shape and not torch.allclose(a.hidden, b.hidden)


def test_search_adapters_return_numpy():
    model = build_model(small_cfg()).eval()
    root = root_inference(model, random_obs(model, 3))  # numpy observations are collated on the fly
    assert root.prior_logits.shape == (3, 16) and root.value.dtype == np.float32
    assert root.map_prob.shape == (3, 2, 16, 16) and root.pose.shape == (3, 3)
    assert root.frame_ego.shape == (3, 4, 2, 8, 10) and root.frame_pose.shape == (3, 4, 3)
    fn = make_recurrent_fn(model, discount=0.97)
    reward, disc, logits, value, emb = fn(root.embedding, np.array([1, 2, 3]))
    for arr, shape in ((reward, (3,)), (disc, (3,)), (logits, (3, 16)), (value, (3,))):
        assert isinstance(arr, np.ndarray) and arr.shape == shape and arr.dtype == np.float32
    assert np.allclose(disc, 0.97) and torch.is_tensor(emb) and not emb.requires_grad


def test_presets_build_with_expected_sizes():
    counts = {}
    for name in ("tiny", "cpu", "paper"):
        model_cfg, learner_cfg = load_preset(name)
        model = build_model(model_cfg)
        counts[name] = parameter_count(model)
        assert learner_cfg.unroll_steps >= 1
    paper, _ = load_preset("paper")
    assert (paper.hidden_channels, paper.hidden_size, paper.dynamics_blocks) == (64, 16, 8)
    assert paper.observation.mode == "rgb" and paper.observation.rgb_size == 256
    cpu, _ = load_preset("cpu")
    assert (cpu.hidden_channels, cpu.hidden_size, cpu.dynamics_blocks) == (32, 8, 2)
    assert cpu.observation.mode == "scan" and load_preset("tiny")[0].observation.mode == "scan"
    assert counts["tiny"] < counts["cpu"] < counts["paper"]


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="observation.map_size"):
        ModelConfig(observation=ObservationConfig(map_size=48), hidden_size=8)
    with pytest.raises(ConfigError, match="action_encoding"):
        ModelConfig(num_actions=10)
    with pytest.raises(ConfigError, match="observation.frames"):
        from_dict(ModelConfig, {"observation": {"frames": 0}}, "model")
    with pytest.raises(ConfigError, match="model.hiden_size"):
        from_dict(ModelConfig, {"hiden_size": 4}, "model")
    with pytest.raises(ConfigError, match="preset 'nope'"):
        load_preset("nope")
    with pytest.raises(ConfigError, match="rgb_size"):
        ModelConfig(observation=ObservationConfig(mode="rgb", rgb_size=48))
    with pytest.raises(ConfigError, match="mapper.train_frames"):
        from_dict(ModelConfig, {"mapper": {"train_frames": -1}}, "model")


def test_decoder_channels_narrow_only_q_s_map_deconvolutions():
    """model.decoder_channels: 0 (the default) keeps q as it was (encoder_channels wide: old checkpoints load);
    a narrower q has fewer parameters only in its map head and decodes maps of the same shape."""
    base = build_model(small_cfg())
    same = build_model(small_cfg(decoder_channels=8))  # = encoder_channels
    assert {k: v.shape for k, v in base.state_dict().items()} == {k: v.shape for k, v in same.state_dict().items()}
    narrow = build_model(small_cfg(decoder_channels=4))
    a, b = base.state_dict(), narrow.state_dict()
    assert a.keys() == b.keys()
    changed = {k for k in a if a[k].shape != b[k].shape}
    assert changed and all(".map_head." in k for k in changed), changed
    assert parameter_count(narrow) < parameter_count(base)
    obs = collate(random_obs(narrow, 3), narrow.spec)
    out = narrow.initial_inference(obs)
    ref = base.initial_inference(collate(random_obs(base, 3), base.spec))
    assert out.slam[0].shape == ref.slam[0].shape
    step = narrow.recurrent_inference(out.hidden, torch.tensor([0, 5, 15]))
    assert step.slam[0].shape == ref.slam[0].shape
    with pytest.raises(ConfigError, match="model.decoder_channels"):
        from_dict(ModelConfig, {"decoder_channels": -1}, "model")
