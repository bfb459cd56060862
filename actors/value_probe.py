"""Does the model rank goals the way the world does? The value probe's parts, below deploy/ and benchmarks/.

At a probed decision every goal is tried on a copy of the environment (its true coverage gain, optionally
plus ``horizon`` nearest-frontier decisions after it) and compared with the model's r(s, a), Q = r + discount
* v(s') (v(s') shrunk toward v(s) as the search's ``leaf_value_weight`` does) and prior (Spearman rho; the
regret of each ranking's pick). ``benchmarks/value_probe.py`` is the CLI;
the evaluator runs a small :class:`ValueProbe` during training (``run.probe_every_steps``)::

    probe = ValueProbe(agent_1env, make_env, plans, episodes=2, steps=500, every=4, discount=0.99)
    probe.run()      # {"rho_reward", "rho_q", "rho_prior", "regret_*", "roots", "coverage", "root_value_corr", ...}

Ground truth (the copies' true gains) only scores the model here; the agent acts as in evaluation.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..n-1 with ties averaged (the true gains tie often: many goals gain nothing)."""
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x), float)
    r[order] = np.arange(len(x), dtype=float)
    for v in np.unique(x):
        tie = x == v
        if tie.sum() > 1:
            r[tie] = r[tie].mean()
    return r


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = ranks(np.asarray(a, float)), ranks(np.asarray(b, float))
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def true_outcomes(env: Any, step_kwargs: dict | None, actions: np.ndarray, horizon: int, discount: float,
                  draws: int = 1, infos: list | None = None, futures: list | None = None) -> np.ndarray:
    """Coverage gain of each goal from copies of ``env`` (plus ``horizon`` frontier decisions), each copy
    stepped as the agent's real step is: with ``step_kwargs``, the keywords of the agent's step (a slam agent's
    planning map and pose correction; None: the env's own map and pose). With ``draws`` > 1: [draws, A], draw
    0 the copy's own noise stream, each later draw another (``reseed_noise``). ``infos``, when given, receives
    draw 0's step info of each goal (planner status, low-level steps), and ``futures`` its discounted gains after
    the goal (the frontier decisions' part of the outcome; 0 with horizon 0)."""
    kwargs = dict(step_kwargs or {})
    if draws > 1:
        return np.stack([_outcomes(env, kwargs, actions, horizon, discount, d, infos if d == 0 else None,
                                   futures if d == 0 else None) for d in range(draws)])
    return _outcomes(env, kwargs, actions, horizon, discount, 0, infos, futures)


def _outcomes(env: Any, kwargs: dict, actions: np.ndarray, horizon: int, discount: float,
              draw: int, infos: list | None = None, futures: list | None = None) -> np.ndarray:
    out = np.zeros(len(actions))
    for i, a in enumerate(actions):
        e = copy.deepcopy(env)
        if draw > 0:
            e.reseed_noise([draw, i])
        gain, future, info = step_branch(e, int(a), kwargs, horizon, discount)
        if infos is not None:
            infos.append(info)
        if futures is not None:
            futures.append(future)
        out[i] = gain + future
    return out


def step_branch(e: Any, action: int, kwargs: dict, horizon: int, discount: float) -> tuple[float, float, dict]:
    """Step ``e`` (a copy: it is consumed) to goal ``action``, then ``horizon`` nearest-frontier decisions:
    (the goal's gain, the discounted gains after it, sum over k >= 1 of discount**k * gain_k, its step info)."""
    from shared.world.baselines import FrontierAgent

    _, gain, term, trunc, info = e.step(action, **kwargs)
    future, k = 0.0, 1
    if horizon > 0 and not (term or trunc):
        follow = FrontierAgent(seed=0)
        follow.reset(e)
        obs: dict = {}  # the frontier agent reads the env (its map and last_info), not the observation
        for _ in range(horizon):
            _, g, term, trunc, _ = e.step(follow.act(obs, e))
            future += discount**k * float(g)
            k += 1
            if term or trunc:
                break
    return float(gain), future, info


