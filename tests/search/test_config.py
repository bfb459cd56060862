"""SearchConfig validation and the run_search dispatcher; sequential halving's schedule."""

from __future__ import annotations

import numpy as np
import pytest

from shared.config import ConfigError, from_dict, undocumented_fields
from shared.search import MinMax, SearchConfig, gumbel_muzero_policy, muzero_policy, run_search
from shared.search.qtransforms import CompletedByMixValue, ParentAndSiblings
from shared.search.seq_halving import considered_visits, considered_visits_table
from shared.search.toy_model import ToyModel
from tests.search.helpers import random_root


def test_fields_documented_and_defaults_match_mctx():
    assert undocumented_fields(SearchConfig) == []
    cfg = SearchConfig()
    assert (cfg.pb_c_init, cfg.pb_c_base, cfg.dirichlet_fraction, cfg.dirichlet_alpha) == (
        1.25,
        19652.0,
        0.25,
        0.3,
    )
    assert cfg.make_qtransform() == ParentAndSiblings()
    assert SearchConfig(policy="gumbel").make_qtransform() == CompletedByMixValue()
    assert SearchConfig(qtransform="min_max", qtransform_min_value=-2).make_qtransform() == MinMax(-2.0, 1.0)


@pytest.mark.parametrize(
    "data, key",
    [
        ({"num_simulations": 0}, "num_simulations"),
        ({"dirichlet_fraction": 1.5}, "dirichlet_fraction"),
        ({"max_depth": 0}, "max_depth"),
        ({"policy": "alphazero"}, "policy"),
        ({"qtransform": "softmax"}, "qtransform"),
        ({"qtransform_min_value": 2.0}, "qtransform_max_value"),
        ({"temperature_schedule": [[10, 1.0], [5, 0.5]]}, "temperature_schedule"),
        ({"num_simulation": 3}, "num_simulation"),
    ],
)
def test_bad_values_are_rejected_naming_the_field(data, key):
    with pytest.raises(ConfigError, match=key):
        from_dict(SearchConfig, data, prefix="search")


def test_temperature_schedule():
    cfg = from_dict(SearchConfig, {"temperature": 1.0, "temperature_schedule": [[100, 0.5], [200, 0.25]]})
    assert [cfg.temperature_at(s) for s in (0, 99, 100, 250)] == [1.0, 1.0, 0.5, 0.25]


@pytest.mark.parametrize("policy", ["muzero", "gumbel"])
def test_run_search_dispatches(policy):
    model = ToyModel.random(8, seed=1)
    root = random_root(model, 4)
    invalid = np.zeros((4, 8), bool)
    invalid[:, 3] = True
    cfg = SearchConfig(policy=policy, num_simulations=12, max_depth=4, max_num_considered_actions=4)
    out = run_search(cfg, root, model, invalid, np.random.default_rng(2))
    if policy == "muzero":
        ref = muzero_policy(root, model, 12, np.random.default_rng(2), invalid, 4)
    else:
        ref = gumbel_muzero_policy(root, model, 12, np.random.default_rng(2), invalid, 4, max_num_considered_actions=4)
    np.testing.assert_array_equal(out.summary.visit_counts, ref.summary.visit_counts)
    np.testing.assert_array_equal(out.action, ref.action)
    assert out.tree.max_tree_depth <= 4


def test_sequential_halving_schedule_matches_mctx_values():
    # Values produced by mctx v0.0.71's get_sequence_of_considered_visits.
    assert considered_visits(4, 8) == [0, 0, 0, 0, 1, 1, 2, 2]
    assert considered_visits(3, 10) == [0, 0, 0, 1, 1, 2, 2, 3, 3, 4]
    assert considered_visits(16, 30) == [0] * 16 + [1] * 8 + [2] * 4 + [3, 3]
    assert considered_visits(1, 4) == [0, 1, 2, 3]
    table = considered_visits_table(16, 30)
    assert table.shape == (17, 30) and table.dtype == np.float32 and not table.flags.writeable
