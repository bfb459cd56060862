"""The rollout worker: N environments, one :class:`shared.core.Agent` acting on all of them as a batch,
segments to the replay. It knows no algorithm: SLAMuZero/MuZero (actors/muzero_agent.py: goal decisions,
batched search) and PPO (actors/ppo_agent.py: low-level moves, an LSTM policy) plug in as agents.

A plain class (deploy/ray_actors.py wraps it as the Ray actor ``rollout_worker_i``)::

    worker = RolloutWorker(envs, plans, agent, truth, replay, variables, cfg, layout, worker_id=0)
    while not stop:
        metrics = worker.run(cfg.decisions_per_call)   # acts, pushes segments, pulls weights when due
        worker.update()                                # optional explicit weight pickup

Per decision: ``agent.act()`` for all envs at once, then each env steps. The segment step stores what the
agent saw and chose (``ActStep.obs``/``fields``), the env's reward, and the ground-truth targets that
``truth(env, info)`` read at the time of that observation (true map, true pose, ...). Ground truth goes
only there: the agent gets the env's observation and the ``info`` without ``info["truth"]``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from shared.core import Agent
from shared.types import SegmentLayout

from .config import ActorsConfig
from .muzero_agent import block_no_progress  # noqa: F401  (re-exported: the goal-cooldown rule)
from .segments import Segment, SegmentBuilder, StepRecord

log = logging.getLogger(__name__)

Truth = Callable[[Any, dict | None], dict[str, Any]]
"""(env, info of the step just taken or None after a reset) -> the ground-truth fields of the segment step
whose observation is the env's current one (training targets only; e.g. true_map, true_pose)."""

_MAX_BAD_PLANS = 20
TIMING_KEYS = ("env_s", "plan_s", "observe_s", "inference_s", "search_s", "segment_s", "insert_s")


def without_truth(info: dict | None) -> dict:
    """What an agent may read of a step's info: everything but ground truth."""
    if not info:
        return {}
    return {k: v for k, v in info.items() if k != "truth"}


def no_truth(env: Any, info: dict | None) -> dict[str, Any]:
    return {}


