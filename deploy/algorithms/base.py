"""The plug-in interface of an algorithm (see deploy/algorithms/__init__.py for the calling code)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from shared.types import SegmentLayout

if TYPE_CHECKING:
    from deploy.config import TrainConfig


@runtime_checkable
class Algorithm(Protocol):
    """What an algorithm supplies to the generic system. Every method is pure construction: no Ray."""

    name: str
    """The value of the run config's ``algorithm`` field."""

    def check_config(self, cfg: TrainConfig) -> None:
        """Cross-section checks of a run config for this algorithm; raises ConfigError naming the key."""
        ...

    def layout(self, cfg: TrainConfig) -> SegmentLayout:
        """The segment layout every component of the run agrees on."""
        ...

    def replay_mode(self, cfg: TrainConfig) -> str:
        """``prioritized`` (sampled K-step windows) or ``on_policy`` (whole segments, consumed once); the
        one source of truth is ``replay.mode``, which ``check_config`` validates for the algorithm."""
        ...

    def make_env(self, cfg: TrainConfig, plans: Any, seed: int, max_steps: int | None = None) -> Any:
        """One environment (GoalEnv for goal decisions, a low-level env for PPO) on ``plans``."""
        ...

    def make_agent(self, cfg: TrainConfig, num_envs: int, rng: np.random.Generator, device: str = "cpu") -> Any:
        """A :class:`shared.core.Agent` for ``num_envs`` envs, with freshly initialised weights."""
        ...

    def truth(self, cfg: TrainConfig, seed: int = 0, targets: bool = True) -> Any:
        """The ground-truth probe ``truth(env, info) -> fields`` (actors.rollout.Truth); ``seed`` is the
        worker's, for a probe that samples; ``targets=False`` for a worker that stores nothing (evaluation):
        only what scoring reads, none of the training-only targets (goal gains, branches: their env copies)."""
        ...

    def temperature(self, cfg: TrainConfig) -> Any:
        """weight version -> acting temperature."""
        ...

    def make_trainer(self, cfg: TrainConfig, device: str) -> Any:
        """The learner math (learner.worker.TrainerLike)."""
        ...

    def make_batch_source(self, cfg: TrainConfig, client: Any, device: str = "cpu", depth: int = 0) -> Any:
        """The learner's batches over a replay client (learner.worker.BatchSource), prepared for ``device``
        with ``depth`` requests kept in flight."""
        ...

    def bind_learner(self, source: Any, worker: Any) -> None:
        """Connects the batch source to the learner worker that owns it (its step or weight version)."""
        ...

    def load_weights(self, agent: Any, trainer_state: dict[str, Any]) -> None:
        """Loads a checkpoint's trainer state (``state["trainer"]``) into an agent for evaluation."""
        ...
