"""SLAMuZero and MuZero (``model.kind``): goal decisions searched with the learned model, K-step windows
sampled from the prioritized replay."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from shared.config import ConfigError
from shared.types import SegmentLayout

if TYPE_CHECKING:
    from deploy.config import TrainConfig
    from shared.world.goal_config import GoalConfig


def env_goal_config(cfg: TrainConfig) -> GoalConfig:
    """The GoalConfig of the run's envs: ``cfg.goal``, with the gain estimate observed when h reads it
    (``model.gain_input``). Anything that builds a GoalEnv for a MuZero/SLAMuZero config by hand uses this."""
    import dataclasses

    if cfg.model.gain_input and not cfg.goal.gain_estimate:
        return dataclasses.replace(cfg.goal, gain_estimate=True)
    return cfg.goal


def check_sensing(cfg: TrainConfig) -> None:
    """scan/rgb: the world's scan patch and map extent are the ones the network is built for."""
    o, sp, wm = cfg.model.observation, cfg.world.scan_patch, cfg.world.map
    if cfg.model.mapper.manhattan and o.frame_mode and cfg.model.has_slam:  # (a model without the mapper ignores it)
        if o.mode != "scan":
            raise ConfigError(f"model.mapper.manhattan: the {o.mode} mode senses no range scan, so no wall compass: "
                              "set it to false")
        if not cfg.world.wall_compass:
            raise ConfigError("model.mapper.manhattan: needs world.wall_compass: true (the frames' wall compass)")
    if not o.frame_mode:
        return
    extent = wm.size * wm.resolution
    if abs(o.pose_scale_m - extent) > 1e-6:
        raise ConfigError(
            f"model.observation.pose_scale_m: {o.pose_scale_m} must equal the map extent world.map.size x "
            f"resolution = {extent:g} m in the {o.mode} mode (the network registers its map over it)"
        )
    if o.mode == "rgb" and not cfg.model.has_slam:
        return  # the MuZero ablation on RGB reads no patch
    if not sp.enabled:
        raise ConfigError(f"world.scan_patch.enabled: the {o.mode} mode needs the scan patch (set it to true)")
    for ours, theirs in (("patch_rows", "rows"), ("patch_cols", "cols"), ("patch_resolution_m", "resolution_m")):
        if abs(getattr(o, ours) - getattr(sp, theirs)) > 1e-9:
            raise ConfigError(
                f"model.observation.{ours}: {getattr(o, ours)} differs from world.scan_patch.{theirs} = "
                f"{getattr(sp, theirs)}"
            )


