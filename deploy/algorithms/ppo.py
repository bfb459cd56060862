"""The PPO CNN-LSTM explorer: low-level moves from stacked egocentric local maps, whole segments served
once by the on-policy replay, E epochs of clipped PPO per learner step (docs/ppo.md)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from shared.config import ConfigError
from shared.types import SegmentLayout

if TYPE_CHECKING:
    from deploy.config import TrainConfig


class PPOAlgorithm:
    name = "ppo"

    def check_config(self, cfg: TrainConfig) -> None:
        if cfg.replay.mode != "on_policy":
            raise ConfigError(f"replay.mode: algorithm 'ppo' trains on whole segments: needs 'on_policy', "
                              f"got {cfg.replay.mode!r}")
        if cfg.run.learner.prefetch != 0:
            raise ConfigError("run.learner.prefetch: must be 0 for ppo (a prefetched batch would be taken under "
                              f"an older weight version), got {cfg.run.learner.prefetch}")
        if not cfg.world.local_map.enabled:
            raise ConfigError("world.local_map.enabled: the PPO agent observes the egocentric local map")
        if cfg.model.gain_input:
            raise ConfigError("model.gain_input: a goal-mode input of SLAMuZero/MuZero; the PPO agent moves low-level")
        if cfg.branch_value.enabled:
            raise ConfigError("branch_value.goals: goal branches are targets of SLAMuZero/MuZero's v(s'); PPO has none "
                              "(set it to 0)")
        from shared.world.lowlevel import observation_shape

        observation_shape(cfg.world, cfg.ppo.env)  # raises a ConfigError naming the field
        t = cfg.ppo.train
        if t.segments_per_batch < t.minibatches:
            raise ConfigError(f"ppo.train.segments_per_batch: {t.segments_per_batch} segments cannot make "
                              f"{t.minibatches} minibatches")

    def layout(self, cfg: TrainConfig) -> SegmentLayout:
        from actors.ppo_agent import ppo_layout

        return ppo_layout(cfg.world, cfg.ppo.env, cfg.ppo.net, cfg.actors.segment_length)

    def replay_mode(self, cfg: TrainConfig) -> str:
        return cfg.replay.mode  # check_config insists on "on_policy"

    def make_env(self, cfg: TrainConfig, plans: Any, seed: int, max_steps: int | None = None) -> Any:
        from shared.world.lowlevel import LowLevelEnv
        from shared.world.world import ExploreWorld

        world_cfg, env_cfg = cfg.world, cfg.ppo.env
        if max_steps is not None:
            # evaluation: exactly T moves, as every agent is scored; the 95 % early end is a training setting
            world_cfg = dataclasses.replace(world_cfg, max_steps=max_steps)
            env_cfg = dataclasses.replace(env_cfg, terminate_coverage=1.0)
        return LowLevelEnv(ExploreWorld(world_cfg, plans, seed=seed), env_cfg)

    def make_agent(self, cfg: TrainConfig, num_envs: int, rng: np.random.Generator, device: str = "cpu") -> Any:
        from actors.ppo_agent import PPOAgent, build_ppo_net

        return PPOAgent(build_ppo_net(cfg.world, cfg.ppo.env, cfg.ppo.net, seed=cfg.run.seed), num_envs, rng,
                        device)

    def truth(self, cfg: TrainConfig, seed: int = 0, targets: bool = True) -> Any:
        from actors.ppo_agent import ppo_truth

        return ppo_truth

    def temperature(self, cfg: TrainConfig) -> Any:
        return lambda version: 1.0

    def make_trainer(self, cfg: TrainConfig, device: str) -> Any:
        from actors.ppo_agent import build_ppo_net
        from learner.ppo.trainer import PPOTrainer

        return PPOTrainer(build_ppo_net(cfg.world, cfg.ppo.env, cfg.ppo.net, seed=cfg.run.seed), cfg.ppo.train,
                          device)

    def make_batch_source(self, cfg: TrainConfig, client: Any, device: str = "cpu", depth: int = 0) -> Any:
        from learner.ppo.source import PPOBatchSource

        t = cfg.ppo.train
        return PPOBatchSource(client, t.segments_per_batch, t.take_timeout_s, t.min_segments,
                              max_version_lag=cfg.replay.max_version_lag)

    def bind_learner(self, source: Any, worker: Any) -> None:
        source.bind(lambda: worker.version)  # takes name the learner's current version (staleness)

    def load_weights(self, agent: Any, trainer_state: dict[str, Any]) -> None:
        from actors.ppo_agent import load_trainer_weights

        load_trainer_weights(agent, trainer_state)

    def segments_per_batch(self, cfg: TrainConfig) -> int:
        return cfg.ppo.train.min_segments or cfg.ppo.train.segments_per_batch


PPO = PPOAlgorithm()