def model_predictions(model: Any, x: dict, discount: float, leaf_value_weight: float = 1.0) -> dict[str, np.ndarray]:
    """The prior and, for every goal at once, r(s, a), discount * v(s') and the search's depth-one Q:
    r + discount * (w * v(s') + (1 - w) * v(s)), w = ``leaf_value_weight`` (``search``); the decoded map."""
    root = model.initial([x])
    a = root.prior_logits.shape[1]
    emb = root.embedding
    emb = emb.expand(a, *emb.shape[1:]).contiguous() if hasattr(emb, "expand") else np.repeat(emb, a, 0)
    reward, _, _, value, _ = model.recurrent_fn()(emb, np.arange(a))
    logits = root.prior_logits[0].astype(np.float64)
    prior = np.exp(logits - logits.max())
    reward, next_value = np.asarray(reward, float), discount * np.asarray(value, float)
    root_value = discount * float(np.asarray(root.value, float).reshape(-1)[0])
    out = {
        "prior": prior / prior.sum(),
        "reward": reward,
        "next_value": next_value,
        "q": reward + leaf_value_weight * next_value + (1.0 - leaf_value_weight) * root_value,
        "map": None if root.map_estimate is None else root.map_estimate[0],
    }
    if "goal_gains" in x:  # model.gain_input: how well the input itself ranks, next to what the model makes of it
        out["estimate"] = np.asarray(x["goal_gains"], float)
        dynamics = getattr(getattr(model, "net", None), "dynamics", None)
        if getattr(dynamics, "gain_read", None) is not None:  # model.gain_read: r without the read-out too
            with dynamics.read_off():
                out["reward_noread"] = np.asarray(model.recurrent_fn()(emb, np.arange(a))[0], float)
    return out


def goal_features(env: Any, infos: list) -> dict[str, list]:
    """Per goal, for reading a probe's rows (which goals does a ranking get wrong?): the distance from the
    believed pose (m), the fraction of the goal's grid block the agent's own map has explored, the fraction
    that is explorable in truth (scoring only: never an input), and the copy's planner status and low-level
    steps (draw 0)."""
    from shared.world.goal_gain import _coarse, _true_masks

    world = env.world
    res, size, g = float(world.grid.resolution), int(world.grid.size), int(env.cfg.grid)
    block = size // g
    _, explored = env.planning_masks()
    r, c = env.robot_rc()
    outside, unexplored = _true_masks(world, 1)  # the truth on the map grid, resampled once
    inside = _coarse(~outside, block, "mean")  # per goal block: explorable, and explorable but unexplored
    true_unexplored = _coarse(unexplored > 0, block, "mean")
    known = _coarse(explored, block, "mean")
    cells = np.array([env.goal_cell(a) for a in range(env.num_actions)], float)
    return {
        "dist_m": np.round(np.hypot(cells[:, 0] - r, cells[:, 1] - c) * res, 2).tolist(),
        "known_frac": np.round(known.reshape(-1), 3).tolist(),
        "true_inside_frac": np.round(inside.reshape(-1), 3).tolist(),
        "true_unexplored_frac": np.round(true_unexplored[:g, :g].reshape(-1), 3).tolist(),
        "planner": [str(i.get("planner", "")) for i in infos],
        "low_level_steps": [int(i.get("low_level_steps", 0)) for i in infos],
    }


def per_goal_arrays(pred: dict, gain: np.ndarray, valid: np.ndarray) -> dict[str, list]:
    """The root's per-goal numbers as lists (``--per-goal`` rows): the true gain (mean over draws, and each
    draw), each prediction, and the valid mask."""
    out: dict[str, list] = {"valid": valid.astype(int).tolist(),
                            "gain": np.round(gain.mean(0) if gain.ndim == 2 else gain, 6).tolist()}
    if gain.ndim == 2:
        out["gain_draws"] = np.round(gain, 6).tolist()
    for key in ("reward", "q", "prior", "estimate", "next_value", "reward_noread"):
        if key in pred:
            out[key] = np.round(np.asarray(pred[key], float), 6).tolist()
    return out