class MuZeroAlgorithm:
    name = "muzero"
    supports_reanalyse = True  # make_batch_source takes a reanalyse pool (the reanalyse: section)
    supports_value_probe = True  # its agent answers actors/value_probe.py (run.probe_every_steps)

    def check_config(self, cfg: TrainConfig) -> None:
        goal_actions = cfg.goal.grid * cfg.goal.grid
        if goal_actions != cfg.model.num_actions:
            raise ConfigError(
                f"model.num_actions: {cfg.model.num_actions} does not match goal.grid^2 = {goal_actions}"
            )
        if cfg.actors.segment_tail and cfg.actors.segment_tail < cfg.learner.unroll_steps:
            raise ConfigError(
                f"actors.segment_tail: {cfg.actors.segment_tail} is shorter than learner.unroll_steps "
                f"= {cfg.learner.unroll_steps}; windows would run out of targets"
            )
        if cfg.model.observation.mode == "rgb" and not cfg.world.camera.rgb:
            raise ConfigError("world.camera.rgb: the rgb observation mode needs the camera (set it to true)")
        check_sensing(cfg)
        if cfg.actors.planning_map == "slam" and not cfg.model.has_slam:
            raise ConfigError(
                "actors.planning_map: 'slam' needs model.kind = slamuzero (MuZero has no decoder)"
            )
        aux_terms = [p for p in cfg.learner.extra_losses if p.startswith("learner.aux_losses:GoalGain")]
        if aux_terms and not cfg.goal_gain.enabled:
            raise ConfigError(
                f"learner.extra_losses.{aux_terms[0]}: trains aux/goal_gain, which needs goal_gain.enabled: true"
            )
        branch_terms = [p for p in cfg.learner.extra_losses if p.startswith("learner.aux_losses:Branch")]
        if branch_terms and not cfg.branch_value.enabled:
            raise ConfigError(
                f"learner.extra_losses.{branch_terms[0]}: trains aux/branch_*, which needs branch_value.goals >= 2"
            )
        if cfg.branch_value.goals > cfg.model.num_actions:
            raise ConfigError(f"branch_value.goals: {cfg.branch_value.goals} is more than model.num_actions "
                              f"= {cfg.model.num_actions}")
        mode = cfg.replay.mode
        if mode != "prioritized":
            raise ConfigError(
                f"replay.mode: algorithm 'muzero' samples K-step windows: needs 'prioritized', got {mode!r}"
            )

    def layout(self, cfg: TrainConfig) -> SegmentLayout:
        from shared.networks.observation import ObservationSpec

        tail = cfg.actors.segment_tail or (cfg.learner.unroll_steps + cfg.learner.td_steps)
        return SegmentLayout(
            length=cfg.actors.segment_length,
            tail=tail,
            num_actions=cfg.model.num_actions,
            map_size=cfg.model.observation.map_size,
            obs_shapes=ObservationSpec.from_config(cfg.model).obs_shapes(),
            # Reanalyse reads observations up to t + K + n: stored for the tail too unless switched off
            tail_obs=cfg.reanalyse.enabled and cfg.reanalyse.tail_observations,
            # the per-goal gain target of every core step (goal_gain.enabled; learner/aux_losses.py trains it),
            # and the mapper's per-frame targets (scan/rgb SLAMuZero: aux/frame_true_pose, ...)
            core_shapes=((("aux/goal_gain", (cfg.model.num_actions,), "float32"),) if cfg.goal_gain.enabled else ())
            + cfg.branch_value.core_shapes()  # counterfactual branches (actors/branch_value.py)
            + ObservationSpec.from_config(cfg.model).core_shapes(),
        )

    def replay_mode(self, cfg: TrainConfig) -> str:
        return cfg.replay.mode  # check_config insists on "prioritized"

    def make_env(self, cfg: TrainConfig, plans: Any, seed: int, max_steps: int | None = None) -> Any:
        import dataclasses

        from shared.world.goal import GoalEnv
        from shared.world.world import ExploreWorld

        world_cfg = cfg.world if max_steps is None else dataclasses.replace(cfg.world, max_steps=max_steps)
        return GoalEnv(ExploreWorld(world_cfg, plans, seed=seed), env_goal_config(cfg))

    def make_agent(self, cfg: TrainConfig, num_envs: int, rng: np.random.Generator, device: str = "cpu") -> Any:
        from actors.agent import SearchAgent
        from actors.model import ConfiguredSearch, TorchPolicyModel
        from actors.muzero_agent import MuZeroAgent
        from actors.slam_carry import next_carry
        from shared.networks.observation import ObservationSpec, build_observation

        model = TorchPolicyModel(cfg.model, cfg.learner.discount, device)
        # version v was published at learner step v * W: the simulations schedule is by learner step
        steps = cfg.run.learner.publish_every
        search = SearchAgent(model, ConfiguredSearch(cfg.search, steps), cfg.model.num_actions, rng)
        spec = ObservationSpec.from_config(cfg.model)

        def observe(frames: Any, env_obs: dict, carry: dict | None) -> dict:
            return build_observation(frames, env_obs, carry, spec)

        def carry_fn(obs: dict, rows: dict, prev: dict | None) -> dict | None:
            return next_carry(obs, rows, spec, prev)

        import inspect

        from shared.world.goal import GoalEnv

        corrects = "pose_correction" in inspect.signature(GoalEnv.step).parameters  # once GoalEnv takes it
        a = cfg.actors
        return MuZeroAgent(search, observe, num_envs, a.planning_map, a.goal_cooldown, a.min_map_gain_cells,
                           carry_fn=carry_fn, pose_correction=corrects)

    def truth(self, cfg: TrainConfig, seed: int = 0, targets: bool = True) -> Any:
        from actors.truth import muzero_truth
        from shared.networks.observation import ObservationSpec

        if not targets:  # the true map and pose that scoring reads (slam figures), no goal gains nor branches
            return muzero_truth(cfg.model.observation.map_size)
        return muzero_truth(cfg.model.observation.map_size, cfg.goal_gain, ObservationSpec.from_config(cfg.model),
                            cfg.branch_value, cfg.learner.discount, seed)

    def temperature(self, cfg: TrainConfig) -> Any:
        # version v was published at learner step v * W: the search's schedule is by learner step
        every = cfg.run.learner.publish_every
        return lambda version: cfg.search.temperature_at(version * every)

    def make_trainer(self, cfg: TrainConfig, device: str) -> Any:
        from learner.trainer import Trainer

        return Trainer(cfg.model, cfg.learner, device)

    def make_batch_source(
        self, cfg: TrainConfig, client: Any, device: str = "cpu", depth: int = 0, reanalyse: Any = None
    ) -> Any:
        return WindowBatchSource(client, cfg, depth=depth, device=device, reanalyse=reanalyse)

    def bind_learner(self, source: Any, worker: Any) -> None:
        source.learner_step = lambda: worker.step_count  # the IS exponent anneals by learner step
        source.learner_version = lambda: worker.version  # dates each batch: the targets' version lag

    def segments_per_batch(self, cfg: TrainConfig) -> int:
        return 0  # windows are sampled, not whole segments

    def load_weights(self, agent: Any, trainer_state: dict[str, Any]) -> None:
        agent.model.net.load_state_dict(trainer_state["model"])