class RolloutWorker:
    def __init__(
        self,
        envs: Sequence[Any],
        plans: Any,
        agent: Agent,
        truth: Truth,
        replay: Any,
        variables: Any,
        cfg: ActorsConfig,
        layout: SegmentLayout,
        worker_id: int = 0,
        eval_mode: bool = False,
        seed: int | None = None,
        temperature: Callable[[int], float] = lambda version: 1.0,
        incarnation: int = 0,
    ) -> None:
        """``incarnation`` (> 0 for a restarted worker) keeps its episode ids apart from its predecessor's."""
        self.envs, self.plans, self.agent, self.truth = list(envs), plans, agent, truth
        self.replay, self.variables, self.cfg, self.layout = replay, variables, cfg, layout
        self.worker_id, self.eval_mode = worker_id, eval_mode
        self.temperature = temperature  # weight version -> acting temperature (search.temperature_schedule)
        self.rng = np.random.default_rng(cfg.seed + 1000 * worker_id if seed is None else seed)
        self.version = -1
        self.decisions = 0
        self.frames = 0
        self.skipped_plans: list[str] = []
        self._pending: list[Segment] = []
        self._episode_counter = incarnation * 1_000_000  # episode id = worker_id * 10^12 + this counter
        self._since_update = 0
        self.last_map_sample: dict[str, Any] | None = None
        n = len(self.envs)
        self._builders = [SegmentBuilder(layout, worker_id, e) for e in range(n)]
        self._truth: list[dict[str, Any]] = [{} for _ in range(n)]
        self._ep = [self._new_episode_stats() for _ in range(n)]
        self.update(force=True)
        for e in range(n):
            self._reset_env(e)

    # -- weights -----------------------------------------------------------------------------
    def update(self, wait: bool = False, force: bool = False) -> int:
        """Pulls the newest weights when their version differs from ours; returns the version in use."""
        if self.variables is None:
            return self.version
        version, weights = self.variables.get_variables()
        if force or version != self.version:
            self.agent.set_weights(weights)
            self.version = int(version)
            on_version = getattr(self.agent, "on_weight_version", None)
            if on_version is not None:  # e.g. MuZero's simulations schedule by learner step
                on_version(self.version)
        self._since_update = 0
        return self.version

    # -- episodes ----------------------------------------------------------------------------
    @staticmethod
    def _new_episode_stats() -> dict[str, Any]:
        return {"return": 0.0, "decisions": 0, "frames": 0, "planner_failures": 0, "plan": ""}

    def _reset_env(self, e: int) -> None:
        """Starts a new episode on a fresh plan; a plan that fails to load or reset is logged and skipped."""
        for _ in range(_MAX_BAD_PLANS):
            name = "?"
            try:
                plan = self.plans.sample(self.rng) if self.plans is not None else None
                name = getattr(plan, "name", "?")
                env_obs = self.envs[e].reset(seed=int(self.rng.integers(2**31)), plan=plan)
                break
            except Exception as exc:  # a bad floor plan must not take the worker down
                log.error("worker %d env %d: skipping floor plan %s: %s", self.worker_id, e, name, exc)
                self.skipped_plans.append(f"{name}: {exc}")
        else:
            raise RuntimeError(
                f"worker {self.worker_id}: {_MAX_BAD_PLANS} floor plans in a row failed; "
                f"last: {self.skipped_plans[-1]}"
            )
        self._episode_counter += 1
        self._builders[e].start_episode(self.worker_id * 10**12 + self._episode_counter)
        self.agent.begin_episode(e, env_obs)
        self._truth[e] = self.truth(self.envs[e], None)
        self._ep[e] = self._new_episode_stats()
        self._ep[e]["plan"] = name

    def _finish_episode(self, e: int, info: dict) -> dict[str, Any]:
        world = getattr(self.envs[e], "world", None)
        st = self._ep[e]
        out = {
            "worker_id": self.worker_id,
            "env_id": e,
            "plan": st["plan"],
            "coverage": float(info.get("coverage", getattr(world, "coverage", 0.0))),
            "covered_m2": float(info.get("covered_m2", getattr(world, "covered_m2", 0.0))),
            "steps": int(getattr(world, "steps", st["frames"])),
            "collisions": int(getattr(world, "collisions", 0)),
            "planner_failures": st["planner_failures"],
            "decisions": st["decisions"],
            "return": st["return"],
            "weight_version": self.version,
        }
        summary = dict(self.agent.episode_summary(e) or {})
        estimate = summary.pop("map_estimate", None)
        pose, odom = summary.pop("pose_estimate", None), summary.pop("odom_at_decision", None)
        out.update(summary)
        then = self._truth[e].get("true_pose")  # the truth at the last decision's observation
        if estimate is not None and world is not None and then is not None and hasattr(world, "odom_pose"):
            from shared.world.slam_metrics import episode_figures

            out.update(episode_figures(estimate, pose, world, None if odom is None else then, odom))
        if estimate is not None and e == 0:
            # the estimate after the last decision vs the truth it was trained towards
            true_map = self.truth(self.envs[e], info).get("true_map")
            if true_map is not None:
                self.last_map_sample = out["map_sample"] = {
                    "predicted": np.asarray(estimate, np.float16), "true": true_map, "plan": st["plan"]}
        return out

    # -- acting ------------------------------------------------------------------------------
    def run(self, num_decisions: int) -> dict[str, Any]:
        """``num_decisions`` batched decisions over all envs; returns metrics and finished episodes."""
        t0 = time.perf_counter()
        frames0, episodes, segments, map_sample = self.frames, [], 0, None
        timings = dict.fromkeys(TIMING_KEYS, 0.0)
        temperature = self.temperature(max(self.version, 0))
        for _ in range(num_decisions):
            step = self.agent.act(greedy=self.eval_mode, temperature=temperature)
            for k, v in step.timings.items():
                timings[k] = timings.get(k, 0.0) + v
            ended = False
            for e, env in enumerate(self.envs):
                ta = time.perf_counter()
                try:
                    env_obs, reward, term, trunc, info = env.step(int(step.actions[e]), **step.env_kwargs[e])
                except Exception as exc:  # a plan that breaks mid-episode: drop the episode, keep going
                    log.error("worker %d env %d: episode on %s failed: %s", self.worker_id, e,
                              self._ep[e]["plan"], exc)
                    self.skipped_plans.append(f"{self._ep[e]['plan']}: {exc}")
                    self._reset_env(e)
                    continue
                tb = time.perf_counter()
                timings["env_s"] += tb - ta
                timings["plan_s"] += float((info.get("timing") or {}).get("plan_s", 0.0))
                done = bool(term or trunc)
                n_frames = int(info.get("low_level_steps", 1))
                self.frames += n_frames
                st = self._ep[e]
                st["return"] += float(reward)
                st["decisions"] += 1
                st["frames"] += n_frames
                st["planner_failures"] += int(info.get("planner") == "unreachable")
                seen = {**without_truth(info), "time_limit": bool(trunc and not term)}
                extra = self.agent.observe(e, env_obs, float(reward), done, seen) or {}
                tc = time.perf_counter()
                timings["observe_s"] += tc - tb
                if not self.eval_mode:
                    fields = {**step.fields[e], **extra, "reward": float(reward), **self._truth[e]}
                    rec = StepRecord(step.obs[e], fields, done, max(self.version, 0))
                    self._pending += self._builders[e].add(rec)
                timings["segment_s"] += time.perf_counter() - tc
                if done:
                    ended = True
                    ep = self._finish_episode(e, info)
                    map_sample = ep.pop("map_sample", map_sample)
                    episodes.append(ep)
                    if not self.eval_mode:
                        self._pending += self._builders[e].end_episode()
                    self._reset_env(e)
                else:
                    td = time.perf_counter()
                    self._truth[e] = self.truth(env, info)
                    timings["segment_s"] += time.perf_counter() - td
            self.decisions += 1
            self._since_update += 1
            if len(self._pending) >= self.cfg.push_batch:
                ti = time.perf_counter()
                segments += self._flush()
                timings["insert_s"] += time.perf_counter() - ti
            due = self.cfg.weight_update_every and self._since_update >= self.cfg.weight_update_every
            if due or (ended and self.cfg.update_at_episode_end):
                self.update()
                temperature = self.temperature(max(self.version, 0))
        if self._pending:
            ti = time.perf_counter()
            segments += self._flush()
            timings["insert_s"] += time.perf_counter() - ti
        dt = max(time.perf_counter() - t0, 1e-9)
        frames = self.frames - frames0
        timings["env_s"] -= timings["plan_s"]  # env_s: world stepping and the rest of the env, without planning
        return {
            "worker_id": self.worker_id,
            "frames": frames,
            "decisions": num_decisions * len(self.envs),
            "frames_per_s": frames / dt,
            "decisions_per_s": num_decisions * len(self.envs) / dt,
            "segments": segments,
            "episodes": episodes,
            "weight_version": self.version,
            "skipped_plans": len(self.skipped_plans),
            "map_sample": map_sample,
            "seconds": dt,
            "timings": timings,
        }

    def _flush(self) -> int:
        batch, self._pending = self._pending, []
        if self.replay is not None:
            self.replay.insert_many(batch)
        return len(batch)

    def get_version(self) -> int:
        return self.version

    def get_map_sample(self) -> dict[str, Any] | None:
        return self.last_map_sample