def probe_root(pred: dict, gain: np.ndarray, valid: np.ndarray, chosen: int) -> dict:
    """Ranks and regrets against ``gain`` [A], or its mean over noise draws [draws, A] (then also
    ``rho_retest``: how one draw ranks another, the ceiling noise puts on any one-draw ranking)."""
    retest = None
    if gain.ndim == 2:
        retest = spearman(gain[0][valid], gain[1][valid])
        gain = gain.mean(0)
    g = gain[valid]
    best = float(g.max())
    row: dict[str, Any] = {"true_best": best, "true_mean": float(g.mean()), "valid": int(valid.sum())}
    for key in ("reward", "q", "prior", "estimate"):
        if key not in pred:
            continue
        p = pred[key][valid]
        row[f"rho_{key}"] = spearman(p, g)
        row[f"regret_{key}"] = best - float(g[int(np.argmax(p))])
        # the true gain of the ranking's top 5 above the mean goal's, and of its bottom 5 below it: a ranking
        # can correlate with the gains by finding the worthless goals while its top picks are no better
        order = np.argsort(-p, kind="stable")
        row[f"lift5_{key}"] = float(g[order[:5]].mean() - g.mean())
        row[f"drop5_{key}"] = float(g.mean() - g[order[-5:]].mean())
    row["regret_search"] = best - float(gain[chosen])
    row["regret_random"] = best - float(g.mean())
    # the reward head's spread across goals next to the true spread (a head that ignores the goal has ~0)
    r = pred["reward"][valid]
    row["reward_pred_mean"], row["reward_pred_std"] = float(r.mean()), float(r.std())
    row["gain_std"] = float(g.std())
    # discount * v(s'): its spread across goals next to r's (a flat, noisy v can undo r's ranking in Q)
    row["next_value_std"] = float(pred["next_value"][valid].std())
    if "reward_noread" in pred:
        # model.gain_read: the read-out's part of r (its spread across goals, and its slope per m2 of the
        # estimate, which its start calibrates), and how r ranks without it
        part, est = r - pred["reward_noread"][valid], pred["estimate"][valid]
        row["read_std"] = float(part.std())
        row["read_slope_per_m2"] = float(np.polyfit(est, part, 1)[0]) if est.std() > 0 else 0.0
        row["rho_reward_noread"] = spearman(pred["reward_noread"][valid], g)
    if retest is not None:
        row["rho_retest"] = retest
    return row


def future_figures(pred: dict, future: np.ndarray, valid: np.ndarray) -> dict:
    """With a horizon: how discount * v(s') ranks the gains after each goal (``rho_next_value_future``; the
    target of learner.aux_losses:BranchValueLoss), and those gains' spread next to v's (``future_std``)."""
    f = future[valid]
    return {"rho_next_value_future": spearman(pred["next_value"][valid], f), "future_std": float(f.std())}


class ProbingAgent:
    """One env's MuZeroAgent, probing every ``every``-th root before the real (searched, greedy) decision.
    ``env_of`` is a list whose last entry is the env the agent plays (the probe's make_env appends it)."""

    num_envs = 1

    def __init__(self, inner: Any, env_of: list, every: int, horizon: int, discount: float, rows: list,
                 episodes: list, draws: int = 1, leaf_value_weight: float = 1.0, per_goal: bool = False) -> None:
        self.inner, self.env_of, self.every, self.horizon, self.discount = inner, env_of, every, horizon, discount
        self.draws, self.leaf_value_weight, self.per_goal = draws, leaf_value_weight, per_goal
        self.rows, self.episodes = rows, episodes
        self.num_actions = inner.num_actions
        self.n, self.values, self.rewards = 0, [], []

    def set_weights(self, weights: Any) -> None:
        self.inner.set_weights(weights)

    def begin_episode(self, e: int, env_obs: dict) -> None:
        self.inner.begin_episode(e, env_obs)
        self.n, self.values, self.rewards = 0, [], []
        self.episodes.append({"values": self.values, "rewards": self.rewards})

    def act(self, greedy: bool = True, temperature: float = 1.0) -> Any:
        probe = self.n % self.every == 0
        x = self.inner.current_observation(0)
        pred = model_predictions(self.inner.model, x, self.discount, self.leaf_value_weight) if probe else None
        valid = self.inner.valid_actions(0)
        step = self.inner.act(greedy=True)  # the real decision (search, cooldown mask), as in eval
        action = int(step.actions[0])
        self.values.append(float(self.inner.last_root_value[0]))
        if probe and valid.any():
            infos: list | None = [] if self.per_goal else None
            futures: list = []
            env = self.env_of[-1]
            # each copy steps with the real step's keywords (its planning map and believed pose)
            gain = true_outcomes(env, step.env_kwargs[0], np.arange(len(valid)), self.horizon, self.discount,
                                 self.draws, infos, futures)
            row = {"episode": len(self.episodes) - 1, "decision": self.n, **probe_root(pred, gain, valid, action)}
            if self.horizon > 0:  # what v(s') should rank: the discounted gains after each goal (draw 0's)
                row.update(future_figures(pred, np.asarray(futures, float), valid))
            if self.per_goal:  # the env is still at the root: evaluate_agent steps it after act returns
                row["per_goal"] = {**per_goal_arrays(pred, gain, valid), **goal_features(env, infos or []),
                                   "chosen": action}
            self.rows.append(row)
        self.n += 1
        return step

    def observe(self, e: int, env_obs: dict, reward: float, done: bool, info: dict) -> None:
        self.rewards.append(float(reward))
        self.inner.observe(e, env_obs, reward, done, info)

    def episode_summary(self, e: int) -> dict:
        return self.inner.episode_summary(e)