class WindowBatchSource:
    """The learner's BatchSource over a ReplayClient: the shards cut the K-step windows
    (learner.window_cutter.WindowCutter, handed to them with each request); ``depth`` requests stay in
    flight to every shard (replay/prefetch.py); each batch is copied once into a preallocated, reused batch
    (pinned on CUDA). ``learner_step`` (a callable, set by the builder) anneals the IS exponent.

    With ``reanalyse`` (a learner.reanalyse_worker.ReanalysePool) ``reanalyse.windows_per_batch(B)`` windows of
    each batch come from it, with fresh targets, and the rest from the replay as before; the IS weights are
    recomputed over the merged batch from each window's draw probability P(i) ((N P)^-beta / max: N cancels).
    ``learner_version`` (a callable, set by the builder) dates the batch: :meth:`metrics` reports the
    weight-version lag of its targets (learner version minus the acting version, or minus the target version
    for reanalysed windows) and the fraction of targets the reanalysis refreshed."""

    def __init__(self, client: Any, cfg: TrainConfig, depth: int = 0, device: str = "cpu",
                 reanalyse: Any = None) -> None:
        import threading

        from learner.batch_buffer import BatchBuffer
        from learner.window_cutter import WindowCutter
        from replay.prefetch import WindowPrefetcher

        c = cfg.learner
        self.client, self.cfg, self.reanalyse = client, cfg, reanalyse
        self.num_reanalysed = cfg.reanalyse.windows_per_batch(c.batch_size) if reanalyse is not None else 0
        main = c.batch_size - self.num_reanalysed
        self.cutter = WindowCutter(c.unroll_steps, c.td_steps, c.discount, versions=True)
        self.prefetcher = WindowPrefetcher(client, main, self.cutter, depth) if main > 0 else None
        self.buffer = BatchBuffer(device)
        self.learner_step: Any = None
        self.learner_version: Any = None
        # waiting for the shards' windows, for the reanalysed part, and the copy into the batch
        self.timings = {"sample_s": 0.0, "reanalyse_wait_s": 0.0, "window_s": 0.0}
        self._lock = threading.Lock()  # the prefetch thread adds, the training thread reads metrics
        self._window: dict[str, float] = {}
        self._total: dict[str, float] = {}
        self._main: Any = None  # see sample_batch

    def sample_batch(self) -> tuple[Any, Any]:
        import time

        from learner.window_cutter import split_meta
        from replay.client import importance_weights

        step = self.learner_step() if self.learner_step is not None else None
        t0 = time.perf_counter()
        parts, keys, probs, weights = [], [], [], None
        if self.prefetcher is not None:
            # a batch sampled before the reanalysed part timed out (rate limiter) is kept for the retry
            wb, self._main = self._main or self.prefetcher.get(learner_step=step), None
            parts, keys, probs, weights = list(wb.parts), [wb.keys], [wb.probabilities], wb.weights
        t1 = time.perf_counter()
        try:
            rean = self.reanalyse.get() if self.num_reanalysed else None
        except TimeoutError:
            self._main = wb if self.prefetcher is not None else None
            raise
        t2 = time.perf_counter()
        if rean is not None:
            parts.append(rean["arrays"])
            keys.append(rean["keys"])
            probs.append(rean["probabilities"])
            weights = importance_weights(np.concatenate(probs), 1, self.cfg.replay.beta_at(step))
        split = [split_meta(p) for p in parts]
        batch = self.buffer.fill([a for a, _ in split], weights)
        self._record([m for _, m in split], rean)
        self.timings["sample_s"] += t1 - t0
        self.timings["reanalyse_wait_s"] += t2 - t1
        self.timings["window_s"] += time.perf_counter() - t2
        return batch, np.concatenate(keys)

    def _record(self, metas: list[dict[str, np.ndarray]], rean: dict[str, Any] | None) -> None:
        """Adds this batch's version lags (and reanalysis counts) to the report window."""
        if self.learner_version is None:
            return
        version = float(self.learner_version())
        acting = np.concatenate([m["weight_version"] for m in metas]).astype(np.float64)
        target = np.concatenate([m.get("target_version", m["weight_version"]) for m in metas]).astype(np.float64)
        add = {"windows": float(len(acting)), "lag_acting": float((version - acting).sum()),
               "lag_target": float((version - target).sum())}
        if rean is not None:
            st = rean["stats"]
            add.update(reanalysed=st["windows"], lag_reanalyse=st["windows"] * (version - rean["target_version"]),
                       **{f"r_{k}": st[k] for k in ("real_steps", "policy_refreshed", "value_bootstrapped",
                                                    "value_refreshed")})
        with self._lock:
            for acc in (self._window, self._total):
                for k, v in add.items():
                    acc[k] = acc.get(k, 0.0) + v

    @staticmethod
    def _figures(acc: dict[str, float]) -> dict[str, float]:
        if not acc.get("windows"):
            return {}
        w = acc["windows"]
        out = {"lag/acting": acc["lag_acting"] / w, "lag/target": acc["lag_target"] / w}
        if acc.get("reanalysed"):
            r = acc["reanalysed"]
            out.update({
                "lag/reanalyse": acc["lag_reanalyse"] / r,
                "reanalyse/fraction": r / w,
                "reanalyse/policy_refreshed": acc["r_policy_refreshed"] / max(acc["r_real_steps"], 1.0),
                "reanalyse/value_refreshed": acc["r_value_refreshed"] / max(acc["r_value_bootstrapped"], 1.0),
            })
        return out

    def metrics(self) -> dict[str, float]:
        """Means over the batches since the last call: ``lag/acting`` (learner version minus the version
        that played each window), ``lag/target`` (the same, but the target version for reanalysed windows),
        ``lag/reanalyse``, ``reanalyse/fraction`` of windows reanalysed and the fractions of their real
        steps whose policy / bootstrapped value target was refreshed. The learner adds them to its metrics
        (run log columns ``lag_acting``, ...)."""
        with self._lock:
            acc, self._window = self._window, {}
        return self._figures(acc)

    def stats(self) -> dict[str, float]:
        """The same figures over the whole run so far."""
        with self._lock:
            return self._figures(dict(self._total))

    def update_priorities(self, keys: Any, priorities: np.ndarray) -> None:
        self.client.update_priorities(keys, priorities, wait=False)


MUZERO = MuZeroAlgorithm()
