import numpy as np
import pytest

from learner.targets import make_windows
from shared.types import SegmentLayout

LAYOUT = SegmentLayout(length=4, tail=6, num_actions=4, map_size=4, obs_shapes=(("pose", (3,), "float32"),))
G = 0.5


def segment(end_at=None, valid_until=None):
    n = LAYOUT.total
    rng = np.random.default_rng(0)
    seg = {name: np.zeros(shape, dtype) for name, (shape, dtype) in LAYOUT.array_specs().items()}
    seg["obs/pose"] = np.arange(4 * 3, dtype=np.float32).reshape(4, 3)
    seg["reward"] = 0.1 * (np.arange(n) + 1).astype(np.float32)  # r_i = 0.1 (i + 1)
    seg["root_value"] = (np.arange(n) + 10).astype(np.float32)  # v_i = i + 10
    seg["action"] = (np.arange(n) % 4).astype(np.int32)
    seg["policy"] = np.eye(4, dtype=np.float32)[np.arange(n) % 4]
    seg["true_map"] = rng.integers(0, 2, seg["true_map"].shape).astype(np.uint8)
    seg["true_pose"] = np.arange(n * 3, dtype=np.float32).reshape(n, 3)
    seg["valid"][:] = True
    if end_at is not None:
        seg["episode_end"][end_at] = True
        seg["valid"][end_at + 1 :] = False
        seg["reward"][end_at + 1 :] = 99.0  # garbage past the end must never be read
        seg["root_value"][end_at + 1 :] = 99.0
    if valid_until is not None:
        seg["valid"][valid_until:] = False
        seg["root_value"][valid_until:] = 99.0
    return seg


def r(i):
    return 0.1 * (i + 1)


def v(i):
    return i + 10.0


def test_window_crossing_core_into_tail():
    seg = segment()
    b = make_windows([seg], [3], K=2, n=3, discount=G)
    for k, j in enumerate((3, 4, 5)):
        z = r(j) + G * r(j + 1) + G**2 * r(j + 2) + G**3 * v(j + 3)
        assert b.target_value[0, k] == pytest.approx(z, rel=1e-6)
        assert np.array_equal(b.target_map[0, k], seg["true_map"][j])
        assert np.array_equal(b.target_pose[0, k], seg["true_pose"][j])
        assert np.array_equal(b.target_policy[0, k], seg["policy"][j])
    assert b.target_reward[0].tolist() == pytest.approx([0.0, r(3), r(4)])
    assert b.actions[0].tolist() == [3, 0]
    assert b.mask_reward[0].tolist() == [0, 1, 1]
    for m in (b.mask_value, b.mask_policy, b.mask_state):
        assert m[0].tolist() == [1, 1, 1]
    assert np.array_equal(b.obs["pose"][0], seg["obs/pose"][3])  # the observation at the window start


def test_bootstrap_shortens_when_the_segment_ends():
    b = make_windows([segment()], [3], K=2, n=5, discount=G)
    j = 5  # j + n = 10 = total: bootstrap from the last stored state, 9
    z = sum(G**i * r(j + i) for i in range(4)) + G**4 * v(9)
    assert b.target_value[0, 2] == pytest.approx(z, rel=1e-6)


def test_episode_end_inside_the_window_is_absorbing():
    b = make_windows([segment(end_at=4)], [3], K=3, n=3, discount=G, rng=np.random.default_rng(1))
    assert b.target_value[0].tolist() == pytest.approx([r(3) + G * r(4), r(4), 0.0, 0.0])  # no bootstrap
    assert b.mask_value[0].tolist() == [1, 1, 1, 1]  # absorbing values are trained towards 0
    assert b.target_reward[0].tolist() == pytest.approx([0.0, r(3), r(4), 0.0])
    assert b.mask_reward[0].tolist() == [0, 1, 1, 1]
    assert b.mask_policy[0].tolist() == [1, 1, 0, 0]  # policy masked after the end (target uniform)
    assert b.mask_state[0].tolist() == [1, 1, 0, 0]
    assert np.allclose(b.target_policy[0, 2:], 0.25)
    assert not b.target_map[0, 2:].any()
    assert b.actions[0, :2].tolist() == [3, 0] and 0 <= b.actions[0, 2] < 4


def test_end_at_the_window_start():
    b = make_windows([segment(end_at=2)], [2], K=2, n=4, discount=G)
    assert b.target_value[0].tolist() == pytest.approx([r(2), 0.0, 0.0])
    assert b.mask_reward[0].tolist() == [0, 1, 1]
    assert b.target_reward[0].tolist() == pytest.approx([0.0, r(2), 0.0])