class OneStepOracle:
    """Picks the goal with the largest true gain (from copies of the env): a reference, not an agent."""

    def __init__(self, horizon: int, discount: float, seed: int = 0) -> None:
        self.horizon, self.discount, self.rng = horizon, discount, np.random.default_rng(seed)

    def reset(self, env: Any) -> None:
        pass

    def act(self, obs: dict, env: Any) -> int:
        gain = true_outcomes(env, None, np.arange(env.num_actions), self.horizon, self.discount)
        return int(self.rng.choice(np.flatnonzero(gain >= gain.max() - 1e-12)))


def discounted_returns(rewards: list[float], discount: float) -> np.ndarray:
    out, acc = np.zeros(len(rewards)), 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + discount * acc
        out[t] = acc
    return out


def summarize_probe(rows: list[dict], episodes: list[dict], results: list, discount: float) -> dict:
    """Means over the probed roots, the episodes' coverage and root value vs the realised discounted return."""
    def mean(key: str) -> float | None:
        v = np.array([r[key] for r in rows], float)
        v = v[np.isfinite(v)]
        return float(v.mean()) if v.size else None

    values = np.concatenate([np.array(e["values"][: len(e["rewards"])]) for e in episodes])
    returns = np.concatenate([discounted_returns(e["rewards"], discount) for e in episodes])
    keys = [k for k in rows[0] if k not in ("episode", "decision", "per_goal")] if rows else []
    return {
        "roots": len(rows),
        "coverage": float(np.mean([r.final_coverage for r in results])),
        "per_root_mean": {k: mean(k) for k in keys},
        "root_value": {
            "mean_pred": float(values.mean()),
            "mean_return": float(returns.mean()),
            "corr": float(np.corrcoef(values, returns)[0, 1]) if values.std() > 0 and returns.std() > 0 else None,
        },
    }


PROBE_FIGURES = ("rho_reward", "rho_q", "rho_prior", "regret_reward", "regret_q", "regret_prior", "regret_search",
                 "regret_random", "reward_pred_std", "gain_std", "next_value_std", "rho_retest", "lift5_reward",
                 "lift5_q", "lift5_prior")
"""The per-root means a :class:`ValueProbe` reports (flat), with roots, coverage and root_value_corr
(``rho_retest`` is None with one draw)."""


class ValueProbe:
    """A few greedy episodes of a one-env agent with every ``every``-th root probed (module docstring)."""

    def __init__(self, agent: Any, make_env: Callable[[], Any], plans: Any, episodes: int, steps: int, every: int,
                 discount: float, horizon: int = 0, seed: int = 0, draws: int = 1,
                 leaf_value_weight: float = 1.0) -> None:
        if episodes < 1 or steps < 1 or every < 1 or horizon < 0 or draws < 1:
            raise ValueError("ValueProbe: episodes, steps, every and draws must be >= 1 and horizon >= 0")
        self.agent, self.make_env, self.plans = agent, make_env, plans
        self.episodes, self.steps, self.every, self.discount = episodes, steps, every, discount
        self.horizon, self.seed, self.draws, self.leaf_value_weight = horizon, seed, draws, leaf_value_weight

    def run_full(self) -> tuple[dict, list[dict]]:
        """(summarize_probe's summary, the per-root rows)."""
        from .evaluation import evaluate_agent

        rows: list[dict] = []
        episodes: list[dict] = []
        env_of: list[Any] = []

        def make_env() -> Any:
            env_of.append(self.make_env())
            return env_of[-1]

        probing = ProbingAgent(self.agent, env_of, self.every, self.horizon, self.discount, rows, episodes,
                               self.draws, self.leaf_value_weight)
        results = evaluate_agent(probing, make_env, self.plans, self.episodes, self.steps, self.seed, name="probe")
        return summarize_probe(rows, episodes, results, self.discount), rows

    def run(self) -> dict[str, Any]:
        """The flat figures of one probe (None where no root was probed)."""
        t0 = time.perf_counter()
        summary, _ = self.run_full()
        per = summary["per_root_mean"]
        out: dict[str, Any] = {k: per.get(k) for k in PROBE_FIGURES}
        out.update(roots=summary["roots"], coverage=summary["coverage"],
                   root_value_corr=summary["root_value"]["corr"], seconds=time.perf_counter() - t0)
        return out
