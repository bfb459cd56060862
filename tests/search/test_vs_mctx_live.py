"""Side by side with a live mctx (the ``bench`` extra) on settings the reference file lacks: max_depth
binding, A=256, other constants. Slow (mctx compiles each call); run with ``-m slow``."""

from __future__ import annotations

import functools
import os

import numpy as np
import pytest

from shared.search import MinMax, gumbel_muzero_policy, muzero_policy
from shared.search.toy_model import ToyModel

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def mx():
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    jax = pytest.importorskip("jax")
    mctx = pytest.importorskip("mctx")
    return jax, jax.numpy, mctx


CASES = [
    ("muzero", 64, 50, 3, False, {}),
    ("muzero", 64, 50, 2, True, {"pb_c_init": 25.0}),
    ("muzero", 64, 50, 4, True, {"minmax": True}),
    ("muzero", 256, 100, None, False, {"pb_c_init": 5.0, "pb_c_base": 500.0}),
    ("gumbel", 64, 50, 2, True, {}),
    ("gumbel", 64, 40, None, True, {"max_num_considered_actions": 4}),
    ("gumbel", 256, 100, 3, False, {"max_num_considered_actions": 32}),
]


@pytest.mark.parametrize("policy, A, S, max_depth, masked, kw", CASES)
def test_equal_to_live_mctx(mx, policy, A, S, max_depth, masked, kw):
    jax, jnp, mctx = mx
    kw = dict(kw)
    B, seed = 16, A + S
    model = ToyModel.random(A, seed=seed)
    emb = np.random.default_rng(seed + 1).standard_normal((B, 16)).astype(np.float32)
    root = model.root(emb)
    invalid = (np.random.default_rng(seed + 2).random((B, A)) < 0.3) if masked else None
    params = {k: jnp.asarray(getattr(model, k)) for k in ("W_emb", "A_emb", "W_logits", "w_value", "w_reward")}

    def recurrent(p, key, a, e):
        nxt = jnp.tanh(e @ p["W_emb"] + p["A_emb"][a])
        out = mctx.RecurrentFnOutput(
            reward=jnp.tanh(nxt @ p["w_reward"]),
            discount=jnp.full(a.shape, 0.997, jnp.float32),
            prior_logits=nxt @ p["W_logits"],
            value=jnp.tanh(nxt @ p["w_value"]),
        )
        return out, nxt

    jroot = mctx.RootFnOutput(
        prior_logits=jnp.asarray(root.prior_logits), value=jnp.asarray(root.value), embedding=jnp.asarray(emb)
    )
    jinv = None if invalid is None else jnp.asarray(invalid.astype(np.float32))
    key = jax.random.PRNGKey(0)
    rng = np.random.default_rng(0)
    if policy == "muzero":
        minmax = kw.pop("minmax", False)
        jq = {"qtransform": functools.partial(mctx.qtransform_by_min_max, min_value=-1, max_value=1)} if minmax else {}
        ref = mctx.muzero_policy(
            params,
            key,
            jroot,
            recurrent,
            S,
            invalid_actions=jinv,
            max_depth=max_depth,
            dirichlet_fraction=0.0,
            **jq,
            **kw,
        )
        out = muzero_policy(
            root,
            model,
            S,
            rng,
            invalid,
            max_depth,
            dirichlet_fraction=0.0,
            qtransform=MinMax(-1.0, 1.0) if minmax else None,
            **kw,
        )
    else:
        ref = mctx.gumbel_muzero_policy(
            params, key, jroot, recurrent, S, invalid_actions=jinv, max_depth=max_depth, gumbel_scale=0.0, **kw
        )
        out = gumbel_muzero_policy(root, model, S, rng, invalid, max_depth, gumbel_scale=0.0, **kw)
        np.testing.assert_array_equal(out.action, np.asarray(ref.action))
    summary = ref.search_tree.summary()
    np.testing.assert_array_equal(out.summary.visit_counts, np.asarray(summary.visit_counts))
    np.testing.assert_allclose(out.action_weights, np.asarray(ref.action_weights), atol=1e-5)
    np.testing.assert_allclose(out.summary.value, np.asarray(summary.value), atol=1e-4)
    np.testing.assert_allclose(out.summary.qvalues, np.asarray(summary.qvalues), atol=1e-4)