def test_data_that_stops_without_an_end_is_masked():
    b = make_windows([segment(valid_until=6)], [3], K=3, n=2, discount=G)
    assert b.target_value[0, :3].tolist() == pytest.approx([r(3) + G * r(4) + G**2 * v(5), r(4) + G * v(5), v(5)])
    assert b.mask_value[0].tolist() == [1, 1, 1, 0]  # state 6 is unknown, not absorbing
    assert b.mask_reward[0].tolist() == [0, 1, 1, 1]  # reward after action 5 was stored
    assert b.mask_state[0].tolist() == [1, 1, 1, 0]


def test_batch_of_several_segments_and_weights():
    segs = [segment(), segment(end_at=5), segment(valid_until=7)]
    b = make_windows(segs, np.array([0, 1, 2]), K=5, n=10, discount=0.9, weights=[1.0, 0.5, 2.0])
    assert b.size == 3 and b.unroll_steps == 5
    assert b.target_value.shape == (3, 6) and b.target_map.shape == (3, 6, 2, 4, 4)
    assert b.weights.tolist() == [1.0, 0.5, 2.0]
    assert b.mask_state[1].tolist() == [1, 1, 1, 1, 1, 0]  # start 1, end after 5


def test_bad_windows_are_rejected():
    with pytest.raises(ValueError, match="outside the segment's core"):
        make_windows([segment()], [4], K=2, n=3, discount=G)
    seg = segment(valid_until=2)
    with pytest.raises(ValueError, match="not a valid step"):
        make_windows([seg], [3], K=2, n=3, discount=G)
    del seg["policy"]
    with pytest.raises(KeyError, match="policy"):
        make_windows([seg], [0], K=2, n=3, discount=G)
    with pytest.raises(ValueError, match="2 starts"):
        make_windows([segment()], [0, 1], K=2, n=3, discount=G)


def value_target(
    reward: np.ndarray,
    root_value: np.ndarray,
    valid: np.ndarray,
    end: np.ndarray,
    j: int,
    n: int,
    discount: float,
) -> float:
    """The n-step bootstrapped return at real index j (see the module docstring)."""
    total = len(valid)
    z, g = 0.0, 1.0
    for i in range(n):
        idx = j + i
        z += g * float(reward[idx])
        if end[idx]:
            return z
        nxt = idx + 1
        if nxt >= total or not valid[nxt]:  # data stops: bootstrap from the last stored state instead
            return z - g * float(reward[idx]) + g * float(root_value[idx])
        g *= discount
    return z + g * float(root_value[j + n])


def reference_window(seg, t, K, n, discount):
    """The step-by-step definition (module docstring): per k, real / absorbing / unknown."""
    valid, end, total = seg["valid"], seg["episode_end"], len(seg["valid"])
    rows, state = [], 0
    for k in range(K + 1):
        j = t + k
        reward, mask_reward = 0.0, 0.0
        if k > 0:
            if state == 0:
                reward, mask_reward = float(seg["reward"][j - 1]), 1.0
                state = 1 if end[j - 1] else (2 if j >= total or not valid[j] else 0)
            elif state == 1:
                mask_reward = 1.0
        z = value_target(seg["reward"], seg["root_value"], valid, end, j, n, discount) if state == 0 else 0.0
        rows.append((state, z, reward, mask_reward))
    return rows


@pytest.mark.parametrize("seed", range(5))
def test_vectorised_windows_match_the_step_by_step_definition(seed):
    rng = np.random.default_rng(seed)
    segs, starts = [], []
    for _ in range(40):
        seg = segment()
        seg["reward"] = rng.normal(size=LAYOUT.total).astype(np.float32)
        seg["root_value"] = rng.normal(size=LAYOUT.total).astype(np.float32)
        seg["episode_end"][:] = rng.random(LAYOUT.total) < 0.15
        stop = rng.integers(1, LAYOUT.total + 1)
        seg["valid"][stop:] = False
        segs.append(seg)
        starts.append(int(rng.integers(0, min(4, stop))))
    K, n = int(rng.integers(1, 6)), int(rng.integers(1, 8))
    b = make_windows(segs, starts, K=K, n=n, discount=0.9, rng=rng)
    for w, (seg, t) in enumerate(zip(segs, starts)):
        for k, (state, z, reward, mask_reward) in enumerate(reference_window(seg, t, K, n, 0.9)):
            assert b.mask_policy[w, k] == b.mask_state[w, k] == (state == 0)
            assert b.mask_value[w, k] == (state in (0, 1))
            assert b.target_value[w, k] == pytest.approx(z, rel=1e-5, abs=1e-6)
            assert b.target_reward[w, k] == pytest.approx(reward) and b.mask_reward[w, k] == mask_reward
            if state == 0:
                assert np.array_equal(b.target_map[w, k], seg["true_map"][t + k])
                assert np.array_equal(b.target_pose[w, k], seg["true_pose"][t + k])
                if k < K:
                    assert b.actions[w, k] == seg["action"][t + k]
            else:
                assert not b.target_map[w, k].any() and np.allclose(b.target_policy[w, k], 0.25)
