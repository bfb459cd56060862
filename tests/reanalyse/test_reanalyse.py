"""Reanalysed targets against a recomputation by hand, for a fixed model, from the same stored observations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from learner.reanalyse import Reanalyser, reanalysis_search_config
from learner.reanalyse_config import ReanalyseConfig
from learner.reanalyse_cutter import ReanalyseCutter
from learner.window_cutter import WindowCutter, split_meta
from shared.networks.model import build_model
from shared.networks.search_adapter import make_recurrent_fn, root_inference
from shared.search import RootFnOutput, SearchConfig, run_search
from shared.types import SegmentLayout

from .helpers import observation_at, segment, tiny_setup

SEARCH = SearchConfig(num_simulations=6)


def _windows(layout: SegmentLayout, seed: int = 0, count: int = 9):
    rng = np.random.default_rng(seed)
    segs = []
    for i in range(count):  # plain, episode end inside the window span, data that stops early
        kind = i % 3
        segs.append(segment(layout, rng, end_at=9 if kind == 1 else None, valid_until=11 if kind == 2 else None,
                            version=i))
    starts = np.array([i % layout.length for i in range(count)])
    return segs, starts


def _is_real(seg: dict, t: int, k: int) -> bool:
    """Step k of the window at t is real: the state exists and no episode ended in [t, t + k - 1]."""
    j = t + k
    return j < len(seg["valid"]) and bool(seg["valid"][j]) and not seg["episode_end"][t:j].any()


def _z(seg: dict, j: int, n: int, discount: float, value_at) -> float:
    """The n-step return of learner/targets.py, step by step, with bootstrap values from ``value_at(index)``."""
    total, z, g = len(seg["valid"]), 0.0, 1.0
    for i in range(n):
        idx = j + i
        if seg["episode_end"][idx]:
            return z + g * float(seg["reward"][idx])
        if idx + 1 >= total or not seg["valid"][idx + 1]:
            return z + g * value_at(idx)
        z += g * float(seg["reward"][idx])
        g *= discount
    return z + g * value_at(j + n)


class _ByHand:
    """The fixed model, one observation at a time: root value and search (no root noise) at a stored step."""

    def __init__(self, model_cfg, weights, search_cfg, discount):
        import torch

        self.model = build_model(model_cfg).eval()
        self.model.load_state_dict({k: torch.as_tensor(v) for k, v in weights.items()})
        self.recurrent, self.search_cfg = make_recurrent_fn(self.model, discount), search_cfg

    def value(self, obs: dict) -> float:
        return float(root_inference(self.model, [obs]).value[0])

    def search(self, obs: dict) -> tuple[np.ndarray, float]:
        root = root_inference(self.model, [obs])
        out = run_search(self.search_cfg, RootFnOutput(root.prior_logits, root.value, root.embedding), self.recurrent,
                         None, np.random.default_rng(0))
        return out.action_weights[0], float(out.summary.value[0])


@pytest.mark.parametrize("value_source", ["network", "search"])
@pytest.mark.parametrize("tail_obs", [True, False])
def test_reanalysed_targets_equal_a_recomputation_by_hand(value_source, tail_obs):
    model_cfg, lcfg, layout, weights = tiny_setup(tail_obs=tail_obs)
    K, n, discount = lcfg.unroll_steps, lcfg.td_steps, lcfg.discount
    rcfg = ReanalyseConfig(fraction=0.5, value_source=value_source)
    segs, starts = _windows(layout)
    arrays = ReanalyseCutter(K, n, discount)(segs, starts, np.random.default_rng(1))
    plain = WindowCutter(K, n, discount)(segs, starts, np.random.default_rng(1))
    rean = Reanalyser(model_cfg, SEARCH, rcfg, K, n, discount)
    rean.set_target(7, weights)
    out, stats = rean.reanalyse(arrays)
    hand = _ByHand(model_cfg, weights, reanalysis_search_config(SEARCH, rcfg), discount)

    policy_fresh = value_fresh = booted = real_steps = 0
    for b, (seg, t) in enumerate(zip(segs, starts)):
        for k in range(K + 1):
            if not _is_real(seg, t, k):  # absorbing / unknown steps keep the plain window's targets
                assert out["target_value"][b, k] == plain["target_value"][b, k]
                np.testing.assert_array_equal(out["target_policy"][b, k], plain["target_policy"][b, k])
                continue
            real_steps += 1
            obs = observation_at(seg, layout, t + k)
            if obs is None:
                np.testing.assert_array_equal(out["target_policy"][b, k], seg["policy"][t + k])
            else:
                policy_fresh += 1
                np.testing.assert_allclose(out["target_policy"][b, k], hand.search(obs)[0], atol=1e-6)

            used: list[int] = []

            def value_at(idx: int, used=used, seg=seg) -> float:
                used.append(idx)
                o = observation_at(seg, layout, idx)
                if o is None:
                    return float(seg["root_value"][idx])
                return hand.value(o) if value_source == "network" else hand.search(o)[1]

            z = _z(seg, t + k, n, discount, value_at)
            booted += len(used)
            value_fresh += sum(observation_at(seg, layout, i) is not None for i in used)
            assert out["target_value"][b, k] == pytest.approx(z, abs=1e-5), (b, k)
    # every other field is the plain window's; the bookkeeping names the target weights
    windows, meta = split_meta(out)
    for name, value in plain.items():
        if name not in ("target_value", "target_policy"):
            np.testing.assert_array_equal(windows[name], value, err_msg=name)
    assert set(windows) == set(plain)
    assert (meta["target_version"] == 7).all()
    np.testing.assert_array_equal(meta["weight_version"], np.arange(len(segs)))
    assert stats["real_steps"] == real_steps and stats["policy_refreshed"] == policy_fresh
    assert stats["value_bootstrapped"] == booted and stats["value_refreshed"] == value_fresh
    if tail_obs:  # every position is stored: everything is refreshed
        assert policy_fresh == real_steps and value_fresh == booted
    else:  # core only (length 8): windows late in the core reach past it
        assert 0 < policy_fresh < real_steps and 0 < value_fresh < booted


def test_root_noise_and_simulation_overrides():
    cfg = reanalysis_search_config(SEARCH, ReanalyseConfig(fraction=0.1, num_simulations=3))
    assert (cfg.num_simulations, cfg.dirichlet_fraction, cfg.gumbel_scale) == (3, 0.0, 0.0)
    noisy = reanalysis_search_config(SEARCH, ReanalyseConfig(fraction=0.1, root_noise=True))
    assert noisy == SEARCH


def test_target_refresh_every_n_versions():
    model_cfg, lcfg, _, weights = tiny_setup()
    rean = Reanalyser(model_cfg, SEARCH, ReanalyseConfig(fraction=0.5, target_update_every=3), 3, 5, 0.99)

    class Variables:
        version = 0

        def get_variables(self):
            return self.version, weights

    v = Variables()
    taken = []
    for version in range(8):
        v.version = version
        if rean.refresh(v):
            taken.append(version)
    assert taken == [0, 3, 6] and rean.target_version == 6
    with pytest.raises(RuntimeError, match="no target weights"):
        Reanalyser(model_cfg, SEARCH, ReanalyseConfig(fraction=0.5), 3, 5, 0.99).reanalyse({})


def test_layout_stores_tail_observations_only_when_asked():
    model_cfg, _, layout, _ = tiny_setup(tail_obs=True)
    specs = layout.array_specs()
    for name, shape, _ in layout.obs_shapes:
        assert specs[f"tail_obs/{name}"][0] == (layout.tail, *shape)
    plain = dataclasses.replace(layout, tail_obs=False).array_specs()
    assert not any(k.startswith("tail_obs/") for k in plain)
    assert {k: v for k, v in specs.items() if not k.startswith("tail_obs/")} == plain
